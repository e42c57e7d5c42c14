// Joint 6-DoF pose regions (docs/design.md 9): the Joint and JointProduct calibrations
// (calibration/pose_scale_calibration.hpp), the 6-D ellipsoid (propagation/joint_region.hpp) and the
// rules in make_pose_region (propagation/pose_region.hpp).
//
// The coverage tests simulate pose errors directly (no PnP): per instance a random SPD 6x6 Sigma_i
// in (deg, m) with rotation-translation correlation, and a true error d ~ N(0, T Sigma_i T) with the
// blocks mis-scaled by T = diag(sqrt(k_R) I3, sqrt(k_t) I3). With one test instance per fresh
// calibration set the indicator is an exact Bernoulli(rank / (m + 1)) draw, so a Clopper-Pearson
// interval applies without any independence caveat.
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <catch2/catch.hpp>

#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/metrics/metrics.hpp"
#include "conformal_pose/pipeline/pose_calibration.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/propagation/joint_region.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "coverage_util.hpp"
#include "test_util.hpp"

namespace cp = conformal_pose;

namespace {

struct ErrorModel {
  double k_R = 3.0, k_t = 0.4;  ///< true / propagated variance per block
  double sd_deg = 1.0, sd_m = 2e-3;
  double cross = 0.5;  ///< strength of the rotation-translation coupling in Sigma
};

/// A record: Sigma (the "propagated covariance"), and a true error drawn from T Sigma T.
cp::PoseCalibrationRecord draw_record(std::mt19937_64& rng, const ErrorModel& m) {
  std::normal_distribution<double> g(0.0, 1.0);
  std::lognormal_distribution<double> size(0.0, 0.5);
  cp::Matrix6d G;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) G(i, j) = g(rng) * (((i < 3) != (j < 3)) ? m.cross : 1.0);
  cp::Vector6d unit;
  unit << cp::Vector6d::Constant(1.0);
  unit.head<3>() *= m.sd_deg * size(rng);
  unit.tail<3>() *= m.sd_m * size(rng);
  const cp::Matrix6d S = unit.asDiagonal() * (G * G.transpose() / 6.0 + 0.2 * cp::Matrix6d::Identity()) * unit.asDiagonal();
  cp::Vector6d z;
  for (int i = 0; i < 6; ++i) z(i) = g(rng);
  cp::Vector6d d = Eigen::LLT<cp::Matrix6d>(S).matrixL() * z;
  d.head<3>() *= std::sqrt(m.k_R);
  d.tail<3>() *= std::sqrt(m.k_t);
  cp::PoseCalibrationRecord r;
  r.valid = true;
  r.shape_pose = S;
  r.shape_rotation = S.topLeftCorner<3, 3>();
  r.shape_translation = S.bottomRightCorner<3, 3>();
  r.error_rotation = d.head<3>();
  r.error_translation = d.tail<3>();
  return r;
}

std::vector<cp::PoseCalibrationRecord> draw_records(std::mt19937_64& rng, const ErrorModel& m, std::size_t n) {
  std::vector<cp::PoseCalibrationRecord> v;
  v.reserve(n);
  for (std::size_t i = 0; i < n; ++i) v.push_back(draw_record(rng, m));
  return v;
}

// Membership written out independently of the library's scoring code.
bool in_joint(const cp::PoseCalibrationRecord& r, const cp::JointScale& j) {
  cp::Vector6d w;
  w << cp::Vector6d::Constant(1.0);
  w.head<3>() *= std::sqrt(j.rotation_weight);
  w.tail<3>() *= std::sqrt(j.translation_weight);
  const cp::Matrix6d S = w.asDiagonal() * r.shape_pose * w.asDiagonal();
  const cp::Vector6d d = r.error();
  return d.dot(S.inverse() * d) <= j.scale;
}
double block_score(const Eigen::Matrix3d& S, const Eigen::Vector3d& d) { return d.dot(S.inverse() * d); }
bool in_blocks(const cp::PoseCalibrationRecord& r, const cp::PoseScales& s) {
  return block_score(r.shape_rotation, r.error_rotation) <= s.rotation &&
         block_score(r.shape_translation, r.error_translation) <= s.translation;
}

}  // namespace

// m = 10 scores per quantile, so (m+1)(1-eps) = 9.9 and 7.7: a rank taken with floor instead of ceil,
// or with m instead of m + 1, gives coverage 9/11 = 0.818 (eps 0.1) and 7/11 = 0.636 (eps 0.3), 0.08
// and 0.06 below the band, against a 99.99% Clopper-Pearson half-width of about 0.02 at 4000 draws.
// Both mutations were applied to conformal_rank and this test failed on each. Six band checks at
// 1e-4 each: family-wise false alarm <= 6e-4.
TEST_CASE("joint coverage by simulation: Joint, rescaled Joint and JointProduct inside the rank band at eps 0.1 and 0.3, per-block short of it",
          "[joint][coverage]") {
  auto rng = cp_test::rng_for_test();
  const ErrorModel model;
  const std::size_t m = 10, reps = 4000;
  for (double eps : {0.1, 0.3}) {
    std::size_t plain = 0, rescaled = 0, product = 0, per_block = 0;
    cp::JointCalibrationOptions no_prescale;
    no_prescale.prescale_blocks = false;
    for (std::size_t rep = 0; rep < reps; ++rep) {
      const auto cal = draw_records(rng, model, 2 * m);  // held-out half + m
      const cp::PoseCalibrationRecord test = draw_record(rng, model);
      const std::vector<cp::PoseCalibrationRecord> first(cal.begin(), cal.begin() + m);
      const cp::JointScaleCalibration a = cp::calibrate_joint_scale(first, eps, no_prescale);
      const cp::JointScaleCalibration b = cp::calibrate_joint_scale(cal, eps);
      const cp::JointProductCalibration c = cp::calibrate_joint_product_scales(cal, eps);
      const cp::PoseScaleCalibration blocks = cp::calibrate_pose_scales(first, eps);
      REQUIRE(a.held_out == 0);
      REQUIRE(b.held_out == m);
      REQUIRE(b.quantile.n == m);
      REQUIRE(c.quantile.n == m);
      plain += in_joint(test, a.parameters) ? 1 : 0;
      rescaled += in_joint(test, b.parameters) ? 1 : 0;
      product += in_blocks(test, c.scales) ? 1 : 0;
      per_block += in_blocks(test, blocks.scales) ? 1 : 0;
    }
    cp_test::check_in_band(plain, reps, eps, m, "joint, no prescale");
    cp_test::check_in_band(rescaled, reps, eps, m, "joint, blocks rescaled on the held-out half");
    cp_test::check_in_band(product, reps, eps, m, "joint-product");
    // Per-block pose-conformal covers each block, not the pose: its joint coverage is clearly short.
    const cp::BinomialInterval pb = cp::binomial_interval(per_block, reps, 1.0 - 1e-4);
    INFO("per-block pose-conformal, both blocks: " << double(per_block) / double(reps) << " at eps " << eps);
    CHECK(pb.upper < 1.0 - eps);
  }
}

// Gaussian theory at eps = 0.1: chi2_3 quantile 6.251, chi2_6 10.645, and the max of two independent
// chi2_3 has its 0.9 quantile where P(chi2_3 <= x) = sqrt(0.9), x = 7.815. With blocks mis-scaled 4x
// and 0.25x (uncorrelated errors), the unweighted joint quantile is set by rotation and the
// translation shadow swells about 16x beyond its per-block scale; the held-out weights bring it back
// to 10.645 / 6.251 = 1.70, and joint-product's blocks sit at 7.815 / 6.251 = 1.25.
TEST_CASE("joint volume price: rescaled shadows near Gaussian theory, unweighted ones swell with mis-scaled blocks",
          "[joint][volume]") {
  auto rng = cp_test::rng_for_test();
  ErrorModel model;
  model.k_R = 4.0;
  model.k_t = 0.25;
  model.cross = 0.0;
  const auto cal = draw_records(rng, model, 8000);
  const double eps = 0.1;
  const cp::PoseScaleCalibration c = cp::calibrate_pose_scales(cal, eps);
  cp::JointCalibrationOptions no_prescale;
  no_prescale.prescale_blocks = false;
  const cp::JointScaleCalibration plain = cp::calibrate_joint_scale(cal, eps, no_prescale);
  REQUIRE(c.finite);
  REQUIRE(c.joint.finite);
  REQUIRE(c.joint_product.finite);
  const double theory_joint = 10.645 / 6.251, theory_product = 7.815 / 6.251;
  // Per block scale ratio (the volume ratio is its 1.5th power).
  CHECK(c.joint.parameters.scale * c.joint.parameters.rotation_weight / c.scales.rotation == Approx(theory_joint).epsilon(0.06));
  CHECK(c.joint.parameters.scale * c.joint.parameters.translation_weight / c.scales.translation == Approx(theory_joint).epsilon(0.06));
  CHECK(c.joint_product.scales.rotation / c.scales.rotation == Approx(theory_product).epsilon(0.06));
  CHECK(c.joint_product.scales.translation / c.scales.translation == Approx(theory_product).epsilon(0.06));
  CHECK(plain.parameters.scale / c.scales.translation > 8.0 * theory_joint);
  // The weights recover the mis-scalings (medians over the chi2_3 median).
  CHECK(c.joint.parameters.rotation_weight == Approx(4.0).epsilon(0.1));
  CHECK(c.joint.parameters.translation_weight == Approx(0.25).epsilon(0.1));
}

TEST_CASE("joint calibration: records carry the 6x6 shape, block-only records fall back, infinite quantiles stay infinite",
          "[joint][calibration]") {
  auto rng = cp_test::rng_for_test();
  const ErrorModel model;
  auto cal = draw_records(rng, model, 40);
  const cp::PoseScaleCalibration full = cp::calibrate_pose_scales(cal, 0.2);
  // Without the 6x6 shape: the block-diagonal one (no correlation), a different but valid score.
  auto blocks_only = cal;
  for (auto& r : blocks_only) r.shape_pose.setZero();
  CHECK(blocks_only[0].pose_shape().topRightCorner<3, 3>().isZero(0.0));
  CHECK(blocks_only[0].pose_shape().topLeftCorner<3, 3>() == cal[0].shape_rotation);
  const cp::PoseScaleCalibration bd = cp::calibrate_pose_scales(blocks_only, 0.2);
  CHECK(bd.scales.rotation == full.scales.rotation);  // the per-block API is unchanged
  CHECK(bd.joint.parameters.scale != full.joint.parameters.scale);
  // An invalid record scores +inf and is counted.
  cal[25].valid = false;
  const cp::PoseScaleCalibration inv = cp::calibrate_pose_scales(cal, 0.2);
  CHECK(inv.joint.invalid == 1);
  CHECK(inv.joint_product.invalid == 1);
  CHECK(inv.joint.finite);
  // A block shape that is not positive definite scores +inf (not covered), never a finite negative
  // score: with every rotation shape negative definite no finite rotation scale exists.
  auto indefinite = cal;
  for (auto& r : indefinite) r.shape_rotation = -r.shape_rotation;
  const cp::PoseScaleCalibration neg = cp::calibrate_pose_scales(indefinite, 0.2);
  CHECK_FALSE(neg.rotation.finite);
  CHECK(std::isinf(neg.scales.rotation));
  CHECK(neg.scales.translation == inv.scales.translation);
  // Too few records for eps: +inf, finite == false, never a NaN.
  const std::vector<cp::PoseCalibrationRecord> three(cal.begin(), cal.begin() + 3);
  const cp::PoseScaleCalibration small = cp::calibrate_pose_scales(three, 0.2);
  CHECK_FALSE(small.joint.finite);
  CHECK(std::isinf(small.joint.parameters.scale));
  CHECK_FALSE(small.joint_product.finite);
  CHECK(std::isinf(small.joint_product.scales.rotation));
  CHECK(std::isinf(small.joint_product.scales.translation));
  // n = 1: nothing held out, weights 1.
  const cp::JointScaleCalibration one = cp::calibrate_joint_scale({cal[0]}, 0.2);
  CHECK(one.held_out == 0);
  CHECK(one.parameters.rotation_weight == 1.0);
  CHECK_THROWS_AS(cp::calibrate_joint_scale({}, 0.2), cp::invalid_argument);
  CHECK_THROWS_AS(cp::calibrate_joint_product_scales(cal, 1.0), cp::invalid_argument);
}

namespace {

struct SceneRegion {
  cp_test::Scene scene;
  cp::KeypointPrediction<double> predictions;
  cp::KeypointRegions<double> regions;
};

using Estimator = cp::PoseEstimator<cp::PinholeObjective<cp::HuberLoss>, cp::EpnpInitializer>;

/// Noisy keypoints with a predicted sigma that is `miscalibration` times too small.
SceneRegion observe(std::mt19937_64& rng, const cp_test::Scene& geometry, double sigma, double miscalibration) {
  std::normal_distribution<double> g(0.0, sigma * miscalibration);
  SceneRegion s;
  s.scene = geometry;
  for (const auto& x : geometry.keypoints) {
    s.predictions.emplace_back(Eigen::Vector2d(x + Eigen::Vector2d(g(rng), g(rng))),
                               Eigen::Matrix2d(sigma * sigma * Eigen::Matrix2d::Identity()));
    s.regions.push_back(cp::KeypointRegion<double>::ellipse(s.predictions.back().mean(), s.predictions.back().cov()));
  }
  return s;
}

cp_test::Scene new_pose(std::mt19937_64& rng, const cp_test::Scene& object, const cp::PinholeCamera<double>& cam) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  cp_test::Scene s = object;
  s.pose.R = cp_test::random_rotation(rng);
  s.pose.t = Eigen::Vector3d(0.05 * u(rng), 0.05 * u(rng), 0.8 + 0.2 * u(rng));
  s.keypoints.clear();
  for (const auto& p : s.points_obj) s.keypoints.push_back(cam(Eigen::Vector3d(s.pose.transform(p))));
  return s;
}

}  // namespace

TEST_CASE("joint region: 6-D ellipsoid, its block shadows, volume, membership and the Unbounded status",
          "[joint][region]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene object = cp_test::random_scene(rng, 8, cam, 0.06, 0.8);
  Estimator est(cp::PinholeObjective<cp::HuberLoss>(cam, object.points_obj), cp::EpnpInitializer(cam, object.points_obj));
  const SceneRegion s = observe(rng, object, 1.5, 1.0);
  const cp::PoseSolution& sol = est.estimate(s.predictions);
  REQUIRE(sol.ok());

  cp::PoseRegionOptions o;
  o.rule = cp::RegionRule::Joint;
  o.joint_scale = {9.0, 2.0, 0.5};
  const cp::PoseRegion<cp::Tangent> r = cp::make_pose_region<cp::Tangent>(sol, s.regions, o);
  REQUIRE(r.ok());
  CHECK(std::string(cp::to_string(r.rule)) == "joint");
  cp::Vector6d w;
  w << cp::Vector6d::Constant(1.0);
  w.head<3>() *= std::sqrt(2.0);
  w.tail<3>() *= std::sqrt(0.5);
  CHECK(r.joint.shape.isApprox(w.asDiagonal() * r.covariance * w.asDiagonal()));
  CHECK(r.joint.scale == 9.0);
  CHECK(r.joint.center.head<3>() == r.rotation.center);
  CHECK(r.joint.center.tail<3>() == r.translation.center);
  // Shadows: block shapes are Sigma_bb, the weight is in the scale.
  CHECK(r.rotation.shape == r.covariance.topLeftCorner<3, 3>());
  CHECK(r.rotation.scale == Approx(18.0));
  CHECK(r.translation.scale == Approx(4.5));
  const double pi = cp::Constants<double>::pi();
  CHECK(r.joint.volume() == Approx(pi * pi * pi / 6.0 * 729.0 * std::sqrt(r.joint.shape.determinant())).epsilon(1e-9));
  // The shadow of the 6-D ellipsoid is the block ellipsoid: every boundary point projects inside it,
  // and the lift d = S[:, b] S_bb^-1 d_b of a block boundary point is on the 6-D boundary.
  std::normal_distribution<double> g(0.0, 1.0);
  const Eigen::LLT<cp::Matrix6d> L(r.joint.shape);
  for (int k = 0; k < 200; ++k) {
    cp::Vector6d z;
    for (int i = 0; i < 6; ++i) z(i) = g(rng);
    const cp::Vector6d d = L.matrixL() * (z.normalized() * std::sqrt(r.joint.scale));
    CHECK(r.rotation.mahalanobis_squared(d.head<3>()) <= r.rotation.scale * (1 + 1e-9));
    CHECK(r.translation.mahalanobis_squared(d.tail<3>()) <= r.translation.scale * (1 + 1e-9));
    Eigen::Vector3d zb(g(rng), g(rng), g(rng));
    const Eigen::Matrix3d Sbb = r.joint.shape.topLeftCorner<3, 3>();
    const Eigen::Vector3d db = Eigen::LLT<Eigen::Matrix3d>(Sbb).matrixL() * (zb.normalized() * std::sqrt(r.joint.scale));
    const cp::Vector6d lift = r.joint.shape.leftCols<3>() * Sbb.inverse() * db;
    CHECK(r.joint.mahalanobis_squared(lift) == Approx(r.joint.scale).epsilon(1e-9));
  }
  // Membership of a full pose: the 6-D test, not the product of the shadows.
  int joint_in = 0, both_shadows = 0;
  for (int k = 0; k < 400; ++k) {
    cp::Vector6d z;
    for (int i = 0; i < 6; ++i) z(i) = g(rng);
    const cp::Vector6d d = L.matrixL() * (z * 1.3);
    cp::Pose<double> p;
    p.R = cp::so3_exp(Eigen::Vector3d(d.head<3>() / cp::Constants<double>::deg_per_rad())) * r.pose.R;
    p.t = r.pose.t + d.tail<3>();
    REQUIRE((r.pose_offset(p) - d).norm() < 1e-9 * (1 + d.norm()));
    const bool expect = r.joint.mahalanobis_squared(d) <= r.joint.scale;
    CHECK(r.contains(p) == expect);
    joint_in += expect ? 1 : 0;
    both_shadows += (r.contains_rotation(p.R) && r.contains_translation(p.t)) ? 1 : 0;
  }
  CHECK(both_shadows > joint_in);  // the product of the shadows is strictly larger

  // Euler chart: the same rule, consistently in that chart's coordinates.
  const cp::PoseRegion<cp::EulerZYX> e = cp::make_pose_region<cp::EulerZYX>(sol, s.regions, o);
  if (e.ok()) {
    CHECK(e.joint.shape.topLeftCorner<3, 3>().isApprox(2.0 * e.covariance.topLeftCorner<3, 3>()));
    CHECK(e.contains(sol.pose()));
  }

  // JointProduct: the two block ellipsoids at the given scales, membership = both.
  cp::PoseRegionOptions jp;
  jp.rule = cp::RegionRule::JointProduct;
  jp.joint_product_scales = {7.0, 3.0};
  const cp::PoseRegion<cp::Tangent> p = cp::make_pose_region<cp::Tangent>(sol, s.regions, jp);
  REQUIRE(p.ok());
  CHECK(p.rotation.scale == 7.0);
  CHECK(p.translation.scale == 3.0);
  CHECK(std::string(cp::to_string(p.rule)) == "joint-product");

  // Infinite scales: Unbounded (formed, not ok), infinite volumes, every pose contained, no NaN.
  o.joint_scale.scale = std::numeric_limits<double>::infinity();
  const cp::PoseRegion<cp::Tangent> u = cp::make_pose_region<cp::Tangent>(sol, s.regions, o);
  CHECK(u.status == cp::PoseRegionStatus::Unbounded);
  CHECK(u.formed());
  CHECK_FALSE(u.ok());
  CHECK(std::isinf(u.joint.volume()));
  CHECK(std::isinf(u.rotation.volume()));
  CHECK(std::isinf(u.translation.volume()));
  cp::Pose<double> far = sol.pose();
  far.t += Eigen::Vector3d(10.0, 0.0, 0.0);
  CHECK(u.contains(far));
  jp.joint_product_scales.translation = std::numeric_limits<double>::infinity();
  const cp::PoseRegion<cp::Tangent> up = cp::make_pose_region<cp::Tangent>(sol, s.regions, jp);
  CHECK(up.status == cp::PoseRegionStatus::Unbounded);
  CHECK(up.contains(far));
  // Misuse throws, naming the value.
  o.joint_scale = {0.0, 1.0, 1.0};
  CHECK_THROWS_AS(cp::make_pose_region<cp::Tangent>(sol, s.regions, o), cp::invalid_argument);
  o.joint_scale = {std::nan(""), 1.0, 1.0};
  CHECK_THROWS_AS(cp::make_pose_region<cp::Tangent>(sol, s.regions, o), cp::invalid_argument);
  o.joint_scale = {1.0, -1.0, 1.0};
  CHECK_THROWS_AS(cp::make_pose_region<cp::Tangent>(sol, s.regions, o), cp::invalid_argument);
}

// End to end: PnP + IFT regions on a fixed object, predicted sigmas 1.4x too small, records from the
// estimator, scales from calibrate_pose_scales. Pooled over 5 fresh calibration sets (n = 200) of 200
// test images each: the conditional coverage varies by ~0.02 between sets, so the band here is
// [0.90 - 0.06, 0.90 + 1/201 + 0.06] (about 4 standard deviations of the pooled estimate).
TEST_CASE("joint regions end to end through the estimator cover about 1 - eps", "[joint][estimator]") {
  auto rng = cp_test::rng_for_test();
  const auto cam = cp_test::linemod_camera();
  const cp_test::Scene object = cp_test::random_scene(rng, 8, cam, 0.06, 0.8);
  Estimator est(cp::PinholeObjective<cp::HuberLoss>(cam, object.points_obj), cp::EpnpInitializer(cam, object.points_obj));
  const double eps = 0.1;
  std::size_t tests = 0, joint = 0, product = 0, per_block = 0, invalid = 0;
  for (int set = 0; set < 5; ++set) {
    std::vector<cp::PoseCalibrationRecord> records;
    for (int i = 0; i < 200; ++i) {
      const SceneRegion s = observe(rng, new_pose(rng, object, cam), 1.5, 1.4);
      records.push_back(cp::pose_calibration_record<cp::Tangent>(est.estimate(s.predictions), s.regions, s.scene.pose));
      // A failed solve is an invalid record: it scores +inf (conservative), and stays in the ranks.
      if (!records.back().valid) {
        ++invalid;
        continue;
      }
      REQUIRE(records.back().shape_pose.topLeftCorner<3, 3>() == records.back().shape_rotation);
    }
    const cp::PoseScaleCalibration c = cp::calibrate_pose_scales(records, eps);
    REQUIRE(c.joint.finite);
    REQUIRE(c.joint_product.finite);
    cp::PoseRegionOptions oj, op, ob;
    oj.rule = cp::RegionRule::Joint;
    oj.joint_scale = c.joint.parameters;
    op.rule = cp::RegionRule::JointProduct;
    op.joint_product_scales = c.joint_product.scales;
    ob.rule = cp::RegionRule::PoseConformal;
    ob.scales = c.scales;
    for (int i = 0; i < 200; ++i) {
      const SceneRegion s = observe(rng, new_pose(rng, object, cam), 1.5, 1.4);
      const cp::PoseSolution& sol = est.estimate(s.predictions);
      ++tests;
      if (!sol.ok()) continue;  // no region: not covered
      joint += cp::make_pose_region<cp::Tangent>(sol, s.regions, oj).contains(s.scene.pose) ? 1 : 0;
      product += cp::make_pose_region<cp::Tangent>(sol, s.regions, op).contains(s.scene.pose) ? 1 : 0;
      per_block += cp::make_pose_region<cp::Tangent>(sol, s.regions, ob).contains(s.scene.pose) ? 1 : 0;
    }
  }
  const double cj = double(joint) / double(tests), cpd = double(product) / double(tests),
               cb = double(per_block) / double(tests);
  INFO("joint " << cj << ", joint-product " << cpd << ", per-block pose-conformal (both blocks) " << cb << ", invalid "
                 << invalid << " of 1000 calibration records");
  CHECK(invalid < 20);
  CHECK(cj >= 0.84);
  CHECK(cj <= 0.965);
  CHECK(cpd >= 0.84);
  CHECK(cpd <= 0.965);
  CHECK(cb < cj);
}
