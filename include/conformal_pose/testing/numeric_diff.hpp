/// @file
/// Checks of a user's loss, objective term, whole objective, rotation parameterization, score or
/// estimator against numeric differentiation: the same checks the library's own tests run
/// (tests/test_numeric_diff.cpp; docs/design.md 7).
///
/// Derivation. A central difference D(h) = (f(x+h) - f(x-h)) / 2h errs by h^2/6 f''' (truncation)
/// plus about eps |f| / h (rounding); the second difference (f(x+h) - 2 f(x) + f(x-h)) / h^2 by
/// h^2/12 f'''' plus about 4 eps |f| / h^2. Every numeric derivative here except the estimator's
/// is the Richardson extrapolation R(h) = (4 D(h) - D(2h)) / 3 of the central differences at h
/// and 2h (second and mixed differences for second derivatives): the h^2 terms cancel, leaving
/// O(h^4) truncation and the same rounding. No fixed h in fixed units suits every problem. The
/// truncation (h/L)^4 needs h well below the scale L on which the function varies, and for t
/// that scale is a keypoint sigma seen through the camera: 3.5 mm for 2 px at f = 572 px,
/// Z = 1 m, but 0.1 mm for 0.3 px at Z = 0.3 m, f = 1000 px. So R is taken at the levels
/// h_k = step / 4^k, k = 0..levels-1 (default 1e-3 down to ~1e-6, in each coordinate's unit:
/// rad, m, px; losses: times max(1, s)). The kept estimate is the finer one of the adjacent pair
/// that minimises |R(h_k) - R(h_k+1)| + rounding(h_k+1). Coarse levels lose to truncation and fine
/// ones to rounding, so the kept level is where both are small (the idea of Ridders' method,
/// Numerical Recipes sec. 5.7). A level whose stencil crosses a kink or leaves the function's
/// domain loses as well.
/// One entry passes when
///   |analytic - numeric| <= absolute_tolerance + relative_tolerance * scale + rounding,
///   rounding = function_precision * sum_k |c_k f(x_k)|  (c_k: the kept stencil's weights).
/// The scale of a matrix entry (i, j) is sqrt(r_i c_j), with r_i and c_j the largest magnitudes in
/// row i and column j of either matrix. A change of units (rad vs m vs px) leaves it unchanged, so
/// one tolerance fits every block. A gradient entry's scale is max(|g_i|, step max_j |H_ij|), the
/// change the largest step makes in it, so that a zero gradient (zero residual, a minimum) is
/// not compared with bare noise. On smooth functions the kept estimates are good to 1e-8..1e-10
/// where rounding allows, hence the default relative_tolerance 1e-6; a wrong sign, factor or
/// dropped term is off by far more.
/// The function is evaluated in plain double at the exact retraction tangent_retract(pose, dy)
/// (rotation/tangent_chart.hpp: R = Exp(delta) R_hat, t + dt, delta in rad), independently of how
/// the library differentiates it.
///
/// The estimator's Jacobian is checked against plain central differences of the estimator itself
/// (docs/design.md 2.7: perturb one keypoint coordinate by +-h, re-solve, difference the poses). Each
/// evaluation is a full solve carrying the solver's stopping error, so extrapolation would buy
/// nothing. One pair of solves per coordinate at h = 1e-3 px errs by ~h^2/6 relative (truncation,
/// for a solution that varies on a scale of 1 px) plus ~1e-12 px / h (solver floor).
///
/// Usage:
/// \code
///   #include "conformal_pose/testing/numeric_diff.hpp"
///   namespace cpt = conformal_pose::testing;
///   cpt::CheckResult r = cpt::check_loss(MyLoss{}, {0.1, 1.0, 10.0}, {/* kinks in s */});
///   if (!r.ok) std::cerr << r.message << '\n';                        // what failed, where, a vs n
///   r = cpt::check_term(my_term, pose, x);                             // gradient, H_yy, H_yx of one term
///   r = cpt::check_objective(my_objective, pose);                      // gradient, H_yy of a PoseObjective
///   r = cpt::check_objective_with_keypoints(
///       [&](const std::vector<Eigen::Vector2d>& x) {                   // + H_yx: an objective for keypoints x
///         PinholeObjective<HuberLoss> o(camera, points, HuberLoss(1.345));
///         for (std::size_t n = 0; n < x.size(); ++n) o.observe(n, x[n], W[n]);
///         return o;
///       },
///       keypoints, pose);
///   r = cpt::check_parameterization<MyChart>(R_hat);                   // J_param_tangent, error, center
///   r = cpt::check_score<MyScore>(prediction, x_gt);                   // region == {score <= q}
///   r = cpt::check_estimator_jacobian(estimator, predictions);         // J_pose_keypoints vs re-solves
/// \endcode
///
/// Pitfalls:
/// - Check away from a minimum and at a nonzero residual. At a stationary pose the gradient is ~0
///   and comparing it says little. At zero residual the curvature term 2 rho' sum_k w_k d2r_k/dy2
///   and the rho'' terms vanish, so errors in them go unseen.
/// - Kinks. Huber's rho'' jumps at s = delta^2, so the term, the objective and the solution are
///   only C^1 where a whitened residual norm equals delta. A stencil that crosses such a point
///   averages across the jump. The level choice steps around a kink unless the point is within
///   twice the finest step of it. check_loss skips points that close to a declared kink, and the
///   other checks fail there. A failure message flags an entry whose estimates still disagree
///   across step sizes, which is the mark of a kink.
/// - Units: steps are used as-is in rad, m and px. The default levels suit functions that vary
///   on scales from ~0.05 down to ~5e-5 in each coordinate; set `step` (the largest) for others.
/// - check_term evaluates the term in double; the library differentiates it in nested autodiff.
///   A term that branches on its scalar type or freezes an intermediate (a cast to double,
///   `.value()`, a weight computed from the value) evaluates correctly and differentiates wrongly.
///   This is what the check catches.
/// - check_estimator_jacobian runs 4N + 2 solves, with the refiner's gradient tolerance tightened
///   during the perturbed ones. It restores the options and ends with the unperturbed solve, so
///   the estimator holds the same solution as after estimate(predictions, initial). An estimator
///   with EstimatorOptions::hessian = GaussNewton has an approximate J (~1e-3 relative at 1.5 px
///   noise) and fails by design.
/// - Every point should stay in front of the camera under perturbations of up to 2 step in every
///   coordinate. Levels whose stencil leaves the domain are dropped, and an entry with none left
///   fails.
///
/// Read next: `conformal_pose/objective/pose_objective.hpp` (the PoseObjective contract that
/// check_objective tests) and `conformal_pose/objective/reprojection_term.hpp` (the term contract
/// of check_term).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdio>
#include <limits>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/losses.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"
#include "conformal_pose/objective/term_objective.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace conformal_pose {
namespace testing {

/// Steps and tolerances of the derivative checks (see the file comment for the rule).
struct NumericDiffOptions {
  /// The largest step h_0 of the levels h_k = h_0 / 4^k, in each coordinate's unit (rad, m, px);
  /// for a loss h_0 max(1, s).
  double step = 1e-3;
  /// Number of levels (>= 2); 6 reach h_0 / 1024, about 1e-6 by default.
  int levels = 6;
  /// Tolerance relative to the entry's scale (file comment).
  double relative_tolerance = 1e-6;
  /// In the compared quantity's own unit. 0: the scales are unit-free and the rounding bound
  /// covers entries that are zero, so an absolute floor is rarely needed.
  double absolute_tolerance = 0.0;
  /// Relative precision of one evaluation of the function. A reprojection cost carries
  /// ~eps |u| / |r| ~ 1e-13 (a residual of 1 px at u ~ 600 px); 1e-12 leaves room for sums over
  /// terms and larger images.
  double function_precision = 1e-12;
  /// The finest level's step.
  /// @return h_0 / 4^(levels - 1), in the coordinates' units.
  double finest_step() const { return step / std::pow(4.0, levels - 1); }
};

/// check_estimator_jacobian: plain central differences of the estimator (file comment).
struct EstimatorCheckOptions {
  double step = 1e-3;  ///< keypoint perturbation h, px
  /// Relative to the largest entry of the row: the solver's error is per pose coordinate.
  double relative_tolerance = 1e-5;
  double absolute_tolerance = 0.0;  ///< rad/px and m/px
  /// RefineOptions::gradient_tolerance during the perturbed solves (tighter of this and the
  /// estimator's; 0 keeps the estimator's). The default 1e-10 leaves a pose error worth up to
  /// ~1e-9 px, which /h would be ~1e-6 relative; 1e-12 is reachable (rounding floor ~1e-13 px).
  double refine_gradient_tolerance = 1e-12;
};

/// check_score: the region at q (1 +- margin).
struct ScoreCheckOptions {
  /// Far above the regions' rounding (~1e-15 relative), far below any real mismatch.
  double margin = 1e-9;
  /// Also probe x - mean rotated by 45-degree steps and scaled by 1/4 and 4 (24 points): one
  /// point tests one direction and one q only, and a region of the wrong shape or the wrong
  /// growth in q can agree with the score there.
  bool probe_around = true;
};

/// Outcome of one check. Filled anew by every call.
struct CheckResult {
  bool ok = false;             ///< every entry within tolerance, no hard failure, something was checked
  double max_abs_error = 0.0;  ///< max |analytic - numeric| over the entries (each in its own unit)
  /// max |analytic - numeric| / (scale + rounding / relative_tolerance): an entry passes when
  /// its value is <= relative_tolerance (absolute_tolerance aside). check_score: max |region extent
  /// / distance - 1|.
  double max_rel_error = 0.0;
  /// max |analytic - numeric| / tolerance over the entries: how close the worst one came (<= 1 passes).
  double max_error_over_tolerance = 0.0;
  std::size_t checked = 0;     ///< entries compared
  std::size_t failed = 0;      ///< entries outside tolerance
  std::size_t skipped = 0;     ///< points not checked (check_loss: near a kink; check_score: score 0)
  std::string worst;           ///< the entry with the largest error relative to its tolerance, e.g. "H_yx(3,1)"
  double worst_analytic = std::numeric_limits<double>::quiet_NaN();  ///< analytic value of `worst`; NaN if none
  double worst_numeric = std::numeric_limits<double>::quiet_NaN();   ///< numeric (reference) value of `worst`; NaN if none
  /// What was checked and, on failure, which entries (analytic vs numeric, tolerance) and why.
  std::string message;
};

namespace detail {

inline std::string fmt(double v) {  // as an ostream with precision 9 prints it
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.9g", v);
  return buffer;
}

inline std::string index_label(const char* what, Eigen::Index i) { return std::string(what) + "(" + std::to_string(i) + ")"; }
inline std::string index_label(const char* what, Eigen::Index i, Eigen::Index j) {
  return std::string(what) + "(" + std::to_string(i) + "," + std::to_string(j) + ")";
}

/// Collects entries and hard failures and writes the CheckResult.
class Comparison {
 public:
  Comparison(std::string what, double relative_tolerance, double absolute_tolerance)
      : what_(std::move(what)), rtol_(relative_tolerance), atol_(absolute_tolerance) {}

  /// One numeric comparison. `spread`: NumericEntry::spread (0 if unknown).
  void compare(std::string label, double analytic, double numeric, double scale, double rounding, double spread = 0.0) {
    const double error = std::abs(analytic - numeric);
    const double tolerance = atol_ + rtol_ * scale + rounding;
    const bool finite = std::isfinite(analytic) && std::isfinite(numeric);
    const bool passed = finite && error <= tolerance;
    const double rel_scale = scale + (rtol_ > 0.0 ? rounding / rtol_ : 0.0);
    const double rel = rel_scale > 0.0 ? error / rel_scale : (error > 0.0 ? inf() : 0.0);
    const double excess = !finite ? inf() : tolerance > 0.0 ? error / tolerance : (error > 0.0 ? inf() : 0.0);
    std::string detail;
    if (!passed) {
      if (!std::isfinite(numeric))
        detail = "numeric value " + fmt(numeric) +
                 " (the function is not finite near the point at any step: a point behind the camera or a domain boundary?)";
      else if (!std::isfinite(analytic))
        detail = "analytic value " + fmt(analytic) + " is not finite";
      else
        detail = "analytic " + fmt(analytic) + ", numeric " + fmt(numeric) + ", |difference| " + fmt(error) +
                 " > tolerance " + fmt(tolerance) + " (relative error " + fmt(rel) + ")";
      // On a smooth function the best pair agrees to ~1e-8 relative (truncation shrinks ~256x
      // per level); a pair that still disagrees by more than 1e-4 and the tolerance means a kink.
      if (finite && spread > tolerance && spread > 1e-4 * std::max(std::abs(numeric), scale))
        detail += "; the numeric estimates at successive steps still disagree by " + fmt(spread) +
                  ": the function is not smooth here (a kink, e.g. Huber's at whitened norm delta?)";
    }
    record(std::move(label), passed, error, rel, excess, analytic, numeric, std::move(detail));
  }

  /// One entry judged by the caller (check_score).
  void record(std::string label, bool passed, double abs_error, double rel_error, double excess, double analytic,
              double numeric, std::string detail) {
    ++checked_;
    if (std::isfinite(abs_error)) max_abs_ = std::max(max_abs_, abs_error);
    else max_abs_ = inf();
    if (!(rel_error <= max_rel_)) max_rel_ = std::isnan(rel_error) ? inf() : rel_error;
    if (!(excess <= worst_excess_)) {
      worst_excess_ = std::isnan(excess) ? inf() : excess;
      max_excess_ = worst_excess_;
      worst_ = label;
      worst_analytic_ = analytic;
      worst_numeric_ = numeric;
    }
    if (!passed) failures_.push_back({excess, label + ": " + detail});
  }

  void fail(std::string why) { hard_.push_back(std::move(why)); }
  void skip(std::string why) {
    ++skipped_;
    if (skip_notes_.size() < 4) skip_notes_.push_back(std::move(why));
  }
  /// Appended to a failure message: what usually causes this check to fail.
  void hint(std::string text) { hint_ = std::move(text); }

  CheckResult result() const {
    CheckResult r;
    r.checked = checked_;
    r.failed = failures_.size();
    r.skipped = skipped_;
    r.max_abs_error = max_abs_;
    r.max_rel_error = max_rel_;
    r.max_error_over_tolerance = max_excess_;
    r.worst = worst_;
    r.worst_analytic = worst_analytic_;
    r.worst_numeric = worst_numeric_;
    r.ok = hard_.empty() && failures_.empty() && checked_ > 0;
    std::string m = what_;
    if (r.ok) {
      m += ": ok, " + std::to_string(checked_) + " entries, max relative error " + fmt(max_rel_) + "; worst " + worst_ +
           " at " + fmt(max_excess_) + " of its tolerance";
    } else {
      m += ": FAILED";
      for (const auto& h : hard_) m += "; " + h;
      if (checked_ == 0 && hard_.empty()) m += "; nothing was checked";
      if (!failures_.empty()) {
        std::vector<std::pair<double, std::string>> sorted = failures_;
        std::stable_sort(sorted.begin(), sorted.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
        m += "; " + std::to_string(sorted.size()) + " of " + std::to_string(checked_) + " entries outside tolerance, worst first: ";
        const std::size_t shown = std::min<std::size_t>(sorted.size(), 5);
        for (std::size_t k = 0; k < shown; ++k) m += (k ? "; " : "") + sorted[k].second;
        if (sorted.size() > shown) m += "; ...";
      }
      if (!hint_.empty()) m += ". " + hint_;
    }
    if (skipped_ > 0) {
      m += " [" + std::to_string(skipped_) + " skipped:";
      for (const auto& s : skip_notes_) m += " " + s + ";";
      if (skipped_ > skip_notes_.size()) m += " ...";
      m += "]";
    }
    r.message = std::move(m);
    return r;
  }

 private:
  static double inf() { return std::numeric_limits<double>::infinity(); }

  std::string what_;
  double rtol_, atol_;
  std::size_t checked_ = 0, skipped_ = 0;
  double max_abs_ = 0.0, max_rel_ = 0.0, worst_excess_ = -1.0, max_excess_ = 0.0;
  std::string worst_;
  double worst_analytic_ = std::numeric_limits<double>::quiet_NaN(), worst_numeric_ = std::numeric_limits<double>::quiet_NaN();
  std::vector<std::pair<double, std::string>> failures_;
  std::vector<std::string> hard_, skip_notes_;
  std::string hint_;
};

/// A numeric derivative: the kept estimate, its rounding bound, and |R(h_k) - R(h_k+1)| of the
/// kept pair (large when the function is not smooth at the point).
struct NumericEntry {
  double value = std::numeric_limits<double>::quiet_NaN();
  double rounding = 0.0, spread = std::numeric_limits<double>::infinity();
};

/// Keeps the finer estimate of the adjacent pair with the least disagreement plus rounding
/// (file comment). Pairs with a non-finite member are never kept.
inline NumericEntry keep_best(const double* value, const double* rounding, int levels) {
  NumericEntry best;
  double best_score = std::numeric_limits<double>::infinity();
  for (int k = 0; k + 1 < levels; ++k) {
    const double spread = std::abs(value[k] - value[k + 1]);
    const double score = spread + rounding[k + 1];
    if (std::isfinite(score) && score < best_score) {
      best_score = score;
      best.value = value[k + 1];
      best.rounding = rounding[k + 1];
      best.spread = spread;
    }
  }
  return best;
}

/// Numeric first and second derivatives at 0 of f: R^n -> R (f takes const Eigen::VectorXd&),
/// Richardson-extrapolated central differences at the levels h_k = step / 4^k. `offset` is added
/// to |f| in the rounding bounds: for a function that is a difference of larger quantities (an
/// angle difference) whose own size understates its rounding.
template <class F>
class NumericDiff {
 public:
  static constexpr int kMaxLevels = 12;

  NumericDiff(const F& f, Eigen::Index n, double step, int levels, double precision, double offset = 0.0)
      : f_(f), n_(n), step_(step), levels_(levels), p_(precision), offset_(offset), f0_(eval(0, 0.0, 0, 0.0)) {
    if (!(levels >= 2 && levels <= kMaxLevels))
      conformal_pose::detail::throw_invalid("numeric differentiation: levels must be in [2, 12]", levels);
    if (!(step > 0.0) || !std::isfinite(step))
      conformal_pose::detail::throw_invalid("numeric differentiation: step must be positive and finite", step);
  }

  double value() const { return f0_; }

  /// d f / d v_i and d2 f / d v_i^2 from f(+-h e_i), f(+-2h e_i) at every level.
  void axis(Eigen::Index i, NumericEntry& first, NumericEntry& second) const {
    double d1[kMaxLevels], r1[kMaxLevels], d2[kMaxLevels], r2[kMaxLevels];
    const double a0 = std::abs(f0_) + offset_;
    for (int k = 0; k < levels_; ++k) {
      const double h = level(k);
      const double f1 = eval(i, h, i, 0.0), fm1 = eval(i, -h, i, 0.0);
      const double f2 = eval(i, 2.0 * h, i, 0.0), fm2 = eval(i, -2.0 * h, i, 0.0);
      const double a1 = std::abs(f1) + std::abs(fm1) + 2.0 * offset_, a2 = std::abs(f2) + std::abs(fm2) + 2.0 * offset_;
      // (4 D(h) - D(2h)) / 3 written out: (8 (f1 - f-1) - (f2 - f-2)) / 12h, and for the second
      // derivative (16 (f1 + f-1) - 30 f0 - (f2 + f-2)) / 12h^2.
      d1[k] = (8.0 * (f1 - fm1) - (f2 - fm2)) / (12.0 * h);
      r1[k] = p_ * (8.0 * a1 + a2) / (12.0 * h);
      d2[k] = (16.0 * (f1 + fm1) - 30.0 * f0_ - (f2 + fm2)) / (12.0 * h * h);
      r2[k] = p_ * (16.0 * a1 + 30.0 * a0 + a2) / (12.0 * h * h);
    }
    first = keep_best(d1, r1, levels_);
    second = keep_best(d2, r2, levels_);
  }

  /// d2 f / d v_i d v_j (i != j) from f(+-h e_i +-h e_j) and f(+-2h e_i +-2h e_j) at every level.
  NumericEntry mixed(Eigen::Index i, Eigen::Index j) const {
    double d[kMaxLevels], r[kMaxLevels];
    for (int k = 0; k < levels_; ++k) {
      double sum[2], mag[2];
      for (int m = 0; m < 2; ++m) {
        const double s = (m + 1) * level(k);
        const double pp = eval(i, s, j, s), pm = eval(i, s, j, -s), mp = eval(i, -s, j, s), mm = eval(i, -s, j, -s);
        sum[m] = (pp - pm - mp + mm) / (4.0 * s * s);
        mag[m] = (std::abs(pp) + std::abs(pm) + std::abs(mp) + std::abs(mm) + 4.0 * offset_) / (4.0 * s * s);
      }
      d[k] = (4.0 * sum[0] - sum[1]) / 3.0;
      r[k] = p_ * (4.0 * mag[0] + mag[1]) / 3.0;
    }
    return keep_best(d, r, levels_);
  }

 private:
  double level(int k) const { return std::ldexp(step_, -2 * k); }

  double eval(Eigen::Index i, double a, Eigen::Index j, double b) const {
    Eigen::VectorXd v = Eigen::VectorXd::Zero(n_);
    v(i) += a;
    v(j) += b;
    return static_cast<double>(f_(v));
  }

  const F& f_;
  Eigen::Index n_;
  double step_;
  int levels_;
  double p_, offset_;
  double f0_;
};

/// Largest magnitudes of each row and column over two same-sized matrices.
template <class A, class B>
void row_col_max(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b, Eigen::VectorXd& rows, Eigen::VectorXd& cols) {
  rows = a.cwiseAbs().rowwise().maxCoeff().cwiseMax(b.cwiseAbs().rowwise().maxCoeff());
  cols = a.cwiseAbs().colwise().maxCoeff().cwiseMax(b.cwiseAbs().colwise().maxCoeff()).transpose();
}

/// Matrix entries on the unit-free scale sqrt(r_i c_j).
template <class A, class B, class R>
void compare_matrix(Comparison& cmp, const char* what, const Eigen::MatrixBase<A>& analytic, const Eigen::MatrixBase<B>& numeric,
                    const Eigen::MatrixBase<R>& rounding, const Eigen::MatrixBase<R>& spread, bool symmetric_upper_only = false) {
  Eigen::VectorXd rows, cols;
  row_col_max(analytic, numeric, rows, cols);
  for (Eigen::Index i = 0; i < analytic.rows(); ++i)
    for (Eigen::Index j = symmetric_upper_only ? i : 0; j < analytic.cols(); ++j)
      cmp.compare(index_label(what, i, j), analytic(i, j), numeric(i, j), std::sqrt(rows(i) * cols(j)), rounding(i, j),
                  spread(i, j));
}

/// Numeric gradient, H_yy and (n_x > 0) H_yx of cost(v), v = (dy (6), dx (n_x)), against `lin`.
/// Returns the gradient entries' scales (for comparisons of other linearizations' gradients).
template <class Cost>
Vector6d compare_linearization(Comparison& cmp, const Cost& cost, Eigen::Index n_x, const Linearization& lin,
                               const NumericDiffOptions& o) {
  const NumericDiff<Cost> nd(cost, 6 + n_x, o.step, o.levels, o.function_precision);
  Vector6d g, g_round, g_spread;
  Matrix6d H, H_round, H_spread;
  Eigen::MatrixXd X(6, n_x), X_round(6, n_x), X_spread(6, n_x);
  for (Eigen::Index i = 0; i < 6; ++i) {
    NumericEntry first, second;
    nd.axis(i, first, second);
    g(i) = first.value;
    g_round(i) = first.rounding;
    g_spread(i) = first.spread;
    H(i, i) = second.value;
    H_round(i, i) = second.rounding;
    H_spread(i, i) = second.spread;
    for (Eigen::Index j = i + 1; j < 6; ++j) {
      const NumericEntry e = nd.mixed(i, j);
      H(i, j) = H(j, i) = e.value;
      H_round(i, j) = H_round(j, i) = e.rounding;
      H_spread(i, j) = H_spread(j, i) = e.spread;
    }
    for (Eigen::Index j = 0; j < n_x; ++j) {
      const NumericEntry e = nd.mixed(i, 6 + j);
      X(i, j) = e.value;
      X_round(i, j) = e.rounding;
      X_spread(i, j) = e.spread;
    }
  }
  // Gradient scale: the change the largest step makes in g_i, over every coordinate.
  Vector6d g_scale;
  for (Eigen::Index i = 0; i < 6; ++i) {
    double row = std::max(H.row(i).cwiseAbs().maxCoeff(), lin.H_yy.row(i).cwiseAbs().maxCoeff());
    if (n_x > 0) row = std::max({row, X.row(i).cwiseAbs().maxCoeff(), lin.H_yx.row(i).cwiseAbs().maxCoeff()});
    g_scale(i) = std::max({std::abs(lin.gradient(i)), std::abs(g(i)), o.step * row});
    cmp.compare(index_label("gradient", i), lin.gradient(i), g(i), g_scale(i), g_round(i), g_spread(i));
  }
  compare_matrix(cmp, "H_yy", lin.H_yy, H, H_round, H_spread, true);
  if (n_x > 0) compare_matrix(cmp, "H_yx", lin.H_yx, X, X_round, X_spread);
  return g_scale;
}

/// The gradient (and H_yx) of the Gauss-Newton kinds must be the exact ones: the refiner steps on
/// the model but tests convergence with this gradient, and the IFT takes H_yx from any kind.
template <class Objective>
void compare_model_kinds(Comparison& cmp, const Objective& objective, const Pose<double>& pose, const Linearization& exact,
                         const Vector6d& g_scale, const NumericDiffOptions& o) {
  if constexpr (has_gauss_newton_v<Objective>) {
    for (HessianKind kind : {HessianKind::GaussNewton, HessianKind::RobustGaussNewton}) {
      Linearization lin;
      lin.with_H_yx = exact.with_H_yx;
      const std::string tag = std::string("[") + to_string(kind) + "]";
      if (!objective.linearize(pose, kind, lin)) {
        cmp.fail("the " + std::string(to_string(kind)) + " linearization failed: " + to_string(lin.status));
        continue;
      }
      cmp.compare("cost" + tag, lin.cost, exact.cost, std::abs(exact.cost), o.function_precision * std::abs(exact.cost));
      for (Eigen::Index i = 0; i < 6; ++i)
        cmp.compare(index_label(("gradient" + tag).c_str(), i), lin.gradient(i), exact.gradient(i), g_scale(i), 0.0);
      if (exact.with_H_yx) {
        const Eigen::MatrixXd zero = Eigen::MatrixXd::Zero(6, exact.H_yx.cols());
        compare_matrix(cmp, ("H_yx" + tag).c_str(), lin.H_yx, exact.H_yx, zero, zero);
      }
    }
  } else {
    (void)cmp, (void)objective, (void)pose, (void)exact, (void)g_scale, (void)o;
  }
}

template <class = void>
void require_pose(const Pose<double>& pose, const char* who) {
  if (!is_rotation(pose.R) || !all_finite(pose.t))
    conformal_pose::detail::throw_invalid(std::string(who) + ": pose.R is not a rotation or pose.t is not finite; max |R^T R - I|",
                                          orthonormality_error(pose.R));
}

inline const char* pose_row_name(Eigen::Index i) {
  static const char* const names[6] = {"delta_x", "delta_y", "delta_z", "t_x", "t_y", "t_z"};
  return names[i];
}

}  // namespace detail

/// Loss: d1 and d2 against numeric derivatives of operator()(double) at each s (steps times
/// max(1, s)). Points within twice the finest step of a declared kink (Huber: delta^2), or of 0
/// (the domain's end), are skipped and counted in `skipped`. There every stencil crosses the
/// kink: the numeric d2 blends both sides and d1 errs at O(h), whichever side's value the code
/// returns at the kink itself. A loss with the packet form evaluate4 (objective/losses.hpp) must
/// also give exactly the scalar functions' numbers at every s. Throws invalid_argument for a
/// negative or non-finite s or a non-finite kink.
/// @tparam Loss a loss (objective/losses.hpp contract, checked at compile time).
/// @param loss the loss rho(s), with d1 = rho'(s) and d2 = rho''(s), s = r^T W r.
/// @param s_values points to check, s >= 0 and finite (unitless, a squared whitened residual norm).
/// @param kinks values of s where rho is only C^1 (Huber: delta^2); points near them are skipped.
/// @param options steps and tolerances.
/// @return the comparison: ok, the worst entry, and a message naming the failing entries.
/// @throws conformal_pose::invalid_argument as above, or for options.levels outside [2, 12] or a
///   step that is not positive and finite.
template <class Loss>
CheckResult check_loss(const Loss& loss, const std::vector<double>& s_values, const std::vector<double>& kinks = {},
                       const NumericDiffOptions& options = {}) {
  CONFORMAL_POSE_CHECK_LOSS(Loss);
  detail::Comparison cmp("check_loss", options.relative_tolerance, options.absolute_tolerance);
  for (double k : kinks)
    if (!std::isfinite(k)) conformal_pose::detail::throw_invalid("check_loss: a kink is not finite", k);
  for (double s : s_values) {
    if (!(s >= 0.0) || !std::isfinite(s)) conformal_pose::detail::throw_invalid("check_loss: s must be finite and >= 0", s);
    const double h = options.step * std::max(1.0, s), h_min = options.finest_step() * std::max(1.0, s);
    if (s <= 2.0 * h_min) {
      cmp.skip("s=" + detail::fmt(s) + " within 2 finest steps of 0");
      continue;
    }
    bool near = false;
    for (double k : kinks)
      if (std::abs(s - k) <= 2.0 * h_min) {
        cmp.skip("s=" + detail::fmt(s) + " within 2 finest steps of the kink " + detail::fmt(k));
        near = true;
        break;
      }
    if (near) continue;
    auto rho = [&](const Eigen::VectorXd& v) { return static_cast<double>(loss(s + v(0))); };
    const detail::NumericDiff<decltype(rho)> nd(rho, 1, h, options.levels, options.function_precision);
    detail::NumericEntry first, second;
    nd.axis(0, first, second);
    const double d1 = static_cast<double>(loss.d1(s)), d2 = static_cast<double>(loss.d2(s));
    const std::string at = "(s=" + detail::fmt(s) + ")";
    const double d1_scale = std::max({std::abs(d1), std::abs(first.value), h * std::max(std::abs(d2), std::abs(second.value))});
    cmp.compare("d1" + at, d1, first.value, d1_scale, first.rounding, first.spread);
    cmp.compare("d2" + at, d2, second.value, std::max(std::abs(d2), std::abs(second.value)), second.rounding, second.spread);
  }
  if constexpr (has_evaluate4_v<Loss>) {
    // The packet form must give the scalar functions' numbers to the bit: the pinhole kernel runs
    // packets and the scalar remainder (N mod 4) side by side.
    for (std::size_t i = 0; i < s_values.size(); i += 4) {
      Eigen::Array4d s4, rho, d1, d2;
      for (int l = 0; l < 4; ++l) s4(l) = s_values[std::min(i + static_cast<std::size_t>(l), s_values.size() - 1)];
      loss.evaluate4(s4, rho, d1, d2);
      for (int l = 0; l < 4; ++l) {
        const double s = s4(l);
        if (!(rho(l) == static_cast<double>(loss(s)) && d1(l) == static_cast<double>(loss.d1(s)) &&
              d2(l) == static_cast<double>(loss.d2(s))))
          cmp.fail("evaluate4 differs from the scalar functions at s=" + detail::fmt(s) + ": rho " + detail::fmt(rho(l)) +
                   " vs " + detail::fmt(static_cast<double>(loss(s))) + ", d1 " + detail::fmt(d1(l)) + " vs " +
                   detail::fmt(static_cast<double>(loss.d1(s))) + ", d2 " + detail::fmt(d2(l)) + " vs " +
                   detail::fmt(static_cast<double>(loss.d2(s))));
      }
    }
  }
  cmp.hint("d1 and d2 must be the first and second derivatives of operator()(s) in s = r^T W r (not in the norm sqrt(s)); declare every kink in `kinks`; evaluate4, if the loss has it, must equal the scalar functions lane by lane");
  return cmp.result();
}

/// One objective term (objective/reprojection_term.hpp contract): the value, gradient, H_yy and
/// H_yx (6x2) that TermObjectiveView linearizes (nested autodiff; what the refiner and the IFT
/// use) against numeric derivatives, the second ones straight from the function (second and
/// mixed differences), of the term in plain double at
/// tangent_retract(pose, dy) and x + dx. Works for any term, one that calls a camera functor included.
/// Throws invalid_argument unless pose is a rotation with finite t and x is finite.
/// @tparam Term an objective term (checked at compile time).
/// @param term the term: term(R, t, x) is its cost at pose (R, t) for keypoint x.
/// @param pose linearization point (R rotation, t in m); away from a minimum is best (file comment).
/// @param x the keypoint the term observes, px.
/// @param options steps and tolerances.
/// @return the comparison: ok, the worst entry, and a message naming the failing entries.
/// @throws conformal_pose::invalid_argument as above, or for bad options.levels / options.step.
template <class Term>
CheckResult check_term(const Term& term, const Pose<double>& pose, const Eigen::Vector2d& x, const NumericDiffOptions& options = {}) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, double);
  detail::require_pose(pose, "check_term");
  if (!all_finite(x)) conformal_pose::detail::throw_invalid("check_term: the keypoint x is not finite");
  detail::Comparison cmp("check_term", options.relative_tolerance, options.absolute_tolerance);
  cmp.hint(
      "a term that branches on its scalar type or freezes an intermediate (a cast to double, .value(), a weight computed "
      "from the value) evaluates right in double but differentiates wrong; a residual within ~2h of a kink of the loss "
      "makes the numeric derivatives unreliable");
  Linearization lin;
  lin.with_H_yx = true;
  const TermObjectiveView<Term> view{&term, &x, 1};
  if (!view.linearize(pose, HessianKind::Exact, lin)) {
    cmp.fail(std::string("the term's autodiff linearization is ") + to_string(lin.status) + " (cost " + detail::fmt(lin.cost) + ")");
    return cmp.result();
  }
  auto cost = [&](const Eigen::VectorXd& v) {
    const Pose<double> p = tangent_retract(pose, Vector6d(v.head<6>()));
    const Eigen::Vector2d xv = x + v.tail<2>();
    return static_cast<double>(term(p.R, p.t, xv));
  };
  const double value = cost(Eigen::VectorXd::Zero(8));
  cmp.compare("value", lin.cost, value, std::max(std::abs(lin.cost), std::abs(value)), options.function_precision * std::abs(value));
  detail::compare_linearization(cmp, cost, 2, lin, options);
  return cmp.result();
}

/// Any PoseObjective (objective/pose_objective.hpp): the gradient and exact H_yy of
/// linearize(pose, Exact) against numeric derivatives of the cost of
/// linearize() at tangent_retract(pose, dy). For objectives with Gauss-Newton models, the cost
/// and gradient of the GaussNewton and RobustGaussNewton linearizations must equal the exact ones.
/// H_yx needs the keypoints: check_objective_with_keypoints.
/// @tparam Objective a PoseObjective (checked at compile time).
/// @param objective the objective, keypoints already observed.
/// @param pose linearization point (R rotation, t in m).
/// @param options steps and tolerances.
/// @return the comparison: ok, the worst entry, and a message naming the failing entries.
/// @throws conformal_pose::invalid_argument unless pose.R is a rotation and pose.t finite, or for
///   bad options.levels / options.step. A failing linearize(pose, Exact) is a failed result, not a throw.
template <class Objective>
CheckResult check_objective(const Objective& objective, const Pose<double>& pose, const NumericDiffOptions& options = {}) {
  CONFORMAL_POSE_CHECK_POSE_OBJECTIVE(Objective);
  detail::require_pose(pose, "check_objective");
  detail::Comparison cmp("check_objective", options.relative_tolerance, options.absolute_tolerance);
  cmp.hint("for a closed-form objective, a loss whose d1 or d2 disagrees with its operator() shows here (check_loss); a residual within ~2h of a kink of the loss makes the numeric derivatives unreliable");
  Linearization lin;
  if (!objective.linearize(pose, HessianKind::Exact, lin)) {
    cmp.fail(std::string("linearize(pose, Exact) is ") + to_string(lin.status));
    return cmp.result();
  }
  if (lin.kind != HessianKind::Exact) {
    cmp.fail(std::string("linearize(pose, Exact) returned kind ") + to_string(lin.kind));
    return cmp.result();
  }
  Linearization probe;
  auto cost = [&](const Eigen::VectorXd& v) {
    return objective.linearize(tangent_retract(pose, Vector6d(v.head<6>())), HessianKind::Exact, probe)
               ? probe.cost
               : std::numeric_limits<double>::quiet_NaN();
  };
  const Vector6d g_scale = detail::compare_linearization(cmp, cost, 0, lin, options);
  detail::compare_model_kinds(cmp, objective, pose, lin, g_scale, options);
  return cmp.result();
}

/// check_objective plus H_yx (6 x 2N): `make_objective(keypoints)` returns the objective observing
/// those keypoints (the same weights every time), and H_yx is checked against mixed central
/// differences of its cost in (dy, dx). A column pair n is d2O/dy dx_n, exactly what the IFT uses.
/// @tparam MakeObjective callable const std::vector<Eigen::Vector2d>& -> PoseObjective.
/// @param make_objective builds the objective for given keypoints; called once per perturbation.
/// @param keypoints the unperturbed keypoints, px (N of them; the objective's size() must be N).
/// @param pose linearization point (R rotation, t in m).
/// @param options steps and tolerances.
/// @return the comparison: ok, the worst entry, and a message naming the failing entries.
/// @throws conformal_pose::invalid_argument unless pose.R is a rotation and pose.t finite, when
///   make_objective(keypoints).size() != N, or for bad options.levels / options.step.
template <class MakeObjective>
CheckResult check_objective_with_keypoints(const MakeObjective& make_objective, const std::vector<Eigen::Vector2d>& keypoints,
                                           const Pose<double>& pose, const NumericDiffOptions& options = {}) {
  using Objective = std::decay_t<decltype(make_objective(keypoints))>;
  CONFORMAL_POSE_CHECK_POSE_OBJECTIVE(Objective);
  detail::require_pose(pose, "check_objective_with_keypoints");
  detail::Comparison cmp("check_objective_with_keypoints", options.relative_tolerance, options.absolute_tolerance);
  cmp.hint("for a closed-form objective, a loss whose d1 or d2 disagrees with its operator() shows here (check_loss); a residual within ~2h of a kink of the loss makes the numeric derivatives unreliable");
  const Objective base = make_objective(keypoints);
  if (base.size() != keypoints.size())
    conformal_pose::detail::throw_invalid("check_objective_with_keypoints: make_objective(keypoints).size() differs from keypoints.size()",
                                          base.size());
  Linearization lin;
  lin.with_H_yx = true;
  if (!base.linearize(pose, HessianKind::Exact, lin)) {
    cmp.fail(std::string("linearize(pose, Exact) is ") + to_string(lin.status));
    return cmp.result();
  }
  if (lin.kind != HessianKind::Exact) {
    cmp.fail(std::string("linearize(pose, Exact) returned kind ") + to_string(lin.kind));
    return cmp.result();
  }
  const Eigen::Index n_x = static_cast<Eigen::Index>(2 * keypoints.size());
  std::vector<Eigen::Vector2d> moved = keypoints;
  Linearization probe;
  auto cost = [&](const Eigen::VectorXd& v) {
    const Pose<double> p = tangent_retract(pose, Vector6d(v.head<6>()));
    bool keypoints_moved = false;
    for (Eigen::Index j = 0; j < n_x; ++j) keypoints_moved = keypoints_moved || v(6 + j) != 0.0;
    if (!keypoints_moved)
      return base.linearize(p, HessianKind::Exact, probe) ? probe.cost : std::numeric_limits<double>::quiet_NaN();
    for (std::size_t n = 0; n < keypoints.size(); ++n)
      moved[n] = keypoints[n] + v.segment<2>(6 + 2 * static_cast<Eigen::Index>(n));
    const Objective o = make_objective(moved);
    return o.linearize(p, HessianKind::Exact, probe) ? probe.cost : std::numeric_limits<double>::quiet_NaN();
  };
  const Vector6d g_scale = detail::compare_linearization(cmp, cost, n_x, lin, options);
  detail::compare_model_kinds(cmp, base, pose, lin, g_scale, options);
  return cmp.result();
}

/// Rotation parameterization (rotation/parameterization.hpp contract) at R_hat:
/// - J_param_tangent(R_hat) (degrees per degree) against numeric derivatives of
///   error(Exp(delta) R_hat, R_hat) (degrees) in delta (radians, converted);
/// - error(R_hat, R_hat) = 0;
/// - center consistent with error: either absolute coordinates (d center(Exp(delta) R_hat) /
///   d delta equals the numeric d error / d delta, as for EulerZYX and AxisAngle: center + error is
///   where R sits) or a chart anchored at R_hat (center constant and 0, as for Tangent).
/// R_hat must be more than 100 finest steps (rad) from the singularity (singularity_margin_deg):
/// nearer, the Jacobian varies on the stencils' scale and the check reports that instead. Throws
/// invalid_argument unless R_hat is a rotation.
/// @tparam Param a rotation parameterization (checked at compile time).
/// @param R_hat rotation at which to check; orthonormal with det +1.
/// @param options steps and tolerances.
/// @return the comparison: ok, the worst entry, and a message naming the failing entries.
/// @throws conformal_pose::invalid_argument unless R_hat is a rotation, or for bad
///   options.levels / options.step. Too near the singularity is a failed result, not a throw.
template <class Param>
CheckResult check_parameterization(const Eigen::Matrix3d& R_hat, const NumericDiffOptions& options = {}) {
  CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(Param);
  if (!is_rotation(R_hat))
    conformal_pose::detail::throw_invalid("check_parameterization: R_hat is not a rotation; max |R^T R - I|", orthonormality_error(R_hat));
  detail::Comparison cmp(std::string("check_parameterization<") + Param::name + ">", options.relative_tolerance,
                         options.absolute_tolerance);
  const double deg = Constants<double>::deg_per_rad(), h = options.step;
  const double margin = Param::template singularity_margin_deg<double>(R_hat);
  const double min_margin = 100.0 * options.finest_step() * deg;
  if (!(margin > min_margin)) {
    cmp.fail("R_hat is " + detail::fmt(margin) + " deg from the parameterization's singularity (singularity_margin_deg); the check needs > " +
             detail::fmt(min_margin) + " deg (100 finest steps) to be meaningful");
    return cmp.result();
  }
  const Eigen::Matrix3d J = Param::template J_param_tangent<double>(R_hat);
  const Eigen::Vector3d center = Param::template center<double>(R_hat);
  if (!all_finite(center)) cmp.fail("center(R_hat) is not finite");
  // Rounding: an angle difference carries the absolute error of the angles it differences
  // (~eps * |coordinates|, +1 deg for charts centred at 0), not only of the difference itself.
  const double coordinate_size = center.cwiseAbs().maxCoeff() + 1.0;
  Eigen::Matrix3d J_numeric, J_round, J_spread, C_numeric, C_round, C_spread;
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(k);
    for (int component = 0; component < 3; ++component) {
      // error(Exp(d e_k) R_hat, R_hat)_component and wrap(center(Exp(d e_k) R_hat) - center(R_hat))_component.
      auto err = [&](const Eigen::VectorXd& v) {
        const Eigen::Matrix3d R = so3_exp(Eigen::Vector3d(v(0) * e)) * R_hat;
        return static_cast<double>(Param::template error<double>(R, R_hat)(component));
      };
      auto cen = [&](const Eigen::VectorXd& v) {
        const Eigen::Matrix3d R = so3_exp(Eigen::Vector3d(v(0) * e)) * R_hat;
        return static_cast<double>(wrap_degrees(Param::template center<double>(R)(component) - center(component)));
      };
      const detail::NumericDiff<decltype(err)> nd_e(err, 1, h, options.levels, options.function_precision, coordinate_size);
      const detail::NumericDiff<decltype(cen)> nd_c(cen, 1, h, options.levels, options.function_precision, coordinate_size);
      detail::NumericEntry first, second;
      nd_e.axis(0, first, second);
      // Per radian to per degree.
      J_numeric(component, k) = first.value / deg;
      J_round(component, k) = first.rounding / deg;
      J_spread(component, k) = first.spread / deg;
      nd_c.axis(0, first, second);
      C_numeric(component, k) = first.value / deg;
      C_round(component, k) = first.rounding / deg;
      C_spread(component, k) = first.spread / deg;
    }
  }
  detail::compare_matrix(cmp, "J_param_tangent", J, J_numeric, J_round, J_spread);
  // error(R_hat, R_hat) = 0 to relative_tolerance of what the largest step changes it by.
  const Eigen::Vector3d e0 = Param::template error<double>(R_hat, R_hat);
  for (int i = 0; i < 3; ++i)
    cmp.compare(detail::index_label("error(R_hat,R_hat)", i), e0(i), 0.0, h * deg * J_numeric.row(i).cwiseAbs().maxCoeff(), 0.0);
  // Absolute coordinates or an anchored chart; a mix of the two is inconsistent.
  const double J_size = J_numeric.cwiseAbs().maxCoeff();
  if (C_numeric.cwiseAbs().maxCoeff() <= 1e-3 * J_size) {
    for (int i = 0; i < 3; ++i)
      cmp.compare(detail::index_label("center(R_hat) of a chart anchored at R_hat", i), center(i), 0.0, h * deg * J_size, 0.0);
  } else {
    detail::compare_matrix(cmp, "d center/d delta vs d error/d delta", C_numeric, J_numeric, C_round, C_spread);
  }
  cmp.hint("J_param_tangent is d error(Exp(delta) R_hat, R_hat) / d delta with BOTH in degrees, for the LEFT perturbation R = Exp(delta) R_hat");
  return cmp.result();
}

/// Score (scores/nonconformity_scores.hpp contract): at q = score(prediction, x), the library's
/// calibrated region score_region<Score>(prediction, q) must have x on its boundary, i.e. contain
/// x at q (1 + margin) and not at q (1 - margin); the conformal guarantee holds only for the region
/// {score <= q} exactly. With probe_around, also for 24 points around the mean (ScoreCheckOptions).
/// max_rel_error is |extent - 1|, extent = the region's reach along the probe's direction over the
/// probe's distance (2 for a region twice too large). Throws invalid_argument for a non-finite x
/// or a margin outside (0, 0.5).
/// @tparam Score a nonconformity score (checked at compile time).
/// @param prediction the predicted Gaussian.
/// @param x a point with positive, finite score (not the mean), px; fails otherwise.
/// @param options margin and whether to probe around the mean.
/// @return the comparison: ok, the worst probe, and a message naming the failing ones.
/// @throws conformal_pose::invalid_argument as above, or when a region at a probe's q leaves the
///   floating-point range.
template <class Score>
CheckResult check_score(const KeypointGaussian<double>& prediction, const Eigen::Vector2d& x, const ScoreCheckOptions& options = {}) {
  CONFORMAL_POSE_CHECK_SCORE(Score);
  if (!all_finite(x)) conformal_pose::detail::throw_invalid("check_score: x is not finite");
  const double m = options.margin;
  if (!(m > 0.0 && m < 0.5)) conformal_pose::detail::throw_invalid("check_score: margin must be in (0, 0.5)", m);
  detail::Comparison cmp(std::string("check_score<") + Score::name + ">", m, 0.0);
  const Eigen::Vector2d c = prediction.mean(), d = x - c;
  struct Probe {
    std::string label;
    Eigen::Vector2d p;
  };
  std::vector<Probe> probes{{"x", x}};
  if (options.probe_around) {
    for (int k = 0; k < 8; ++k)
      for (double scale : {0.25, 1.0, 4.0}) {
        if (k == 0 && scale == 1.0) continue;
        const double a = k * Constants<double>::pi() / 4.0;
        const Eigen::Vector2d r(std::cos(a) * d(0) - std::sin(a) * d(1), std::sin(a) * d(0) + std::cos(a) * d(1));
        probes.push_back({"x - mean rotated " + std::to_string(45 * k) + " deg, scaled " + detail::fmt(scale), c + scale * r});
      }
  }
  for (const Probe& pr : probes) {
    const double q = static_cast<double>(Score::score(prediction, pr.p));
    if (!(q > 0.0) || !std::isfinite(q)) {
      if (&pr == &probes.front())
        cmp.fail("score(prediction, x) = " + detail::fmt(q) + ": x must have a positive, finite score (not the mean)");
      else
        cmp.skip(pr.label + " has score " + detail::fmt(q));
      continue;
    }
    const KeypointRegion<double> at = score_region<Score>(prediction, q);
    const bool in_above = score_region<Score>(prediction, q * (1.0 + m)).contains(pr.p);
    const bool in_below = score_region<Score>(prediction, q * (1.0 - m)).contains(pr.p);
    const double m2 = static_cast<double>(at.mahalanobis_squared(pr.p));
    const double extent = m2 > 0.0 ? 1.0 / std::sqrt(m2) : std::numeric_limits<double>::infinity();
    const double rel = std::abs(extent - 1.0);
    std::string why;
    if (!in_above)
      why = "the region at q (1 + " + detail::fmt(m) + ") does not contain it: smaller than {score <= q} here";
    else if (in_below)
      why = "the region at q (1 - " + detail::fmt(m) + ") contains it: larger than {score <= q} here";
    if (!why.empty()) why += " (score q = " + detail::fmt(q) + ", region extent / distance = " + detail::fmt(extent) + ")";
    cmp.record("contains(" + pr.label + ")", in_above && !in_below, std::abs(m2 - 1.0), rel, rel / m, extent, 1.0, why);
  }
  cmp.hint("region(prediction, q) (or radius) must be exactly {x : score(prediction, x) <= q}, for every q > 0");
  return cmp.result();
}

/// The estimator's J_pose_keypoints (6 x 2N: rows delta [rad] then t [m], columns u1, v1, u2, ..)
/// against central differences of the estimator itself: keypoint coordinate j of the prediction
/// means moved by +-h, re-solved from the unperturbed pose (passed as `initial`), the poses
/// differenced in the tangent chart (tangent_difference), divided by 2h. Entries are compared
/// relative to the largest entry of their row. Runs estimate(predictions, initial) first and again
/// at the end, so that the estimator holds that solution afterwards; its options are restored.
/// `Estimator` needs estimate(const KeypointPrediction<double>&, const Pose<double>*) returning a
/// solution with ok(), message, pose() and J_pose_keypoints(), and options().refine (PoseEstimator).
/// @tparam Estimator e.g. PoseEstimator; see above.
/// @param estimator the estimator; re-solved 4N + 2 times, left holding the unperturbed solution.
/// @param predictions the N keypoint predictions to perturb.
/// @param options perturbation step (px), tolerances and the tightened gradient tolerance.
/// @param initial initial pose for the unperturbed solves; nullptr: the estimator's initializer.
/// @return the comparison of all 6 x 2N entries; a failed solve is a failed result.
/// @throws conformal_pose::invalid_argument for a step that is not positive and finite; whatever
///   the estimator throws passes through (its options are restored first).
template <class Estimator>
CheckResult check_estimator_jacobian(Estimator& estimator, const KeypointPrediction<double>& predictions,
                                     const EstimatorCheckOptions& options = {}, const Pose<double>* initial = nullptr) {
  detail::Comparison cmp("check_estimator_jacobian", options.relative_tolerance, options.absolute_tolerance);
  cmp.hint(
      "J must come from the exact Hessian (EstimatorOptions::hessian = Exact); a residual whose whitened norm is within "
      "~step of a kink of the loss (Huber: delta) makes the solution only C^1 there; perturbed solves that stop early "
      "show as noise ~ tolerance / step (lower refine_gradient_tolerance)");
  if (!(options.step > 0.0) || !std::isfinite(options.step))
    conformal_pose::detail::throw_invalid("check_estimator_jacobian: step must be positive and finite", options.step);
  const std::size_t N = predictions.size();
  Pose<double> pose0;
  Matrix6Xd J;
  {
    const auto& s = estimator.estimate(predictions, initial);
    if (!s.ok()) {
      cmp.fail("the unperturbed estimate failed: " + s.message);
      return cmp.result();
    }
    pose0 = s.pose();
    J = s.J_pose_keypoints();
  }
  if (J.cols() != static_cast<Eigen::Index>(2 * N)) {
    cmp.fail("J_pose_keypoints has " + std::to_string(J.cols()) + " columns for " + std::to_string(N) + " keypoints");
    return cmp.result();
  }
  Matrix6Xd J_fd(6, static_cast<Eigen::Index>(2 * N));
  {
    // Restores the options even if a re-solve throws.
    struct RestoreOptions {
      Estimator& e;
      const std::decay_t<decltype(estimator.options())> saved;
      ~RestoreOptions() { e.options() = saved; }
    } restore{estimator, estimator.options()};
    if (options.refine_gradient_tolerance > 0.0)
      estimator.options().refine.gradient_tolerance =
          std::min(restore.saved.refine.gradient_tolerance, options.refine_gradient_tolerance);
    KeypointPrediction<double> moved = predictions;
    for (std::size_t n = 0; n < N; ++n)
      for (int c = 0; c < 2; ++c) {
        const Eigen::Index col = static_cast<Eigen::Index>(2 * n) + c;
        Eigen::Vector2d plus = predictions[n].mean(), minus = plus;
        plus(c) += options.step;
        minus(c) -= options.step;
        Vector6d y[2];
        bool solved = true;
        for (int side = 0; side < 2; ++side) {
          moved[n] = KeypointGaussian<double>(side == 0 ? plus : minus, predictions[n].cov());
          const auto& s = estimator.estimate(moved, &pose0);
          if (!s.ok()) {
            cmp.fail(std::string("the re-solve with ") + (c == 0 ? "u" : "v") + std::to_string(n) + (side == 0 ? " + h" : " - h") +
                     " failed: " + s.message);
            solved = false;
            break;
          }
          y[side] = tangent_difference(s.pose(), pose0);
        }
        moved[n] = predictions[n];
        // plus - minus is exact (Sterbenz), unlike 2h after rounding u + h.
        J_fd.col(col) = solved ? Vector6d((y[0] - y[1]) / (plus(c) - minus(c)))
                               : Vector6d::Constant(std::numeric_limits<double>::quiet_NaN());
      }
  }
  for (Eigen::Index i = 0; i < 6; ++i) {
    const double row = std::max(J.row(i).cwiseAbs().maxCoeff(), J_fd.row(i).cwiseAbs().maxCoeff());
    for (Eigen::Index j = 0; j < J.cols(); ++j)
      cmp.compare(detail::index_label("J_pose_keypoints", i, j) + " (" + detail::pose_row_name(i) + " / " + (j % 2 ? "v" : "u") +
                      std::to_string(j / 2) + ")",
                  J(i, j), J_fd(i, j), row, 0.0);
  }
  const auto& last = estimator.estimate(predictions, initial);
  if (!last.ok()) cmp.fail("the final unperturbed re-solve failed: " + last.message);
  return cmp.result();
}

}  // namespace testing
}  // namespace conformal_pose
