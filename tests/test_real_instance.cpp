// The real LM-O duck instance of the sampling baseline (../shared/data/lmo_duck_purse_instance.json):
// nine real conformal balls, the baseline's average pose and its two worst-case poses.
#include <fstream>
#include <nlohmann/json.hpp>

#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "test_util.hpp"

using namespace conformal_pose;
using nlohmann::json;

namespace {
bool load(json& out) {
  std::ifstream f(std::string(CONFORMAL_POSE_SHARED_DATA_DIR) + "/lmo_duck_purse_instance.json");
  if (!f) return false;
  out = json::parse(f);
  return true;
}
Eigen::Matrix3d mat3(const json& j) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = j[r][c].get<double>();
  return m;
}
Pose<double> pose(const json& j) {
  return Pose<double>{mat3(j["R"]), Eigen::Vector3d(j["t_m"][0].get<double>(), j["t_m"][1].get<double>(), j["t_m"][2].get<double>())};
}
}  // namespace

TEMPLATE_TEST_CASE("real duck instance: unit ellipsoids do not reach the baseline's worst-case poses", "[real]",
                   HuberLoss, QuadraticLoss) {
  json d;
  if (!load(d)) {
    WARN("shared data folder missing: skipped");
    return;
  }
  std::vector<Eigen::Vector3d> pts;
  for (const auto& p : d["keypoints_3d_m"]) pts.emplace_back(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
  KeypointRegions<double> balls;
  for (const auto& b : d["keypoint_balls"])
    balls.push_back(KeypointRegion<double>::ball(Eigen::Vector2d(b["center_px"][0].get<double>(), b["center_px"][1].get<double>()),
                                                 b["radius_px"].get<double>()));
  const PinholeCamera<double> cam(mat3(d["camera_K"]));
  DeterministicPoseRegion<EulerZYX, TestType> est(cam, pts);
  const auto& r = est.estimate(balls);
  REQUIRE(r.ok());
  // stationary by the refiner's relative test (pnp/refine.hpp), which the IFT accepted
  REQUIRE(r.ift.gradient_norm <= 1e-10 * r.ift.gradient_scale);
  const Pose<double> avg = pose(d["baseline_average_pose"]);
  const Pose<double> worst_R = pose(d["baseline_worst_rotation_pose"]);
  const Pose<double> worst_t = pose(d["baseline_worst_translation_pose"]);
  // Our weighted single-shot estimate and the baseline's sample average agree to a few degrees / cm.
  const double dR = rotation_angle(r.pose().R, avg.R) * 180 / 3.14159265358979;
  const double dt = (r.pose().t - avg.t).norm();
  const double rad_R = r.region.rotation_radius(worst_R.R), rad_t = r.region.translation_radius(worst_t.t);
  WARN("loss " << (std::is_same<TestType, HuberLoss>::value ? "huber" : "quadratic") << ": |R - R_avg| = " << dR
       << " deg, |t - t_avg| = " << dt << " m; unit volumes " << r.region.rotation.volume() << " deg^3, "
       << r.region.translation.volume() << " m^3; worst-case Mahalanobis radii: rotation " << rad_R << ", translation " << rad_t);
  CHECK(dR < 5.0);
  CHECK(dt < 0.05);
  // design.md 2.8: the worst-case poses sit at radius ~2.3 (rotation) and ~3.6 (translation) of
  // the unit ellipsoid (weighted PnP, Sigma_x = r^2 I): the paper's unit region does not cover them.
  CHECK(rad_R == Approx(2.3).margin(0.1));
  CHECK(rad_t == Approx(3.6).margin(0.1));
  CHECK_FALSE(r.region.contains_rotation(worst_R.R));
  CHECK_FALSE(r.region.contains_translation(worst_t.t));
}
