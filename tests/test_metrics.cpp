// Tests for metrics/metrics.hpp: hand-computed metric cases and the Clopper-Pearson interval.
#include <cmath>
#include <limits>
#include <vector>

#include "conformal_pose/metrics/metrics.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "test_util.hpp"
#include "../examples/evaluation/methods.hpp"

using namespace conformal_pose;

TEMPLATE_TEST_CASE("mean_reprojection_error_px by hand", "[metrics]", double, float) {
  using T = TestType;
  using V3 = Eigen::Matrix<T, 3, 1>;
  using V2 = Eigen::Matrix<T, 2, 1>;
  const PinholeCamera<T> cam(T(100), T(100), T(0), T(0));
  Pose<T> pose;                                            // identity
  const std::vector<V3> pts = {V3(0, 0, 1), V3(1, 0, 1)};  // project to (0,0) and (100,0)
  const std::vector<V2> gt = {V2(3, 4), V2(100, 0)};       // errors 5 and 0
  CHECK(mean_reprojection_error_px(cam, pose, pts, gt) == Approx(2.5).epsilon(1e-6));

  pose.t = V3(0, 0, 1);  // depth 2: projections (0,0), (50,0); errors 5 and 50
  CHECK(mean_reprojection_error_px(cam, pose, pts, gt) == Approx(27.5).epsilon(1e-6));

  pose.t = V3(0, 0, -1.5);  // a point behind the camera: unusable estimate
  const T e = mean_reprojection_error_px(cam, pose, pts, gt);
  CHECK(std::isinf(static_cast<double>(e)));
  CHECK_FALSE(accurate(static_cast<double>(e)));

  CHECK_THROWS_AS(mean_reprojection_error_px(cam, pose, pts, std::vector<V2>{V2(0, 0)}),
                  conformal_pose::invalid_argument);
  CHECK_THROWS_AS(mean_reprojection_error_px(cam, pose, std::vector<V3>{}, std::vector<V2>{}),
                  conformal_pose::invalid_argument);
  pose.t(0) = std::numeric_limits<T>::quiet_NaN();
  CHECK_THROWS_AS(mean_reprojection_error_px(cam, pose, pts, gt), conformal_pose::invalid_argument);
}

TEST_CASE("accurate: strictly below 5 px", "[metrics]") {
  CHECK(accurate(0.0));
  CHECK(accurate(4.999999));
  CHECK_FALSE(accurate(5.0));
  CHECK_FALSE(accurate(std::nextafter(5.0, 10.0)));
  CHECK(accurate(std::nextafter(5.0, 0.0)));
  CHECK_FALSE(accurate(std::numeric_limits<double>::infinity()));
  CHECK(accurate(9.0, 10.0));
  CHECK_FALSE(accurate(10.0, 10.0));
  CHECK(kAccuracyThresholdPx == 5.0);
  CHECK_THROWS_AS(accurate(std::nan("")), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(accurate(-1.0), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(accurate(1.0, 0.0), conformal_pose::invalid_argument);
}

TEST_CASE("keypoints_covered and mean_region_radius_px", "[metrics]") {
  KeypointRegions<double> regions = {
      KeypointRegion<double>::ball(Eigen::Vector2d(0, 0), 2.0),
      KeypointRegion<double>::ellipse(Eigen::Vector2d(10, 0), Eigen::Vector2d(16.0, 1.0).asDiagonal())};
  // On the boundary counts as inside: (2,0) is at radius 2; (14,0) on the ellipse's major axis end.
  CHECK(keypoints_covered(regions, std::vector<Eigen::Vector2d>{{2.0, 0.0}, {14.0, 0.0}}));
  CHECK(keypoints_covered(regions, std::vector<Eigen::Vector2d>{{0.0, 1.9}, {10.0, 1.0}}));
  CHECK_FALSE(keypoints_covered(regions, std::vector<Eigen::Vector2d>{{0.0, 2.01}, {10.0, 0.0}}));
  CHECK_FALSE(keypoints_covered(regions, std::vector<Eigen::Vector2d>{{0.0, 0.0}, {10.0, 1.01}}));  // minor axis is 1
  CHECK_THROWS_AS(keypoints_covered(regions, std::vector<Eigen::Vector2d>{{0.0, 0.0}}),
                  conformal_pose::invalid_argument);

  // ball radius 2, ellipse det(S)^(1/4) = 16^(1/4) = 2.
  CHECK(mean_region_radius_px(regions) == Approx(2.0).epsilon(1e-12));
  const KeypointRegions<double> balls = {KeypointRegion<double>::ball(Eigen::Vector2d(0, 0), 3.0),
                                         KeypointRegion<double>::ball(Eigen::Vector2d(5, 5), 5.0)};
  CHECK(mean_region_radius_px(balls) == Approx(4.0).epsilon(1e-12));
  const KeypointRegions<double> open = {KeypointRegion<double>::ball(Eigen::Vector2d(0, 0), 3.0),
                                        KeypointRegion<double>::unbounded(Eigen::Vector2d(0, 0), RegionShape::Ball)};
  CHECK(std::isinf(mean_region_radius_px(open)));
  CHECK_THROWS_AS(mean_region_radius_px(KeypointRegions<double>{}), conformal_pose::invalid_argument);
}

TEST_CASE("volume threshold: Out exactly above tau", "[metrics]") {
  CHECK(kTauRotationDeg3 == 729000.0);
  CHECK(kTauTranslationM3 == 1.0);
  CHECK_FALSE(volume_out(kTauRotationDeg3, kTauRotationDeg3));
  CHECK(volume_out(std::nextafter(kTauRotationDeg3, 1e9), kTauRotationDeg3));
  CHECK_FALSE(volume_out(1.0, 1.0));
  CHECK(volume_out(std::nextafter(1.0, 2.0), 1.0));
  CHECK(volume_out(std::numeric_limits<double>::infinity(), 1.0));
  CHECK_FALSE(volume_out(0.0, 1.0));
  CHECK(pose_region_covers(true, 1.0, 1.0));
  CHECK_FALSE(pose_region_covers(true, std::nextafter(1.0, 2.0), 1.0));
  CHECK_FALSE(pose_region_covers(false, 0.5, 1.0));
  CHECK_THROWS_AS(volume_out(std::nan(""), 1.0), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(volume_out(-1e-9, 1.0), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(volume_out(0.5, 0.0), conformal_pose::invalid_argument);
}

namespace {
InstanceRecord record(bool acc, bool kpt, double radius, bool rin, double rvol, bool tin, double tvol, bool rtan,
                      double us) {
  return InstanceRecord{acc, kpt, radius, rin, rvol, tin, tvol, rtan, std::nullopt, std::nullopt, us};
}
const double kInf = std::numeric_limits<double>::infinity();
}  // namespace

TEST_CASE("MethodMetrics on hand-computed records", "[metrics]") {
  MethodMetrics mm;
  // r1: everything in; r2: rotation volume exactly tau (in), translation exactly tau (in);
  // r3: truths outside, translation Out, tangent region Out by its own volume; r4: rotation Out (inf).
  mm.add(record(true, true, 2.0, true, 1000.0, true, 0.001, true, 10.0));
  mm.add(record(false, false, 4.0, true, kTauRotationDeg3, true, 1.0, false, 20.0));
  InstanceRecord r3 = record(true, true, 6.0, false, 3000.0, false, 1.5, true, 30.0);
  r3.rot_volume_tangent = 1e6;  // tangent-chart region Out though the Euler one is not
  mm.add(r3);
  mm.add(record(false, true, 8.0, true, kInf, true, 0.002, true, 40.0));

  const MethodSummary s = mm.summary();
  CHECK(s.instances == 4);
  CHECK(s.acc == 0.5);
  CHECK(s.eta_kpt == 0.75);
  CHECK(s.mean_radius_px == 5.0);
  CHECK(s.eta_R == 0.5);           // r1, r2
  CHECK(s.eta_t == 0.75);          // r1, r2, r4
  CHECK(s.eta_R_tangent == 0.25);  // r1 only: r3's own tangent volume is Out, r4 falls back to inf
  CHECK(s.out_R == 1);
  CHECK(s.out_t == 1);
  REQUIRE(s.V_R_1e3deg3.has_value());
  REQUIRE(s.V_t_1em3m3.has_value());
  CHECK(*s.V_R_1e3deg3 == Approx((1000.0 + 729000.0 + 3000.0) / 3.0 / 1e3).epsilon(1e-14));
  CHECK(*s.V_t_1em3m3 == Approx((0.001 + 1.0 + 0.002) / 3.0 / 1e-3).epsilon(1e-14));
  CHECK(s.us_per_instance == 25.0);

  // A rejected record changes nothing.
  CHECK_THROWS_AS(mm.add(record(true, true, 1.0, true, std::nan(""), true, 0.1, true, 1.0)),
                  conformal_pose::invalid_argument);
  CHECK_THROWS_AS(mm.add(record(true, true, 1.0, true, 1.0, true, -0.1, true, 1.0)), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(mm.add(record(true, true, std::nan(""), true, 1.0, true, 0.1, true, 1.0)),
                  conformal_pose::invalid_argument);
  CHECK_THROWS_AS(mm.add(record(true, true, 1.0, true, 1.0, true, 0.1, true, -1.0)), conformal_pose::invalid_argument);
  CHECK(mm.instances() == 4);

  // merge == adding the same records to one accumulator
  MethodMetrics a, b;
  a.add(record(true, true, 2.0, true, 1000.0, true, 0.001, true, 10.0));
  b.add(record(false, false, 4.0, true, kTauRotationDeg3, true, 1.0, false, 20.0));
  b.add(r3);
  b.add(record(false, true, 8.0, true, kInf, true, 0.002, true, 40.0));
  a.merge(b);
  const MethodSummary m = a.summary();
  CHECK(m.instances == s.instances);
  CHECK(m.eta_R == s.eta_R);
  CHECK(m.eta_t == s.eta_t);
  CHECK(m.eta_R_tangent == s.eta_R_tangent);
  CHECK(*m.V_R_1e3deg3 == Approx(*s.V_R_1e3deg3).epsilon(1e-14));
  CHECK(m.out_R == s.out_R);
  CHECK(m.out_t == s.out_t);

  MethodMetrics other_tau(VolumeThresholds{1.0, 1.0});
  CHECK_THROWS_AS(a.merge(other_tau), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(MethodMetrics(VolumeThresholds{0.0, 1.0}), conformal_pose::invalid_argument);
}

TEST_CASE("MethodMetrics: volume is absent when every region is Out", "[metrics]") {
  MethodMetrics mm;
  mm.add(record(true, true, 1.0, true, kInf, true, 0.5, true, 1.0));
  mm.add(record(true, true, 1.0, true, std::nextafter(kTauRotationDeg3, kInf), true, 0.25, true, 1.0));
  const MethodSummary s = mm.summary();
  CHECK_FALSE(s.V_R_1e3deg3.has_value());
  REQUIRE(s.V_t_1em3m3.has_value());
  CHECK(*s.V_t_1em3m3 == Approx(375.0).epsilon(1e-14));
  CHECK(s.out_R == 2);
  CHECK(s.eta_R == 0.0);  // inside, but Out counts as not covering
  CHECK(s.eta_t == 1.0);
  CHECK_THROWS_AS(MethodMetrics().summary(), conformal_pose::invalid_argument);
}

TEST_CASE("mean_over_objects: unweighted shares, volumes where present", "[metrics]") {
  MethodSummary a, b;
  a.acc = 0.5;
  b.acc = 1.0;
  a.eta_kpt = 0.8;
  b.eta_kpt = 0.9;
  a.eta_R = 0.2;
  b.eta_R = 0.4;
  a.V_R_1e3deg3 = 3.0;  // b: every region Out
  a.V_t_1em3m3 = 1.0;
  b.V_t_1em3m3 = 3.0;
  a.out_R = 0;
  b.out_R = 7;
  a.instances = 10;
  b.instances = 30;
  a.us_per_instance = 4.0;
  b.us_per_instance = 8.0;
  const MethodSummary m = mean_over_objects({a, b});
  CHECK(m.acc == 0.75);
  CHECK(m.eta_kpt == Approx(0.85).epsilon(1e-14));
  CHECK(m.eta_R == Approx(0.3).epsilon(1e-14));
  REQUIRE(m.V_R_1e3deg3.has_value());
  CHECK(*m.V_R_1e3deg3 == 3.0);
  CHECK(*m.V_t_1em3m3 == 2.0);
  CHECK(m.out_R == 7);
  CHECK(m.instances == 40);
  CHECK(m.us_per_instance == 7.0);  // (10*4 + 30*8) / 40
  MethodSummary c = b;
  c.V_R_1e3deg3.reset();
  CHECK_FALSE(mean_over_objects({c, b}).V_R_1e3deg3.has_value());
  CHECK_THROWS_AS(mean_over_objects({}), conformal_pose::invalid_argument);
}

TEST_CASE("Euler difference wraps around: 179 vs -179 is 2 degrees apart", "[metrics]") {
  CHECK(wrap_degrees(179.0 - (-179.0)) == Approx(-2.0).epsilon(1e-12));
  CHECK(wrap_degrees(-179.0 - 179.0) == Approx(2.0).epsilon(1e-12));
  CHECK(wrap_degrees(180.0) == Approx(180.0));  // (-180, 180]
  CHECK(wrap_degrees(-180.0) == Approx(180.0));
  const Eigen::Vector3d a(179.0, 10.0, -179.5), b(-179.0, 12.0, 179.5);
  const Eigen::Vector3d d = euler_zyx_difference(a, b);
  CHECK(std::abs(d(0)) == Approx(2.0).epsilon(1e-12));
  CHECK(std::abs(d(1)) == Approx(2.0).epsilon(1e-12));
  CHECK(std::abs(d(2)) == Approx(1.0).epsilon(1e-12));
}

// ---------------------------------------------------------------------------------------------
// Binomial helpers.

TEST_CASE("regularized_incomplete_beta: closed forms and symmetry", "[metrics][binomial]") {
  for (double x : {0.0, 0.01, 0.3, 0.5, 0.77, 0.999, 1.0}) {
    CHECK(regularized_incomplete_beta(1.0, 1.0, x) == Approx(x).margin(1e-14));          // uniform cdf
    CHECK(regularized_incomplete_beta(3.0, 1.0, x) == Approx(x * x * x).margin(1e-14));  // I_x(a,1) = x^a
    CHECK(regularized_incomplete_beta(1.0, 4.0, x) == Approx(1.0 - std::pow(1.0 - x, 4)).margin(1e-14));
    CHECK(regularized_incomplete_beta(2.5, 7.0, x) + regularized_incomplete_beta(7.0, 2.5, 1.0 - x) ==
          Approx(1.0).margin(1e-13));
  }
  CHECK_THROWS_AS(regularized_incomplete_beta(0.0, 1.0, 0.5), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(regularized_incomplete_beta(1.0, 1.0, 1.5), conformal_pose::invalid_argument);
}

TEST_CASE("binomial_cdf against the direct sum", "[metrics][binomial]") {
  for (int n : {1, 5, 10, 37}) {
    for (double p : {0.03, 0.5, 0.9}) {
      double cum = 0.0, coef = 1.0;  // C(n, k), built incrementally
      for (int k = 0; k <= n; ++k) {
        if (k > 0) coef = coef * (n - k + 1) / k;
        cum += coef * std::pow(p, k) * std::pow(1.0 - p, n - k);
        CHECK(binomial_cdf(static_cast<std::size_t>(k), static_cast<std::size_t>(n), p) == Approx(cum).margin(1e-12));
      }
    }
  }
  CHECK(binomial_cdf(0, 10, 0.5) == Approx(1.0 / 1024.0).epsilon(1e-12));
}

TEST_CASE("binomial_interval: Clopper-Pearson known values", "[metrics][binomial]") {
  // Reference values: exact binomial tails bisected independently (Python), and the closed forms
  // 0/n -> upper 1 - (alpha/2)^(1/n), n/n -> lower (alpha/2)^(1/n).
  const BinomialInterval z = binomial_interval(0, 10, 0.95);
  CHECK(z.lower == 0.0);
  CHECK(z.upper == Approx(1.0 - std::pow(0.025, 0.1)).margin(1e-12));
  CHECK(z.upper == Approx(0.3085).margin(5e-5));
  const BinomialInterval f = binomial_interval(10, 10, 0.95);
  CHECK(f.lower == Approx(std::pow(0.025, 0.1)).margin(1e-12));
  CHECK(f.lower == Approx(0.6915).margin(5e-5));
  CHECK(f.upper == 1.0);
  const BinomialInterval h = binomial_interval(5, 10, 0.95);
  CHECK(h.lower == Approx(0.187086028447).margin(1e-10));
  CHECK(h.upper == Approx(0.812913971553).margin(1e-10));
  const BinomialInterval o = binomial_interval(1, 10, 0.95);
  CHECK(o.lower == Approx(0.002528578544).margin(1e-10));
  CHECK(o.upper == Approx(0.445016117028).margin(1e-10));
  const BinomialInterval t = binomial_interval(180, 200, 0.95);
  CHECK(t.lower == Approx(0.849787212132).margin(1e-9));
  CHECK(t.upper == Approx(0.937840633746).margin(1e-9));
  CHECK(t.contains(0.9));
  CHECK_FALSE(t.contains(0.95));

  CHECK_THROWS_AS(binomial_interval(0, 0), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(binomial_interval(11, 10), conformal_pose::invalid_argument);
  CHECK_THROWS_AS(binomial_interval(5, 10, 1.0), conformal_pose::invalid_argument);
}

TEST_CASE("binomial_interval: each bound leaves alpha/2 in its tail at test-set sizes", "[metrics][binomial]") {
  // Defining property of Clopper-Pearson: P(X >= k | p = lower) = alpha/2 = P(X <= k | p = upper).
  for (std::size_t n : {200u, 1000u, 1214u, 12000u}) {
    for (double share : {0.6, 0.9, 0.98}) {
      const std::size_t k = static_cast<std::size_t>(share * static_cast<double>(n));
      for (double conf : {0.95, 0.999}) {
        const double half_alpha = 0.5 * (1.0 - conf);
        const BinomialInterval ci = binomial_interval(k, n, conf);
        CHECK(ci.lower < static_cast<double>(k) / static_cast<double>(n));
        CHECK(ci.upper > static_cast<double>(k) / static_cast<double>(n));
        CHECK(1.0 - binomial_cdf(k - 1, n, ci.lower) == Approx(half_alpha).epsilon(1e-8));
        CHECK(binomial_cdf(k, n, ci.upper) == Approx(half_alpha).epsilon(1e-8));
      }
    }
  }
}

TEST_CASE("deterministic methods: evaluation results do not depend on the thread count", "[metrics][evaluation][determinism]") {
  // Without qhull too (tests/test_evaluation.cpp covers all methods only when the baselines
  // build): paper-unit and ours-pose-conformal on 3 objects, 1 thread against 2.
  std::vector<evaluation::EvaluationSplit> splits = evaluation::make_lmo_replica(cp_test::seed_from_test_name(), 40, 6);
  splits.resize(3);
  cp_eval::EvaluationOptions o;
  o.methods = {cp_eval::Method::PaperUnit, cp_eval::Method::OursPoseConformal};
  o.threads = 1;
  const cp_eval::EvaluationResult a = cp_eval::evaluate("lmo", splits, o);
  o.threads = 2;
  const cp_eval::EvaluationResult b = cp_eval::evaluate("lmo", splits, o);
  REQUIRE(a.splits.size() == 3);
  REQUIRE(b.splits.size() == 3);
  std::size_t finite_volumes = 0;
  for (std::size_t s = 0; s < 3; ++s) {
    CHECK(a.splits[s].name == b.splits[s].name);
    for (bool symmetric : {true, false}) {
      const auto& ka = a.splits[s].calibration.keypoints(symmetric);
      const auto& kb = b.splits[s].calibration.keypoints(symmetric);
      CHECK(ka.mahalanobis.quantile == kb.mahalanobis.quantile);
      CHECK(ka.paper_det.quantile == kb.paper_det.quantile);
    }
    for (const cp_eval::Method m : o.methods) {
      CAPTURE(s, cp_eval::method_name(m));
      const auto& x = a.at(s, m);
      const auto& y = b.at(s, m);
      REQUIRE(x.ran);
      REQUIRE(y.ran);
      CHECK(x.failures == y.failures);
      CHECK(x.rotation_volume_deg3 == y.rotation_volume_deg3);  // bitwise, element by element
      CHECK(x.translation_volume_m3 == y.translation_volume_m3);
      const MethodSummary p = x.metrics.summary(), q = y.metrics.summary();
      CHECK(p.instances == 6);
      CHECK(p.instances == q.instances);
      CHECK(p.acc == q.acc);
      CHECK(p.eta_kpt == q.eta_kpt);
      CHECK(p.mean_radius_px == q.mean_radius_px);
      CHECK(p.eta_R == q.eta_R);
      CHECK(p.eta_t == q.eta_t);
      CHECK(p.eta_R_tangent == q.eta_R_tangent);
      CHECK(p.eta_pose == q.eta_pose);
      CHECK(p.V_R_1e3deg3 == q.V_R_1e3deg3);
      CHECK(p.V_t_1em3m3 == q.V_t_1em3m3);
      CHECK(p.out_R == q.out_R);
      CHECK(p.out_t == q.out_t);
      for (const double v : x.rotation_volume_deg3) finite_volumes += std::isfinite(v) ? 1 : 0;
    }
  }
  CHECK(finite_volumes >= 18);  // not vacuous: most of the 36 regions were formed
}
