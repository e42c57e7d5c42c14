// The estimator (pipeline/pose_estimator.hpp) and the classic pipeline on top of it: every stage's
// status is this call's, never the previous one's; initializer policies; any objective through the
// whole estimator, checked against ground truth, OpenCV's undistortion and the solver's own
// central differences.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>
#include <catch2/catch.hpp>

#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/objective/term_objective.hpp"
#include "conformal_pose/pipeline/correspondence_batch.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "batch_buffers.hpp"
#include "test_util.hpp"

#ifdef CONFORMAL_POSE_HAVE_OPENCV
#include <opencv2/calib3d.hpp>
#endif

namespace cp = conformal_pose;

namespace {

cp::KeypointPrediction<double> noisy_predictions(const cp_test::Scene& s, std::mt19937_64& rng, double sigma) {
  std::normal_distribution<double> g(0.0, sigma);
  cp::KeypointPrediction<double> p;
  for (const auto& x : s.keypoints)
    p.emplace_back(Eigen::Vector2d(x + Eigen::Vector2d(g(rng), g(rng))),
                   Eigen::Matrix2d(sigma * sigma * Eigen::Matrix2d::Identity()));
  return p;
}

cp::KeypointRegions<double> balls(const cp::KeypointPrediction<double>& p, double r) {
  cp::KeypointRegions<double> out;
  for (const auto& g : p) out.push_back(cp::KeypointRegion<double>::ball(g.mean(), r));
  return out;
}

/// EPnP, or a scripted failure: isolates the estimator's reset logic from EPnP's own behaviour.
struct ScriptedInitializer {
  cp::EpnpInitializer epnp;
  bool fail = false;
  cp::PnpStatus initialize(const Eigen::Vector2d* x, const double* w, std::size_t n, cp::Pose<double>& pose,
                           const char*& message) {
    if (fail) {
      message = "scripted failure";
      return cp::PnpStatus::DegenerateGeometry;
    }
    return epnp.initialize(x, w, n, pose, message);
  }
};

using Pipeline = cp::DeterministicPoseRegion<cp::EulerZYX, cp::HuberLoss>;

void require_all_later_stages_not_run_after_refine(const Pipeline::Result& r) {
  CHECK(r.ift.status == cp::IftStatus::NotRun);
  // Every entry NaN, not just one left over: the arrays are filled at the end of a failed call.
  CHECK(r.ift.J_pose_keypoints.array().isNaN().all());
  CHECK(r.ift.H_yx.array().isNaN().all());
  CHECK(r.ift.H_inv.isZero(0.0));
  CHECK_FALSE(r.ift.jacobian_formed);
  CHECK(r.region.status == cp::PoseRegionStatus::NotRun);
  CHECK_FALSE(r.region.ok());
  CHECK_FALSE(r.region.formed());
  CHECK(std::isinf(r.region.rotation.volume()));
  CHECK_FALSE(r.region.joint.bounded());
}

/// B items of N correspondences, each with its own skewed camera and object, anisotropic correlated
/// covariances and weights, different for every keypoint; the arrays of a CorrespondenceBatch.
struct CorrespondenceItems {
  std::vector<double> x2d, x3d, K, covs, weights;
  std::vector<cp::PinholeCamera<double>> cams;
  std::vector<std::vector<Eigen::Vector3d>> objects;
  std::vector<cp::KeypointPrediction<double>> preds;
  std::size_t B = 0, N = 0;

  cp::CorrespondenceBatch batch() const {
    cp::CorrespondenceBatch in;
    in.batch = B;
    in.keypoints = N;
    in.x2d = x2d.data();
    in.x3d = x3d.data();
    in.x3d_per_item = true;
    in.K = K.data();
    in.K_per_item = true;
    in.covs = covs.data();
    in.weights = weights.data();
    return in;
  }
};

CorrespondenceItems correspondence_items(std::mt19937_64& rng, std::size_t B, std::size_t N) {
  CorrespondenceItems c;
  c.B = B;
  c.N = N;
  c.x2d.resize(B * N * 2);
  c.x3d.resize(B * N * 3);
  c.K.resize(B * 9);
  c.covs.resize(B * N * 4);
  c.weights.resize(B * N);
  std::uniform_real_distribution<double> u(0.5, 2.0);
  for (std::size_t i = 0; i < B; ++i) {
    const cp::PinholeCamera<double> cam(500.0 + 20.0 * i, 510.0 + 10.0 * i, 320.0 + i, 240.0 - i, 0.1 * i);
    const cp_test::Scene s = cp_test::random_scene(rng, static_cast<int>(N), cam);
    c.cams.push_back(cam);
    c.objects.push_back(s.points_obj);
    c.preds.push_back(noisy_predictions(s, rng, 1.5));
    const Eigen::Matrix3d Km = cam.K();
    for (int k = 0; k < 9; ++k) c.K[9 * i + k] = Km(k / 3, k % 3);
    for (std::size_t n = 0; n < N; ++n) {
      const std::size_t o = N * i + n;
      for (int e = 0; e < 3; ++e) c.x3d[3 * o + e] = s.points_obj[n](e);
      Eigen::Matrix2d S;
      S << u(rng) * 2.0, 0.3, 0.3, u(rng) * 2.0;
      c.preds[i][n] = cp::KeypointGaussian<double>(c.preds[i][n].mean(), S);
      for (int e = 0; e < 2; ++e) c.x2d[2 * o + e] = c.preds[i][n].mean()(e);
      for (int e = 0; e < 4; ++e) c.covs[4 * o + e] = S(e / 2, e % 2);
      c.weights[o] = u(rng);
    }
  }
  return c;
}

/// The forward's outputs a backward test reads, for B items of N correspondences.
struct BatchForward {
  std::vector<double> R, t, H, J;
  std::vector<cp::PipelineStatus> status;
};

BatchForward solve_correspondence_batch(const cp::CorrespondenceBatch& b, const cp::HuberLoss& loss,
                                        const cp::EstimatorOptions& options) {
  const std::size_t B = b.batch, N = b.keypoints;
  BatchForward f{std::vector<double>(B * 9), std::vector<double>(B * 3), std::vector<double>(B * 36),
                 std::vector<double>(B * 12 * N), std::vector<cp::PipelineStatus>(B)};
  cp::PoseBatchOutput o;
  o.R = f.R.data();
  o.t = f.t.data();
  o.H_yy = f.H.data();
  o.J_pose_keypoints = f.J.data();
  o.status = f.status.data();
  cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(loss, b, std::numeric_limits<double>::infinity(),
                                                                       {}, o, {1}, options);
  return f;
}

cp::Pose<double> batch_pose(const BatchForward& f, std::size_t i) {
  cp::Pose<double> p;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) p.R(r, c) = f.R[9 * i + 3 * r + c];
    p.t(r) = f.t[3 * i + r];
  }
  return p;
}

/// The backward's view of a forward's results, with upstream gradient g and item mask ok (kept
/// alive by the caller).
cp::CorrespondenceBatchUpstream upstream_of(const BatchForward& f, const std::vector<double>& g,
                                            const std::vector<unsigned char>& ok) {
  cp::CorrespondenceBatchUpstream up;
  up.R = f.R.data();
  up.t = f.t.data();
  up.H_yy = f.H.data();
  up.grad_pose = g.data();
  up.ok = ok.data();
  return up;
}

/// An upstream gradient dL/dy of B poses, N(0, 1) entries.
std::vector<double> random_upstream(std::mt19937_64& rng, std::size_t B) {
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<double> g(B * 6);
  for (double& x : g) x = n01(rng);
  return g;
}

/// Every gradient correspondence_batch_backward gives, sized for b's layout and filled with 7
/// first (so that a zero is seen written); without `geometry` x3d and K are not asked for.
struct BackwardGradients {
  std::vector<double> x2d, covs, weights, x3d, K;
};

BackwardGradients backward_gradients(const cp::HuberLoss& loss, const cp::CorrespondenceBatch& b,
                                     const cp::CorrespondenceBatchUpstream& up, unsigned threads, bool geometry) {
  const std::size_t B = b.batch, N = b.keypoints;
  BackwardGradients gr{std::vector<double>(B * N * 2, 7.0), std::vector<double>(B * N * 4, 7.0),
                       std::vector<double>(B * N, 7.0),
                       std::vector<double>(geometry ? (b.x3d_per_item ? B : 1) * N * 3 : 0, 7.0),
                       std::vector<double>(geometry ? (b.K_per_item ? B : 1) * 9 : 0, 7.0)};
  cp::CorrespondenceBatchGradients out;
  out.x2d = gr.x2d.data();
  out.covs = gr.covs.data();
  out.weights = gr.weights.data();
  if (geometry) {
    out.x3d = gr.x3d.data();
    out.K = gr.K.data();
  }
  cp::correspondence_batch_backward(loss, b, up, out, cp::BatchOptions{threads});
  return gr;
}

/// The refinement tolerance of the central differences of the backward tests, which re-solve: the
/// floor of a difference is ~1e-13 / h.
cp::EstimatorOptions tight_estimator() {
  cp::EstimatorOptions tight;
  tight.refine.gradient_tolerance = 1e-13;
  tight.refine.max_iterations = 200;
  return tight;
}

}  // namespace

TEST_CASE("estimator: after a good call, every failing stage leaves the later stages not run", "[estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene s = cp_test::random_scene(rng, 9, cam, 0.05, 0.8);
  const auto pred = noisy_predictions(s, rng, 1.5);
  const auto regions = balls(pred, 4.0);
  Pipeline pipeline(cam, s.points_obj);

  const Pipeline::Result& good = pipeline.estimate(pred, regions);
  REQUIRE(good.ok());
  REQUIRE(good.region.ok());
  const cp::Pose<double> good_pose = good.pose();
  const double good_volume = good.region.rotation.volume();
  REQUIRE(std::isfinite(good_volume));

  SECTION("refinement failure: NoConvergence, no IFT, no region, this call's pose") {
    pipeline.estimator().options().refine.max_iterations = 0;
    const cp::Pose<double> far{cp::so3_exp(Eigen::Vector3d(0.2, 0.0, 0.0)) * s.pose.R, s.pose.t};
    const Pipeline::Result& r = pipeline.estimate(pred, regions, &far);
    CHECK(r.status == cp::PipelineStatus::RefinementFailed);
    CHECK(r.init_status == cp::PnpStatus::Success);
    CHECK(r.refine.status == cp::PnpStatus::NoConvergence);
    require_all_later_stages_not_run_after_refine(r);
    CHECK(cp::rotation_angle(r.pose().R, far.R) == Approx(0.0).margin(1e-12));  // this call's start, not good_pose
    CHECK(cp::rotation_angle(r.pose().R, good_pose.R) > 0.1);
  }
  SECTION("IFT refusal: IllConditioned, no region") {
    pipeline.estimator().options().ift.max_condition_number = 1.0;  // every Hessian is refused
    const Pipeline::Result& r = pipeline.estimate(pred, regions);
    CHECK(r.status == cp::PipelineStatus::IftFailed);
    CHECK(r.refine.ok());
    CHECK(r.ift.status == cp::IftStatus::IllConditioned);
    CHECK(r.ift.J_pose_keypoints.hasNaN());
    CHECK(r.region.status == cp::PoseRegionStatus::NotRun);
    CHECK(std::isinf(r.region.rotation.volume()));
  }
  SECTION("7 keypoints on one pixel: whatever stage fails, no stale region") {
    cp::KeypointPrediction<double> same;
    for (std::size_t n = 0; n < pred.size(); ++n)
      same.emplace_back(Eigen::Vector2d(320.0, 240.0), Eigen::Matrix2d(2.25 * Eigen::Matrix2d::Identity()));
    const Pipeline::Result& r = pipeline.estimate(same, balls(same, 4.0));
    CHECK_FALSE(r.ok());
    CHECK_FALSE(r.region.formed());
    CHECK(r.region.rotation.volume() != good_volume);
    if (r.status == cp::PipelineStatus::InitializationFailed) CHECK(r.refine.status == cp::PnpStatus::NotRun);
    if (r.status == cp::PipelineStatus::RefinementFailed) CHECK(r.ift.status == cp::IftStatus::NotRun);
  }
  // The same estimator works again afterwards, with the same answer as the first time.
  pipeline.estimator().options() = cp::EstimatorOptions{};
  const Pipeline::Result& again = pipeline.estimate(pred, regions);
  REQUIRE(again.ok());
  CHECK(cp_test::near(again.pose().t, good_pose.t, 1e-12));
}

TEST_CASE("estimator: without J (IftOptions::jacobian = false) every rule gives the regions made from J",
          "[estimator][propagation]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int N : {9, 64}) {
    const cp_test::Scene s = cp_test::random_scene(rng, N, cam, 0.05, 0.8);
    const auto pred = noisy_predictions(s, rng, 1.5);
    const auto regions = balls(pred, 4.0);
    Pipeline with_J(cam, s.points_obj);
    Pipeline::Options no_J_options;
    no_J_options.ift.jacobian = false;
    Pipeline without_J(cam, s.points_obj, no_J_options);
    const Pipeline::Result& a = with_J.estimate(pred, regions);
    const Pipeline::Result& b = without_J.estimate(pred, regions);
    REQUIRE(a.ok());
    REQUIRE(b.ok());
    CHECK(a.ift.jacobian_formed);
    CHECK_FALSE(b.ift.jacobian_formed);
    CHECK(b.ift.J_pose_keypoints.cols() == 0);
    // The solve is the same; only what is made from the linearization differs.
    CHECK(a.pose().t == b.pose().t);
    CHECK(a.ift.H_yx == b.ift.H_yx);
    CHECK(a.ift.H_inv == b.ift.H_inv);
    for (cp::RegionRule rule : {cp::RegionRule::Unit, cp::RegionRule::Linearized, cp::RegionRule::Joint}) {
      CAPTURE(N, cp::to_string(rule));
      cp::PoseRegionOptions o;
      o.rule = rule;
      o.joint_scale = cp::JointScale{12.0, 1.3, 0.8};
      const auto from_J = cp::make_pose_region<cp::EulerZYX>(a.pose(), a.ift.J_pose_keypoints, regions, o);
      const auto from_H = cp::make_pose_region<cp::EulerZYX>(b.pose(), b.ift, regions, o);
      REQUIRE(from_J.ok());
      REQUIRE(from_H.ok());
      // Sigma = sum J_n S J_n^T against H^-1 (sum H_yx,n S H_yx,n^T) H^-1: the same to rounding.
      CHECK(cp_test::max_abs_diff(from_H.covariance, from_J.covariance) <= 1e-12 * from_J.covariance.cwiseAbs().maxCoeff());
      CHECK(from_H.rotation.volume() == Approx(from_J.rotation.volume()).epsilon(1e-11));
      CHECK(from_H.translation.volume() == Approx(from_J.translation.volume()).epsilon(1e-11));
      CHECK(from_H.joint.volume() == Approx(from_J.joint.volume()).epsilon(1e-11));
      CHECK(from_H.near_singularity == from_J.near_singularity);
    }
    // The pipeline's own region is the H_yx one.
    CHECK(b.region.covariance == cp::make_pose_region<cp::EulerZYX>(b.pose(), b.ift, regions, {}).covariance);
    // J on request is the J of a solve that formed it, to the bit (the same loop).
    cp::IftResult later = b.ift;
    CHECK(later.form_jacobian() == a.ift.J_pose_keypoints);
    CHECK(later.jacobian_formed);
  }
  // A failure without J: no J, H_yx NaN; form_jacobian() and the region refuse.
  const cp_test::Scene s = cp_test::random_scene(rng, 9, cam, 0.05, 0.8);
  const auto pred = noisy_predictions(s, rng, 1.5);
  Pipeline::Options o;
  o.ift.jacobian = false;
  o.ift.max_condition_number = 1.0;
  Pipeline p(cam, s.points_obj, o);
  const Pipeline::Result& r = p.estimate(pred, balls(pred, 4.0));
  CHECK(r.status == cp::PipelineStatus::IftFailed);
  CHECK(r.ift.J_pose_keypoints.cols() == 0);
  CHECK(r.ift.H_yx.array().isNaN().all());
  cp::IftResult failed = r.ift;
  CHECK_THROWS_WITH(failed.form_jacobian(), Catch::Contains("did not succeed (ill-conditioned)"));
  CHECK_THROWS_WITH(cp::make_pose_region<cp::Tangent>(r.pose(), r.ift, balls(pred, 4.0)),
                    Catch::Contains("the IFT did not succeed"));
  // Misused region options are misuse whether or not the solve succeeded, and from construction on.
  cp::PoseRegionOptions bad;
  bad.rule = cp::RegionRule::JointProduct;
  bad.joint_product_scales = {-1.0, 2.0};
  CHECK(cp::make_pose_region<cp::Tangent>(r, balls(pred, 4.0)).status == cp::PoseRegionStatus::NotRun);
  CHECK_THROWS_WITH(cp::make_pose_region<cp::Tangent>(r, balls(pred, 4.0), bad),
                    Catch::Contains("joint-product scales must be positive"));
  Pipeline::Options ob = o;
  ob.region = bad;
  CHECK_THROWS_WITH(Pipeline(cam, s.points_obj, ob), Catch::Contains("got rotation -1, translation 2"));
  CHECK_THROWS_WITH(p.set_region_options(bad), Catch::Contains("joint-product scales must be positive"));
  CHECK(p.options().region.rule == o.region.rule);  // the old options kept
}

TEST_CASE("estimator: an initializer failure resets refine, IFT, J and the pose", "[estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene s = cp_test::random_scene(rng, 8, cam, 0.05, 0.9);
  const auto pred = noisy_predictions(s, rng, 1.0);
  cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, ScriptedInitializer> est(
      cp::PinholeObjective<cp::HuberLoss>(cam, s.points_obj), ScriptedInitializer{cp::EpnpInitializer(cam, s.points_obj)});
  const cp::PoseSolution& good = est.estimate(pred);
  REQUIRE(good.ok());
  REQUIRE_FALSE(good.J_pose_keypoints().hasNaN());
  est.initializer().fail = true;
  const cp::PoseSolution& bad = est.estimate(pred);
  CHECK(bad.status == cp::PipelineStatus::InitializationFailed);
  CHECK(bad.init_status == cp::PnpStatus::DegenerateGeometry);
  CHECK(bad.message.find("scripted failure") != std::string::npos);
  CHECK(bad.refine.status == cp::PnpStatus::NotRun);
  CHECK(bad.ift.status == cp::IftStatus::NotRun);
  CHECK(bad.J_pose_keypoints().hasNaN());
  CHECK(bad.pose().R.isIdentity(0.0));  // never the previous call's pose
  CHECK(bad.pose().t.isZero(0.0));
  const cp::PoseRegion<cp::Tangent> region = est.region<cp::Tangent>(balls(pred, 3.0));
  CHECK(region.status == cp::PoseRegionStatus::NotRun);
  CHECK_FALSE(region.contains(s.pose));
}

TEST_CASE("estimator: a region failure (Euler pitch exactly 90) leaves the solution usable in the tangent chart",
          "[estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  cp_test::Scene s = cp_test::random_scene(rng, 9, cam, 0.05, 0.8);
  s.pose.R = cp::euler_zyx_to_matrix(Eigen::Vector3d(30.0, 90.0, -20.0));
  s.keypoints.clear();
  for (const auto& p : s.points_obj) s.keypoints.push_back(cam(Eigen::Vector3d(s.pose.transform(p))));
  cp::KeypointPrediction<double> exact;
  for (const auto& x : s.keypoints) exact.emplace_back(x, Eigen::Matrix2d::Identity());
  const auto regions = balls(exact, 2.0);
  Pipeline pipeline(cam, s.points_obj);
  const Pipeline::Result& r = pipeline.estimate(exact, regions);
  REQUIRE(r.ift.ok());
  CHECK(r.status == cp::PipelineStatus::RegionFailed);
  CHECK(r.region.status == cp::PoseRegionStatus::Singular);
  CHECK_FALSE(r.region.contains_rotation(s.pose.R));
  const cp::PoseRegion<cp::Tangent> tangent = cp::make_pose_region<cp::Tangent>(r, regions);
  CHECK(tangent.ok());
  CHECK(tangent.contains(s.pose));
}

TEST_CASE("estimator: noise-free input gives the true pose, and one solve serves every chart and rule", "[estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  for (int trial = 0; trial < 20; ++trial) {
    const cp_test::Scene s = cp_test::random_scene(rng, 4 + trial, cam, 0.06, 0.7 + 0.05 * trial);
    cp::KeypointPrediction<double> exact;
    for (const auto& x : s.keypoints) exact.emplace_back(x, Eigen::Matrix2d::Identity());
    cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer> est(
        cp::PinholeObjective<cp::HuberLoss>(cam, s.points_obj), cp::EpnpInitializer(cam, s.points_obj));
    const cp::PoseSolution& sol = est.estimate(exact);
    REQUIRE(sol.ok());
    CHECK(cp::rotation_angle(sol.pose().R, s.pose.R) < 1e-9);
    CHECK((sol.pose().t - s.pose.t).norm() < 1e-9);
    const auto regions = balls(exact, 2.0);
    cp::PoseRegionOptions lin;
    lin.rule = cp::RegionRule::Linearized;
    const auto unit_t = est.region<cp::Tangent>(regions);
    const auto lin_t = est.region<cp::Tangent>(regions, lin);
    const auto unit_e = est.region<cp::EulerZYX>(regions);
    REQUIRE(unit_t.ok());
    REQUIRE(lin_t.ok());
    CHECK(unit_t.covariance.isApprox(cp::make_pose_region<cp::Tangent>(sol.pose(), sol.J_pose_keypoints(), regions).covariance));
    CHECK(lin_t.rotation.volume() > unit_t.rotation.volume());
    if (unit_e.ok()) CHECK(unit_e.contains(s.pose));
  }
}

TEST_CASE("estimator: invalid input throws, naming the argument", "[estimator]") {
  const auto cam = cp_test::linemod_camera();
  auto rng = cp_test::rng_for_test();
  const cp_test::Scene s = cp_test::random_scene(rng, 6, cam);
  cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer> est(
      cp::PinholeObjective<cp::HuberLoss>(cam, s.points_obj), cp::EpnpInitializer(cam, s.points_obj));
  cp::KeypointPrediction<double> five(5);
  CHECK_THROWS_WITH(est.estimate(five), Catch::Contains("predictions: count does not match"));
  cp::KeypointPrediction<double> six(6);
  cp::Pose<double> not_rotation;
  not_rotation.R(0, 0) = 2.0;
  CHECK_THROWS_WITH(est.estimate(six, &not_rotation), Catch::Contains("initial pose: R is not a rotation"));
  cp::GivenPoseInitializer given;
  CHECK_THROWS_AS(given.set_pose(not_rotation), cp::invalid_argument);
  cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::GivenPoseInitializer> unset(
      cp::PinholeObjective<cp::HuberLoss>(cam, s.points_obj), cp::GivenPoseInitializer{});
  const cp::PoseSolution& r = unset.estimate(six);
  CHECK(r.status == cp::PipelineStatus::InitializationFailed);
  CHECK(r.init_status == cp::PnpStatus::NotRun);
}

TEST_CASE("radial-tangential undistort inverts the projection (and matches OpenCV)", "[estimator][camera]") {
  const cp::PinholeCamera<double> pin(572.4114, 573.57043, 325.2611, 242.04899);
  cp::RadialTangentialCamera<double>::Coefficients k;
  k << -0.12, 0.03, 1e-4, -2e-4, 0.002;
  const cp::RadialTangentialCamera<double> cam(pin, k);
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-0.45, 0.45);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d p(u(rng), 0.8 * u(rng), 1.0);
    const Eigen::Vector2d px = cam(p);
    Eigen::Vector2d m;
    REQUIRE(cam.undistort(px, m));
    CHECK((m - p.head<2>()).norm() < 1e-12);
#ifdef CONFORMAL_POSE_HAVE_OPENCV
    cv::Mat K = (cv::Mat_<double>(3, 3) << pin.fx(), 0, pin.cx(), 0, pin.fy(), pin.cy(), 0, 0, 1);
    cv::Mat D = (cv::Mat_<double>(1, 5) << k(0), k(1), k(2), k(3), k(4));
    std::vector<cv::Point2d> in{cv::Point2d(px(0), px(1))}, out;
    cv::undistortPoints(in, out, K, D, cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-14));
    CHECK(std::abs(out[0].x - m(0)) < 1e-9);
    CHECK(std::abs(out[0].y - m(1)) < 1e-9);
#endif
  }
}

TEST_CASE("estimator: a distorted camera with a Cauchy loss, from no start pose, by the autodiff adapter",
          "[estimator][autodiff]") {
  using Term = cp::ReprojectionTerm<cp::RadialTangentialCamera<double>, cp::CauchyLoss>;
  const cp::PinholeCamera<double> pin(572.4114, 573.57043, 325.2611, 242.04899);
  cp::RadialTangentialCamera<double>::Coefficients k;
  k << -0.12, 0.03, 1e-4, -2e-4, 0.0;
  const cp::RadialTangentialCamera<double> cam(pin, k);
  auto rng = cp_test::rng_for_test();
  const cp_test::Scene s = cp_test::random_scene(rng, 9, pin, 0.05, 0.9);
  std::vector<Term> terms;
  cp::KeypointPrediction<double> exact, noisy;
  std::normal_distribution<double> g(0.0, 1.5);
  for (const auto& z : s.points_obj) {
    Term t;
    t.z = z;
    t.camera = cam;
    t.loss = cp::CauchyLoss(2.0);
    terms.push_back(t);
    const Eigen::Vector2d x = cam(Eigen::Vector3d(s.pose.transform(z)));
    exact.emplace_back(x, Eigen::Matrix2d(2.25 * Eigen::Matrix2d::Identity()));
    noisy.emplace_back(Eigen::Vector2d(x + Eigen::Vector2d(g(rng), g(rng))), Eigen::Matrix2d(2.25 * Eigen::Matrix2d::Identity()));
  }
  cp::PoseEstimator<cp::TermObjective<Term>, cp::UndistortedEpnpInitializer> est(
      cp::TermObjective<Term>(terms), cp::UndistortedEpnpInitializer(cam, s.points_obj));
  const cp::PoseSolution& sol = est.estimate(exact);
  REQUIRE(sol.ok());
  CHECK(sol.init_status == cp::PnpStatus::Success);
  CHECK(cp::rotation_angle(sol.initial_pose.R, s.pose.R) < 1e-8);  // undistorted EPnP is exact too
  CHECK(cp::rotation_angle(sol.pose().R, s.pose.R) < 1e-10);
  CHECK((sol.pose().t - s.pose.t).norm() < 1e-10);

  // J against central differences of the estimator itself on the noisy image. The re-solves must
  // be tighter than the default test (whose remaining gradient is worth ~1e-10 px per term): a
  // looser solve leaves a pose error proportional to the tolerance, i.e. a constant relative FD error.
  est.options().refine.gradient_tolerance = 1e-12;
  est.options().refine.max_iterations = 200;
  const cp::PoseSolution& n0 = est.estimate(noisy);
  REQUIRE(n0.ok());
  const cp::Pose<double> hat = n0.pose();
  const Eigen::MatrixXd J = n0.J_pose_keypoints();
  const double h = 1e-3;  // px: truncation O(h^2) ~1e-8 relative, solver floor ~1e-12 / h
  double worst = 0.0;
  for (std::size_t j = 0; j < 2 * noisy.size(); ++j) {
    cp::KeypointPrediction<double> plus = noisy, minus = noisy;
    Eigen::Vector2d d = Eigen::Vector2d::Zero();
    d(static_cast<Eigen::Index>(j % 2)) = h;
    plus[j / 2] = cp::KeypointGaussian<double>(plus[j / 2].mean() + d, plus[j / 2].cov());
    minus[j / 2] = cp::KeypointGaussian<double>(minus[j / 2].mean() - d, minus[j / 2].cov());
    const cp::Pose<double> pp = est.estimate(plus, &hat).pose();
    REQUIRE(est.solution().ok());
    const cp::Pose<double> pm = est.estimate(minus, &hat).pose();
    REQUIRE(est.solution().ok());
    const cp::Vector6d fd = (cp::tangent_difference(pp, hat) - cp::tangent_difference(pm, hat)) / (2 * h);
    worst = std::max(worst, (fd - J.col(static_cast<Eigen::Index>(j))).cwiseAbs().maxCoeff() /
                                std::max(1e-6, J.col(static_cast<Eigen::Index>(j)).cwiseAbs().maxCoeff()));
  }
  CHECK(worst < 1e-5);
}

// A batch item's status is the pipeline's; the old name stays an alias for one release (CHANGELOG.md).
static_assert(std::is_same_v<cp::BatchItemStatus, cp::PipelineStatus>);

TEST_CASE("pipeline status: every value has its name, Error (batches only) included", "[estimator][batch]") {
  CHECK(std::string(cp::to_string(cp::PipelineStatus::Success)) == "success");
  CHECK(std::string(cp::to_string(cp::PipelineStatus::RegionFailed)) == "region failed");
  CHECK(std::string(cp::to_string(cp::PipelineStatus::Error)) == "error");
}

TEST_CASE("correspondence batch: per-item cameras, objects, covariances and weights give the estimator's numbers",
          "[estimator][batch]") {
  auto rng = cp_test::rng_for_test();
  constexpr std::size_t B = 6, N = 8;
  CorrespondenceItems items = correspondence_items(rng, B, N);
  const auto &x2d = items.x2d, &x3d = items.x3d, &K = items.K, &covs = items.covs, &weights = items.weights;
  const auto& cams = items.cams;
  const auto& objects = items.objects;
  const auto& preds = items.preds;
  const cp::CorrespondenceBatch in = items.batch();
  const double q = 9.0;
  cp::PoseRegionOptions options;
  options.rule = cp::RegionRule::Joint;
  options.joint_scale = {12.0, 0.8, 1.3};

  auto run = [&](unsigned threads, cp_test::BatchBuffers& b) {
    return cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(cp::HuberLoss(1.345), in, q, options,
                                                                                b.output(B, N), cp::BatchOptions{threads});
  };
  cp_test::BatchBuffers one, two;
  REQUIRE(run(1, one).succeeded == B);
  REQUIRE(run(2, two).succeeded == B);
  CHECK(one.R == two.R);  // bit-identical for any thread count
  CHECK(one.J == two.J);
  CHECK(one.joint_shape == two.joint_shape);

  for (std::size_t i = 0; i < B; ++i) {
    // The reference: one estimator of item i's geometry, W_n = w_n Sigma_n^-1.
    cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer> est(
        cp::PinholeObjective<cp::HuberLoss>(cams[i], objects[i], cp::HuberLoss(1.345)), cp::EpnpInitializer(cams[i], objects[i]));
    cp::KeypointRegions<double> regions;
    for (std::size_t n = 0; n < N; ++n) {
      est.observe(n, preds[i][n].mean(), Eigen::Matrix2d(preds[i][n].cov() / weights[N * i + n]));
      regions.push_back(cp::score_region<cp::MahalanobisScore>(preds[i][n], q));
    }
    const auto& s = est.solve();
    REQUIRE(s.ok());
    const Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> Rb(one.R.data() + 9 * i);
    CHECK(cp_test::max_abs_diff(Rb, s.pose().R) == 0.0);
    const Eigen::Map<const Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> Jb(one.J.data() + 12 * N * i, 6, 2 * N);
    CHECK(cp_test::max_abs_diff(Jb, s.J_pose_keypoints()) == 0.0);
    const cp::PoseRegion<cp::Tangent> region = est.region<cp::Tangent>(regions, options);
    REQUIRE(region.ok());
    const Eigen::Map<const Eigen::Matrix<double, 6, 6, Eigen::RowMajor>> Sb(one.joint_shape.data() + 36 * i);
    CHECK(cp_test::max_abs_diff(Sb, region.joint.shape) == 0.0);
    // The weights matter: the unweighted solve is a different pose.
    cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer> plain(
        cp::PinholeObjective<cp::HuberLoss>(cams[i], objects[i], cp::HuberLoss(1.345)), cp::EpnpInitializer(cams[i], objects[i]));
    CHECK(cp_test::max_abs_diff(plain.estimate(preds[i]).pose().t, s.pose().t) > 1e-9);
  }

  // Shared geometry of item 0 for all: the same as the per-item call with item 0's geometry repeated.
  {
    cp::CorrespondenceBatch shared = in;
    shared.x3d_per_item = false;
    shared.K_per_item = false;
    std::vector<double> x3d_rep(B * N * 3), K_rep(B * 9);
    for (std::size_t i = 0; i < B; ++i) {
      std::copy(x3d.begin(), x3d.begin() + 3 * N, x3d_rep.begin() + 3 * N * i);
      std::copy(K.begin(), K.begin() + 9, K_rep.begin() + 9 * i);
    }
    cp::CorrespondenceBatch repeated = in;
    repeated.x3d = x3d_rep.data();
    repeated.K = K_rep.data();
    std::vector<double> Ra(B * 9), Rb(B * 9);
    cp::PoseBatchOutput oa, ob;
    oa.R = Ra.data();
    ob.R = Rb.data();
    cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(cp::QuadraticLoss{}, shared, q, {}, oa, {2});
    cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(cp::QuadraticLoss{}, repeated, q, {}, ob, {2});
    CHECK(Ra == Rb);
  }

  // Bad input names the lowest bad item and what is wrong.
  auto throws = [&](cp::CorrespondenceBatch bad, const std::string& what) {
    std::vector<double> R(B * 9);
    cp::PoseBatchOutput out;
    out.R = R.data();
    CHECK_THROWS_WITH((cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(cp::HuberLoss(1.345), bad, q, {},
                                                                                            out, {2})),
                      Catch::Contains(what));
  };
  std::vector<double> w_bad = weights, K_bad = K, x3d_bad = x3d, cov_bad = covs;
  w_bad[N * 4 + 5] = 0.0;
  w_bad[N * 2 + 5] = -1.0;
  cp::CorrespondenceBatch b1 = in;
  b1.weights = w_bad.data();
  throws(b1, "weights[2][5]: must be positive");
  K_bad[9 * 3 + 3] = 1.0;  // K(1, 0) != 0
  cp::CorrespondenceBatch b2 = in;
  b2.K = K_bad.data();
  throws(b2, "K[3]: camera_K must be upper triangular with K(2,2) = 1");
  std::vector<double> K_bad_f = K;
  K_bad_f[9 * 1] = -500.0;  // fx of item 1
  cp::CorrespondenceBatch b2f = in;
  b2f.K = K_bad_f.data();
  throws(b2f, "K[1]: camera focal lengths must be positive and finite (got -500)");
  x3d_bad[3 * (N * 1 + 4) + 2] = std::numeric_limits<double>::quiet_NaN();
  cp::CorrespondenceBatch b3 = in;
  b3.x3d = x3d_bad.data();
  throws(b3, "x3d[1][4]: not finite");
  cov_bad[4 * (N * 5 + 0) + 3] = -1.0;
  cp::CorrespondenceBatch b4 = in;
  b4.covs = cov_bad.data();
  throws(b4, "covs[5][0]");
  cp::CorrespondenceBatch b5 = in;
  b5.keypoints = 3;
  throws(b5, "at least 4 correspondences");
  // Misused region options: make_pose_region's own message (one check), before any item is written.
  cp::PoseRegionOptions bad_rule;
  bad_rule.rule = cp::RegionRule::PoseConformal;
  bad_rule.scales = {0.0, 9.0};
  std::string expected;
  try {
    cp::check_pose_region_options(bad_rule);
  } catch (const cp::invalid_argument& e) {
    expected = e.what();
  }
  REQUIRE_THAT(expected, Catch::Contains("got rotation 0, translation 9"));
  std::vector<double> R_kept(B * 9, 7.0);
  cp::PoseBatchOutput kept;
  kept.R = R_kept.data();
  CHECK_THROWS_WITH((cp::estimate_correspondence_batch<cp::Tangent, cp::MahalanobisScore>(cp::HuberLoss(1.345), in, q,
                                                                                          bad_rule, kept, {2})),
                    expected);
  CHECK(std::all_of(R_kept.begin(), R_kept.end(), [](double v) { return v == 7.0; }));
  std::vector<double> x2d_bad = x2d;
  x2d_bad[2 * (N * 2 + 3) + 1] = std::numeric_limits<double>::quiet_NaN();
  cp::CorrespondenceBatch b6 = in;
  b6.x2d = x2d_bad.data();
  throws(b6, "x2d[2][3]: not finite");

  // The prediction batch loads its Gaussians the same way: the same names for the same faults.
  const cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer> proto(
      cp::PinholeObjective<cp::HuberLoss>(cams[0], objects[0], cp::HuberLoss(1.345)),
      cp::EpnpInitializer(cams[0], objects[0]));
  const auto prediction_throws = [&](const std::vector<double>& means, const std::vector<double>& pcovs,
                                     const std::string& what) {
    const cp::PredictionBatch pb{B, N, means.data(), pcovs.data()};
    std::vector<double> R(B * 9);
    cp::PoseBatchOutput out;
    out.R = R.data();
    CHECK_THROWS_WITH((cp::estimate_batch<cp::Tangent, cp::MahalanobisScore>(proto, pb, q, {}, out, {2})),
                      Catch::Contains(what));
  };
  prediction_throws(x2d_bad, covs, "means[2][3]: not finite");
  prediction_throws(x2d, cov_bad, "covs[5][0]");
}

TEST_CASE("correspondence batch backward: J^T g for x2d, central differences for covariances and weights",
          "[estimator][batch]") {
  auto rng = cp_test::rng_for_test();
  constexpr std::size_t B = 4, N = 10;
  const CorrespondenceItems items = correspondence_items(rng, B, N);
  const cp::CorrespondenceBatch in = items.batch();
  const cp::HuberLoss loss(1.345);
  const cp::EstimatorOptions tight = tight_estimator();
  const auto forward = [&](const cp::CorrespondenceBatch& b) { return solve_correspondence_batch(b, loss, tight); };
  const BatchForward f = forward(in);
  REQUIRE(std::all_of(f.status.begin(), f.status.end(), [](cp::PipelineStatus st) { return st == cp::PipelineStatus::Success; }));
  const std::vector<double> g = random_upstream(rng, B);
  std::vector<unsigned char> ok(B, 1);
  ok[2] = 0;  // a failed item: zero gradients, whatever its numbers
  const cp::CorrespondenceBatchUpstream up = upstream_of(f, g, ok);
  const BackwardGradients one = backward_gradients(loss, in, up, 1, false), two = backward_gradients(loss, in, up, 2, false);
  CHECK(one.x2d == two.x2d);  // bit-identical for any thread count
  CHECK(one.covs == two.covs);
  CHECK(one.weights == two.weights);

  const double h = 1e-4;  // relative to the entry
  for (std::size_t i = 0; i < B; ++i) {
    CAPTURE(i);
    const Eigen::Map<const cp::Vector6d> gi(g.data() + 6 * i);
    if (!ok[i]) {
      CHECK(std::all_of(one.x2d.begin() + 2 * N * i, one.x2d.begin() + 2 * N * (i + 1), [](double v) { return v == 0.0; }));
      CHECK(std::all_of(one.covs.begin() + 4 * N * i, one.covs.begin() + 4 * N * (i + 1), [](double v) { return v == 0.0; }));
      CHECK(std::all_of(one.weights.begin() + N * i, one.weights.begin() + N * (i + 1), [](double v) { return v == 0.0; }));
      continue;
    }
    const Eigen::Map<const Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> J(f.J.data() + 12 * N * i, 6, 2 * N);
    const Eigen::VectorXd Jg = J.transpose() * gi;
    const Eigen::Map<const Eigen::VectorXd> gx(one.x2d.data() + 2 * N * i, 2 * N);
    CHECK((gx - Jg).norm() <= 1e-10 * Jg.norm());
    // One keypoint's covariance (a symmetric direction) and weight, by re-solving the whole batch.
    const std::size_t n = 3 + i, k = N * i + n;
    const auto L = [&](const std::vector<double>& cov, const std::vector<double>& w) {
      cp::CorrespondenceBatch b = in;
      b.covs = cov.data();
      b.weights = w.data();
      const BatchForward fw = forward(b);
      REQUIRE(fw.status[i] == cp::PipelineStatus::Success);
      return gi.dot(cp::tangent_difference(batch_pose(fw, i), batch_pose(f, i)));
    };
    const double E[4] = {0.7, -0.4, -0.4, 1.1};
    std::vector<double> cov_plus = items.covs, cov_minus = items.covs;
    double exact_cov = 0.0;
    for (int e = 0; e < 4; ++e) {
      cov_plus[4 * k + e] += h * E[e];
      cov_minus[4 * k + e] -= h * E[e];
      exact_cov += one.covs[4 * k + e] * E[e];
    }
    const double fd_cov = (L(cov_plus, items.weights) - L(cov_minus, items.weights)) / (2.0 * h);
    CAPTURE(fd_cov, exact_cov);
    CHECK(std::abs(fd_cov - exact_cov) <= 1e-5 * std::abs(exact_cov));
    CHECK(one.covs[4 * k + 1] == one.covs[4 * k + 2]);
    std::vector<double> wp = items.weights, wm = items.weights;
    const double dw = h * items.weights[k];
    wp[k] += dw;
    wm[k] -= dw;
    const double fd_w = (L(items.covs, wp) - L(items.covs, wm)) / (2.0 * dw);
    CAPTURE(fd_w, one.weights[k]);
    CHECK(std::abs(fd_w - one.weights[k]) <= 1e-5 * std::abs(one.weights[k]));
  }

  // Bad input: named, with the lowest bad item; an item not differentiated is not read.
  const auto throws = [&](const cp::CorrespondenceBatchUpstream& u, const cp::CorrespondenceBatchGradients& out,
                          const std::string& what) {
    CHECK_THROWS_WITH(cp::correspondence_batch_backward(loss, in, u, out, cp::BatchOptions{2}), Catch::Contains(what));
  };
  std::vector<double> gx(B * N * 2);
  cp::CorrespondenceBatchGradients only_x;
  only_x.x2d = gx.data();
  std::vector<double> H_bad = f.H, R_bad = f.R, g_bad = g;
  H_bad[36 * 3 + 7] = std::numeric_limits<double>::quiet_NaN();
  H_bad[36 * 2] = -1.0;  // item 2 is not differentiated
  cp::CorrespondenceBatchUpstream u1 = up;
  u1.H_yy = H_bad.data();
  throws(u1, only_x, "H_yy[3]: not symmetric positive definite");
  R_bad[9 * 1] = 2.0;
  cp::CorrespondenceBatchUpstream u2 = up;
  u2.R = R_bad.data();
  throws(u2, only_x, "R[1]: not a rotation");
  g_bad[6 * 0 + 4] = std::numeric_limits<double>::infinity();
  cp::CorrespondenceBatchUpstream u3 = up;
  u3.grad_pose = g_bad.data();
  throws(u3, only_x, "grad_pose[0]: not finite");
  // A caller's pose that puts the object behind the camera: named, not mirrored gradients.
  std::vector<double> t_bad = f.t;
  t_bad[3 * 1 + 2] = -t_bad[3 * 1 + 2];
  cp::CorrespondenceBatchUpstream u4 = up;
  u4.t = t_bad.data();
  throws(u4, only_x, "R[1], t[1]: object point 0 is at depth -");
  // A masked item is not read at all: its object points may be anything.
  REQUIRE(in.x3d_per_item);
  std::vector<double> x3d_bad(in.x3d, in.x3d + B * N * 3);
  x3d_bad[3 * N * 2 + 1] = std::numeric_limits<double>::quiet_NaN();
  cp::CorrespondenceBatch b_x3d = in;
  b_x3d.x3d = x3d_bad.data();
  cp::CorrespondenceBatchGradients x_again;
  std::vector<double> gx_again(B * N * 2, 7.0);
  x_again.x2d = gx_again.data();
  cp::correspondence_batch_backward(loss, b_x3d, up, x_again, cp::BatchOptions{2});
  CHECK(gx_again == one.x2d);
  ok[2] = 1;
  CHECK_THROWS_WITH(cp::correspondence_batch_backward(loss, b_x3d, up, only_x), Catch::Contains("x3d[2][0]: not finite"));
  ok[2] = 0;
  cp::CorrespondenceBatch no_cov = in;
  no_cov.covs = nullptr;
  std::vector<double> gc(B * N * 4);
  cp::CorrespondenceBatchGradients cov_out;
  cov_out.covs = gc.data();
  CHECK_THROWS_WITH(cp::correspondence_batch_backward(loss, no_cov, up, cov_out), Catch::Contains("needs covs"));
  std::vector<double> w_bad = items.weights;
  w_bad[N * 1 + 2] = 0.0;
  cp::CorrespondenceBatch b_w = in;
  b_w.weights = w_bad.data();
  CHECK_THROWS_WITH(cp::correspondence_batch_backward(loss, b_w, up, only_x), Catch::Contains("weights[1][2]: must be positive"));
}

TEST_CASE("correspondence batch backward: x3d and K by central differences, per item and summed when shared",
          "[estimator][batch]") {
  auto rng = cp_test::rng_for_test();
  constexpr std::size_t B = 4, N = 10;
  const CorrespondenceItems items = correspondence_items(rng, B, N);  // skew 0.1 i: every intrinsic moves
  const cp::CorrespondenceBatch in = items.batch();
  const cp::HuberLoss loss(1.345);
  const cp::EstimatorOptions tight = tight_estimator();
  const BatchForward f = solve_correspondence_batch(in, loss, tight);
  REQUIRE(std::all_of(f.status.begin(), f.status.end(), [](cp::PipelineStatus st) { return st == cp::PipelineStatus::Success; }));
  const std::vector<double> g = random_upstream(rng, B);
  std::vector<unsigned char> ok(B, 1);
  ok[1] = 0;
  cp::CorrespondenceBatchUpstream up = upstream_of(f, g, ok);
  const auto backward = [&](const cp::CorrespondenceBatch& b, unsigned threads) {
    return backward_gradients(loss, b, up, threads, true);
  };
  const BackwardGradients one = backward(in, 1), two = backward(in, 2);
  CHECK(one.x3d == two.x3d);
  CHECK(one.K == two.K);
  // Asking for the geometry changes none of the other gradients.
  const BackwardGradients plain = backward_gradients(loss, in, up, 2, false);
  CHECK(plain.x2d == one.x2d);
  CHECK(plain.covs == one.covs);
  CHECK(plain.weights == one.weights);

  const auto L = [&](std::size_t i, const std::vector<double>& x3d, const std::vector<double>& K) {
    cp::CorrespondenceBatch b = in;
    b.x3d = x3d.data();
    b.K = K.data();
    const BatchForward fw = solve_correspondence_batch(b, loss, tight);
    REQUIRE(fw.status[i] == cp::PipelineStatus::Success);
    return Eigen::Map<const cp::Vector6d>(g.data() + 6 * i).dot(cp::tangent_difference(batch_pose(fw, i), batch_pose(f, i)));
  };
  for (std::size_t i = 0; i < B; ++i) {
    CAPTURE(i);
    if (!ok[i]) {
      CHECK(std::all_of(one.x3d.begin() + 3 * N * i, one.x3d.begin() + 3 * N * (i + 1), [](double v) { return v == 0.0; }));
      CHECK(std::all_of(one.K.begin() + 9 * i, one.K.begin() + 9 * (i + 1), [](double v) { return v == 0.0; }));
      continue;
    }
    // Every coordinate of two object points (m; h = 1e-5 m on a 0.2 m object).
    for (const std::size_t n : {std::size_t(2 + i), std::size_t(N - 1)}) {
      for (int e = 0; e < 3; ++e) {
        CAPTURE(n, e);
        const std::size_t k = 3 * (N * i + n) + e;
        const double h = 1e-5;
        std::vector<double> xp = items.x3d, xm = items.x3d;
        xp[k] += h;
        xm[k] -= h;
        const double fd = (L(i, xp, items.K) - L(i, xm, items.K)) / (2.0 * h);
        CAPTURE(fd, one.x3d[k]);
        CHECK(std::abs(fd - one.x3d[k]) <= 1e-5 * std::abs(one.x3d[k]) + 1e-9 * std::abs(fd) + 1e-10);
      }
    }
    // The five intrinsics (h relative to the focal length), and zero for K's constant entries.
    for (const int e : {0, 1, 2, 4, 5}) {
      CAPTURE(e);
      const std::size_t k = 9 * i + static_cast<std::size_t>(e);
      const double h = 1e-5 * items.K[9 * i];
      std::vector<double> Kp = items.K, Km = items.K;
      Kp[k] += h;
      Km[k] -= h;
      const double fd = (L(i, items.x3d, Kp) - L(i, items.x3d, Km)) / (2.0 * h);
      CAPTURE(fd, one.K[k]);
      CHECK(std::abs(fd - one.K[k]) <= 1e-5 * std::abs(one.K[k]) + 1e-12);
    }
    for (const int e : {3, 6, 7, 8}) CHECK(one.K[9 * i + static_cast<std::size_t>(e)] == 0.0);
  }

  // Shared x3d and K (item 0's, every item observed through them): the per-item gradients summed
  // in item order, to the bit.
  CorrespondenceItems shared_items = items;
  std::normal_distribution<double> n01(0.0, 1.0);
  for (std::size_t i = 1; i < B; ++i) {
    const cp::Pose<double> pose{cp_test::random_rotation(rng), Eigen::Vector3d(0.02 * double(i), -0.01, 1.0)};
    for (std::size_t n = 0; n < N; ++n) {
      const Eigen::Vector3d z(items.x3d.data() + 3 * n);
      const Eigen::Vector2d x = items.cams[0](Eigen::Vector3d(pose.transform(z)));
      for (int e = 0; e < 2; ++e) shared_items.x2d[2 * (N * i + n) + e] = x(e) + n01(rng);
      for (int e = 0; e < 3; ++e) shared_items.x3d[3 * (N * i + n) + e] = z(e);
    }
    for (int e = 0; e < 9; ++e) shared_items.K[9 * i + e] = items.K[e];
  }
  const cp::CorrespondenceBatch per_item = shared_items.batch();
  const BatchForward fs = solve_correspondence_batch(per_item, loss, tight);
  REQUIRE(std::all_of(fs.status.begin(), fs.status.end(), [](cp::PipelineStatus st) { return st == cp::PipelineStatus::Success; }));
  up.R = fs.R.data();
  up.t = fs.t.data();
  up.H_yy = fs.H.data();
  cp::CorrespondenceBatch shared = per_item;
  shared.x3d_per_item = shared.K_per_item = false;  // item 0's arrays
  const BackwardGradients each = backward(per_item, 2), summed = backward(shared, 2);
  std::vector<double> x3d_sum(N * 3, 0.0), K_sum(9, 0.0);
  for (std::size_t i = 0; i < B; ++i) {
    for (std::size_t e = 0; e < 3 * N; ++e) x3d_sum[e] += each.x3d[3 * N * i + e];
    for (std::size_t e = 0; e < 9; ++e) K_sum[e] += each.K[9 * i + e];
  }
  CHECK(summed.x3d == x3d_sum);
  CHECK(summed.K == K_sum);
  CHECK(summed.x2d == each.x2d);
  CHECK(backward(shared, 1).x3d == summed.x3d);
}

TEST_CASE("EPnP initializer on dense input: an evenly spaced subset, the same optimum, fallback to all points",
          "[estimator][epnp]") {
  auto rng = cp_test::rng_for_test();
  const cp::PinholeCamera<double> cam = cp_test::linemod_camera();
  constexpr int N = 300;
  const cp_test::Scene s = cp_test::random_scene(rng, N, cam);
  const cp::KeypointPrediction<double> pred = noisy_predictions(s, rng, 2.0);
  std::vector<Eigen::Vector2d> kp;
  std::vector<double> w;
  for (const auto& p : pred) {
    kp.push_back(p.mean());
    w.push_back(0.5);
  }
  cp::EpnpInitializer init(cam, s.points_obj);
  REQUIRE(init.max_points() == cp::kEpnpInitializerMaxPoints);
  cp::Pose<double> pose;
  const char* msg = "";
  REQUIRE(init.initialize(kp.data(), w.data(), N, pose, msg) == cp::PnpStatus::Success);
  // The subset is i = floor(j N / 64): EPnP on exactly those points gives exactly this pose.
  std::vector<Eigen::Vector3d> sp;
  std::vector<Eigen::Vector2d> skp;
  std::vector<double> sw;
  for (std::size_t j = 0; j < cp::kEpnpInitializerMaxPoints; ++j) {
    const std::size_t i = j * N / cp::kEpnpInitializerMaxPoints;
    sp.push_back(s.points_obj[i]);
    skp.push_back(kp[i]);
    sw.push_back(w[i]);
  }
  const auto ref = cp::epnp(cam, sp.data(), skp.data(), sp.size(), sw.data());
  REQUIRE(ref.ok());
  CHECK(cp_test::max_abs_diff(pose.R, ref.pose.R) == 0.0);
  CHECK(cp_test::max_abs_diff(pose.t, ref.pose.t) == 0.0);

  // The estimator lands on the same optimum as with EPnP on all points (max_points = N).
  using Est = cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer>;
  Est sub(cp::PinholeObjective<cp::HuberLoss>(cam, s.points_obj, cp::HuberLoss(1.345)), cp::EpnpInitializer(cam, s.points_obj));
  Est all(cp::PinholeObjective<cp::HuberLoss>(cam, s.points_obj, cp::HuberLoss(1.345)),
          cp::EpnpInitializer(cam, s.points_obj, {}, N));
  const cp::PoseSolution a = sub.estimate(pred), b = all.estimate(pred);
  REQUIRE(a.ok());
  REQUIRE(b.ok());
  CHECK(cp_test::max_abs_diff(a.initial_pose.t, b.initial_pose.t) > 0.0);  // different starts ...
  // ... one optimum, to the LM's stopping test (relative gradient 1e-10): measured here < 1e-10 in
  // the pose and 1.0e-9 in J (J moves faster with the pose than the pose with its start).
  CHECK(cp_test::max_abs_diff(a.pose().R, b.pose().R) <= 1e-10);
  CHECK(cp_test::max_abs_diff(a.pose().t, b.pose().t) <= 1e-10 * b.pose().t.norm());
  CHECK(cp_test::row_relative_error_of(a.J_pose_keypoints(), b.J_pose_keypoints()) <= 1e-8);

  // A subset that cannot solve (all its weights zero) falls back to every point.
  std::vector<double> w0 = w;
  for (std::size_t j = 0; j < cp::kEpnpInitializerMaxPoints; ++j) w0[j * N / cp::kEpnpInitializerMaxPoints] = 0.0;
  cp::Pose<double> fallback;
  REQUIRE(init.initialize(kp.data(), w0.data(), N, fallback, msg) == cp::PnpStatus::Success);
  const auto full = cp::epnp(cam, s.points_obj.data(), kp.data(), N, w0.data());
  CHECK(cp_test::max_abs_diff(fallback.t, full.pose.t) == 0.0);
  // Half the subset's weights zero (less than half its share of the positive ones): all points.
  std::vector<double> wh = w;
  for (std::size_t j = 0; j < cp::kEpnpInitializerMaxPoints; j += 2) wh[j * N / cp::kEpnpInitializerMaxPoints] = 0.0;
  for (std::size_t j = 1; j < cp::kEpnpInitializerMaxPoints; j += 8) wh[j * N / cp::kEpnpInitializerMaxPoints] = 0.0;
  REQUIRE(init.initialize(kp.data(), wh.data(), N, fallback, msg) == cp::PnpStatus::Success);
  const auto full_h = cp::epnp(cam, s.points_obj.data(), kp.data(), N, wh.data());
  CHECK(cp_test::max_abs_diff(fallback.t, full_h.pose.t) == 0.0);
  // A bad weight outside the subset is still refused.
  std::vector<double> wbad = w;
  wbad[1] = -1.0;  // index 1 is not in the subset (stride 300 / 64 > 4)
  CHECK_THROWS_WITH(init.initialize(kp.data(), wbad.data(), N, fallback, msg), Catch::Contains("row_scales[1]"));
  CHECK_THROWS_AS(cp::EpnpInitializer(cam, s.points_obj, {}, 3), cp::invalid_argument);
}

TEST_CASE("region pipeline: the AVX2 kernel gives the baseline kernel's pose, J and region on dense scenes",
          "[estimator][isa]") {
  // bench_region's scenes (a 20 cm object 1 m away, 3 px by 2 px anisotropic noise, Mahalanobis
  // regions), and the same with a fifth of the keypoints 40 px off. From N = 32 the refiner's
  // steps far from the minimum are single precision (objective/pinhole_objective.hpp), whose float
  // sums the AVX2 copy rounds eight lanes wide: the path to the minimum differs by float rounding,
  // the minimum by the refiner's tolerance. Below 32 every pass is double and the bits are equal.
  CP_TEST_NEED_AVX2_KERNEL(restore);
  const cp::PinholeCamera<double> cam = cp_test::linemod_camera();
  cp_test::ResultDifference worst;
  for (int N : {9, 16, 31, 32, 64, 256, 1024}) {
    for (bool outliers : {false, true}) {
      CAPTURE(N, outliers);
      const cp_test::DenseScene d = cp_test::dense_scene(N, outliers);
      const std::vector<Eigen::Vector3d>& points = d.points;
      const cp::KeypointPrediction<double>& predictions = d.predictions;
      const cp::KeypointRegions<double>& regions = d.regions;
      Pipeline est[2] = {Pipeline(cam, points), Pipeline(cam, points)};
      const Pipeline::Result* r[2];
      for (int isa = 0; isa < 2; ++isa) {
        cp::limit_kernel_isa(isa ? cp::KernelIsa::Avx2 : cp::KernelIsa::Baseline);
        r[isa] = &est[isa].estimate(predictions, regions);
        REQUIRE(r[isa]->ok());
      }
      const Pipeline::Result &base = *r[0], &avx = *r[1];
      const cp_test::ResultDifference diff = cp_test::result_difference(avx, base);
      if (N < 32) {
        CHECK(diff.pose == 0.0);
        CHECK(diff.J == 0.0);
        CHECK(diff.region == 0.0);
        CHECK(avx.refine.iterations == base.refine.iterations);
      }
      // The bound for "the same answers" (issue 16): 1e-9 relative.
      CHECK(diff.pose <= 1e-9);
      CHECK(diff.J <= 1e-9);
      CHECK(diff.region <= 1e-9);
      worst.keep_worst(diff);
    }
  }
  WARN("AVX2 against baseline kernel, worst relative difference: pose " << worst.pose << ", J " << worst.J << ", region "
                                                                        << worst.region);
}
