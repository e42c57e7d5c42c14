/// @file
/// Seeded replicas of the paper's LM-O and SPEED evaluations: real geometry, simulated keypoint detector.
///
/// Real LM-O / SPEED images and a trained network are not available here (docs/design.md 3), so each image
/// is a random pose of the real object in the real camera, and the detector's Gaussians are drawn from
/// the model in DetectorModel, whose every parameter is a named field so that the evaluation can print
/// it. The same seed gives the same data on every platform: only std::mt19937_64's raw output (fixed
/// by the C++ standard) is used, turned into uniforms and normals here rather than by the standard
/// distributions, whose algorithms are unspecified. (log, sqrt, exp, sin, cos come from libm: glibc is
/// correctly rounded in practice; another libm could differ in the last bit.)
///
/// Each image has its own engine, seeded from (seed, dataset, object, split, index) by splitmix64, so an
/// image does not change when the number of images asked for changes.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "conformal_pose/core/random.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/evaluation/geometry_data.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

namespace conformal_pose {
namespace evaluation {

// ---------------------------------------------------------------------------------------------
// Portable random numbers.

/// splitmix64 finaliser (Steele, Lea & Flood, OOPSLA 2014): decorrelates neighbouring seeds.
inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Seed of a derived stream: splitmix64 chained over the parts.
inline std::uint64_t derive_seed(std::uint64_t seed, std::uint64_t a, std::uint64_t b = 0, std::uint64_t c = 0,
                                 std::uint64_t d = 0) {
  std::uint64_t h = splitmix64(seed);
  h = splitmix64(h ^ a);
  h = splitmix64(h ^ b);
  h = splitmix64(h ^ c);
  return splitmix64(h ^ d);
}

/// Uniforms, normals and rotations from std::mt19937_64's raw 64-bit output, identical on every
/// standard library.
class PortableRandom {
 public:
  explicit PortableRandom(std::uint64_t seed) : engine_(seed) {}

  std::uint64_t bits() { return engine_(); }
  /// [0, 1) on the 2^-53 grid.
  double uniform01() { return uniform01_from_bits(bits()); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform01(); }
  /// Uniform integer in [0, n), unbiased (rejection of the incomplete last block).
  std::uint64_t index(std::uint64_t n) {
    if (n == 0) detail::throw_invalid("PortableRandom::index: n must be positive");
    const std::uint64_t limit = ~std::uint64_t(0) - (~std::uint64_t(0) % n);
    std::uint64_t x;
    do x = bits();
    while (x >= limit);
    return x % n;
  }
  /// Standard normal, Marsaglia's polar method (Marsaglia & Bray 1964): pairs, the second kept.
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u, v, s;
    do {
      u = 2.0 * uniform01() - 1.0;
      v = 2.0 * uniform01() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double f = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * f;
    has_spare_ = true;
    return u * f;
  }
  double normal(double mean, double stddev) { return mean + stddev * normal(); }
  /// exp(N(log median, log_sigma^2)): median `median`, spread `log_sigma` in log units.
  double lognormal(double median, double log_sigma) { return median * std::exp(log_sigma * normal()); }
  /// Uniform on SO(3): the unit quaternion of four standard normals (uniform on S^3).
  Eigen::Matrix3d rotation() {
    Eigen::Vector4d q;
    do
      for (int k = 0; k < 4; ++k) q(k) = normal();  // in order: a call's argument order is unspecified
    while (q.squaredNorm() < 1e-12);
    q.normalize();
    return Eigen::Quaterniond(q(0), q(1), q(2), q(3)).toRotationMatrix();
  }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

// ---------------------------------------------------------------------------------------------
// The simulated detector.

/// One scalar field of a model struct, by name: `real` or `integer` points at it. The one list of a
/// model's names, read by its describe(), by the CLI's `evaluate --detector` reader and by its
/// error messages.
template <class Model>
struct NamedField {
  const char* name;
  double Model::*real = nullptr;
  int Model::*integer = nullptr;
};

/// The errors a detector makes on a whole image of one object at once (DetectorModel), drawn once
/// per image: its severity for that object.
struct ImageErrors {
  /// Standard deviation of the shared offset o of every keypoint, per image axis (px).
  double offset_px = 0.0;
  /// Log-space standard deviation of the shared scale s about the keypoints' centroid.
  double scale_log_spread = 0.0;
  /// Standard deviation of the shared in-plane rotation phi about the centroid (degrees).
  double rotation_deg = 0.0;
  /// For an object with symmetries: the share of images whose predictions follow a symmetric
  /// equivalent T_gt * S instead of T_gt (S uniform over the non-identity transforms, drawn per
  /// image). A detector cannot tell those poses apart, so its labels follow whichever it saw in
  /// training.
  double symmetric_label_share = 0.0;

  /// The fields by name, in the order describe() prints them.
  static std::array<NamedField<ImageErrors>, 4> fields() {
    return {{{"offset_px", &ImageErrors::offset_px},
             {"scale_log_spread", &ImageErrors::scale_log_spread},
             {"rotation_deg", &ImageErrors::rotation_deg},
             {"symmetric_label_share", &ImageErrors::symmetric_label_share}}};
  }

  /// Throws invalid_argument naming the first bad field; `where` prefixes the names.
  void validate(const std::string& where) const {
    const auto nonnegative = [&](double v, const char* name) {
      if (!(v >= 0.0) || !std::isfinite(v)) detail::throw_invalid(where + "." + name + " must be >= 0", v);
    };
    nonnegative(offset_px, "offset_px");
    nonnegative(scale_log_spread, "scale_log_spread");
    nonnegative(rotation_deg, "rotation_deg");
    if (!(symmetric_label_share >= 0.0 && symmetric_label_share <= 1.0))
      detail::throw_invalid(where + ".symmetric_label_share must be in [0, 1]", symmetric_label_share);
  }
};

/// One object's fitted whole-image errors.
struct FittedImageErrors {
  int object_id;  ///< BOP id (LM-O), 0 for SPEED's Tango
  ImageErrors errors;
};

// The fitted detector parameters. tools/fit-replica.py writes the lines between BEGIN and END and
// checks them (--check); do not edit them by hand. The fit matches paper-unit (no symmetry
// handling, eps = 0.1, seed 1) to the paper's Table 3 per object (paper_results.hpp): offset_px to
// eta_t, rotation_deg to eta_R (the eggbox: symmetric_label_share, its rotation_deg the others'
// mean); LM-O's sigma_median_px and sigma_log_spread, one pair, from a grid for the paper's mean Acc,
// V_t and V_R. SPEED: scale_log_spread to eta_t and rotation_deg to eta_R on a grid, offset_px 0.
// Fixed, not fitted: LM-O's scale_log_spread 0.03; glue's symmetric_label_share 0 (the paper's glue
// row shows no collapse).
// BEGIN fitted by tools/fit-replica.py
// paper-unit on the fitted replica (seed 1, eps = 0.1) against paper_results.hpp:
//   ape: eta_t 70.59 % (paper 70.52), eta_R 91.27 % (paper 91.26)
//   can: eta_t 88.71 % (paper 88.73), eta_R 89.79 % (paper 89.98)
//   cat: eta_t 77.68 % (paper 77.28), eta_R 87.56 % (paper 87.55)
//   driller: eta_t 85.01 % (paper 85.09), eta_R 96.54 % (paper 96.62)
//   duck: eta_t 97.20 % (paper 97.18), eta_R 79.74 % (paper 79.70)
//   eggbox: eta_t 98.35 % (paper 98.36), eta_R 1.24 % (paper 1.46)
//   glue: eta_t 79.98 % (paper 79.73), eta_R 87.73 % (paper 87.76)
//   holepuncher: eta_t 72.57 % (paper 69.01), eta_R 86.99 % (paper 86.94)
//   LM-O mean Acc 65.03 % (paper 74.45), V_t 6.81 1e-3 m^3 (paper 8.6), V_R 99.6 1e3 deg^3 (paper 91.3)
//   SPEED: eta_t 86.75 % (paper 86.69), eta_R 88.85 % (paper 88.81)
inline constexpr double kLmoSigmaMedianPx = 1.0;
inline constexpr double kLmoSigmaLogSpread = 0.1;
inline constexpr FittedImageErrors kLmoImageErrors[8] = {
    {1, {1.85, 0.03, 4.01, 0.0}},
    {5, {2.23, 0.03, 4.29, 0.0}},
    {6, {1.74, 0.03, 3.64, 0.0}},
    {8, {0.68, 0.03, 1.16, 0.0}},
    {9, {0.73, 0.03, 5.11, 0.0}},
    {10, {15.07, 0.03, 4.81, 0.16}},
    {11, {5.38, 0.03, 8.68, 0.0}},
    {12, {3.8, 0.03, 6.75, 0.0}}};
inline constexpr double kSpeedSigmaLogSpread = 0.25;
inline constexpr FittedImageErrors kSpeedImageErrors = {0, {0.0, 0.0414, 5.62, 0.0}};
// END fitted by tools/fit-replica.py

/// The detector model. Per image and keypoint n (docs/design.md 3):
///   predicted covariance  Sigma_n = U(theta) diag(a sigma^2, sigma^2 / a) U(theta)^T, so det(Sigma_n)^(1/4) = sigma,
///                         sigma ~ lognormal(median, sigma_log_spread), a ~ U[1, max_aspect], theta ~ U[0, pi);
///   actual error          e_n = m_n L_n z, z ~ N(0, I), L_n L_n^T = Sigma_n, i.e. e_n ~ N(0, m_n^2 Sigma_n),
///                         m_n ~ lognormal(1, miscalibration_log_spread) drawn once per object-keypoint;
///   occlusion             with probability occlusion_probability per image, k ~ U{occluded_min..occluded_max}
///                         distinct keypoints instead get an error of length U[occlusion_error_min_px,
///                         occlusion_error_max_px] in a uniform direction, and Sigma_n *= occlusion_sigma_inflation^2
///                         (larger, but not enough to explain the error).
///   symmetric labels      for an object with symmetries, with probability symmetric_label_share per
///                         image the detector aims at the keypoints x_S of T_gt * S (S uniform over
///                         the non-identity transforms) instead of x_gt;
///   whole-image errors    per image, the aimed-at keypoints move together about their centroid c:
///                         x -> c + s R(phi) (x - c) + o, s = exp(scale_log_spread z_1),
///                         phi = rotation_deg z_2 (degrees), o ~ N(0, offset_px^2 I) (ImageErrors, a
///                         severity per object): blur, a wrong scale or a tilt moves a real detector's
///                         keypoints in one piece, which independent errors cannot imitate;
///   prediction            mean = x_gt (or x_S), moved, + e_n, covariance Sigma_n.
struct DetectorModel {
  /// Median of the predicted std sigma (px), used for every keypoint unless keypoint_sigma_median_px is set.
  double sigma_median_px = 3.0;
  /// Per-keypoint medians of sigma (px), overriding sigma_median_px; empty = not used.
  std::vector<double> keypoint_sigma_median_px;
  /// Log-space spread of sigma around its median, per image and keypoint.
  double sigma_log_spread = 0.3;
  /// Largest ratio a of the covariance's principal standard deviations, a ~ U[1, max_aspect]
  /// (axis stds sigma sqrt(a) and sigma / sqrt(a)): anisotropy makes the Mahalanobis score matter.
  double max_aspect = 2.0;
  /// Log-space spread of the miscalibration factor m (median 1), fixed per object-keypoint.
  double miscalibration_log_spread = 0.25;
  /// Probability that an image is occluded.
  double occlusion_probability = 0.2;
  /// Number of occluded keypoints in an occluded image, uniform in [min, max] (capped at N).
  int occluded_min = 1;
  int occluded_max = 3;
  /// Length of an occluded keypoint's error, uniform in [min, max] px.
  double occlusion_error_min_px = 15.0;
  double occlusion_error_max_px = 50.0;
  /// Factor on the predicted std of an occluded keypoint.
  double occlusion_sigma_inflation = 3.0;
  /// Whole-image errors of every object not in image_errors_per_object.
  ImageErrors image_errors;
  /// Whole-image errors per object id (BOP id; 0 for SPEED's Tango), overriding image_errors.
  std::map<int, ImageErrors> image_errors_per_object;

  /// The scalar fields by name, in the order describe() prints them. keypoint_sigma_median_px,
  /// image_errors and image_errors_per_object are the structured rest.
  static std::array<NamedField<DetectorModel>, 10> fields() {
    using D = DetectorModel;
    return {{{"sigma_median_px", &D::sigma_median_px},
             {"sigma_log_spread", &D::sigma_log_spread},
             {"max_aspect", &D::max_aspect},
             {"miscalibration_log_spread", &D::miscalibration_log_spread},
             {"occlusion_probability", &D::occlusion_probability},
             {"occluded_min", nullptr, &D::occluded_min},
             {"occluded_max", nullptr, &D::occluded_max},
             {"occlusion_error_min_px", &D::occlusion_error_min_px},
             {"occlusion_error_max_px", &D::occlusion_error_max_px},
             {"occlusion_sigma_inflation", &D::occlusion_sigma_inflation}}};
  }

  /// The whole-image errors of object `object_id`.
  const ImageErrors& image_errors_for(int object_id) const {
    const auto it = image_errors_per_object.find(object_id);
    return it == image_errors_per_object.end() ? image_errors : it->second;
  }

  /// The LM-O detector: the defaults above, with the fitted sigma_median_px, sigma_log_spread and
  /// per-object whole-image errors (kLmoImageErrors).
  static DetectorModel lmo() {
    DetectorModel m;
    m.sigma_median_px = kLmoSigmaMedianPx;
    m.sigma_log_spread = kLmoSigmaLogSpread;
    for (const FittedImageErrors& f : kLmoImageErrors) m.image_errors_per_object[f.object_id] = f.errors;
    return m;
  }
  /// The SPEED detector: no occlusion, the fitted whole-image errors (kSpeedImageErrors), per-keypoint
  /// scale from the source's error statistics. The file's
  /// mean is read as the mean error length E||e||, which for an isotropic Gaussian is sigma sqrt(pi/2),
  /// so sigma_n = mean_n / sqrt(pi/2) (0.44 .. 0.84 px, errors about 1 px).
  static DetectorModel speed() {
    DetectorModel m;
    m.keypoint_sigma_median_px.clear();
    const double sqrt_half_pi = std::sqrt(2.0 * std::atan(1.0));
    for (double mean : kTangoKeypointErrorMeanPx) m.keypoint_sigma_median_px.push_back(mean / sqrt_half_pi);
    m.sigma_log_spread = kSpeedSigmaLogSpread;
    m.image_errors = kSpeedImageErrors.errors;
    m.max_aspect = 2.0;
    m.miscalibration_log_spread = 0.15;
    m.occlusion_probability = 0.0;
    return m;
  }

  /// Median of sigma for keypoint n of an object with `count` keypoints.
  double sigma_median_for(std::size_t n, std::size_t count) const {
    if (keypoint_sigma_median_px.empty()) return sigma_median_px;
    if (keypoint_sigma_median_px.size() != count)
      detail::throw_invalid("DetectorModel.keypoint_sigma_median_px size does not match the keypoint count",
                            keypoint_sigma_median_px.size());
    return keypoint_sigma_median_px[n];
  }

  /// Throws invalid_argument naming the first bad field.
  void validate() const {
    const auto positive = [](double v, const char* name) {
      if (!(v > 0.0) || !std::isfinite(v))
        detail::throw_invalid(std::string("DetectorModel.") + name + " must be positive", v);
    };
    const auto nonnegative = [](double v, const char* name) {
      if (!(v >= 0.0) || !std::isfinite(v))
        detail::throw_invalid(std::string("DetectorModel.") + name + " must be >= 0", v);
    };
    positive(sigma_median_px, "sigma_median_px");
    for (double s : keypoint_sigma_median_px) positive(s, "keypoint_sigma_median_px[]");
    nonnegative(sigma_log_spread, "sigma_log_spread");
    if (!(max_aspect >= 1.0) || !std::isfinite(max_aspect))
      detail::throw_invalid("DetectorModel.max_aspect must be >= 1", max_aspect);
    nonnegative(miscalibration_log_spread, "miscalibration_log_spread");
    if (!(occlusion_probability >= 0.0 && occlusion_probability <= 1.0))
      detail::throw_invalid("DetectorModel.occlusion_probability must be in [0, 1]", occlusion_probability);
    if (occluded_min < 0) detail::throw_invalid("DetectorModel.occluded_min must be >= 0", occluded_min);
    if (occluded_max < occluded_min)
      detail::throw_invalid("DetectorModel.occluded_max must be >= occluded_min", occluded_max);
    nonnegative(occlusion_error_min_px, "occlusion_error_min_px");
    if (!(occlusion_error_max_px >= occlusion_error_min_px) || !std::isfinite(occlusion_error_max_px))
      detail::throw_invalid("DetectorModel.occlusion_error_max_px must be >= occlusion_error_min_px",
                            occlusion_error_max_px);
    if (!(occlusion_sigma_inflation >= 1.0) || !std::isfinite(occlusion_sigma_inflation))
      detail::throw_invalid("DetectorModel.occlusion_sigma_inflation must be >= 1", occlusion_sigma_inflation);
    image_errors.validate("DetectorModel.image_errors");
    for (const auto& [id, e] : image_errors_per_object)
      e.validate("DetectorModel.image_errors_per_object[" + std::to_string(id) + "]");
  }

  /// "name = value" lines, for the evaluation's report.
  std::string describe() const {
    std::ostringstream os;
    os.precision(6);
    for (const NamedField<DetectorModel>& f : fields()) {
      if (f.real == &DetectorModel::sigma_median_px && !keypoint_sigma_median_px.empty()) {
        os << "keypoint_sigma_median_px =";
        for (double s : keypoint_sigma_median_px) os << ' ' << s;
      } else {
        os << f.name << " = ";
        if (f.real) os << this->*f.real;
        else os << this->*f.integer;
      }
      os << '\n';
    }
    const auto line = [&os](const std::string& name, const ImageErrors& e) {
      os << name << " =";
      const char* separator = " ";
      for (const NamedField<ImageErrors>& f : ImageErrors::fields()) {
        os << separator << f.name << ' ' << e.*f.real;
        separator = ", ";
      }
      os << '\n';
    };
    line("image_errors", image_errors);
    for (const auto& [id, e] : image_errors_per_object) line("image_errors_per_object[" + std::to_string(id) + "]", e);
    return os.str();
  }
};

/// Where the object is: distance of the object origin from the camera centre, uniform in [min, max] m,
/// along the ray of a pixel uniform in the image, random rotation; redrawn until every keypoint
/// projects inside the image (which thins the nearest distances when the object is large in view).
struct SceneModel {
  double min_distance_m = 0.6;
  double max_distance_m = 1.4;
  /// Redraws before giving up (std::runtime_error): far more than any geometry here needs.
  int max_attempts = 100000;

  static SceneModel lmo() { return SceneModel{0.6, 1.4, 100000}; }
  static SceneModel speed() { return SceneModel{3.0, 30.0, 100000}; }
};

// ---------------------------------------------------------------------------------------------
// Data.

/// One annotated object instance with its detector's predictions: what every evaluation method
/// reads. The replicas simulate these; the BOP reader (examples/evaluation/bop.hpp) reads them.
struct EvaluationInstance {
  int object_id = 0;  ///< BOP id (LM-O, BOP datasets) or 0 (SPEED's Tango)
  std::string object_name;
  std::size_t index = 0;                         ///< position in its dataset stream; seeds the sampling methods
  Pose<double> pose_gt;                          ///< p_cam = R p_obj + t (m)
  std::vector<Eigen::Vector3d> keypoints_3d;     ///< object frame, metres
  std::vector<Eigen::Vector2d> keypoints_2d_gt;  ///< camera_of(split, *this)(pose_gt.transform(keypoints_3d[n])), px
  KeypointPrediction<double> predictions;        ///< the detector's Gaussians
  /// This instance's camera when it differs from the split's (BOP: cam_K per image); empty: the split's.
  std::optional<PinholeCamera<double>> camera;
  /// BOP: the instance's scene, image and index in scene_gt.json; -1 on the replicas.
  int scene_id = -1, im_id = -1, gt_index = -1;
  double visib_fract = -1.0;  ///< BOP scene_gt_info.json's visible share; -1 where not known
  // Simulator truth, for tests and diagnostics (a real dataset has none of it):
  std::vector<double> miscalibration;  ///< m_n of each keypoint (DetectorModel)
  std::vector<int> occluded;           ///< 1 where keypoint n received an occlusion error
  /// Index into the split's symmetry transforms of the equivalent T_gt * S the detector predicted
  /// (0: the annotated pose itself).
  std::size_t predicted_equivalent = 0;
};

/// The instances of one object (or SPEED fold), split into calibration and test.
struct EvaluationSplit {
  std::string name;  ///< LM-O: the object's name; SPEED: "fold0" .. "fold5"; BOP: the obj_id ("10")
  int object_id = 0;
  std::string object_name;
  PinholeCamera<double> camera;  ///< every instance's camera unless the instance has its own
  Eigen::Vector2i image_size = Eigen::Vector2i::Zero();  ///< width, height
  std::vector<EvaluationInstance> calibration, test;
  /// The object's symmetries (trivial for an object without): the evaluation's scores and coverage
  /// take the nearest equivalent when EvaluationOptions::symmetry is on.
  SymmetryGroup symmetry;
  /// Whether the predictions are simulated (the replicas: detector and scene are the models used);
  /// false for a real dataset, whose `source` then says where the data came from.
  bool simulated = true;
  std::string source;
  DetectorModel detector;
  SceneModel scene;
  std::uint64_t seed = 0;
};

/// The camera of an instance: its own, or its split's.
inline const PinholeCamera<double>& camera_of(const EvaluationSplit& split, const EvaluationInstance& instance) {
  return instance.camera ? *instance.camera : split.camera;
}

}  // namespace evaluation

namespace detail {

enum : std::uint64_t {
  kReplicaStreamLmo = 0x4C4D4F,
  kReplicaStreamSpeed = 0x5350454544,
  kReplicaStreamMiscalibration = 0x4D4953
};

inline bool replica_in_image(const Eigen::Vector2d& uv, const Eigen::Vector2i& size) {
  return uv(0) >= 0.0 && uv(1) >= 0.0 && uv(0) <= double(size(0) - 1) && uv(1) <= double(size(1) - 1);
}

/// m_n ~ lognormal(1, spread) for every keypoint of one object, from its own stream.
inline std::vector<double> replica_miscalibration(std::uint64_t seed, std::uint64_t dataset, std::uint64_t object,
                                                  std::size_t count, const evaluation::DetectorModel& model) {
  evaluation::PortableRandom rng(evaluation::derive_seed(seed, kReplicaStreamMiscalibration, dataset, object));
  std::vector<double> m(count);
  for (double& v : m) v = rng.lognormal(1.0, model.miscalibration_log_spread);
  return m;
}

inline evaluation::EvaluationInstance replica_simulate_image(
    std::uint64_t image_seed, int object_id, const std::string& object_name, std::size_t index,
    const std::vector<Eigen::Vector3d>& keypoints_3d, const PinholeCamera<double>& camera,
    const Eigen::Vector2i& image_size, const evaluation::DetectorModel& model, const evaluation::SceneModel& scene,
    const std::vector<double>& miscalibration, const SymmetryGroup& symmetry = SymmetryGroup()) {
  evaluation::PortableRandom rng(image_seed);
  const std::size_t N = keypoints_3d.size();
  evaluation::EvaluationInstance im;
  im.object_id = object_id;
  im.object_name = object_name;
  im.index = index;
  im.keypoints_3d = keypoints_3d;
  im.keypoints_2d_gt.resize(N);
  im.miscalibration = miscalibration;
  im.occluded.assign(N, 0);

  bool placed = false;
  for (int attempt = 0; attempt < scene.max_attempts && !placed; ++attempt) {
    im.pose_gt.R = rng.rotation();
    const double u = rng.uniform(0.0, double(image_size(0) - 1));  // u first, then v: one draw per statement
    const double v = rng.uniform(0.0, double(image_size(1) - 1));
    const Eigen::Vector2d pixel(u, v);
    const double distance = rng.uniform(scene.min_distance_m, scene.max_distance_m);
    const Eigen::Vector2d xy = camera.unproject(pixel);
    im.pose_gt.t = Eigen::Vector3d(xy(0), xy(1), 1.0).normalized() * distance;
    placed = true;
    for (std::size_t n = 0; n < N && placed; ++n) {
      const Eigen::Vector3d p = im.pose_gt.transform(keypoints_3d[n]);
      if (!PinholeCamera<double>::in_front(p)) {
        placed = false;
        break;
      }
      im.keypoints_2d_gt[n] = camera(p);
      placed = replica_in_image(im.keypoints_2d_gt[n], image_size);
    }
  }
  if (!placed) throw std::runtime_error("replica: could not place " + object_name + " with every keypoint in view");

  const double pi = Constants<double>::pi();
  std::vector<Eigen::Matrix2d> L(N);
  std::vector<Eigen::Vector2d> error(N);
  for (std::size_t n = 0; n < N; ++n) {
    const double sigma = rng.lognormal(model.sigma_median_for(n, N), model.sigma_log_spread);
    const double aspect = rng.uniform(1.0, model.max_aspect);
    const double theta = rng.uniform(0.0, pi);
    const double c = std::cos(theta), s = std::sin(theta);
    const double s_major = sigma * std::sqrt(aspect), s_minor = sigma / std::sqrt(aspect);
    L[n] << c * s_major, -s * s_minor, s * s_major, c * s_minor;  // U(theta) diag(s_major, s_minor)
    Eigen::Vector2d z;
    z(0) = rng.normal();  // one draw per statement: a call's argument order is unspecified
    z(1) = rng.normal();
    error[n] = miscalibration[n] * (L[n] * z);
  }
  // Occlusion, drawn after the regular errors so that those do not depend on it.
  if (rng.uniform01() < model.occlusion_probability && N > 0) {
    const std::size_t span = static_cast<std::size_t>(model.occluded_max - model.occluded_min + 1);
    std::size_t k = static_cast<std::size_t>(model.occluded_min) + static_cast<std::size_t>(rng.index(span));
    if (k > N) k = N;
    std::vector<std::size_t> order(N);
    for (std::size_t n = 0; n < N; ++n) order[n] = n;
    for (std::size_t i = 0; i < k; ++i) {  // partial Fisher-Yates: k distinct keypoints
      const std::size_t j = i + static_cast<std::size_t>(rng.index(N - i));
      std::swap(order[i], order[j]);
      const std::size_t n = order[i];
      const double length = rng.uniform(model.occlusion_error_min_px, model.occlusion_error_max_px);
      const double phi = rng.uniform(0.0, 2.0 * pi);
      error[n] = Eigen::Vector2d(length * std::cos(phi), length * std::sin(phi));
      L[n] *= model.occlusion_sigma_inflation;
      im.occluded[n] = 1;
    }
  }
  // Symmetric labels, drawn only for a symmetric object. An equivalent with a keypoint behind the
  // camera cannot be what the detector saw: the image keeps its annotated labels.
  const evaluation::ImageErrors& whole = model.image_errors_for(object_id);
  std::vector<Eigen::Vector2d> target = im.keypoints_2d_gt;
  if (!symmetry.trivial() && rng.uniform01() < whole.symmetric_label_share) {
    const std::size_t k = 1 + static_cast<std::size_t>(rng.index(symmetry.size() - 1));
    const Pose<double>& S = symmetry.transforms()[k];
    const Pose<double> equivalent{im.pose_gt.R * S.R, im.pose_gt.R * S.t + im.pose_gt.t};
    bool visible = true;
    std::vector<Eigen::Vector2d> x(N);
    for (std::size_t n = 0; n < N && visible; ++n) {
      const Eigen::Vector3d p = equivalent.transform(keypoints_3d[n]);
      visible = PinholeCamera<double>::in_front(p);
      if (visible) x[n] = camera(p);
    }
    if (visible) {
      target = std::move(x);
      im.predicted_equivalent = k;
    }
  }
  // Whole-image errors, drawn last (always four normals, so that a zero severity draws the same
  // numbers as any other).
  {
    const double z_scale = rng.normal();
    const double z_rotation = rng.normal();
    const double z_u = rng.normal();
    const double z_v = rng.normal();
    const Eigen::Vector2d offset = whole.offset_px * Eigen::Vector2d(z_u, z_v);
    const double scale = std::exp(whole.scale_log_spread * z_scale);
    const double phi = whole.rotation_deg * z_rotation / Constants<double>::deg_per_rad();
    Eigen::Matrix2d A;
    A << std::cos(phi), -std::sin(phi), std::sin(phi), std::cos(phi);
    A *= scale;
    Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
    for (const Eigen::Vector2d& x : target) centroid += x;
    if (N > 0) centroid /= double(N);
    for (Eigen::Vector2d& x : target) x = centroid + A * (x - centroid) + offset;
  }
  im.predictions.reserve(N);
  for (std::size_t n = 0; n < N; ++n) {
    const Eigen::Matrix2d cov = L[n] * L[n].transpose();
    im.predictions.emplace_back(Eigen::Vector2d(target[n] + error[n]), cov);
  }
  return im;
}

}  // namespace detail

namespace evaluation {

/// The paper's split sizes (sec. 4.1): LM-O 200 calibration / 1214 test images per object (after Yang &
/// Pavone 2023); SPEED 12000 images in six folds, each 1000 calibration / 1000 test.
inline constexpr int kLmoCalibrationPerObject = 200;
inline constexpr int kLmoTestPerObject = 1214;
inline constexpr int kSpeedImages = 12000;
inline constexpr int kSpeedFolds = 6;

/// The symmetry group the LM-O replica gives an object: for eggbox (10) and glue (11), a 180 degree
/// turn about the model's z axis through its origin, as BOP's models_info lists for them; the
/// identity alone for the others. It is an approximation: BOP's transform also carries a small
/// translation (the model's origin is not exactly on the axis), and a user's models_info.json,
/// read by the BOP reader, gives the exact one.
inline SymmetryGroup lmo_symmetry(int bop_id) {
  (void)lmo_object(bop_id);  // throws for an id outside LM-O
  if (bop_id != 10 && bop_id != 11) return SymmetryGroup();
  Pose<double> half_turn;
  half_turn.R = Eigen::Vector3d(-1.0, -1.0, 1.0).asDiagonal();
  half_turn.t.setZero();
  return SymmetryGroup({half_turn}, {});
}

/// The LM-O replica: one split per object (BOP ids 1 5 6 8 9 10 11 12), each with
/// `calibration_per_object` calibration and `test_per_object` test images (the paper's 200 / 1214,
/// after Yang & Pavone 2023). LINEMOD camera, 640x480.
inline std::vector<EvaluationSplit> make_lmo_replica(std::uint64_t seed,
                                                  int calibration_per_object = kLmoCalibrationPerObject,
                                                  int test_per_object = kLmoTestPerObject,
                                                  const DetectorModel& model = DetectorModel::lmo(),
                                                  const SceneModel& scene = SceneModel::lmo()) {
  if (calibration_per_object < 0) detail::throw_invalid("calibration_per_object must be >= 0", calibration_per_object);
  if (test_per_object < 0) detail::throw_invalid("test_per_object must be >= 0", test_per_object);
  model.validate();
  std::vector<EvaluationSplit> splits;
  for (std::size_t o = 0; o < kLmoObjectCount; ++o) {
    const LmoObjectGeometry& g = kLmoObjects[o];
    EvaluationSplit sp;
    sp.name = g.name;
    sp.object_id = g.bop_id;
    sp.object_name = g.name;
    sp.camera = linemod_camera();
    sp.image_size = linemod_image_size();
    sp.detector = model;
    sp.scene = scene;
    sp.seed = seed;
    sp.symmetry = lmo_symmetry(g.bop_id);
    const std::vector<Eigen::Vector3d> pts = lmo_keypoints_m(g.bop_id);
    const std::vector<double> miscal =
        detail::replica_miscalibration(seed, detail::kReplicaStreamLmo, o, pts.size(), model);
    const auto make = [&](std::uint64_t role, int count, std::vector<EvaluationInstance>& out) {
      out.reserve(static_cast<std::size_t>(count));
      for (int i = 0; i < count; ++i)
        out.push_back(detail::replica_simulate_image(
            derive_seed(seed, detail::kReplicaStreamLmo, o, role, static_cast<std::uint64_t>(i)), g.bop_id, g.name,
            static_cast<std::size_t>(i), pts, sp.camera, sp.image_size, model, scene, miscal, sp.symmetry));
    };
    make(0, calibration_per_object, sp.calibration);
    make(1, test_per_object, sp.test);
    splits.push_back(std::move(sp));
  }
  return splits;
}

/// The SPEED replica: `images` images of Tango (SPEED camera, 1920x1200), split into `folds` sixths for
/// the paper's sixfold cross-validation: fold f holds images [f m, (f+1) m), m = images / folds, the first
/// floor(m / 2) for calibration and the rest for test (1000 / 1000 at the defaults).
inline std::vector<EvaluationSplit> make_speed_replica(std::uint64_t seed, int images = kSpeedImages,
                                                    int folds = kSpeedFolds,
                                                    const DetectorModel& model = DetectorModel::speed(),
                                                    const SceneModel& scene = SceneModel::speed()) {
  if (folds < 1) detail::throw_invalid("folds must be >= 1", folds);
  if (images < 2 * folds) detail::throw_invalid("images must be >= 2 * folds", images);
  if (images % folds != 0) detail::throw_invalid("images must be a multiple of folds", images);
  model.validate();
  const std::vector<Eigen::Vector3d> pts = tango_keypoints_m();
  const std::vector<double> miscal =
      detail::replica_miscalibration(seed, detail::kReplicaStreamSpeed, 0, pts.size(), model);
  const std::size_t m = static_cast<std::size_t>(images / folds), half = m / 2;
  std::vector<EvaluationSplit> splits;
  for (int f = 0; f < folds; ++f) {
    EvaluationSplit sp;
    sp.name = "fold" + std::to_string(f);
    sp.object_id = 0;
    sp.object_name = "tango";
    sp.camera = speed_camera();
    sp.image_size = speed_image_size();
    sp.detector = model;
    sp.scene = scene;
    sp.seed = seed;
    sp.calibration.reserve(half);
    sp.test.reserve(m - half);
    for (std::size_t i = 0; i < m; ++i) {
      const std::size_t index = static_cast<std::size_t>(f) * m + i;
      EvaluationInstance im =
          detail::replica_simulate_image(derive_seed(seed, detail::kReplicaStreamSpeed, 0, 0, index), 0, "tango", index,
                                         pts, sp.camera, sp.image_size, model, scene, miscal);
      (i < half ? sp.calibration : sp.test).push_back(std::move(im));
    }
    splits.push_back(std::move(sp));
  }
  return splits;
}

}  // namespace evaluation
}  // namespace conformal_pose
