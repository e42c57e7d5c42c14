/// @file
/// Real geometry for the evaluation and examples: LINEMOD camera, LM-O keypoints, Tango and the SPEED camera.
///
/// Generated once from the repository's data/semantic_keypoints_3d_mm.json, data/speed_tango_geometry.json
/// and data/lmo_duck_purse_instance.json (sources in data/README.md) by printing every double with Python
/// repr(), which round-trips exactly; tests/test_replica.cpp checks every figure against those files. Millimetres were converted to metres
/// as x_mm / 1000.0 (one correctly rounded IEEE division, the same the test performs).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"

namespace conformal_pose {
namespace detail {
inline PinholeCamera<double> camera_from_rows(const double (&K)[3][3]) {
  Eigen::Matrix3d k;
  k << K[0][0], K[0][1], K[0][2], K[1][0], K[1][1], K[1][2], K[2][0], K[2][1], K[2][2];
  return PinholeCamera<double>(k);
}
inline std::vector<Eigen::Vector3d> points_from_rows(const double (*p)[3], std::size_t count) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(count);
  for (std::size_t i = 0; i < count; ++i) out.emplace_back(p[i][0], p[i][1], p[i][2]);
  return out;
}
}  // namespace detail

namespace evaluation {

// ---------------------------------------------------------------------------------------------
// LINEMOD / LM-O camera. Source: the LINEMOD camera matrix (Hinterstoisser et al., ACCV 2012; the K of
// the BOP LM-O camera.json), as stored in data/lmo_duck_purse_instance.json "camera_K".

inline constexpr double kLinemodK[3][3] = {
    {572.4114, 0.0, 325.2611},
    {0.0, 573.57043, 242.04899},
    {0.0, 0.0, 1.0},
};
inline constexpr int kLinemodImageWidth = 640;
inline constexpr int kLinemodImageHeight = 480;

// ---------------------------------------------------------------------------------------------
// LM-O semantic 3D keypoints, object frame, METRES. Source: data/semantic_keypoints_3d_mm.json key "lmo"
// (millimetres), the keypoints of Yang & Pavone, CVPR 2023, from github.com/NVlabs/ConformalKeypoint
// keypoint/kpts3d.json. Only the 8 LM-O objects; keys are BOP object ids.

/// BOP id 1 (ape), 9 keypoints.
inline constexpr double kLmoApeKeypointsM[9][3] = {
    {-0.001288366655508677, 0.003129533290863037, 0.04569646581013997},
    {0.021095966974894204, -0.0017706999778747557, 0.012331933339436848},
    {0.03112159983317057, -0.02465006637573242, -0.011980166753133136},
    {0.03683056640625, -0.014924833297729492, -0.043927899678548175},
    {9.723335256179171e-05, -0.036055300394694005, -0.02895633316040039},
    {-0.0022716333468755083, 0.03866613388061523, -0.010237600008646647},
    {-0.03694150034586588, 0.003883399963378906, -0.02277626609802246},
    {0.008891633351643878, 0.020870566685994466, 0.018961099624633788},
    {-0.014561533292134601, 0.018190266291300453, -0.04347476577758789},
};
/// BOP id 5 (can), 8 keypoints.
inline constexpr double kLmoCanKeypointsM[8][3] = {
    {-0.006525433222452799, -0.08253346506754557, 0.01742066637674967},
    {-0.0028023000955581666, -0.04179730033874512, -0.06514384841918945},
    {0.04843893305460612, 0.007149933338165283, 0.01918400001525879},
    {-0.0472505989074707, 0.010961000442504882, 0.019541999816894532},
    {-0.04996250152587891, 0.010480199813842773, -0.09221269989013672},
    {0.04797869873046875, 0.007951900005340577, -0.09578160095214844},
    {0.004330599784851074, 0.06624559783935546, -0.07015699768066407},
    {0.008047566572825113, 0.08782953389485676, -8.0299973487854e-05},
};
/// BOP id 6 (cat), 10 keypoints.
inline constexpr double kLmoCatKeypointsM[10][3] = {
    {0.025542699813842773, 0.020381900787353517, 0.016557500839233397},
    {0.0164906005859375, 0.04284410095214844, 0.0017462999820709228},
    {0.03073593266805013, 0.032015232721964514, 0.002017900029818217},
    {0.012826299667358399, 0.009353099822998047, 0.05770029830932617},
    {-0.02093280029296875, 0.06360409927368164, 0.02607909965515137},
    {0.0002696000039577484, -0.05570819854736328, 0.024994699478149415},
    {0.020292800903320314, 0.017868200302124024, -0.05853010177612305},
    {-0.017397199630737305, 0.01796940040588379, -0.05764979934692383},
    {0.019033899307250978, -0.047417701721191405, -0.05762279891967773},
    {-0.02174530029296875, -0.04460430145263672, -0.05703900146484375},
};
/// BOP id 8 (driller), 11 keypoints.
inline constexpr double kLmoDrillerKeypointsM[11][3] = {
    {0.11451100158691406, -0.0045051666895548495, 0.08879219818115235},
    {-0.0031767999331156413, -0.030387566248575845, 0.07491746520996094},
    {-0.002053633272647858, 0.0283658332824707, 0.07203516642252603},
    {-0.04303396606445312, 1.2733320395151848e-05, 0.08933443450927735},
    {-0.10994833119710286, 0.0012970999889075755, 0.0627914326985677},
    {0.008844900131225585, -0.029966999053955078, 0.03338420104980469},
    {0.016663700103759765, 0.01697960090637207, 0.034248100280761716},
    {0.0368390998840332, 0.03122830009460449, -0.10236499786376953},
    {0.034927398681640624, -0.033090198516845706, -0.10209300231933593},
    {-0.04505009841918945, -0.02890279960632324, -0.10337100219726562},
    {-0.0440703010559082, 0.032314767201741534, -0.10244999949137369},
};
/// BOP id 9 (duck), 9 keypoints.
inline constexpr double kLmoDuckKeypointsM[9][3] = {
    {0.04476286697387695, 0.0008715333143870036, 0.021882333755493165},
    {0.02085076713562012, -0.012663866678873698, 0.026419733683268228},
    {0.021275400161743164, 0.012862500190734863, 0.026390300750732423},
    {-0.01549020004272461, 0.0006639999747276306, 0.03675220108032227},
    {-0.04134260177612305, 0.00011379999667406083, 0.0013524999618530274},
    {-0.009209033330281575, -0.031106300354003903, -0.01523513348897298},
    {-0.007377699851989746, 0.03420669937133789, -0.01736520004272461},
    {0.047891799926757815, 0.015793999671936034, -0.028491100311279296},
    {0.03983060073852539, -0.01939299964904785, -0.02189259910583496},
};
/// BOP id 10 (eggbox), 9 keypoints.
inline constexpr double kLmoEggboxKeypointsM[9][3] = {
    {0.0008489999771118164, -0.05152130126953125, 0.016728399276733398},
    {0.04739469909667969, -0.042855499267578125, 0.03032659912109375},
    {0.045929500579833984, 0.037299400329589845, 0.03383810043334961},
    {-0.04573759841918945, 0.04045389938354492, 0.031904699325561524},
    {-0.04546080017089844, -0.039872100830078125, 0.03165889930725098},
    {-0.0750186996459961, -0.018172800064086916, 0.0004923000037670136},
    {-0.07452940368652344, 0.021402200698852538, 0.005374899864196777},
    {0.07509230041503906, 0.01906730079650879, 0.007163599967956543},
    {0.07425240325927734, -0.019930700302124023, 0.006867800235748291},
};
/// BOP id 11 (glue), 10 keypoints.
inline constexpr double kLmoGlueKeypointsM[10][3] = {
    {-0.000585099995136261, 0.0036373999118804934, 0.08613990020751953},
    {0.010404800415039063, -0.02795899963378906, 0.02076110076904297},
    {-0.013366700172424317, -0.02456410026550293, 0.022245500564575197},
    {-0.016605899810791015, 0.014463500022888183, -0.012054400444030762},
    {0.017635400772094727, 0.014406100273132324, -0.010709699630737304},
    {0.015151700019836426, -0.02281399917602539, -0.06832849884033203},
    {0.01127649974822998, -0.03380450057983399, -0.08280509948730469},
    {0.014972000122070313, 0.03176910018920898, -0.082377197265625},
    {-0.012863800048828125, 0.03304959869384766, -0.08361139678955078},
    {-0.013343700408935547, -0.032339298248291015, -0.08378209686279296},
};
/// BOP id 12 (holepuncher), 10 keypoints.
inline constexpr double kLmoHolepuncherKeypointsM[10][3] = {
    {0.0451817512512207, -0.04128179931640625, -0.03663000106811523},
    {0.04305764961242676, 0.049018199920654294, -0.03663000106811523},
    {0.039985099792480466, 0.0497151985168457, 0.03324499893188477},
    {0.039985099792480466, -0.0455817985534668, 0.033715599060058596},
    {0.016941400527954103, -0.04343180084228516, -0.016204999923706054},
    {0.018485099792480468, 0.04471820068359375, -0.012535400390625},
    {-0.03741490173339844, 0.04864889907836914, -0.03985499954223633},
    {-0.039564899444580075, 0.048074100494384764, 0.0009950000047683717},
    {-0.03931999969482422, -0.0455817985534668, -0.0011549999713897706},
    {-0.029710300445556642, -0.054181800842285154, -0.037705001831054685},
};

/// One LM-O object: BOP id, name and its keypoints (rows of `keypoints_m`, metres).
struct LmoObjectGeometry {
  int bop_id;
  const char* name;
  std::size_t keypoint_count;
  const double (*keypoints_m)[3];
};

/// The 8 LM-O objects in BOP id order.
inline constexpr LmoObjectGeometry kLmoObjects[8] = {
    {1, "ape", 9, kLmoApeKeypointsM},
    {5, "can", 8, kLmoCanKeypointsM},
    {6, "cat", 10, kLmoCatKeypointsM},
    {8, "driller", 11, kLmoDrillerKeypointsM},
    {9, "duck", 9, kLmoDuckKeypointsM},
    {10, "eggbox", 9, kLmoEggboxKeypointsM},
    {11, "glue", 10, kLmoGlueKeypointsM},
    {12, "holepuncher", 10, kLmoHolepuncherKeypointsM},
};
inline constexpr std::size_t kLmoObjectCount = 8;

// ---------------------------------------------------------------------------------------------
// SPEED (Kelvins satellite pose estimation challenge): Tango keypoints and camera. Source:
// data/speed_tango_geometry.json, itself from github.com/wwhitecyan/satellite-pose-estimation ('Revisiting
// Monocular Satellite Pose Estimation With Transformer' folder: all_result.json keypoints, annos/wz_real.json);
// camera from the same repository's utils (focal 17.6 mm, pixel 5.86 um).
// Conventions there (checked by tests/test_replica.cpp on its 5 real images): x = K (R(q) X + t),
// q scalar-first, R(q) the active rotation.

inline constexpr double kSpeedK[3][3] = {
    {3003.4129692832767, 0.0, 960.0},
    {0.0, 3003.4129692832767, 600.0},
    {0.0, 0.0, 1.0},
};
inline constexpr int kSpeedImageWidth = 1920;
inline constexpr int kSpeedImageHeight = 1200;

/// Tango's 11 3D keypoints, object frame, metres.
inline constexpr double kTangoKeypointsM[11][3] = {
    {0.30531443180639595, -0.5789365328147589, 0.25084064329219374},
    {0.5447777012552748, 0.4896098588217239, 0.2527042917812688},
    {-0.5428973667440873, 0.4888589385025832, 0.25350052140860274},
    {0.3666281919575766, -0.3823462337812798, 0.3221231197241823},
    {0.3648084120091035, 0.38159211256229386, 0.3198573872530155},
    {-0.36705288820278714, 0.38095878832554714, 0.32031160558604727},
    {-0.3671484046314764, -0.3815359857639992, 0.3209066585512606},
    {0.3673520558953431, -0.2620043692501464, 0.001723572896525486},
    {0.36711999898725295, 0.30142490961836477, -0.00013418389188803165},
    {-0.36787140119087025, 0.3015820378676121, 0.0012482861217676527},
    {-0.3679806481789124, -0.2621021059553393, 0.0006999278181541126},
};
inline constexpr std::size_t kTangoKeypointCount = 11;

/// Per-keypoint detector error statistics stored beside the 3D points in the source, unlabelled there;
/// they read as the 2D error in pixels on SPEED test images ("keypoint_error_stats_from_source"). Used
/// only as a realistic noise scale for the SPEED replica.
inline constexpr double kTangoKeypointErrorMeanPx[11] = {
    0.9705188319846106, 1.0551473743626691, 0.8905717221826693, 0.7576069522483998,
    0.9575361626722229, 0.8201789751622832, 0.7271084095658203, 0.674815488898881,
    0.5452637283163043, 0.8354098435504798, 0.8325901196759747};
inline constexpr double kTangoKeypointErrorStdPx[11] = {
    0.29014084689618214, 0.5725481720452373, 0.36075444390282085, 0.387984994586431,
    0.5527389019477887, 0.275131401801732, 0.5006462763988285, 0.42080501389668273,
    0.16418994691328992, 0.504572061568409, 0.378711558827269};

// ---------------------------------------------------------------------------------------------

inline PinholeCamera<double> linemod_camera() { return detail::camera_from_rows(kLinemodK); }
inline Eigen::Vector2i linemod_image_size() { return Eigen::Vector2i(kLinemodImageWidth, kLinemodImageHeight); }
inline PinholeCamera<double> speed_camera() { return detail::camera_from_rows(kSpeedK); }
inline Eigen::Vector2i speed_image_size() { return Eigen::Vector2i(kSpeedImageWidth, kSpeedImageHeight); }

/// The LM-O object with this BOP id; throws conformal_pose::invalid_argument for any other id.
inline const LmoObjectGeometry& lmo_object(int bop_id) {
  for (const LmoObjectGeometry& o : kLmoObjects)
    if (o.bop_id == bop_id) return o;
  detail::throw_invalid("bop_id is not an LM-O object (1 5 6 8 9 10 11 12)", bop_id);
}
/// Keypoints of an LM-O object in metres.
inline std::vector<Eigen::Vector3d> lmo_keypoints_m(int bop_id) {
  const LmoObjectGeometry& o = lmo_object(bop_id);
  return detail::points_from_rows(o.keypoints_m, o.keypoint_count);
}
inline std::vector<Eigen::Vector3d> tango_keypoints_m() {
  return detail::points_from_rows(kTangoKeypointsM, kTangoKeypointCount);
}

}  // namespace evaluation
}  // namespace conformal_pose
