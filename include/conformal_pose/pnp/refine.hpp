/// @file
/// Levenberg-Marquardt refinement of a pose on the PnP objective O(y; x) = sum_n O_n (design.md 2.6).
///
/// Iterates in the left chart of the current pose (ift/local_chart.hpp): solve
/// (H + lambda D) dy = -g, D = diag(H) (Marquardt scaling, so radians and metres need no
/// weighting), propose R <- Exp(delta) R, t <- t + dt, accept iff the EXACT objective decreases
/// (Nielsen's lambda update). g is always the exact gradient dO/dy, so the reported gradient_norm
/// is the one the IFT checks (ift/ift.hpp) at the returned pose.
/// - refine_pose: built-in ReprojectionTerm<PinholeCamera<double>, Loss>, closed form
///   (ift/ift_fast.hpp), no heap allocation. H is the robust Gauss-Newton (IRLS) model
///   sum_n G^T J_pi^T (2 rho' W + max(4 rho'', 0) w w^T) J_pi G  (w = W r; PSD: the negative
///   rho'' of Huber/Cauchy would make it indefinite, cf. Triggs et al. 2000, "Bundle adjustment,
///   a modern synthesis", sec. 4.3) while the cost still falls fast, then the exact Hessian once
///   a step lowers the cost by less than 1% (and back to IRLS if the damped exact Hessian is not
///   positive definite or a step fails): Gauss-Newton alone converges only linearly on noisy
///   data, and the gradient test below asks for ~machine precision. (Exact Newton from the start
///   saves ~0.2 steps on average from an EPnP start but lands zero-noise scenes less deep below
///   the tolerance; not worth it.)
/// - refine_pose_generic: any objective-term type (pnp/objective.hpp); Newton-LM with the exact
///   gradient and Hessian from the nested autodiff of ift/ift.hpp. No depth check (the term
///   knows its camera, the refiner does not).
/// Convergence: |g|_2 <= gradient_tolerance * sum_n (|dO_n/dy|_1 + |d2O_n/dy dx_n|_1 * 1 px)
/// (entrywise 1-norms):
/// the remaining gradient is what a keypoint shift of ~gradient_tolerance px would cause, next to
/// the per-term gradients that cancel in g. Rounding in r (~1e-13 px) sets the floor, so the
/// default 1e-10 is reachable for any weights and units, at zero residual too. Near the minimum
/// the cost change of a step drops below the cost's rounding (~1e-15 relative): a step is then
/// also accepted if it lowers |g| while raising the cost by at most 1e-12 relative. A step below
/// step_tolerance (1 + |t|) ends the iteration; Success only if the gradient test holds.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/ift_fast.hpp"
#include "conformal_pose/ift/local_chart.hpp"
#include "conformal_pose/pnp/objective.hpp"
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

struct RefineOptions {
  int max_iterations = 50;  ///< LM steps tried (accepted or not)
  /// Relative gradient test, see the file header.
  double gradient_tolerance = 1e-10;
  /// Stop when |dy| <= step_tolerance * (1 + |t|).
  double step_tolerance = 1e-14;
  /// Initial Marquardt damping (relative to diag(H)).
  double initial_lambda = 1e-4;
};

/// Fewest correspondences the refiner accepts: 2N >= 6 residuals for 6 unknowns.
constexpr std::size_t kRefineMinPoints = 3;

template <class Scalar>
struct RefineResult {
  PnpStatus status = PnpStatus::NoConvergence;
  Pose<Scalar> pose;       ///< last accepted pose (the initial one if none was)
  int iterations = 0;      ///< LM steps tried
  Scalar cost = Scalar(0);           ///< O at `pose`
  Scalar gradient_norm = Scalar(0);  ///< |dO/dy|_2 at `pose`, chart y = (delta [rad], t [m])
  std::string message;     ///< empty on Success
  bool ok() const { return status == PnpStatus::Success; }
};

namespace detail {

struct LmEvaluation {
  double cost = 0.0;
  Vector6d g = Vector6d::Zero();
  Matrix6d H = Matrix6d::Zero();  ///< exact Hessian or the PSD Gauss-Newton model (`exact` says which)
  bool exact = false;
  double gradient_scale = 0.0;  ///< sum_n |dO_n/dy|_1 + |d2O_n/dy dx_n|_1 (x 1 px)
  std::size_t bad_index = 0;    ///< point behind the camera when an evaluation returns false
  /// Optional 6 x 2N column-major storage for d2O_n/dy dx_n (the IFT's H_yx), built-in model only.
  double* hyx = nullptr;
};

/// Built-in reprojection terms, closed form (ift/ift_fast.hpp).
template <class Loss>
struct ReprojectionLmModel {
  const PinholeReprojectionTerm<Loss>* terms;
  const Eigen::Vector2d* keypoints;
  std::size_t n;
  static constexpr bool has_gauss_newton = true;

  /// exact: d2O/dy2; otherwise the IRLS model sum_n G^T J_pi^T (2 rho' W + max(4 rho'', 0) w w^T) J_pi G.
  bool linearize(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, bool exact, LmEvaluation& e) const {
    return exact ? run<TermHessian::Exact>(R, t, e) : run<TermHessian::Irls>(R, t, e);
  }

 private:
  template <TermHessian kMode>
  bool run(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, LmEvaluation& e) const {
    ChartSums sums;
    e.exact = kMode == TermHessian::Exact;
    e.bad_index = n;  // n: no point behind the camera (a failure is then a non-finite value)
    for (std::size_t i = 0; i < n; ++i) {
      if (!add_reprojection_term<kMode>(terms[i], R, t, keypoints[i], sums, e.hyx ? e.hyx + 12 * i : nullptr)) {
        e.bad_index = i;
        return false;
      }
    }
    e.cost = sums.cost;
    e.gradient_scale = sums.scale;
    sums.store(e.g, e.H);
    // A finite cost can still have an overflowing gradient or Hessian (a point at 1e-300 depth):
    // such a linearization is unusable, never a converged one.
    return std::isfinite(e.cost) && std::isfinite(e.gradient_scale) && all_finite(e.g) && all_finite(e.H);
  }
};

/// Any objective term: exact gradient and Hessian by nested autodiff (no Gauss-Newton model).
template <class Term>
struct GenericLmModel {
  const Term* terms;
  const Eigen::Vector2d* keypoints;
  std::size_t n;
  static constexpr bool has_gauss_newton = false;

  bool linearize(const Eigen::Matrix3d& R, const Eigen::Vector3d& t, bool, LmEvaluation& e) const {
    e.cost = 0.0;
    e.g.setZero();
    e.H.setZero();
    e.gradient_scale = 0.0;
    e.exact = true;
    e.bad_index = n;
    double value = 0.0;
    Eigen::Matrix<double, 8, 1> g;
    Eigen::Matrix<double, 6, 8> h;
    for (std::size_t i = 0; i < n; ++i) {
      term_second_derivatives(terms[i], R, t, keypoints[i], value, g, h);
      e.cost += value;
      e.g += g.head<6>();
      e.gradient_scale += g.head<6>().cwiseAbs().sum() + h.rightCols<2>().cwiseAbs().sum();
      e.H += h.leftCols<6>();
    }
    e.H = (0.5 * (e.H + e.H.transpose())).eval();
    return std::isfinite(e.cost) && std::isfinite(e.gradient_scale) && all_finite(e.g) && all_finite(e.H);
  }
};

inline bool refine_inputs_finite(const Pose<double>& initial, const Eigen::Vector2d* keypoints, std::size_t n) {
  return pose_and_keypoints_finite(initial, keypoints, n);
}

inline void check_initial_rotation(const Eigen::Matrix3d& R) {
  const double err = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  if (!(err <= 1e-6) || !(R.determinant() > 0.0))
    throw_invalid("refine_pose: initial.R is not a rotation; max |R^T R - I|", err);
}

/// Relative size of a cost change treated as rounding (see levenberg_marquardt).
constexpr double kCostRounding = 1e-12;
/// Relative cost decrease below which the exact Hessian replaces the Gauss-Newton model.
constexpr double kSwitchToNewton = 1e-2;

/// H + lambda D, D = diag(|H_kk|) floored at 1e-12 max_k |H_kk| (Marquardt scaling).
inline Matrix6d damped(const Matrix6d& H, double lambda) {
  Matrix6d A = H;
  const double dmax = std::max(H.diagonal().cwiseAbs().maxCoeff(), std::numeric_limits<double>::min());
  for (int k = 0; k < 6; ++k) A(k, k) += lambda * std::max(std::abs(H(k, k)), 1e-12 * dmax);
  return A;
}

template <class Model>
RefineResult<double> levenberg_marquardt(const Model& model, const Pose<double>& initial, const RefineOptions& opt,
                                         bool model_checks_depth, LmEvaluation* final_evaluation = nullptr,
                                         double* hyx_a = nullptr, double* hyx_b = nullptr) {
  RefineResult<double> res;
  res.pose = initial;
  LmEvaluation cur, probe;
  cur.hyx = hyx_a;
  probe.hyx = hyx_b;
  // Gauss-Newton (IRLS) model while far from the minimum, where it is robust; damped exact
  // Newton once the cost has settled (relative decrease below kSwitchToNewton), because the
  // tight gradient test needs its quadratic convergence when the residuals are not zero.
  bool use_exact = !Model::has_gauss_newton;
  if (!model.linearize(initial.R, initial.t, use_exact, cur)) {
    if (model_checks_depth && cur.bad_index < model.n) {
      res.status = PnpStatus::PointBehindCamera;
      res.message = "point " + to_string(cur.bad_index) + " is behind the camera at the initial pose";
    } else {
      res.status = PnpStatus::NonFiniteInput;
      res.message = "objective or its derivatives not finite at the initial pose (a point at depth ~0, or extreme scale)";
    }
    res.cost = std::numeric_limits<double>::quiet_NaN();
    res.gradient_norm = std::numeric_limits<double>::quiet_NaN();
    return res;
  }
  // Finite by construction (linearize refuses otherwise); the isfinite keeps inf <= inf out.
  auto converged = [&opt](const LmEvaluation& e) {
    const double gn = e.g.norm();
    return std::isfinite(gn) && gn <= opt.gradient_tolerance * e.gradient_scale;
  };
  double lambda = opt.initial_lambda, nu = 2.0;
  bool stalled = false;
  int it = 0;
  while (!converged(cur) && it < opt.max_iterations) {
    ++it;
    Eigen::LLT<Matrix6d> llt(damped(cur.H, lambda));
    if (llt.info() != Eigen::Success && cur.exact && Model::has_gauss_newton) {
      // The damped exact Hessian is indefinite: fall back to the PSD model at this point.
      model.linearize(res.pose.R, res.pose.t, false, cur);
      llt.compute(damped(cur.H, lambda));
    }
    if (llt.info() != Eigen::Success) {
      lambda *= nu;
      nu *= 2.0;
      continue;
    }
    const Vector6d dy = -llt.solve(cur.g);
    if (!all_finite(dy)) break;
    if (dy.norm() <= opt.step_tolerance * (1.0 + res.pose.t.norm())) {
      stalled = true;
      break;
    }
    const Eigen::Matrix3d R_new = so3_exp(Eigen::Vector3d(dy.head<3>())) * res.pose.R;
    const Eigen::Vector3d t_new = res.pose.t + dy.tail<3>();
    // One pass per step: the candidate is linearized right away (steps are rarely rejected from
    // a good start), with the Hessian kind the predicted decrease says the next step will use.
    const double predicted = -(cur.g.dot(dy) + 0.5 * dy.dot(cur.H * dy));
    const bool guess_exact = use_exact || !(predicted > kSwitchToNewton * cur.cost);
    const bool valid = model.linearize(R_new, t_new, guess_exact, probe);
    bool accept = valid && probe.cost < cur.cost;
    if (valid && !accept && probe.cost <= cur.cost + kCostRounding * std::abs(cur.cost)) {
      // Near the minimum the predicted decrease falls below the rounding of the cost (about
      // 1e-15 relative): accept a step that lowers the gradient without raising the cost beyond
      // rounding, or the tight gradient test could never be reached.
      accept = probe.g.norm() < cur.g.norm();
    }
    if (accept) {
      const double gain = predicted > 0.0 ? (cur.cost - probe.cost) / predicted : 0.0;
      const double f = 2.0 * gain - 1.0;
      lambda = std::max(lambda * std::max(1.0 / 3.0, 1.0 - f * f * f), 1e-15);
      nu = 2.0;
      const bool next_exact = use_exact || !(cur.cost - probe.cost > kSwitchToNewton * cur.cost);
      res.pose.R = R_new;
      res.pose.t = t_new;
      std::swap(cur, probe);  // swaps the H_yx storage along with the evaluation
      if (next_exact != cur.exact && Model::has_gauss_newton) model.linearize(R_new, t_new, next_exact, cur);
      use_exact = next_exact;
    } else {
      lambda *= nu;
      nu *= 2.0;
      if (Model::has_gauss_newton && use_exact) {
        use_exact = false;
        model.linearize(res.pose.R, res.pose.t, false, cur);
      }
    }
  }
  res.iterations = it;
  if (final_evaluation) *final_evaluation = cur;
  res.cost = cur.cost;
  res.gradient_norm = cur.g.norm();
  if (!std::isfinite(cur.cost) || !std::isfinite(res.gradient_norm) || !all_finite(cur.H)) {
    // A re-linearization at an accepted pose (model switch) overflowed: no usable result.
    res.status = PnpStatus::NonFiniteInput;
    res.message = "objective, gradient or Hessian not finite at the current pose after " + to_string(it) +
                  " iterations (extreme input scale)";
    res.cost = std::numeric_limits<double>::quiet_NaN();
    res.gradient_norm = std::numeric_limits<double>::quiet_NaN();
    return res;
  }
  if (converged(cur)) {
    res.status = PnpStatus::Success;
  } else {
    res.status = PnpStatus::NoConvergence;
    res.message = std::string(stalled ? "step below step_tolerance" : "max_iterations reached") +
                  " with gradient norm " + to_string(res.gradient_norm) + " above " +
                  to_string(opt.gradient_tolerance * cur.gradient_scale) + " after " + to_string(it) +
                  " iterations";
  }
  return res;
}

inline bool refine_precheck(const Eigen::Vector2d* keypoints, std::size_t n, const Pose<double>& initial,
                            RefineResult<double>& res) {
  res.pose = initial;
  res.cost = std::numeric_limits<double>::quiet_NaN();
  res.gradient_norm = std::numeric_limits<double>::quiet_NaN();
  if (!refine_inputs_finite(initial, keypoints, n)) {
    res.status = PnpStatus::NonFiniteInput;
    res.message = "non-finite initial pose or keypoint";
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

}  // namespace detail

namespace detail {

/// refine_pose that also hands back its last linearization (at the returned pose) and, when
/// hyx_a / hyx_b (each 12 n doubles) are given, that linearization's d2O/dy dx in one of them
/// (`final_evaluation.hyx` says which): with `final_evaluation.exact` this is everything the fast
/// IFT computes at that pose, so the pipeline does not linearize twice.
template <class Loss>
RefineResult<double> refine_pose_linearized(const PinholeReprojectionTerm<Loss>* terms, const Eigen::Vector2d* keypoints,
                                            std::size_t n, const Pose<double>& initial, const RefineOptions& options,
                                            LmEvaluation* final_evaluation, double* hyx_a, double* hyx_b) {
  RefineResult<double> res;
  if (!refine_precheck(keypoints, n, initial, res)) return res;
  for (std::size_t i = 0; i < n; ++i) {
    if (!all_finite(terms[i].z) || !all_finite(terms[i].W)) {
      res.status = PnpStatus::NonFiniteInput;
      res.message = "non-finite object point or weight in term " + to_string(i);
      return res;
    }
  }
  const ReprojectionLmModel<Loss> model{terms, keypoints, n};
  return levenberg_marquardt(model, initial, options, true, final_evaluation, hyx_a, hyx_b);
}

}  // namespace detail

/// LM refinement on built-in pinhole reprojection terms (`terms[i]` pairs with `keypoints[i]`).
template <class Loss>
RefineResult<double> refine_pose(const PinholeReprojectionTerm<Loss>* terms, const Eigen::Vector2d* keypoints,
                                 std::size_t n, const Pose<double>& initial, const RefineOptions& options = {}) {
  return detail::refine_pose_linearized(terms, keypoints, n, initial, options, nullptr, nullptr, nullptr);
}

template <class Loss>
RefineResult<double> refine_pose(const std::vector<PinholeReprojectionTerm<Loss>>& terms,
                                 const std::vector<Eigen::Vector2d>& keypoints, const Pose<double>& initial,
                                 const RefineOptions& options = {}) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("refine_pose: terms and keypoints differ in size; keypoints.size()", keypoints.size());
  return refine_pose(terms.data(), keypoints.data(), terms.size(), initial, options);
}

/// Newton-LM refinement for any objective-term type (contract in pnp/objective.hpp).
template <class Term>
RefineResult<double> refine_pose_generic(const Term* terms, const Eigen::Vector2d* keypoints, std::size_t n,
                                         const Pose<double>& initial, const RefineOptions& options = {}) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, double);
  RefineResult<double> res;
  if (!detail::refine_precheck(keypoints, n, initial, res)) return res;
  const detail::GenericLmModel<Term> model{terms, keypoints, n};
  return detail::levenberg_marquardt(model, initial, options, false);
}

template <class Term>
RefineResult<double> refine_pose_generic(const std::vector<Term>& terms, const std::vector<Eigen::Vector2d>& keypoints,
                                         const Pose<double>& initial, const RefineOptions& options = {}) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("refine_pose_generic: terms and keypoints differ in size; keypoints.size()",
                          keypoints.size());
  return refine_pose_generic(terms.data(), keypoints.data(), terms.size(), initial, options);
}

}  // namespace conformal_pose
