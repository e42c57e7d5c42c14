// Property tests over many random scenes (issue 6, item 3), through the public API as a user calls
// it: DeterministicPoseRegion with each rotation parameterization and loss, keypoint regions from
// KeypointCalibrator, the Unit / Linearized / PoseConformal rules, membership tests.
//
// Each property states what must hold EXACTLY (up to the solver's stationarity tolerance and
// rounding) and derives the transformation of the expected output by hand; the tolerances are
// justified where they are set. The refiner stops at |g| <= 1e-10 x (its gradient scale), so two
// runs on equivalent problems land ~1e-10 relative apart in the pose; the IFT Jacobian is a smooth
// function of the pose, so it agrees to ~1e-9 relative times H's condition; 1e-7 leaves margin.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <catch2/catch.hpp>

#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "test_util.hpp"

using namespace conformal_pose;

namespace {

constexpr double kDeg = 180.0 / 3.14159265358979323846;

struct Problem {
  PinholeCamera<double> cam = cp_test::linemod_camera();
  Pose<double> gt;
  std::vector<Eigen::Vector3d> points;
  KeypointPrediction<double> pred;
  KeypointRegions<double> regions;
};

Eigen::Matrix2d random_cov(std::mt19937_64& rng, double sigma) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::Matrix2d A;
  A << 1.0 + 0.4 * u(rng), 0.3 * u(rng), 0.3 * u(rng), 1.0 + 0.4 * u(rng);
  return sigma * sigma * (A * A.transpose());
}

/// Predictions around the true projections (noise drawn from the predicted Gaussian times
/// `noise`; 0 = exact keypoints) and calibrated regions: Mahalanobis ellipses (q = 2.5) or, with
/// `balls`, scale-normalised balls (q = 2.5), both through KeypointCalibrator as a user builds them.
void fill_keypoints(std::mt19937_64& rng, Problem& pb, double noise, bool balls, double sigma = 1.5) {
  std::normal_distribution<double> g(0.0, 1.0);
  pb.pred.clear();
  for (const auto& z : pb.points) {
    const Eigen::Matrix2d C = random_cov(rng, sigma);
    const Eigen::Matrix2d L = C.llt().matrixL();
    const Eigen::Vector2d x = pb.cam(Eigen::Vector3d(pb.gt.transform(z)));
    pb.pred.emplace_back(Eigen::Vector2d(x + noise * (L * Eigen::Vector2d(g(rng), g(rng)))), C);
  }
  pb.regions = balls ? KeypointCalibrator<ScaleNormalizedScore>::regions(pb.pred, 2.5)
                     : KeypointCalibrator<MahalanobisScore>::regions(pb.pred, 2.5);
}

/// N points in a box of half-sizes `half` (m) around the object origin, the object `depth` m away,
/// a random rotation; the caller checks that the points are in front of the camera.
Problem random_problem(std::mt19937_64& rng, int N, const Eigen::Vector3d& half, double depth, double noise, bool balls) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Problem pb;
  pb.gt.R = cp_test::random_rotation(rng);
  pb.gt.t = Eigen::Vector3d(0.1 * depth * u(rng), 0.1 * depth * u(rng), depth);
  for (int n = 0; n < N; ++n) pb.points.emplace_back(half(0) * u(rng), half(1) * u(rng), half(2) * u(rng));
  fill_keypoints(rng, pb, noise, balls);
  return pb;
}

Problem random_problem(std::mt19937_64& rng, double noise = 1.0) {
  std::uniform_int_distribution<int> n_dist(6, 12);
  const int N = n_dist(rng);
  const bool balls = std::uniform_int_distribution<int>(0, 1)(rng) == 1;
  return random_problem(rng, N, Eigen::Vector3d::Constant(0.1), 1.0, noise, balls);
}

template <class Param, class Loss>
using Estimator = DeterministicPoseRegion<Param, Loss>;
template <class Param, class Loss>
using Result = typename Estimator<Param, Loss>::Result;

template <class Param, class Loss>
Result<Param, Loss> run(const Problem& pb, RegionRule rule = RegionRule::Unit, const Pose<double>* initial = nullptr,
                        PoseScales scales = {}, bool min_volume = true) {
  typename Estimator<Param, Loss>::Options o;
  o.region.rule = rule;
  o.region.scales = scales;
  o.region.linearized_min_volume = min_volume;
  Estimator<Param, Loss> est(pb.cam, pb.points, o);
  return est.estimate(pb.pred, pb.regions, initial);  // copied out of the estimator's workspace
}

double angle_between(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) { return rotation_angle(a, b); }

/// max |a - b| / max(|b|_max, floor): a relative comparison of a block whose scale is |b|.
template <class A, class B>
double rel_diff(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b, double floor = 0.0) {
  const double s = std::max(b.cwiseAbs().maxCoeff(), floor);
  return (a - b).cwiseAbs().maxCoeff() / s;
}

/// Everything a successful result reports is finite (the "never a NaN marked success" contract).
template <class R>
bool result_finite(const R& r) {
  return detail::all_finite(r.pose().R) && detail::all_finite(r.pose().t) && detail::all_finite(r.ift.J_pose_keypoints) &&
         detail::all_finite(r.region.covariance) && detail::all_finite(r.region.rotation.shape) &&
         detail::all_finite(r.region.translation.shape) && detail::all_finite(r.region.rotation.center) &&
         std::isfinite(r.region.rotation.volume()) && std::isfinite(r.region.translation.volume());
}

/// Central differences of the whole pipeline (warm-started at the estimate, so that the same
/// minimum is tracked) w.r.t. each keypoint coordinate, in the chart of the estimate. Returns the
/// relative error of the IFT Jacobian per block (rotation rows, translation rows), or -1 when a
/// perturbed solve failed.
template <class Param, class Loss>
Eigen::Vector2d jacobian_vs_central_differences_impl(const Problem& pb, const Result<Param, Loss>& r, double h,
                                                     Eigen::Matrix<double, 6, Eigen::Dynamic>& Jcd,
                                                     bool richardson = false) {
  const std::size_t N = pb.points.size();
  Jcd.resize(6, 2 * N);
  Eigen::Matrix<double, 6, Eigen::Dynamic> Jcd_half;
  typename Estimator<Param, Loss>::Options o;
  Estimator<Param, Loss> est(pb.cam, pb.points, o);
  for (std::size_t k = 0; k < 2 * N; ++k) {
    Pose<double> side[2];
    for (int s = 0; s < 2; ++s) {
      KeypointPrediction<double> pred = pb.pred;
      Eigen::Vector2d m = pred[k / 2].mean();
      m(static_cast<Eigen::Index>(k % 2)) += s == 0 ? h : -h;
      pred[k / 2] = KeypointGaussian<double>(m, pred[k / 2].cov());
      const auto& rs = est.estimate(pred, pb.regions, &r.pose());
      if (!rs.ok()) return Eigen::Vector2d(-1.0, -1.0);
      side[s] = rs.pose();
    }
    Jcd.col(static_cast<Eigen::Index>(k)) =
        (tangent_difference(side[0], r.pose()) - tangent_difference(side[1], r.pose())) / (2.0 * h);
  }
  if (richardson) {
    // (4 D(h/2) - D(h)) / 3 cancels the h^2 term: needed where the solution map is strongly
    // curved relative to its slope (a 10 cm object at 100 m), not a looser tolerance.
    const Eigen::Vector2d half = jacobian_vs_central_differences_impl<Param, Loss>(pb, r, h / 2.0, Jcd_half);
    if (half(0) < 0.0) return half;
    Jcd = (4.0 * Jcd_half - Jcd) / 3.0;
  }
  const auto& J = r.ift.J_pose_keypoints;
  return Eigen::Vector2d(rel_diff(Jcd.topRows(3), J.topRows(3)), rel_diff(Jcd.bottomRows(3), J.bottomRows(3)));
}

/// Richardson-extrapolated central differences (error O(h^4) + solver noise / h). Truncation
/// dominates for strongly curved solution maps (10 cm at 100 m), the solver's stationarity noise
/// (~1e-10 relative in the pose, divided by h) for very sensitive ones (a 1 mm object): so the
/// steps h, 10 h and h / 10 are tried in turn and the best agreement is returned. A wrong
/// Jacobian disagrees at every step.
template <class Param, class Loss>
Eigen::Vector2d jacobian_vs_central_differences(const Problem& pb, const Result<Param, Loss>& r, double h,
                                                double good_enough = 1e-5) {
  Eigen::Matrix<double, 6, Eigen::Dynamic> Jcd;
  Eigen::Vector2d best(-1.0, -1.0);
  for (const double step : {h, 10.0 * h, 0.1 * h}) {
    const Eigen::Vector2d e = jacobian_vs_central_differences_impl<Param, Loss>(pb, r, step, Jcd, true);
    if (e(0) >= 0.0 && (best(0) < 0.0 || e.maxCoeff() < best.maxCoeff())) best = e;
    if (best(0) >= 0.0 && best.maxCoeff() < good_enough) break;
  }
  return best;
}

Eigen::Matrix3d hat3(const Eigen::Vector3d& v) { return hat(v); }

/// x rounded to the nearest float, returned as a double. Through a volatile: GCC 12 at -O2 was seen
/// to drop the rounding of Eigen's double -> float -> double cast round trip (its SLP vectoriser;
/// clang and -fno-tree-slp-vectorize keep it), which made "the same input" differ between paths.
double round_to_float(double x) {
  volatile float f = static_cast<float>(x);
  return static_cast<double>(f);
}
template <class Derived>
Eigen::Matrix<double, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime> round_to_float(
    const Eigen::MatrixBase<Derived>& m) {
  Eigen::Matrix<double, Derived::RowsAtCompileTime, Derived::ColsAtCompileTime> out = m;
  for (Eigen::Index j = 0; j < out.cols(); ++j)
    for (Eigen::Index i = 0; i < out.rows(); ++i) out(i, j) = round_to_float(out(i, j));
  return out;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// 1. Change of object frame.
//
// X' = A X + b and the true pose (R', t') = (R A^T, t - R A^T b) give R' X' + t' = R X + t: the
// same camera points, the same image, the same objective up to the relabelling of the unknowns,
// so the estimate transforms the same way: R_hat' = R_hat A^T, t_hat' = t_hat - R_hat A^T b.
// Chart (ift/local_chart.hpp): R = Exp(delta) R_hat, t = t_hat + dt, a LEFT (camera-side)
// perturbation. Then R' = R A^T = Exp(delta) R_hat', so delta' = delta: the rotation rows of J
// and every Tangent rotation quantity (shape, volume, Log(R_gt R_hat^T), membership) are
// IDENTICAL. The translation is that of the object origin, which moved:
//   t' - t_hat' = dt - (Exp(delta) - I) c = dt + [c]x delta + O(delta^2),  c = R_hat A^T b
// (c = t_hat - t_hat', the old origin seen from the new one in the camera frame), so
//   J' = M J,  M = [I 0; [c]x I],  Sigma' = M Sigma M^T (with [c]x pi/180 for delta in degrees).
// A fixed physical point X0 (X0' = A X0 + b) has camera position p = R X0 + t with
// dp/dy = [-[R_hat X0]x  I], and R_hat' X0' = R_hat X0 + c, so dp/dx is identical in both frames.
// Euler / axis-angle charts depend on R_hat: their rotation shape is P(R_hat') S_delta P(R_hat')^T
// with S_delta the (identical) tangent shape. The translation membership of the truth is NOT an
// exact invariant (t_gt' - t_hat' = t_gt - t_hat - (R_gt - R_hat) A^T b), only to first order, so
// it is tested only for b = 0, where M = I and everything Tangent is identical.
// ---------------------------------------------------------------------------------------------
TEST_CASE("property: change of object frame transforms pose, Jacobian and regions as derived", "[properties]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const int scenes = 100;
  int ok = 0, linearized_checked = 0;
  for (int s = 0; s < scenes; ++s) {
    const Problem pb = random_problem(rng);
    const Eigen::Matrix3d A = cp_test::random_rotation(rng);
    const Eigen::Vector3d b = (s % 2 == 0) ? Eigen::Vector3d::Zero() : Eigen::Vector3d(0.3 * u(rng), 0.3 * u(rng), 0.3 * u(rng));
    Problem pb2 = pb;
    for (auto& z : pb2.points) z = A * z + b;
    pb2.gt.R = pb.gt.R * A.transpose();
    pb2.gt.t = pb.gt.t - pb.gt.R * A.transpose() * b;
    CAPTURE(s, pb.points.size(), b.transpose());

    const bool quadratic = s % 3 == 0;
    // Loss alternates; both branches run the same checks.
    auto check = [&](const auto& t1, const auto& t2, const auto& e1, const auto& e2, const auto& a1, const auto& a2) {
      REQUIRE(t1.ok() == t2.ok());
      if (!t1.ok()) return;
      ++ok;
      const Pose<double>& p1 = t1.pose();
      const Pose<double>& p2 = t2.pose();
      // The estimate transforms like the truth (1e-9: the stationarity tolerance, see the file top).
      CHECK(angle_between(p2.R, Eigen::Matrix3d(p1.R * A.transpose())) < 1e-9);
      CHECK(cp_test::max_abs_diff(p2.t, Eigen::Vector3d(p1.t - p1.R * A.transpose() * b)) < 1e-9);
      // J' = M J.
      const Eigen::Vector3d c = p1.R * A.transpose() * b;
      const auto& J1 = t1.ift.J_pose_keypoints;
      const auto& J2 = t2.ift.J_pose_keypoints;
      CHECK(rel_diff(J2.topRows(3), J1.topRows(3)) < 1e-7);
      const Eigen::MatrixXd J2t_expected = J1.bottomRows(3) + hat3(c) * J1.topRows(3);
      CHECK(rel_diff(J2.bottomRows(3), J2t_expected) < 1e-7);
      // Tangent rotation region identical; translation block Sigma' = M Sigma M^T (delta in degrees).
      Matrix6d M = Matrix6d::Identity();
      M.block<3, 3>(3, 0) = hat3(c) / kDeg;
      const Matrix6d S2_expected = M * t1.region.covariance * M.transpose();
      CHECK(rel_diff(t2.region.rotation.shape, t1.region.rotation.shape) < 1e-7);
      CHECK(rel_diff(t2.region.covariance, S2_expected) < 1e-7);
      CHECK(t2.region.rotation.volume() == Approx(t1.region.rotation.volume()).epsilon(1e-7));
      // The truth's tangent offset Log(R_gt R_hat^T) is a camera-frame quantity: same radius.
      const double rad1 = t1.region.rotation_radius(pb.gt.R), rad2 = t2.region.rotation_radius(pb2.gt.R);
      CHECK(rad2 == Approx(rad1).epsilon(1e-6));
      if (std::abs(rad1 - 1.0) > 1e-5) CHECK(t1.region.contains_rotation(pb.gt.R) == t2.region.contains_rotation(pb2.gt.R));
      // A fixed physical point: identical camera-frame Jacobian.
      const Eigen::Vector3d X0(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng));
      Eigen::Matrix<double, 3, 6> G1, G2;
      G1 << -hat3(Eigen::Vector3d(p1.R * X0)), Eigen::Matrix3d::Identity();
      G2 << -hat3(Eigen::Vector3d(p2.R * (A * X0 + b))), Eigen::Matrix3d::Identity();
      CHECK(rel_diff(G2 * J2, G1 * J1) < 1e-7);
      if (b.isZero()) {
        // M = I: the translation region and the truth's translation membership are invariant too.
        CHECK(rel_diff(t2.region.translation.shape, t1.region.translation.shape) < 1e-7);
        const double tr1 = t1.region.translation_radius(pb.gt.t), tr2 = t2.region.translation_radius(pb2.gt.t);
        CHECK(tr2 == Approx(tr1).epsilon(1e-6));
      }
      // Euler and axis-angle: the same tangent shape pushed through each chart's own Jacobian at R_hat'.
      auto chart_check = [&](const auto& r1c, const auto& r2c, auto param_tag) {
        using P = decltype(param_tag);
        REQUIRE(r1c.ok());
        REQUIRE(r2c.ok());
        for (int f = 0; f < 2; ++f) {
          const auto& rc = f == 0 ? r1c : r2c;
          const Eigen::Matrix3d Pm = P::J_param_tangent(rc.pose().R);
          const Eigen::Matrix3d expected = Pm * t1.region.rotation.shape * Pm.transpose();
          CHECK(rel_diff(rc.region.rotation.shape, expected) < 1e-6);
          CHECK(rel_diff(rc.region.translation.shape, (f == 0 ? t1 : t2).region.translation.shape) < 1e-7);
        }
      };
      if (e1.ok() && e1.region.singularity_margin_deg > 5.0 && e2.region.singularity_margin_deg > 5.0)
        chart_check(e1, e2, EulerZYX{});
      if (a1.ok() && a1.region.singularity_margin_deg > 5.0 && a2.region.singularity_margin_deg > 5.0)
        chart_check(a1, a2, AxisAngle{});
    };
    if (quadratic) {
      check(run<Tangent, QuadraticLoss>(pb), run<Tangent, QuadraticLoss>(pb2), run<EulerZYX, QuadraticLoss>(pb),
            run<EulerZYX, QuadraticLoss>(pb2), run<AxisAngle, QuadraticLoss>(pb), run<AxisAngle, QuadraticLoss>(pb2));
    } else {
      check(run<Tangent, HuberLoss>(pb), run<Tangent, HuberLoss>(pb2), run<EulerZYX, HuberLoss>(pb),
            run<EulerZYX, HuberLoss>(pb2), run<AxisAngle, HuberLoss>(pb), run<AxisAngle, HuberLoss>(pb2));
    }
    // Linearized rule: the rotation blocks J_Rn S_n J_Rn^T are identical, so is their outer
    // ellipsoid. With the min-trace weights p_n = sqrt(tr Q_n) it is a smooth function of the Q_n:
    // 1e-7 as for J. The min-volume refinement stops once an iterate lowers det by less than 1e-12
    // relative; det is stationary at the optimum, so iterates still move the shape by ~sqrt(1e-12)
    // while det no longer changes, and two equivalent inputs may stop one iterate apart: shape to
    // 1e-5, volume to 1e-9.
    for (const bool min_volume : {false, true}) {
      const auto l1 = run<Tangent, HuberLoss>(pb, RegionRule::Linearized, nullptr, {}, min_volume);
      const auto l2 = run<Tangent, HuberLoss>(pb2, RegionRule::Linearized, nullptr, {}, min_volume);
      REQUIRE(l1.ok() == l2.ok());
      if (!l1.ok()) continue;
      ++linearized_checked;
      const double tol = min_volume ? 1e-5 : 1e-7;
      CAPTURE(min_volume);
      CHECK(rel_diff(l2.region.rotation.shape, l1.region.rotation.shape) < tol);
      CHECK(l2.region.rotation.volume() == Approx(l1.region.rotation.volume()).epsilon(min_volume ? 1e-9 : 1e-7));
      if (b.isZero()) {
        CHECK(rel_diff(l2.region.translation.shape, l1.region.translation.shape) < tol);
        CHECK(l2.region.translation.volume() == Approx(l1.region.translation.volume()).epsilon(min_volume ? 1e-9 : 1e-7));
      }
    }
  }
  INFO("successful scenes " << ok << " / " << scenes);
  CHECK(ok >= scenes * 9 / 10);
  CHECK(linearized_checked >= 2 * scenes * 9 / 10);
}

// ---------------------------------------------------------------------------------------------
// 2. Units. Object points and t in millimetres instead of metres (x 1000), the same camera and
// pixels: the same image and, with whitened pixel residuals, the same objective up to the scaling
// t_mm = 1000 t_m. So R_hat is identical, t_hat x 1000, the rotation rows of J identical and its
// translation rows x 1000: rotation shape and volume identical, translation shape x 1e6, volume
// x 1e9 (a 3D region), every Mahalanobis radius (so every membership) identical, and the
// PoseConformal scales (quantiles of dimensionless Mahalanobis numbers) identical.
// ---------------------------------------------------------------------------------------------
namespace {

Problem to_millimetres(const Problem& pb) {
  Problem mm = pb;
  for (auto& z : mm.points) z *= 1000.0;
  mm.gt.t *= 1000.0;
  return mm;
}

template <class Param, class Loss>
void check_units(const Problem& m, const Problem& mm, RegionRule rule, PoseScales scales, int& ok) {
  const auto a = run<Param, Loss>(m, rule, nullptr, scales);
  const auto b = run<Param, Loss>(mm, rule, nullptr, scales);
  REQUIRE(a.ok() == b.ok());
  if (!a.ok()) return;
  ++ok;
  CAPTURE(Param::name, to_string(rule));
  CHECK(angle_between(a.pose().R, b.pose().R) < 1e-9);
  CHECK(rel_diff(b.pose().t, Eigen::Vector3d(1000.0 * a.pose().t)) < 1e-9);
  CHECK(rel_diff(b.ift.J_pose_keypoints.topRows(3), a.ift.J_pose_keypoints.topRows(3)) < 1e-7);
  CHECK(rel_diff(b.ift.J_pose_keypoints.bottomRows(3), Eigen::MatrixXd(1000.0 * a.ift.J_pose_keypoints.bottomRows(3))) < 1e-7);
  // Min-volume Linearized: see the frame test for why its shape is compared at 1e-5.
  const double shape_tol = rule == RegionRule::Linearized ? 1e-5 : 1e-7;
  const double vol_tol = rule == RegionRule::Linearized ? 1e-9 : 1e-7;
  CHECK(rel_diff(b.region.rotation.shape, a.region.rotation.shape) < shape_tol);
  CHECK(rel_diff(b.region.translation.shape, Eigen::Matrix3d(1e6 * a.region.translation.shape)) < shape_tol);
  CHECK(b.region.rotation.scale == a.region.rotation.scale);
  CHECK(b.region.translation.scale == a.region.translation.scale);
  CHECK(b.region.rotation.volume() == Approx(a.region.rotation.volume()).epsilon(vol_tol));
  CHECK(b.region.translation.volume() == Approx(1e9 * a.region.translation.volume()).epsilon(vol_tol));
  const double ra = a.region.rotation_radius(m.gt.R), rb = b.region.rotation_radius(mm.gt.R);
  const double ta = a.region.translation_radius(m.gt.t), tb = b.region.translation_radius(mm.gt.t);
  CHECK(rb == Approx(ra).epsilon(1e-6));
  CHECK(tb == Approx(ta).epsilon(1e-6));
  if (std::abs(ra * ra - a.region.rotation.scale) > 1e-5 * a.region.rotation.scale &&
      std::abs(ta * ta - a.region.translation.scale) > 1e-5 * a.region.translation.scale)
    CHECK(a.region.contains(m.gt) == b.region.contains(mm.gt));
}

}  // namespace

TEST_CASE("property: metres vs millimetres scale translation only, memberships identical", "[properties]") {
  auto rng = cp_test::rng_for_test();
  const int scenes = 60;
  int ok = 0;
  std::vector<PoseCalibrationRecord> rec_m, rec_mm;
  for (int s = 0; s < scenes; ++s) {
    const Problem m = random_problem(rng);
    const Problem mm = to_millimetres(m);
    CAPTURE(s);
    const PoseScales scales{0.5 + (s % 5), 0.7 + (s % 3)};
    switch (s % 3) {
      case 0: check_units<Tangent, HuberLoss>(m, mm, RegionRule::Unit, scales, ok); break;
      case 1: check_units<EulerZYX, QuadraticLoss>(m, mm, RegionRule::Linearized, scales, ok); break;
      default: check_units<AxisAngle, HuberLoss>(m, mm, RegionRule::PoseConformal, scales, ok); break;
    }
    // Pose-conformal calibration records from the same scenes in both units.
    const auto a = run<Tangent, HuberLoss>(m), b = run<Tangent, HuberLoss>(mm);
    rec_m.push_back(make_pose_calibration_record(a.region, m.gt));
    rec_mm.push_back(make_pose_calibration_record(b.region, mm.gt));
  }
  CHECK(ok >= scenes * 9 / 10);
  const PoseScaleCalibration cm = calibrate_pose_scales(rec_m, 0.2), cmm = calibrate_pose_scales(rec_mm, 0.2);
  REQUIRE(cm.finite);
  REQUIRE(cmm.finite);
  CHECK(cmm.invalid == cm.invalid);
  // k-th order statistics are 1-Lipschitz in the max-norm of the scores, which agree to ~1e-7.
  CHECK(cmm.scales.rotation == Approx(cm.scales.rotation).epsilon(1e-6));
  CHECK(cmm.scales.translation == Approx(cm.scales.translation).epsilon(1e-6));
}

// ---------------------------------------------------------------------------------------------
// 6. Correspondence order and duplication.
// Permuting the correspondences (points, predictions, regions alike) permutes the terms of
// O = sum_n O_n: the same minimiser, H_yy the same sum, and column block n of J = -H^-1 H_yx
// moves with its keypoint; Sigma_y = sum_n J_n S_n J_n^T and the Linearized outer ellipsoid are
// symmetric functions of the blocks, so the regions are identical.
// Duplicating EVERY correspondence (each twice) makes O' = 2 O: the same minimiser, H' = 2 H, and
// each copy's block is J_n / 2. Then Sigma' = sum 2 (J_n/2) S_n (J_n/2)^T = Sigma / 2 (the Unit
// rule treats the copies as independent measurements), while the Linearized ellipsoid is
// unchanged: Q_n' = Q_n / 4 twice, p_n' = p_n / 2, (sum p')(sum Q'/p') = (sum p)(sum Q/p), and
// the min-volume fixed point p_n = sqrt(tr(Q^-1 Q_n)) scales the same way (the exact Minkowski sum
// of A/2 and A/2 is A for convex A). Duplicating a single correspondence is not an invariance (it
// re-weights that keypoint), so it is not tested.
// ---------------------------------------------------------------------------------------------
TEST_CASE("property: permuting correspondences permutes J's columns, duplicating all halves Sigma", "[properties]") {
  auto rng = cp_test::rng_for_test();
  const int scenes = 80;
  int ok = 0;
  for (int s = 0; s < scenes; ++s) {
    const Problem pb = random_problem(rng);
    const std::size_t N = pb.points.size();
    std::vector<std::size_t> perm(N);
    std::iota(perm.begin(), perm.end(), std::size_t(0));
    std::shuffle(perm.begin(), perm.end(), rng);
    Problem pp = pb, dup = pb;
    for (std::size_t k = 0; k < N; ++k) {
      pp.points[k] = pb.points[perm[k]];
      pp.pred[k] = pb.pred[perm[k]];
      pp.regions[k] = pb.regions[perm[k]];
    }
    dup.points.insert(dup.points.end(), pb.points.begin(), pb.points.end());
    dup.pred.insert(dup.pred.end(), pb.pred.begin(), pb.pred.end());
    dup.regions.insert(dup.regions.end(), pb.regions.begin(), pb.regions.end());
    CAPTURE(s, N);
    for (const RegionRule rule : {RegionRule::Unit, RegionRule::Linearized}) {
      CAPTURE(to_string(rule));
      const auto a = run<Tangent, HuberLoss>(pb, rule);
      const auto p = run<Tangent, HuberLoss>(pp, rule);
      const auto d = run<Tangent, HuberLoss>(dup, rule);
      REQUIRE(a.ok() == p.ok());
      REQUIRE(a.ok() == d.ok());
      if (!a.ok()) continue;
      ++ok;
      const double shape_tol = rule == RegionRule::Linearized ? 1e-5 : 1e-7;  // see the frame test
      CHECK(angle_between(p.pose().R, a.pose().R) < 1e-9);
      CHECK(cp_test::max_abs_diff(p.pose().t, a.pose().t) < 1e-9);
      CHECK(angle_between(d.pose().R, a.pose().R) < 1e-9);
      CHECK(cp_test::max_abs_diff(d.pose().t, a.pose().t) < 1e-9);
      Eigen::MatrixXd Jp(6, 2 * N), Jd(6, 2 * N), Jd2(6, 2 * N);
      for (std::size_t k = 0; k < N; ++k) {
        const auto kk = static_cast<Eigen::Index>(k);
        Jp.middleCols(2 * static_cast<Eigen::Index>(perm[k]), 2) = p.ift.J_pose_keypoints.middleCols(2 * kk, 2);
        Jd.middleCols(2 * kk, 2) = 2.0 * d.ift.J_pose_keypoints.middleCols(2 * kk, 2);
        Jd2.middleCols(2 * kk, 2) = 2.0 * d.ift.J_pose_keypoints.middleCols(2 * (kk + static_cast<Eigen::Index>(N)), 2);
      }
      CHECK(rel_diff(Jp, a.ift.J_pose_keypoints) < 1e-7);
      CHECK(rel_diff(Jd, a.ift.J_pose_keypoints) < 1e-7);
      CHECK(rel_diff(Jd2, a.ift.J_pose_keypoints) < 1e-7);
      CHECK(rel_diff(p.region.rotation.shape, a.region.rotation.shape) < shape_tol);
      CHECK(rel_diff(p.region.translation.shape, a.region.translation.shape) < shape_tol);
      const double f = rule == RegionRule::Unit ? 0.5 : 1.0;
      CHECK(rel_diff(d.region.rotation.shape, Eigen::Matrix3d(f * a.region.rotation.shape)) < shape_tol);
      CHECK(rel_diff(d.region.translation.shape, Eigen::Matrix3d(f * a.region.translation.shape)) < shape_tol);
      CHECK(p.region.contains(pb.gt) == a.region.contains(pb.gt));
    }
  }
  CHECK(ok >= 2 * scenes * 9 / 10);
}

// ---------------------------------------------------------------------------------------------
// 3. float vs double. The pipeline is double-only; the Scalar-templated public pieces are EPnP,
// the rotation charts, so3, the scores and the keypoint calibrator. Float rounding is
// u = 2^-24 = 6e-8 relative per operation.
// ---------------------------------------------------------------------------------------------
namespace {
bool verbose() { return std::getenv("CP_PROPERTIES_VERBOSE") != nullptr; }
}  // namespace

namespace {

struct FloatEpnpStats {
  double rot = 0.0, t = 0.0, rms_excess = 0.0, rms_consistency = 0.0;
  int worse_candidate = 0, scenes = 0;
};

/// One scene through epnp<double> and epnp<float> (inputs rounded to float for both, so only the
/// arithmetic differs).
FloatEpnpStats float_vs_double_epnp(std::mt19937_64& rng, double noise, int scenes) {
  const PinholeCamera<double> cam = cp_test::linemod_camera();
  const PinholeCamera<float> camf(cam.K().cast<float>());
  FloatEpnpStats st;
  for (int s = 0; s < scenes; ++s) {
    const Problem pb = random_problem(rng, noise);
    std::vector<Eigen::Vector3d> P;
    std::vector<Eigen::Vector2d> px;
    std::vector<Eigen::Vector3f> Pf;
    std::vector<Eigen::Vector2f> pxf;
    for (std::size_t n = 0; n < pb.points.size(); ++n) {
      P.push_back(round_to_float(pb.points[n]));
      px.push_back(round_to_float(pb.pred[n].mean()));
      Pf.push_back(P.back().cast<float>());  // exact: the values are floats
      pxf.push_back(px.back().cast<float>());
    }
    const EpnpResult<double> d = epnp(cam, P, px);
    const EpnpResult<float> f = epnp(camf, Pf, pxf);
    CAPTURE(s, noise);
    REQUIRE(d.ok());
    REQUIRE(f.ok());
    ++st.scenes;
    REQUIRE(detail::all_finite(f.pose.R));
    REQUIRE(detail::all_finite(f.pose.t));
    REQUIRE(std::isfinite(f.reprojection_rms_px));
    const Pose<double> pf = f.pose.cast<double>();
    CHECK(cp_test::max_abs_diff(Eigen::Matrix3d(pf.R.transpose() * pf.R), Eigen::Matrix3d::Identity()) < 1e-5);
    // The reported rms is the rms of the returned pose (recomputed in double).
    double ss = 0.0;
    for (std::size_t n = 0; n < P.size(); ++n) ss += (cam(Eigen::Vector3d(pf.transform(P[n]))) - px[n]).squaredNorm();
    const double rms = std::sqrt(ss / static_cast<double>(P.size()));
    st.rms_consistency = std::max(st.rms_consistency, std::abs(rms - double(f.reprojection_rms_px)));
    st.rot = std::max(st.rot, angle_between(pf.R, d.pose.R));
    st.t = std::max(st.t, (pf.t - d.pose.t).norm() / d.pose.t.norm());
    const double excess = double(f.reprojection_rms_px) - d.reprojection_rms_px;
    st.rms_excess = std::max(st.rms_excess, excess);
    if (excess > 0.01 * d.reprojection_rms_px + 1e-3) ++st.worse_candidate;
  }
  return st;
}

}  // namespace

TEST_CASE("property: float and double EPnP agree at float tolerance, float never succeeds with non-finite output",
          "[properties][float]") {
  auto rng = cp_test::rng_for_test();
  // Exact keypoints: the true pose zeroes M x, so the null space is exact and EPnP's float error
  // is the rounding of the eigen-problem and the Gauss-Newton on the betas: the eigenvector error
  // is u lambda_max / gap of M^T M, ~1e-5 rad for these scenes (10 cm at 1 m, f = 572 px); the
  // worst of 1000 scenes measured was 5.9e-5 rad, 6.5e-5 m and an rms of 2e-3 px, so 3e-4 and
  // 0.01 px leave a 5x margin.
  const FloatEpnpStats exact = float_vs_double_epnp(rng, 0.0, 100);
  INFO("exact keypoints: rotation " << exact.rot << " rad, translation " << exact.t << " rel, rms excess "
                                    << exact.rms_excess << " px, rms consistency " << exact.rms_consistency);
  if (verbose()) WARN("float EPnP, exact keypoints: rotation " << exact.rot << " rad, translation " << exact.t
                                                              << ", rms excess " << exact.rms_excess << " px");
  CHECK(exact.rot < 3e-4);
  CHECK(exact.t < 3e-4);
  CHECK(exact.rms_excess < 0.01);
  // Float rounding of the pose (u |t| f / z ~ 3e-5 px) and of the rms sum: 1e-3 px.
  CHECK(exact.rms_consistency < 1e-3);
  const FloatEpnpStats noisy = float_vs_double_epnp(rng, 1.0, 100);
  if (verbose()) WARN("float EPnP, 1 px noise: rotation " << noisy.rot << " rad, translation " << noisy.t
                                                          << ", worst rms excess " << noisy.rms_excess << " px, "
                                                          << noisy.worse_candidate << " of " << noisy.scenes
                                                          << " scenes with a worse candidate than double");
  CHECK(noisy.rms_consistency < 1e-3);

  // Hostile float inputs: huge, tiny, denormal, duplicated and zero coordinates. Whatever the
  // status, a success must carry a finite, orthonormal pose and a finite rms.
  const PinholeCamera<float> camf(cp_test::linemod_camera().K().cast<float>());
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  const float scales[] = {1e-38f, 1e-30f, 1e-20f, 1e-8f, 1.0f, 1e8f, 1e19f, 1e20f, 1e30f, 3e38f};
  int hostile = 0, hostile_ok = 0;
  for (const float sp : scales) {
    for (const float sx : scales) {
      for (int variant = 0; variant < 3; ++variant) {
        std::vector<Eigen::Vector3f> P;
        std::vector<Eigen::Vector2f> x;
        for (int n = 0; n < 8; ++n) {
          Eigen::Vector3f p(u(rng), u(rng), u(rng));
          if (variant == 1 && n % 2 == 1) p = P.back() / sp;      // duplicated points
          if (variant == 2 && n >= 5) p.setZero();                // several zero points
          P.push_back(p * sp);
          x.emplace_back(Eigen::Vector2f(u(rng), u(rng)) * sx + Eigen::Vector2f(320.0f, 240.0f));
        }
        ++hostile;
        const EpnpResult<float> r = epnp(camf, P, x);
        CAPTURE(sp, sx, variant, to_string(r.status));
        if (!r.ok()) continue;
        ++hostile_ok;
        CHECK(detail::all_finite(r.pose.R));
        CHECK(detail::all_finite(r.pose.t));
        CHECK(std::isfinite(r.reprojection_rms_px));
        CHECK(cp_test::max_abs_diff(Eigen::Matrix3f(r.pose.R.transpose() * r.pose.R), Eigen::Matrix3f::Identity()) < 1e-3f);
      }
    }
  }
  if (verbose()) WARN("hostile float EPnP inputs: " << hostile_ok << " of " << hostile << " reported success");
}

// DEFECT for the lead (pnp/epnp.hpp, not ours to edit): with 1 px noise, epnp<float> sometimes
// returns a markedly worse candidate than epnp<double> on the same (float-rounded) input, e.g. rms
// 8.6 px against 0.97 px and 0.29 rad apart, while reporting Success. See the report.
TEST_CASE("property: float EPnP picks a candidate as good as double's on noisy scenes", "[properties][float]") {
  auto rng = cp_test::rng_for_test();
  const FloatEpnpStats noisy = float_vs_double_epnp(rng, 1.0, 400);
  INFO("worst rms excess " << noisy.rms_excess << " px; rotation " << noisy.rot << " rad");
  // The float candidate's rms may exceed double's by its rounding only (~1e-3 px) plus 1%.
  CHECK(noisy.worse_candidate == 0);
}

TEST_CASE("property: float and double rotation charts, scores and calibrator agree at float tolerance",
          "[properties][float]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double uf = 6e-8;  // float unit roundoff 2^-24
  for (int s = 0; s < 200; ++s) {
    // Rotations drawn uniformly and, one in four, within 10 deg of Euler's singularity.
    Eigen::Matrix3d R = cp_test::random_rotation(rng);
    if (s % 4 == 0) R = euler_zyx_to_matrix(Eigen::Vector3d(180 * u(rng), 90.0 - 10.0 * std::abs(u(rng)), 180 * u(rng)));
    const Eigen::Matrix3f Rf = R.cast<float>();
    const Eigen::Matrix3d R2 = so3_exp(Eigen::Vector3d(0.05 * u(rng), 0.05 * u(rng), 0.05 * u(rng))) * R;
    const Eigen::Matrix3f R2f = R2.cast<float>();
    const double cp = std::sqrt(R(0, 0) * R(0, 0) + R(1, 0) * R(1, 0));
    CAPTURE(s, cp);
    // Euler: the input's rounding u moves the angles by ~u rad ~ 3.4e-6 deg, yaw and roll by
    // u / cos(pitch) (they split an angle whose sum is fixed by entries of size cos(pitch)).
    // 30 u-units of margin for the handful of operations.
    const double deg_tol = 30.0 * uf * kDeg / cp;
    CHECK(cp_test::max_abs_diff(EulerZYX::center(Rf).cast<double>(), EulerZYX::center(R)) < deg_tol);
    CHECK(cp_test::max_abs_diff(EulerZYX::error(R2f, Rf).cast<double>(), EulerZYX::error(R2, R)) < 2.0 * deg_tol);
    // J = E^-1 has entries up to 1/cos(pitch) and 1/cos^2 perturbation sensitivity.
    const Eigen::Matrix3d JE = EulerZYX::J_param_tangent(R);
    CHECK(cp_test::max_abs_diff(EulerZYX::J_param_tangent(Rf).cast<double>(), JE) < 30.0 * uf / (cp * cp));
    // Margin 90 - |pitch|: absolute error ~ u rad in degrees.
    CHECK(std::abs(double(EulerZYX::singularity_margin_deg(Rf)) - EulerZYX::singularity_margin_deg(R)) < 30.0 * uf * kDeg);
    // Tangent and axis-angle: Log is well conditioned away from 180 deg (random rotations get there
    // rarely; the test skips within 1 deg, where the axis of a 180-degree rotation is ill-posed).
    if (AxisAngle::singularity_margin_deg(R) > 1.0) {
      const double margin_rad = AxisAngle::singularity_margin_deg(R) / kDeg;
      CHECK(cp_test::max_abs_diff(AxisAngle::center(Rf).cast<double>(), AxisAngle::center(R)) < 30.0 * uf * kDeg / margin_rad);
      CHECK(cp_test::max_abs_diff(AxisAngle::J_param_tangent(Rf).cast<double>(), AxisAngle::J_param_tangent(R)) <
            30.0 * uf / (margin_rad * margin_rad));
    }
    CHECK(cp_test::max_abs_diff(Tangent::error(R2f, Rf).cast<double>(), Tangent::error(R2, R)) < 30.0 * uf * kDeg);
  }

  // Scores and the calibrator: a few products and square roots per score, so ~10 u relative; the
  // k-th order statistic moves by at most the largest score change (it is 1-Lipschitz in max-norm).
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<CalibrationInstance<double>> cal_d;
  std::vector<CalibrationInstance<float>> cal_f;
  for (int i = 0; i < 150; ++i) {
    CalibrationInstance<double> cd;
    CalibrationInstance<float> cf;
    for (int n = 0; n < 8; ++n) {
      // Inputs rounded to float first, so that both paths see the same numbers: otherwise the
      // rounding of |x| ~ 500 px (3e-5 px) over |x_gt - mean| ~ 2 px dominates (1.5e-5 measured).
      const Eigen::Matrix2d C = round_to_float(random_cov(rng, 2.0 + u(rng)));
      const Eigen::Vector2d mean = round_to_float(Eigen::Vector2d(320 + 200 * u(rng), 240 + 200 * u(rng)));
      const Eigen::Vector2d gt =
          round_to_float(Eigen::Vector2d(mean + Eigen::Vector2d(C.llt().matrixL() * Eigen::Vector2d(g(rng), g(rng)))));
      const Eigen::Matrix2f Cf = C.cast<float>();  // exact: the values are floats
      const Eigen::Vector2f mean_f = mean.cast<float>(), gt_f = gt.cast<float>();
      cd.predictions.emplace_back(mean, C);
      cf.predictions.emplace_back(mean_f, Cf);
      cd.keypoints_gt.push_back(gt);
      cf.keypoints_gt.push_back(gt_f);
    }
    cal_d.push_back(cd);
    cal_f.push_back(cf);
  }
  auto check_score = [&](auto score_tag) {
    using Score = decltype(score_tag);
    CAPTURE(Score::name);
    const KeypointCalibrator<Score, double> kd(0.1);
    const KeypointCalibrator<Score, float> kf(0.1);
    const auto sd = kd.scores(cal_d);
    const auto sf = kf.scores(cal_f);
    double worst = 0.0;
    for (std::size_t i = 0; i < sd.size(); ++i) worst = std::max(worst, std::abs(double(sf[i]) - sd[i]) / sd[i]);
    CHECK(worst < 50.0 * uf);
    const auto qd = kd.calibrate(cal_d);
    const auto qf = kf.calibrate(cal_f);
    CHECK(qf.rank == qd.rank);
    REQUIRE(qd.finite);
    REQUIRE(qf.finite);
    CHECK(double(qf.quantile) == Approx(qd.quantile).epsilon(50.0 * uf));
    const auto Kd = KeypointCalibrator<Score, double>::regions(cal_d[0].predictions, qd);
    const auto Kf = KeypointCalibrator<Score, float>::regions(cal_f[0].predictions, qf);
    for (std::size_t n = 0; n < Kd.size(); ++n)
      CHECK(rel_diff(Kf[n].shape().template cast<double>(), Kd[n].shape()) < 200.0 * uf);
  };
  check_score(PaperDetScore{});
  check_score(ScaleNormalizedScore{});
  check_score(MahalanobisScore{});
  check_score(EuclideanScore{});

  // Hostile float covariances: either invalid_argument or finite regions, never inf/NaN shapes.
  const float big[] = {1e-30f, 1e-19f, 1e19f, 1e30f, 3e38f};
  for (const float c : big) {
    for (const float q : {1e-20f, 1.0f, 1e20f}) {
      CAPTURE(c, q);
      try {
        KeypointPrediction<float> p{KeypointGaussian<float>(Eigen::Vector2f(1.0f, 2.0f), Eigen::Matrix2f::Identity() * c)};
        for (const auto& k : KeypointCalibrator<PaperDetScore, float>::regions(p, q)) CHECK(detail::all_finite(k.shape()));
        for (const auto& k : KeypointCalibrator<MahalanobisScore, float>::regions(p, q)) CHECK(detail::all_finite(k.shape()));
        for (const auto& k : KeypointCalibrator<ScaleNormalizedScore, float>::regions(p, q)) CHECK(detail::all_finite(k.shape()));
      } catch (const conformal_pose::invalid_argument&) {
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// 4. Extreme depth ratios, elongated and near-planar objects. Contract: either a correct result
// or a non-success status / invalid_argument; never a success with NaN/inf, never a wrong pose
// marked success. "Correct" is checked two ways: with EXACT keypoints the truth is the global
// minimum (zero residual), so a success must sit on it, far inside its own region (Mahalanobis
// radius of the truth < 1e-3 in the Unit region); with 1 px noise, a success must be a
// stationary point whose IFT Jacobian matches Richardson-extrapolated central differences of the
// solver (steps 1e-3, 1e-2, 1e-4 px, see jacobian_vs_central_differences; plain central
// differences at 1e-3 px reached 6e-4 at 100 m, the h^2 term of a strongly curved map), where H is conditioned
// well enough for differences to mean anything (equilibrated condition number < 1e8).
// ---------------------------------------------------------------------------------------------
namespace {

struct GeometryCase {
  const char* name;
  Eigen::Vector3d half;
  double depth;
  /// Stated floors (measured rates, see the table in the test): the share of the runs that must
  /// succeed, and of the 1 px successes whose Jacobian is checked against differences.
  double min_success;
  double min_jac_checked;
};

struct CaseTally {
  int runs = 0, success = 0, near_truth = 0, jac_checked = 0, by_status[5] = {0, 0, 0, 0, 0};
  double worst_truth_radius = 0.0, worst_jac = 0.0, worst_cond = 0.0;
};

template <class Loss>
void run_geometry_case(std::mt19937_64& rng, const GeometryCase& gc, double noise, int scenes, CaseTally& t) {
  for (int s = 0; s < scenes; ++s) {
    const int N = 6 + s % 5;
    const Problem pb = random_problem(rng, N, gc.half, gc.depth, noise, s % 2 == 1);
    bool in_front = true;
    for (const auto& z : pb.points) in_front = in_front && pb.gt.transform(z)(2) > 0.05 * gc.depth;
    if (!in_front) continue;
    CAPTURE(gc.name, noise, s, N);
    ++t.runs;
    Result<Tangent, Loss> r;
    try {
      r = run<Tangent, Loss>(pb);
    } catch (const conformal_pose::invalid_argument&) {
      continue;  // an allowed answer, counted as a non-success
    }
    ++t.by_status[static_cast<int>(r.status)];
    if (!r.ok()) {
      CHECK_FALSE(r.region.contains(pb.gt));
      continue;
    }
    ++t.success;
    REQUIRE(result_finite(r));
    t.worst_cond = std::max(t.worst_cond, r.ift.condition_number);
    if (noise == 0.0) {
      const double rad = std::max(r.region.rotation_radius(pb.gt.R), r.region.translation_radius(pb.gt.t));
      t.worst_truth_radius = std::max(t.worst_truth_radius, rad);
      CHECK(rad < 1e-3);
      if (rad < 1e-3) ++t.near_truth;
    } else if (r.ift.condition_number < 1e8) {
      const Eigen::Vector2d e = jacobian_vs_central_differences<Tangent, Loss>(pb, r, 1e-3);
      CHECK(e(0) >= 0.0);  // the perturbed solves succeed
      t.worst_jac = std::max({t.worst_jac, e(0), e(1)});
      // The solver stops at a relative gradient of 1e-10, which H^-1 amplifies by its condition
      // number into the estimate's pose, where J is taken: measured worst 1.4e-5 below cond 1e3,
      // 1.4e-4 below 1e5, and at 10 cm and 100 m (cond 1.6e5) 1.8e-4 or 7.5e-4, depending on where
      // LM happened to stop (the EPnP start moved by rounding between the two; differencing
      // solves converged to 1e-12 instead left it at 6.7e-4, so it is the estimate's stop, not the
      // differences'). A Gauss-Newton Hessian instead of the exact one is ~1e-3 off (docs/design.md
      // 2.7) and is caught below cond 1e5; a wrong sign or scale is far more everywhere.
      const double tol = r.ift.condition_number < 1e3 ? 1e-4 : r.ift.condition_number < 1e5 ? 5e-4 : 1.5e-3;
      CAPTURE(r.ift.condition_number);
      CHECK(e(0) < tol);
      CHECK(e(1) < tol);
      ++t.jac_checked;
    }
  }
}

}  // namespace

TEST_CASE("property: extreme depth ratios and near-planar objects: correct result or a failure status",
          "[properties][geometry]") {
  auto rng = cp_test::rng_for_test();
  // min_success / min_jac_checked: stated floors on the share of runs that succeed and of the
  // 1 px successes whose Jacobian is checked, so a pipeline that always fails cannot pass. Set for
  // the well-posed geometries only (general 3D points, moderate depth: EPnP + LM on exact or 1 px
  // keypoints); the degenerate ones may legitimately fail (a failure status is a correct answer).
  // Per-case tallies: CP_PROPERTIES_VERBOSE=1.
  const GeometryCase cases[] = {
      {"10 cm at 0.3 m", Eigen::Vector3d::Constant(0.05), 0.3, 0.9, 0.9},
      {"10 cm at 100 m", Eigen::Vector3d::Constant(0.05), 100.0, 0.0, 0.0},
      {"elongated 1 m x 2 cm", Eigen::Vector3d(0.5, 0.01, 0.01), 1.5, 0.5, 0.0},
      {"depth spread 60 cm at 0.7 m", Eigen::Vector3d::Constant(0.3), 0.7, 0.9, 0.9},
      {"depth spread 1 mm at 1 m", Eigen::Vector3d::Constant(0.0005), 1.0, 0.0, 0.0},
      {"near-planar 1e-3", Eigen::Vector3d(0.1, 0.1, 1e-4), 1.0, 0.0, 0.0},
      {"near-planar 1e-6", Eigen::Vector3d(0.1, 0.1, 1e-7), 1.0, 0.0, 0.0},
      {"planar (exactly 0)", Eigen::Vector3d(0.1, 0.1, 0.0), 1.0, 0.0, 0.0},
  };
  for (const auto& gc : cases) {
    for (const double noise : {0.0, 1.0}) {
      CaseTally t;
      run_geometry_case<HuberLoss>(rng, gc, noise, 12, t);
      run_geometry_case<QuadraticLoss>(rng, gc, noise, 12, t);
      if (verbose())
        WARN(gc.name << ", noise " << noise << " px: " << t.success << "/" << t.runs << " success (init-fail "
                     << t.by_status[1] << ", refine-fail " << t.by_status[2] << ", IFT-fail " << t.by_status[3]
                     << ", region-fail " << t.by_status[4] << "); worst truth radius " << t.worst_truth_radius
                     << ", Jacobian checked " << t.jac_checked << " worst rel err " << t.worst_jac << ", worst cond "
                     << t.worst_cond);
      INFO(gc.name << ", noise " << noise << " px: " << t.success << "/" << t.runs << " success, near truth "
                   << t.near_truth << ", Jacobian checked " << t.jac_checked);
      // Most of the 24 scenes are kept (points in front of the camera).
      CHECK(t.runs >= 16);
      CHECK(t.success >= gc.min_success * t.runs);
      if (noise == 0.0) {
        CHECK(t.near_truth == t.success);  // every success with exact keypoints sits on the truth
      } else {
        CHECK(t.jac_checked >= gc.min_jac_checked * t.success);
      }
    }
  }
}

// ---------------------------------------------------------------------------------------------
// 5. Euler pitch near +-90 degrees. The Euler chart's margin is 90 - |pitch| of the ESTIMATE; below
// PoseRegionOptions::singular_below_deg (1e-6) the region is Singular (not ok, contains nothing),
// within singularity_warning_deg (5) of it near_singularity is set. The Tangent chart has no
// singularity: at the same poses it must stay correct. Check: an object frame change with b = 0
// leaves every Tangent quantity identical (property 1), so the Tangent region at pitch ~90 must
// equal that of the SAME scene written in an object frame where the pose has pitch 0 (there the
// Euler chart is regular too); and its Jacobian must match central differences.
// ---------------------------------------------------------------------------------------------
TEST_CASE("property: Euler pitch near +-90 is flagged or Singular, the tangent region stays correct",
          "[properties][euler]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double pitches[] = {89.0, 89.9, 89.999, 90.0, -89.999, -90.0};
  for (const double pitch : pitches) {
    int singular = 0, flagged = 0;
    for (int s = 0; s < 20; ++s) {
      const double noise = s % 2 == 0 ? 0.0 : 1.0;
      Problem pb = random_problem(rng, 8, Eigen::Vector3d::Constant(0.1), 1.0, noise, s % 4 < 2);
      const double yaw = 180.0 * u(rng), roll = 180.0 * u(rng);
      pb.gt.R = euler_zyx_to_matrix(Eigen::Vector3d(yaw, pitch, roll));
      fill_keypoints(rng, pb, noise, s % 4 < 2);
      CAPTURE(pitch, s, noise);
      const auto e = run<EulerZYX, HuberLoss>(pb);
      const auto t = run<Tangent, HuberLoss>(pb);
      REQUIRE(t.ok());
      REQUIRE(result_finite(t));
      CHECK_FALSE(t.region.near_singularity);
      const double margin = EulerZYX::singularity_margin_deg(t.pose().R);
      if (margin <= PoseRegionOptions{}.singular_below_deg) {
        ++singular;
        CHECK(e.status == PipelineStatus::RegionFailed);
        CHECK(e.region.status == PoseRegionStatus::Singular);
        CHECK_FALSE(e.ok());
        CHECK_FALSE(e.region.contains(pb.gt));
      } else {
        REQUIRE(e.ok());
        REQUIRE(result_finite(e));
        CHECK(e.region.singularity_margin_deg == Approx(margin).epsilon(1e-6));
        CHECK(e.region.near_singularity == (margin < 5.0));
        flagged += e.region.near_singularity ? 1 : 0;
      }
      // The same scene in an object frame where the pose is Rz(yaw) (pitch 0): A = Rz(yaw)^T R_gt.
      const Eigen::Matrix3d R0 = euler_zyx_to_matrix(Eigen::Vector3d(yaw, 0.0, 0.0));
      const Eigen::Matrix3d A = R0.transpose() * pb.gt.R;
      Problem p0 = pb;
      for (auto& z : p0.points) z = A * z;
      p0.gt.R = R0;
      const auto t0 = run<Tangent, HuberLoss>(p0);
      const auto e0 = run<EulerZYX, HuberLoss>(p0);
      REQUIRE(t0.ok());
      REQUIRE(e0.ok());
      CHECK_FALSE(e0.region.near_singularity);
      CHECK(rel_diff(t.ift.J_pose_keypoints, t0.ift.J_pose_keypoints) < 1e-7);
      CHECK(rel_diff(t.region.covariance, t0.region.covariance) < 1e-7);
      CHECK(t.region.rotation_radius(pb.gt.R) == Approx(t0.region.rotation_radius(p0.gt.R)).epsilon(1e-6).margin(1e-6));
      if (noise > 0.0 && s % 4 == 1) {
        const Eigen::Vector2d err = jacobian_vs_central_differences<Tangent, HuberLoss>(pb, t, 1e-3);
        CHECK(err(0) >= 0.0);
        CHECK(err(0) < 1e-4);
        CHECK(err(1) < 1e-4);
      }
    }
    if (verbose()) WARN("pitch " << pitch << ": Euler Singular in " << singular << " / 20, flagged in " << flagged);
    // With exact keypoints the estimate is the truth to ~1e-10 rad, so at |pitch| = 90 exactly
    // (cos(pi/2) = 6e-17 in double) the margin is ~1e-8 deg: Singular in every exact scene.
    if (std::abs(pitch) == 90.0) CHECK(singular >= 10);
  }
}

// The near_singularity flag promises "a rotation REGION closer than singularity_warning_deg to the
// chart's singularity" (pose_region.hpp): a region whose extent reaches the singularity must be
// flagged even when its centre is farther than the warning distance. Wide keypoint regions
// (sigma 12 px) at pitch 60-84 deg give rotation regions tens of degrees wide.
TEST_CASE("property: an Euler region that reaches pitch +-90 is flagged near_singularity", "[properties][euler]") {
  auto rng = cp_test::rng_for_test();
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int reaching = 0;
  for (int s = 0; s < 60; ++s) {
    Problem pb = random_problem(rng, 8, Eigen::Vector3d::Constant(0.1), 1.0, 0.0, true);
    pb.gt.R = euler_zyx_to_matrix(Eigen::Vector3d(180.0 * u(rng), (s % 2 ? 1 : -1) * (72.0 + 12.0 * u(rng)), 180.0 * u(rng)));
    fill_keypoints(rng, pb, 1.0, s % 3 == 0, 12.0);
    const auto e = run<EulerZYX, QuadraticLoss>(pb);
    if (!e.ok()) continue;
    const double pitch_extent = std::sqrt(e.region.rotation.scale * e.region.rotation.shape(1, 1));
    CAPTURE(s, e.region.singularity_margin_deg, pitch_extent);
    if (e.region.singularity_margin_deg - pitch_extent < PoseRegionOptions{}.singularity_warning_deg) {
      ++reaching;
      CHECK(e.region.near_singularity);
    }
  }
  if (verbose()) WARN("Euler regions reaching within 5 deg of the singularity: " << reaching << " / 60");
  CHECK(reaching >= 10);
}
