// The real LM-O duck instance of the sampling baseline (data/lmo_duck_purse_instance.json):
// nine real conformal balls, the baseline's average pose and its two worst-case poses.
#include <nlohmann/json.hpp>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "data_util.hpp"
#include "test_util.hpp"

using namespace conformal_pose;
using nlohmann::json;

namespace {
json load(const char* file = "lmo_duck_purse_instance.json") { return json::parse(cp_test::read_data(file)); }
Eigen::Matrix3d mat3(const json& j) {
  Eigen::Matrix3d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = j[r][c].get<double>();
  return m;
}
std::vector<Eigen::Vector3d> points3(const json& j) {
  std::vector<Eigen::Vector3d> pts;
  for (const auto& p : j) pts.emplace_back(p[0].get<double>(), p[1].get<double>(), p[2].get<double>());
  return pts;
}
/// The instance's nine conformal balls.
KeypointRegions<double> keypoint_balls(const json& d) {
  KeypointRegions<double> balls;
  for (const auto& b : d["keypoint_balls"])
    balls.push_back(KeypointRegion<double>::ball(Eigen::Vector2d(b["center_px"][0].get<double>(), b["center_px"][1].get<double>()),
                                                 b["radius_px"].get<double>()));
  return balls;
}
Pose<double> pose(const json& j) {
  return Pose<double>{mat3(j["R"]), Eigen::Vector3d(j["t_m"][0].get<double>(), j["t_m"][1].get<double>(), j["t_m"][2].get<double>())};
}
}  // namespace

TEMPLATE_TEST_CASE("real duck instance: unit ellipsoids do not reach the baseline's worst-case poses", "[real]",
                   HuberLoss, QuadraticLoss) {
  const json d = load();
  const std::vector<Eigen::Vector3d> pts = points3(d["keypoints_3d_m"]);
  const KeypointRegions<double> balls = keypoint_balls(d);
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
  // docs/design.md 2.8: the worst-case poses sit at radius ~2.3 (rotation) and ~3.6 (translation) of
  // the unit ellipsoid (weighted PnP, Sigma_x = r^2 I): the paper's unit region does not cover them.
  CHECK(rad_R == Approx(2.3).margin(0.1));
  CHECK(rad_t == Approx(3.6).margin(0.1));
  CHECK_FALSE(r.region.contains_rotation(worst_R.R));
  CHECK_FALSE(r.region.contains_translation(worst_t.t));
}

// Regression (issue 11): t-distributed keypoint errors and occluded keypoints
// (data/regressions/huber_lm_no_convergence.json, `region --quantile 3 --score mahalanobis`).
// The damped exact Huber Hessian is indefinite here for dozens of iterations. LM used to fall back to
// the IRLS model at the same damping, and every IRLS step divided by 3 the damping the exact model
// needed, so it crawled on IRLS steps and stopped at max_iterations (50) with |g| ~ 20, while the
// quadratic loss converged. The robust minimum is the one max_iterations = 200 reached then (54
// iterations). Each model now keeps its own damping (pnp/refine.hpp).
TEST_CASE("Huber LM converges on the heavy-outlier regression image within the default iterations", "[real][refine]") {
  const json d = load("regressions/huber_lm_no_convergence.json");
  const std::vector<Eigen::Vector3d> pts = points3(d["keypoints_3d_m"]);
  KeypointPrediction<double> preds;
  for (const auto& p : d["predictions"]) {
    Eigen::Matrix2d S;
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < 2; ++c) S(r, c) = p["cov"][r][c].get<double>();
    preds.emplace_back(Eigen::Vector2d(p["mean"][0].get<double>(), p["mean"][1].get<double>()), S);
  }
  const KeypointRegions<double> regions = KeypointCalibrator<MahalanobisScore>::regions(preds, 3.0);
  const PinholeCamera<double> cam(mat3(d["camera_K"]));

  DeterministicPoseRegion<Tangent, HuberLoss> huber(cam, pts);  // default options: max_iterations 50
  const auto& h = huber.estimate(preds, regions);
  INFO(h.message);
  REQUIRE(h.ok());
  CHECK(h.refine.iterations < 50);
  CHECK(h.refine.gradient_norm <= RefineOptions{}.gradient_tolerance * h.ift.gradient_scale);  // the refiner's test
  CHECK(cp_test::near(h.pose().t, Eigen::Vector3d(-0.2015511, 0.1350066, 1.2050757), 1e-6));

  DeterministicPoseRegion<Tangent, QuadraticLoss> quadratic(cam, pts);
  const auto& q = quadratic.estimate(preds, regions);
  REQUIRE(q.ok());
  CHECK(h.pose().t(2) - q.pose().t(2) == Approx(0.0793).margin(1e-3));  // the robust pose lies deeper
}

TEST_CASE("real duck instance: the AVX2 kernel gives the baseline kernel's region to the bit", "[real][isa]") {
  const json d = load();
  CP_TEST_NEED_AVX2_KERNEL(restore);
  const std::vector<Eigen::Vector3d> pts = points3(d["keypoints_3d_m"]);
  const KeypointRegions<double> balls = keypoint_balls(d);
  const PinholeCamera<double> cam(mat3(d["camera_K"]));
  // Nine keypoints: every linearization is double, where the two kernels do the same operations.
  DeterministicPoseRegion<EulerZYX, HuberLoss> base(cam, pts), avx(cam, pts);
  limit_kernel_isa(KernelIsa::Baseline);
  const auto& a = base.estimate(balls);
  limit_kernel_isa(KernelIsa::Avx2);
  const auto& b = avx.estimate(balls);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  CHECK(b.pose().R == a.pose().R);
  CHECK(b.pose().t == a.pose().t);
  CHECK(b.refine.iterations == a.refine.iterations);
  CHECK(b.J_pose_keypoints() == a.J_pose_keypoints());
  CHECK(b.region.rotation.shape == a.region.rotation.shape);
  CHECK(b.region.translation.shape == a.region.translation.shape);
}
