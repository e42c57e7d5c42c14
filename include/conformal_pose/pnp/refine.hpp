/// @file
/// Levenberg-Marquardt refinement of a pose on the PnP objective O(y; x) = sum_n O_n (docs/design.md 2.6).
///
/// Runs on any PoseObjective (objective/pose_objective.hpp): it sees only linearizations, so the
/// built-in pinhole term (closed form), a user's term (autodiff adapter) or a whole custom objective
/// all go through the same loop, and the last linearization at the returned pose is handed back
/// for the IFT (ift/ift.hpp), which then needs no second pass over the data.
///
/// Iterates in the tangent chart of the current pose (rotation/tangent_chart.hpp): solve
/// (H + lambda D) dy = -g, D = diag(H) (Marquardt scaling, so radians and metres need no
/// weighting), propose R <- Exp(delta) R, t <- t + dt, accept iff the EXACT objective decreases
/// (Nielsen's lambda update). g is always the exact gradient dO/dy, so the reported gradient_norm
/// is the one the IFT checks (ift/ift.hpp) at the returned pose.
/// - For objectives with Gauss-Newton models (has_gauss_newton, e.g. PinholeObjective, no heap
///   allocation): H is the robust Gauss-Newton (IRLS, HessianKind::RobustGaussNewton) model
///   sum_n G^T J_pi^T (2 rho' W + max(4 rho'', 0) w w^T) J_pi G  (w = W r; PSD: the negative
///   rho'' of Huber/Cauchy would make it indefinite, cf. Triggs et al. 2000, "Bundle adjustment,
///   a modern synthesis", sec. 4.3) while the cost still falls fast, then the exact Hessian once
///   a step lowers the cost by less than 1% (and back to IRLS for one step if an exact step
///   fails): Gauss-Newton alone converges only linearly on noisy data, and the gradient test below
///   asks for ~machine precision. Each model keeps its own damping (lambda, nu; Nielsen's rule): a
///   failed exact step, or a damped exact Hessian that is not positive definite (retried at once
///   with more damping), raises the exact model's lambda, and IRLS steps never lower it. (Exact
///   Newton from the start saves few steps from an EPnP start but lands zero-noise scenes less
///   deep below the tolerance.)
/// - Objectives without (e.g. TermObjective, the autodiff adapter): Newton-LM with the exact
///   gradient and Hessian throughout.
/// - Precision (RefineOptions::single_precision_steps): the first linearization, and the one after
///   each Gauss-Newton step taken where |g| > kSingleAbove * gradient_scale, may be made in single
///   precision (Linearization::allow_single_precision; PinholeObjective does it from 32 terms, in
///   less time than a double pass: docs of bench_kernel): the cost, and so every
///   accept/reject decision, stays double; the gradient and H_yy are good to ~1e-7 of the scale,
///   plenty for a step that only has to shrink a gradient 1e4 times larger. One whose gradient is
///   below kSingleUsable * scale (too close to the minimum for its rounding; or non-finite) is
///   redone in double at once, the gradient test never looks at one, and the linearization handed
///   back is always double. After that, every linearization whose step cannot yet reach the
///   gradient test (the step is taken from |g| > kMayBeLast sqrt(gradient_tolerance) scale, 1e-4 by
///   default) has a double gradient and a single-precision H_yy
///   (Linearization::allow_single_precision_hessian): a step from an exact gradient with H_yy
///   rounded to ~1e-7 shrinks the gradient as a double one does. Only the linearization that may
///   be the last is all double, so pose, J and regions are those of double-only refinement to
///   rounding (the same minimum, reached by other steps; test_pose_estimator).
/// Convergence: |g|_2 <= gradient_tolerance * sum_n (|dO_n/dy|_1 + |d2O_n/dy dx_n|_1 * 1 px)
/// (entrywise 1-norms):
/// the remaining gradient is what a keypoint shift of ~gradient_tolerance px would cause, next to
/// the per-term gradients that cancel in g. Rounding in r (~1e-13 px) sets the floor, so the
/// default 1e-10 is reachable for any weights and units, at zero residual too. Near the minimum
/// the cost change of a step drops below the cost's rounding (~1e-15 relative): a step is then
/// also accepted if it lowers |g| while raising the cost by at most 1e-12 relative. A step below
/// step_tolerance (1 + |t|) ends the iteration; Success only if the gradient test holds.
///
/// Read next: `ift/ift.hpp` (the pose Jacobian from the linearization this hands back),
/// `objective/pose_objective.hpp` (the PoseObjective contract the refiner runs on).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/spd_solve.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/term_objective.hpp"
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// Stopping rules and damping of the Levenberg-Marquardt refinement (see the file comment).
struct RefineOptions {
  int max_iterations = 50;  ///< LM steps tried (accepted or not)
  /// Relative gradient test, see the file header.
  double gradient_tolerance = 1e-10;
  /// Stop when |dy| <= step_tolerance * (1 + |t|).
  double step_tolerance = 1e-14;
  /// Initial Marquardt damping (relative to diag(H)).
  double initial_lambda = 1e-4;
  /// Let the objective linearize in single precision while the pose is far from the minimum
  /// (Linearization::allow_single_precision), and with a double gradient beside a single-precision
  /// H_yy until a step may reach the gradient test (allow_single_precision_hessian); see the file
  /// header. The returned pose and its linearization are double either way.
  bool single_precision_steps = true;
};

/// Fewest correspondences the refiner accepts: 2N >= 6 residuals for 6 unknowns.
constexpr std::size_t kRefineMinPoints = 3;

/// Output of refine_pose(): the refined pose, its cost and gradient, and the status. On failure
/// `pose` is the last accepted one, so it may still serve as a (poor) estimate.
/// @tparam Scalar double (the refiner's precision).
template <class Scalar>
struct RefineResult {
  PnpStatus status = PnpStatus::NotRun;  ///< Success only when the gradient test held.
  Pose<Scalar> pose;       ///< last accepted pose (the initial one if none was; identity if not run)
  int iterations = 0;      ///< LM steps tried
  Scalar cost = Scalar(0);           ///< O at `pose`
  Scalar gradient_norm = Scalar(0);  ///< |dO/dy|_2 at `pose`, chart y = (delta [rad], t [m])
  std::string message;     ///< empty on Success
  /// Back to the state of a refinement that did not run (status NotRun, identity pose, NaN cost).
  void reset() {
    status = PnpStatus::NotRun;
    pose = Pose<Scalar>{};
    iterations = 0;
    cost = gradient_norm = std::numeric_limits<Scalar>::quiet_NaN();
    message = "not run";
  }
  /// @return true when status == PnpStatus::Success.
  bool ok() const { return status == PnpStatus::Success; }
};

/// The refiner's two linearizations. After refine_pose(objective, initial, options, workspace),
/// `last` is the linearization at the returned pose (its kind says whether H_yy is exact, and
/// last.with_H_yx whether it holds H_yx). Set `with_H_yx` to have `last` hold H_yx whenever it is
/// exact (what the IFT needs). Of the LM's own linearizations only exact ones that may be the last
/// hold it (kMayBeLast; IRLS ones never do: they are not derivatives, and skipping the stores is
/// cheaper); should the last be one without, it is made again with H_yx. Setting last.with_H_yx
/// before a call asks for it for that call. Kept across
/// calls, a workspace makes repeated refinements allocation-free.
struct RefineWorkspace {
  /// Linearization at the returned pose (valid after a refine_pose call).
  Linearization last, scratch;  ///< scratch: the LM's trial linearization, unspecified between calls.
  bool with_H_yx = false;  ///< true: `last` holds H_yx whenever exact (set this when the IFT follows)
};

namespace detail {

template <class U = void>
void check_initial_rotation(const Deferred<U, Eigen::Matrix3d>& R) {
  if (!is_rotation(R)) throw_invalid("refine_pose: initial.R is not a rotation; max |R^T R - I|", orthonormality_error(R));
}

/// Relative size of a cost change treated as rounding (see levenberg_marquardt).
constexpr double kCostRounding = 1e-12;
/// Relative cost decrease below which the exact Hessian replaces the Gauss-Newton model.
constexpr double kSwitchToNewton = 1e-2;
/// Nielsen increases of the exact model's damping tried when its damped Hessian is indefinite.
constexpr int kMaxDampingRaises = 16;
/// Relative gradient |g| / gradient_scale above which the pose after a Gauss-Newton (IRLS) step
/// may be linearized in single precision: such steps shrink the gradient about 4x on noisy data,
/// so the next one is not the last. After an exact Newton step (quadratic: 3e-3 -> 4e-6 at
/// N = 1024) the next linearization has a double gradient at least.
constexpr double kSingleAbove = 3e-3;
/// Relative gradient below which a single-precision linearization is redone in double before
/// its step is taken: its rounding (~1e-7 of gradient_scale) would be ~1% of the gradient.
constexpr double kSingleUsable = 1e-5;
/// Near the minimum a Newton step squares the relative gradient |g| / gradient_scale times ~1, so a
/// step from above kMayBeLast * sqrt(gradient_tolerance) (1e-4 by default) lands near 1e-8, not at
/// the test's 1e-10: the exact linearization after it is made without H_yx (12 products and stores
/// per term), which could only be overwritten, and its H_yy in single
/// precision. A step that does pass the test from above costs one more exact pass at the end
/// (test_refine counts them).
constexpr double kMayBeLast = 10.0;

/// H + lambda D, D = diag(|H_kk|) floored at 1e-12 max_k |H_kk| (Marquardt scaling).
inline Matrix6d damped(const Matrix6d& H, double lambda) {
  Matrix6d A = H;
  const double dmax = std::max(H.diagonal().cwiseAbs().maxCoeff(), std::numeric_limits<double>::min());
  for (int k = 0; k < 6; ++k) A(k, k) += lambda * std::max(std::abs(H(k, k)), 1e-12 * dmax);
  return A;
}

/// The precision a linearization is asked for (Linearization::allow_single_precision, and
/// allow_single_precision_hessian for SingleHessian); objectives may decline either.
enum class StepPrecision { Double, SingleHessian, Single };

/// The kind a linearization is asked for: exact, or the PSD model.
inline HessianKind lm_kind(bool exact) { return exact ? HessianKind::Exact : HessianKind::RobustGaussNewton; }

template <class Objective>
RefineResult<double> levenberg_marquardt(const Objective& model, const Pose<double>& initial, const RefineOptions& opt,
                                         Linearization& cur, Linearization& probe) {
  // The two linearizations change roles by pointer on every accepted step; the last one is moved
  // into `cur` once at the end.
  Linearization* c = &cur;
  Linearization* pr = &probe;
  constexpr bool kHasGaussNewton = has_gauss_newton_v<Objective>;
  RefineResult<double> res;
  res.pose = initial;
  res.message.clear();
  // H_yx only where the IFT may use it: with Gauss-Newton models, in exact linearizations that may
  // be the last (`may_be_last`, see kMayBeLast; a single-precision one holds none: the objective
  // clears with_H_yx when it makes one). One that turns out last without it is redone after the loop.
  const bool want_H_yx = c->with_H_yx;
  // Either of the two may end as the last, whatever held H_yx in the previous call: both are sized
  // now, so a kept workspace allocates on its first call only (test_no_allocation).
  if (want_H_yx) {
    c->size_H_yx(model.size());
    pr->size_H_yx(model.size());
  }
  // `single`: single precision allowed (objectives may decline). A single-precision one that
  // overflowed, or whose gradient is too small for its rounding, is redone in double at once.
  const auto linearize = [&](const Pose<double>& pose, bool exact, StepPrecision precision, bool may_be_last,
                             Linearization& lin) {
    const bool with_H_yx = want_H_yx && (!kHasGaussNewton || (exact && may_be_last));
    lin.allow_single_precision = precision == StepPrecision::Single;
    lin.allow_single_precision_hessian = precision == StepPrecision::SingleHessian;
    lin.with_H_yx = with_H_yx;
    bool ok = model.linearize(pose, lm_kind(exact), lin);
    const bool reduced = lin.single_precision || lin.single_precision_hessian;
    if (reduced && (ok ? lin.single_precision && !(lin.gradient.norm() > kSingleUsable * lin.gradient_scale)
                       : lin.status == LinearizationStatus::NonFinite)) {
      lin.allow_single_precision = lin.allow_single_precision_hessian = false;
      lin.with_H_yx = with_H_yx;  // the objective cleared it
      ok = model.linearize(pose, lm_kind(exact), lin);
    }
    return ok;
  };
  // The precision `e` was made in, for a re-linearization at its pose.
  const auto precision_of = [](const Linearization& e) {
    return e.single_precision ? StepPrecision::Single
                              : e.single_precision_hessian ? StepPrecision::SingleHessian : StepPrecision::Double;
  };
  // Whether the pose after a step from `e` is still far enough from the minimum for single precision.
  const auto far = [&opt](const Linearization& e) {
    return opt.single_precision_steps && !e.exact() && e.gradient.norm() > kSingleAbove * e.gradient_scale;
  };
  // Whether the pose after a step from `e` (or `e`'s own pose, re-linearized) may pass the gradient test.
  const double last_below = kMayBeLast * std::sqrt(opt.gradient_tolerance);
  const auto may_be_last = [last_below](const Linearization& e) {
    return !(e.gradient.norm() > last_below * e.gradient_scale);
  };
  // Gauss-Newton (IRLS) model while far from the minimum, where it is robust; damped exact
  // Newton once the cost has settled (relative decrease below kSwitchToNewton), because the
  // tight gradient test needs its quadratic convergence when the residuals are not zero.
  bool use_exact = !kHasGaussNewton;
  if (!linearize(initial, use_exact, opt.single_precision_steps ? StepPrecision::Single : StepPrecision::Double, false,
                 *c)) {
    if (c->status == LinearizationStatus::PointBehindCamera) {
      res.status = PnpStatus::PointBehindCamera;
      res.message = "point " + to_string(c->bad_index) + " is behind the camera at the initial pose (depth " +
                    to_string(c->bad_depth) + ")";
    } else {
      res.status = PnpStatus::NonFiniteInput;
      res.message = "objective or its derivatives not finite at the initial pose (a point at depth ~0, or extreme scale)";
    }
    res.cost = std::numeric_limits<double>::quiet_NaN();
    res.gradient_norm = std::numeric_limits<double>::quiet_NaN();
    return res;
  }
  // Finite by construction (linearize refuses otherwise); the isfinite keeps inf <= inf out.
  auto converged = [&opt](const Linearization& e) {
    const double gn = e.gradient.norm();
    return !e.single_precision && !e.single_precision_hessian && std::isfinite(gn) &&
           gn <= opt.gradient_tolerance * e.gradient_scale;
  };
  // Marquardt damping with Nielsen's update, one state per Hessian model: a step of one model says
  // nothing about the damping the other needs. Far from the minimum the IRLS model is too stiff
  // (its steps gain ~2x their prediction: for Huber it majorizes the cost) and the exact Hessian
  // too soft or indefinite (a Huber term in the linear zone has no radial curvature). With one
  // lambda, every IRLS step taken after an exact failure divided by 3 the damping that failure
  // had raised (or, for an indefinite exact Hessian, had not even raised), so the damped exact
  // Hessian never became positive definite or stopped overshooting, and LM crawled on undamped
  // IRLS steps. The exact model's state starts as a copy of the IRLS one at its first use.
  struct Damping {
    double lambda, nu;
    void fail() {  // Nielsen: lambda *= nu, nu *= 2
      lambda *= nu;
      nu *= 2.0;
    }
  };
  Damping irls_damping{opt.initial_lambda, 2.0}, exact_damping{opt.initial_lambda, 2.0};
  bool exact_damping_started = !kHasGaussNewton;
  bool stalled = false;
  int it = 0;
  while (!converged(*c) && it < opt.max_iterations) {
    ++it;
    if (c->exact() && !exact_damping_started) {
      exact_damping = irls_damping;
      exact_damping_started = true;
    }
    Damping* damping = c->exact() ? &exact_damping : &irls_damping;
    // (H + lambda D) step = g by an LDL^T in fixed loops (core/spd_solve.hpp); dy = -step.
    Vector6d step;
    const auto solve = [&] { return solve_spd<double, 6>(damped(c->H_yy, damping->lambda), c->gradient, step); };
    bool pd = solve();
    if (!pd && c->exact() && kHasGaussNewton) {
      // The damped exact Hessian is indefinite (negative curvature far from the minimum): raise
      // its damping until it is positive definite (a 6x6 factorization per try, no linearization) ...
      for (int k = 0; k < kMaxDampingRaises && !pd; ++k) {
        damping->fail();
        pd = solve();
      }
      if (!pd) {
        // ... or, should that not happen, fall back to the PSD model at this point.
        linearize(res.pose, false, precision_of(*c), false, *c);
        damping = &irls_damping;
        pd = solve();
      }
    }
    if (!pd) {
      damping->fail();
      continue;
    }
    const Vector6d dy = -step;
    if (!all_finite(dy)) break;
    if (dy.norm() <= opt.step_tolerance * (1.0 + res.pose.t.norm())) {
      stalled = true;
      break;
    }
    const Pose<double> candidate{so3_exp(Eigen::Vector3d(dy.head<3>())) * res.pose.R, res.pose.t + dy.tail<3>()};
    // One pass per step: the candidate is linearized right away (steps are rarely rejected from
    // a good start), with the Hessian kind the predicted decrease says the next step will use.
    const double predicted = -(c->gradient.dot(dy) + 0.5 * dy.dot(c->H_yy * dy));
    const bool guess_exact = use_exact || !(predicted > kSwitchToNewton * c->cost);
    // Far from the minimum in single precision; then, while the step cannot reach the gradient
    // test, with a double gradient and a single-precision H_yy; the one that may be last in double.
    const bool last_candidate = may_be_last(*c);
    const StepPrecision precision = far(*c) ? StepPrecision::Single
                                    : opt.single_precision_steps && !last_candidate ? StepPrecision::SingleHessian
                                                                                    : StepPrecision::Double;
    const bool valid = linearize(candidate, guess_exact, precision, last_candidate, *pr);
    bool accept = valid && pr->cost < c->cost;
    if (valid && !accept && pr->cost <= c->cost + kCostRounding * std::abs(c->cost)) {
      // Near the minimum the predicted decrease falls below the rounding of the cost (about
      // 1e-15 relative): accept a step that lowers the gradient without raising the cost beyond
      // rounding, or the tight gradient test could never be reached.
      accept = pr->gradient.norm() < c->gradient.norm();
    }
    if (accept) {
      const double gain = predicted > 0.0 ? (c->cost - pr->cost) / predicted : 0.0;
      const double f = 2.0 * gain - 1.0;
      damping->lambda = std::max(damping->lambda * std::max(1.0 / 3.0, 1.0 - f * f * f), 1e-15);
      damping->nu = 2.0;
      const bool next_exact = use_exact || !(c->cost - pr->cost > kSwitchToNewton * c->cost);
      res.pose = candidate;
      std::swap(c, pr);  // the evaluation and its H_yx storage change roles (no copy, no allocation)
      if (next_exact != c->exact() && kHasGaussNewton) {
        const bool last = may_be_last(*c);
        linearize(res.pose, next_exact, last ? StepPrecision::Double : precision_of(*c), last, *c);
      }
      use_exact = next_exact;
    } else {
      damping->fail();
      if (kHasGaussNewton && use_exact) {
        use_exact = false;
        linearize(res.pose, false, precision_of(*c), false, *c);
      }
    }
  }
  if (c != &cur) std::swap(cur, probe);
  c = &cur;
  // Stopped on a (partly) single-precision linearization (max_iterations, a stalled or non-finite
  // step): the one handed back is double. An exact one made without the H_yx asked for (it was
  // not expected to be the last) is made again with it: the same numbers, to the bit, plus H_yx.
  if (c->single_precision || c->single_precision_hessian || (want_H_yx && c->exact() && !c->with_H_yx))
    linearize(res.pose, c->exact(), StepPrecision::Double, true, *c);
  cur.allow_single_precision = probe.allow_single_precision = false;
  cur.allow_single_precision_hessian = probe.allow_single_precision_hessian = false;
  res.iterations = it;
  res.cost = c->cost;
  res.gradient_norm = c->gradient.norm();
  if (!c->ok() || !std::isfinite(c->cost) || !std::isfinite(res.gradient_norm) || !all_finite(c->H_yy)) {
    // A re-linearization at an accepted pose (model switch) overflowed: no usable result.
    res.status = PnpStatus::NonFiniteInput;
    res.message = "objective, gradient or Hessian not finite at the current pose after " + to_string(it) +
                  " iterations (extreme input scale)";
    res.cost = std::numeric_limits<double>::quiet_NaN();
    res.gradient_norm = std::numeric_limits<double>::quiet_NaN();
    return res;
  }
  if (converged(*c)) {
    res.status = PnpStatus::Success;
  } else {
    res.status = PnpStatus::NoConvergence;
    res.message = std::string(stalled ? "step below step_tolerance" : "max_iterations reached") +
                  " with gradient norm " + to_string(res.gradient_norm) + " above " +
                  to_string(opt.gradient_tolerance * c->gradient_scale) + " after " + to_string(it) +
                  " iterations";
  }
  return res;
}

inline bool refine_precheck(const Pose<double>& initial, std::size_t n, RefineResult<double>& res) {
  res.pose = initial;
  res.iterations = 0;
  res.cost = std::numeric_limits<double>::quiet_NaN();
  res.gradient_norm = std::numeric_limits<double>::quiet_NaN();
  if (!all_finite(initial.R) || !all_finite(initial.t)) {
    res.status = PnpStatus::NonFiniteInput;
    res.message = "non-finite initial pose";
    return false;
  }
  if (n < kRefineMinPoints) {
    res.status = PnpStatus::TooFewPoints;
    res.message = "refinement needs at least 3 correspondences, got " + to_string(n);
    return false;
  }
  check_initial_rotation(initial.R);
  return true;
}

inline bool refine_keypoints_finite(const Eigen::Vector2d* keypoints, std::size_t n, RefineResult<double>& res) {
  for (std::size_t i = 0; i < n; ++i) {
    if (!all_finite(keypoints[i])) {
      res.status = PnpStatus::NonFiniteInput;
      res.message = "non-finite keypoint " + to_string(i);
      return false;
    }
  }
  return true;
}

template <class Loss>
bool pinhole_terms_finite(const PinholeReprojectionTerm<Loss>* terms, std::size_t n, RefineResult<double>& res) {
  for (std::size_t i = 0; i < n; ++i) {
    if (!all_finite(terms[i].z) || !all_finite(terms[i].W)) {
      res.status = PnpStatus::NonFiniteInput;
      res.message = "non-finite object point or weight in term " + to_string(i);
      return false;
    }
  }
  return true;
}

}  // namespace detail

/// LM refinement of `initial` on any PoseObjective; `workspace.last` ends as the linearization at the
/// returned pose. Throws invalid_argument if initial.R is not a rotation.
/// @tparam Objective a PoseObjective (is_pose_objective), observed (keypoints set) beforehand.
/// @param objective the objective O(y; x) at the current keypoints; fewer than kRefineMinPoints
///   terms give TooFewPoints.
/// @param initial start pose; non-finite gives NonFiniteInput, a non-rotation R throws (checked
///   once n >= kRefineMinPoints).
/// @param options stopping rules and damping.
/// @param workspace linearization storage, reusable across calls (allocation-free then); on
///   return `workspace.last` is the linearization at the returned pose.
/// @return the refined pose with status Success, NoConvergence (the message says why), TooFewPoints, NonFiniteInput, or
///   PointBehindCamera (at the initial pose).
template <class Objective, class = std::enable_if_t<is_pose_objective<Objective>::value>>
RefineResult<double> refine_pose(const Objective& objective, const Pose<double>& initial, const RefineOptions& options,
                                 RefineWorkspace& workspace) {
  RefineResult<double> res;
  workspace.last.status = LinearizationStatus::NotRun;
  workspace.last.with_H_yx = workspace.last.with_H_yx || workspace.with_H_yx;  // the request, read by the LM
  if (!detail::refine_precheck(initial, objective.size(), res)) return res;
  return detail::levenberg_marquardt(objective, initial, options, workspace.last, workspace.scratch);
}

/// LM refinement on any PoseObjective with a temporary workspace (allocates; keep a
/// RefineWorkspace and use the overload above in a loop).
/// @param objective the objective at the current keypoints (>= kRefineMinPoints terms).
/// @param initial start pose; non-finite gives NonFiniteInput, a non-rotation R throws
///   invalid_argument (checked once n >= kRefineMinPoints).
/// @param options stopping rules and damping.
/// @return the refined pose with status Success, NoConvergence (the message says why), TooFewPoints, NonFiniteInput, or
///   PointBehindCamera (at the initial pose).
template <class Objective, class = std::enable_if_t<is_pose_objective<Objective>::value>>
RefineResult<double> refine_pose(const Objective& objective, const Pose<double>& initial, const RefineOptions& options = {}) {
  RefineWorkspace workspace;
  return refine_pose(objective, initial, options, workspace);
}

/// The built-in pinhole terms on arrays (`terms[i]` pairs with `keypoints[i]`), closed form.
/// @param terms n pinhole reprojection terms (object point, weight, camera, loss); a non-finite
///   point or weight gives NonFiniteInput.
/// @param keypoints n observed keypoints, px; non-finite gives NonFiniteInput.
/// @param n number of correspondences; fewer than kRefineMinPoints gives TooFewPoints.
/// @param initial start pose; non-finite gives NonFiniteInput, a non-rotation R throws
///   invalid_argument (checked once n >= kRefineMinPoints).
/// @param options stopping rules and damping.
/// @return the refined pose with status Success, NoConvergence (the message says why), TooFewPoints, NonFiniteInput, or
///   PointBehindCamera (at the initial pose).
template <class Loss>
RefineResult<double> refine_pose(const PinholeReprojectionTerm<Loss>* terms, const Eigen::Vector2d* keypoints,
                                 std::size_t n, const Pose<double>& initial, const RefineOptions& options = {}) {
  RefineResult<double> res;
  if (!detail::refine_precheck(initial, n, res) || !detail::refine_keypoints_finite(keypoints, n, res) ||
      !detail::pinhole_terms_finite(terms, n, res))
    return res;
  return refine_pose(PinholeTermsView<Loss>{terms, keypoints, n}, initial, options);
}

/// The built-in pinhole terms on vectors; sizes must match (else invalid_argument).
/// @param terms pinhole reprojection terms, one per keypoint.
/// @param keypoints observed keypoints, px, same size as `terms`.
/// @param initial start pose; non-finite gives NonFiniteInput, a non-rotation R throws
///   invalid_argument (checked once n >= kRefineMinPoints).
/// @param options stopping rules and damping.
/// @return as the array overload.
template <class Loss>
RefineResult<double> refine_pose(const std::vector<PinholeReprojectionTerm<Loss>>& terms,
                                 const std::vector<Eigen::Vector2d>& keypoints, const Pose<double>& initial,
                                 const RefineOptions& options = {}) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("refine_pose: terms and keypoints differ in size; keypoints.size()", keypoints.size());
  return refine_pose(terms.data(), keypoints.data(), terms.size(), initial, options);
}

/// Any objective-term type (objective/reprojection_term.hpp) through the autodiff adapter
/// (TermObjectiveView): Newton-LM with the exact Hessian. No depth check (the term knows its
/// camera, the refiner does not).
/// @tparam Term an objective-term type (checked by CONFORMAL_POSE_CHECK_OBJECTIVE_TERM).
/// @param terms n terms.
/// @param keypoints n observed keypoints, px; non-finite gives NonFiniteInput.
/// @param n number of correspondences; fewer than kRefineMinPoints gives TooFewPoints.
/// @param initial start pose; non-finite gives NonFiniteInput, a non-rotation R throws
///   invalid_argument (checked once n >= kRefineMinPoints).
/// @param options stopping rules and damping.
/// @return the refined pose with status Success, NoConvergence, TooFewPoints or NonFiniteInput.
template <class Term>
RefineResult<double> refine_pose_generic(const Term* terms, const Eigen::Vector2d* keypoints, std::size_t n,
                                         const Pose<double>& initial, const RefineOptions& options = {}) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, double);
  RefineResult<double> res;
  if (!detail::refine_precheck(initial, n, res) || !detail::refine_keypoints_finite(keypoints, n, res)) return res;
  return refine_pose(TermObjectiveView<Term>{terms, keypoints, n}, initial, options);
}

/// Any objective-term type on vectors; sizes must match (else invalid_argument).
/// @param terms terms, one per keypoint.
/// @param keypoints observed keypoints, px, same size as `terms`.
/// @param initial start pose; non-finite gives NonFiniteInput, a non-rotation R throws
///   invalid_argument (checked once n >= kRefineMinPoints).
/// @param options stopping rules and damping.
/// @return as the array overload.
template <class Term>
RefineResult<double> refine_pose_generic(const std::vector<Term>& terms, const std::vector<Eigen::Vector2d>& keypoints,
                                         const Pose<double>& initial, const RefineOptions& options = {}) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("refine_pose_generic: terms and keypoints differ in size; keypoints.size()",
                          keypoints.size());
  return refine_pose_generic(terms.data(), keypoints.data(), terms.size(), initial, options);
}

/// The compiled mode's refine_pose on the pinhole objective of one loss (core/common.hpp), defined
/// by src/pinhole_estimator.cpp with the estimator of that loss: `prefix` is `extern` for the
/// declarations a file linking conformal_pose::compiled sees, and empty for the definition.
#define CONFORMAL_POSE_REFINE_PINHOLE_INSTANCE(prefix, Loss)                                           \
  prefix template RefineResult<double> refine_pose<PinholeObjective<Loss>, void>(                      \
      const PinholeObjective<Loss>&, const Pose<double>&, const RefineOptions&, RefineWorkspace&);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH(CONFORMAL_POSE_REFINE_PINHOLE_INSTANCE, extern)
#endif

}  // namespace conformal_pose
