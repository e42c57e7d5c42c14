/// @file
/// Implicit-function-theorem Jacobian of the PnP solution w.r.t. the keypoints (docs/design.md 2.7),
/// from one linearization of any PoseObjective (objective/pose_objective.hpp).
///
/// Derivation. The solver returns y* = argmin_y O(y; x), y = (delta, t) in the tangent chart
/// R = Exp(delta) R_hat, t = t_hat + dt (rotation/tangent_chart.hpp), x = (u1, v1, u2, v2, ..) in pixels.
/// At the minimum f(y*, x) := dO/dy (y*, x) = 0. If H_yy = d2O/dy2 is nonsingular, the implicit
/// function theorem gives a smooth y*(x) near x with
///   df/dy dy*/dx + df/dx = 0   =>   J = dy*/dx = -H_yy^-1 H_yx,   H_yx = d2O/dy dx  (6 x 2N).
/// For O = sum_n O_n(y, x_n) each term touches only its own x_n, so H_yx is block-diagonal in
/// columns: block n = d2 O_n / dy dx_n (6x2), and H_yy = sum_n d2 O_n / dy2: exactly what a
/// Linearization with H_yx holds (closed form for PinholeObjective, nested autodiff for
/// TermObjective, dynamic autodiff for a whole objective in ift/ift_dynamic.hpp).
/// The theorem holds only at a stationary point of the SAME O with H_yy nonsingular, so the
/// result refuses (status) when |dO/dy| is not small, H_yy is ill-conditioned (or indefinite:
/// not a minimum), or anything is non-finite. Rows of J: delta (rad) then t (m); columns
/// u1, v1, u2, v2, ...
///
/// Usage:
/// \code
///   RefineWorkspace ws;  ws.with_H_yx = true;
///   RefineResult<double> fit = refine_pose(objective, start, {}, ws);
///   IftResult ift;
///   if (fit.ok() && ws.last.exact()) ift_from_linearization(ws.last, ift);  // no second pass
///   else ift_jacobian(objective, fit.pose, ift);                           // linearizes itself
/// \endcode
///
/// Read next: `propagation/pose_region.hpp` (the pose region built from this J and the keypoint
/// regions), `ift/ift_dynamic.hpp` (the same IFT for a whole custom objective via autodiff).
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
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/symmetric_eigen.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/term_objective.hpp"

namespace conformal_pose {

/// Refusal thresholds of the IFT and whether to form J (defaults suit refine_pose's output).
struct IftOptions {
  /// Refuse (NotStationary) when |dO/dy|_2 > max_gradient_norm * IftResult::gradient_scale:
  /// the pose is off the stationary point by more than a ~1e-6 px keypoint shift would move it.
  /// Relative, like RefineOptions::gradient_tolerance (1e-10), so that any N and weights pass
  /// after refine_pose. Set relative_gradient_test = false for an absolute test.
  double max_gradient_norm = 1e-6;
  /// true: scale max_gradient_norm by IftResult::gradient_scale; false: compare |dO/dy|_2 with
  /// max_gradient_norm directly (units of dO/dy).
  bool relative_gradient_test = true;
  /// Refuse (IllConditioned) above this condition number of the equilibrated H_yy (see IftResult).
  double max_condition_number = 1e12;
  /// Full symmetric eigen-decomposition (Jacobi rotations, core/symmetric_eigen.hpp) for the
  /// condition number instead of the power-iteration estimate (see
  /// detail::extreme_eigenvalues_spd); slower, same decision in practice.
  bool exact_condition_number = false;
  /// Form J = -H_yy^-1 H_yx (6 x 2N, 144 flops per keypoint). With false, IftResult keeps H_yx and
  /// H_inv only, which is all that the pose covariance (propagation/pose_region.hpp) and a backward
  /// pass J^T g = -H_yx^T H_inv g need; IftResult::form_jacobian() makes J later if wanted.
  bool jacobian = true;
};

/// Outcome of an IFT call (IftResult::status). Only Success carries J (when IftOptions::jacobian;
/// otherwise IftResult::form_jacobian() makes it), H_yx and H_inv; every other
/// value is a refusal saying why the theorem does not apply.
enum class IftStatus {
  Success,         ///< H_inv, H_yx (and J, if IftOptions::jacobian) hold the IFT solution
  NotStationary,   ///< gradient at the given pose is not ~0: the theorem does not apply
  IllConditioned,  ///< H_yy singular, indefinite or with condition number above the option
  NonFinite,       ///< NaN/inf in the pose, keypoints, derivatives or the solution
  PointBehindCamera,  ///< a point has depth <= 0 under the pose (objectives that check depth)
  NotRun,             ///< the stage did not run (an earlier stage failed)
};

/// Lower-case human-readable name of a status, for logs and error messages.
/// @param s the status.
/// @return a static string such as "not stationary"; "unknown" for a value outside the enum.
inline const char* to_string(IftStatus s) {
  switch (s) {
    case IftStatus::Success: return "success";
    case IftStatus::NotStationary: return "not stationary";
    case IftStatus::IllConditioned: return "ill-conditioned";
    case IftStatus::NonFinite: return "non-finite";
    case IftStatus::PointBehindCamera: return "point behind camera";
    case IftStatus::NotRun: return "not run";
  }
  return "unknown";
}

/// Output of the IFT: J = dy*/dx with the Hessian blocks and diagnostics it came from. Reuse one
/// IftResult across calls to keep its storage (no allocation at a fixed N).
struct IftResult {
  IftStatus status = IftStatus::NotRun;  ///< Success, or the refusal reason (see `message`)
  std::string message;  ///< empty on success
  /// dy*/dx, 6 x 2N. Rows: delta (rad) then t (m); columns u1, v1, u2, v2, ... Filled with NaN
  /// unless status == Success. With IftOptions::jacobian = false the IFT leaves it with 0 columns
  /// and form_jacobian() forms it (jacobian_formed says whether it holds J).
  Eigen::Matrix<double, 6, Eigen::Dynamic> J_pose_keypoints;
  /// d2O/dy dx at the pose (6 x 2N, column pair n = d2O_n/dy dx_n), the linearization's own
  /// storage moved here; NaN unless status == Success.
  Eigen::Matrix<double, 6, Eigen::Dynamic> H_yx;
  /// J_pose_keypoints holds this result's J (false unless Success; see IftOptions::jacobian).
  bool jacobian_formed = false;
  /// d2O/dy2 at the pose (symmetric).
  Matrix6d H_yy = Matrix6d::Zero();
  /// H_yy^-1 (symmetric), zero unless status == Success: J_n = -H_inv H_yx,n.
  Matrix6d H_inv = Matrix6d::Zero();
  /// Condition number lambda_max / lambda_min of the equilibrated S = D^-1/2 H_yy D^-1/2,
  /// D = diag(H_yy): unit-free (radians vs metres do not enter). Power-iteration estimate of the
  /// two extreme symmetric eigenvalues by default (a lower bound, see
  /// detail::extreme_eigenvalues_spd), the full eigen-decomposition with
  /// IftOptions::exact_condition_number. +inf when H_yy is not positive definite.
  double condition_number = std::numeric_limits<double>::infinity();
  /// |dO/dy| (2-norm) at the pose.
  double gradient_norm = std::numeric_limits<double>::infinity();
  /// sum_n (|dO_n/dy|_1 + |d2O_n/dy dx_n|_1 * 1 px) (entrywise 1-norms, cheaper than 2-norms and
  /// as good a scale), the scale of the stationarity test; for the dynamic path, which has no
  /// terms, |dO/dy|_1 + |H_yx|_1.
  double gradient_scale = 0.0;
  /// @return true when status == IftStatus::Success.
  bool ok() const { return status == IftStatus::Success; }
  /// Forms J = -H_inv H_yx into J_pose_keypoints if it is not formed yet (after a solve with
  /// IftOptions::jacobian = false); returns it. Throws invalid_argument unless ok().
  /// @return J_pose_keypoints, 6 x 2N (rows delta [rad], t [m]; per-px columns u1, v1, ...).
  const Eigen::Matrix<double, 6, Eigen::Dynamic>& form_jacobian() {
    if (!ok()) detail::throw_invalid("IftResult::form_jacobian: the IFT did not succeed (" + std::string(to_string(status)) + ")");
    if (!jacobian_formed) {
      if (J_pose_keypoints.cols() != H_yx.cols()) J_pose_keypoints.resize(6, H_yx.cols());
      const Matrix6d minus_H_inv = -H_inv;
      for (Eigen::Index c = 0; c + 1 < H_yx.cols(); c += 2)
        J_pose_keypoints.middleCols<2>(c).noalias() = minus_H_inv * H_yx.middleCols<2>(c);
      jacobian_formed = true;
    }
    return J_pose_keypoints;
  }
  /// Back to "not run": J and H_yx NaN (storage kept), H_yy and H_inv zero, condition number and
  /// gradient norm inf.
  /// @param s status to set (default NotRun).
  /// @param why message to set (default "not run").
  void reset(IftStatus s = IftStatus::NotRun, std::string why = "not run") {
    reset_keeping_arrays(s, std::move(why));
    invalidate_arrays();
  }
  /// J and H_yx filled with NaN at their current sizes.
  void invalidate_arrays() {
    J_pose_keypoints.setConstant(std::numeric_limits<double>::quiet_NaN());
    H_yx.setConstant(std::numeric_limits<double>::quiet_NaN());
  }
  /// reset() without the two O(N) fills, for a caller that fills them itself on every path that
  /// does not end in Success (PoseEstimator::solve_into: a solve overwrites them anyway).
  /// @param s status to set (default NotRun).
  /// @param why message to set (default "not run").
  void reset_keeping_arrays(IftStatus s = IftStatus::NotRun, std::string why = "not run") {
    status = s;
    message = std::move(why);
    jacobian_formed = false;
    H_yy.setZero();
    H_inv.setZero();
    condition_number = std::numeric_limits<double>::infinity();
    gradient_norm = std::numeric_limits<double>::infinity();
    gradient_scale = 0.0;
  }
};

namespace detail {

/// Inverse of an SPD 6x6 matrix by Cholesky, S = L L^T, S^-1 = L^-T L^-1, in plain fixed
/// loops (Eigen's matrix-RHS triangular solve takes its blocked path even at 6x6). Returns false
/// if S is not numerically positive definite.
inline bool spd_inverse6(const Matrix6d& S, Matrix6d& S_inv) {
  double L[6][6] = {};
  double inv_diag[6];  // 1 / L_jj: multiplications instead of 21 divisions on the critical path
  CONFORMAL_POSE_UNROLL for (int j = 0; j < 6; ++j) {
    double d = S(j, j);
    CONFORMAL_POSE_UNROLL for (int k = 0; k < j; ++k) d -= L[j][k] * L[j][k];
    if (!(d > 0.0)) return false;
    L[j][j] = std::sqrt(d);
    inv_diag[j] = 1.0 / L[j][j];
    CONFORMAL_POSE_UNROLL for (int i = j + 1; i < 6; ++i) {
      double v = S(i, j);
      CONFORMAL_POSE_UNROLL for (int k = 0; k < j; ++k) v -= L[i][k] * L[j][k];
      L[i][j] = v * inv_diag[j];
    }
  }
  double Li[6][6] = {};  // L^-1, lower triangular
  CONFORMAL_POSE_UNROLL for (int j = 0; j < 6; ++j) {
    Li[j][j] = inv_diag[j];
    CONFORMAL_POSE_UNROLL for (int i = j + 1; i < 6; ++i) {
      double v = 0.0;
      CONFORMAL_POSE_UNROLL for (int k = j; k < i; ++k) v -= L[i][k] * Li[k][j];
      Li[i][j] = v * inv_diag[i];
    }
  }
  CONFORMAL_POSE_UNROLL for (int i = 0; i < 6; ++i)
    CONFORMAL_POSE_UNROLL for (int j = 0; j <= i; ++j) {
      double v = 0.0;
      CONFORMAL_POSE_UNROLL for (int k = i; k < 6; ++k) v += Li[k][i] * Li[k][j];
      S_inv(i, j) = S_inv(j, i) = v;
    }
  return true;
}

/// Extreme eigenvalues of an SPD 6x6 S by power iteration on S and on S^-1, each started from
/// its largest column. A Rayleigh quotient never exceeds the eigenvalue it converges to, so the
/// estimate lmax / lmin is a lower bound of the condition number; S has unit diagonal here, so
/// 1 <= lmax <= 6 and even the start is within 6x. For degenerate geometry lambda_min is far
/// below lambda_2 and inverse iteration converges in one or two steps. About 0.1 us, against
/// several for the full decomposition (IftOptions::exact_condition_number).
inline void extreme_eigenvalues_spd(const Matrix6d& S, const Matrix6d& S_inv, double& lmin, double& lmax) {
  // Both iterations run in one loop: two independent dependency chains, so the latency of one
  // matrix-vector product hides the other's. No rescaling per step: S^-1 is first divided by its
  // largest entry m (a diagonal entry, since |a_ij| <= sqrt(a_ii a_jj) for SPD), after which both
  // matrices have entries in [-1, 1], largest eigenvalue in [1, 6], and six products grow a vector
  // by at most 6^6. The Rayleigh quotient at the end is scale-free.
  constexpr int kStepsS = 3, kStepsInv = 5;
  double a[6][6], b[6][6];
  double m = 0.0;
  CONFORMAL_POSE_UNROLL for (int c = 0; c < 6; ++c) m = std::max(m, S_inv(c, c));
  const double im = m > 0.0 ? 1.0 / m : 1.0;
  int ka = 0, kb = 0;
  double best_a = -1.0, best_b = -1.0;
  CONFORMAL_POSE_UNROLL for (int c = 0; c < 6; ++c) {
    double na = 0.0, nb = 0.0;
    CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r) {
      a[r][c] = S(r, c);
      b[r][c] = S_inv(r, c) * im;
      na += a[r][c] * a[r][c];
      nb += b[r][c] * b[r][c];
    }
    if (na > best_a) best_a = na, ka = c;
    if (nb > best_b) best_b = nb, kb = c;
  }
  double v[6], u[6], w[6], z[6];
  CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r) {
    v[r] = a[r][ka];
    u[r] = b[r][kb];
  }
  CONFORMAL_POSE_UNROLL for (int it = 0; it <= kStepsInv; ++it) {
    CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r)
      z[r] = b[r][0] * u[0] + b[r][1] * u[1] + b[r][2] * u[2] + b[r][3] * u[3] + b[r][4] * u[4] + b[r][5] * u[5];
    if (it <= kStepsS)
      CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r)
        w[r] = a[r][0] * v[0] + a[r][1] * v[1] + a[r][2] * v[2] + a[r][3] * v[3] + a[r][4] * v[4] + a[r][5] * v[5];
    if (it < kStepsInv)
      CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r) u[r] = z[r];
    if (it < kStepsS)
      CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r) v[r] = w[r];
  }
  auto rayleigh = [](const double* x, const double* Ax) {
    double xy = 0.0, xx = 0.0;
    CONFORMAL_POSE_UNROLL for (int r = 0; r < 6; ++r) {
      xy += x[r] * Ax[r];
      xx += x[r] * x[r];
    }
    return xy / xx;
  };
  lmax = rayleigh(v, w);
  const double inv_min = rayleigh(u, z) * m;
  lmin = inv_min > 0.0 && std::isfinite(inv_min) ? 1.0 / inv_min : 0.0;
}

/// Shared tail of every path: `out.H_yy` and `out.H_yx` set on entry; on exit either Success with
/// H_inv = H_yy^-1 (and J = -H_inv H_yx when options.jacobian), or a refusal status with NaN in J
/// and H_yx.
template <class U = void>
void ift_finish(Deferred<U, IftResult>& out, const Deferred<U, Vector6d>& gradient, double gradient_scale,
                const IftOptions& options) {
  using M6 = Deferred<U, Matrix6d>;  // deferred to the call (core/common.hpp)
  auto refuse = [&out](IftStatus s, std::string msg) {
    out.status = s;
    out.message = std::move(msg);
    out.jacobian_formed = false;
    out.H_inv.setZero();
    out.invalidate_arrays();
  };
  out.jacobian_formed = false;
  out.gradient_norm = gradient.norm();
  out.gradient_scale = gradient_scale;
  out.condition_number = std::numeric_limits<double>::infinity();
  // gradient_scale sums |H_yx| entrywise: finite iff H_yx is (short of overflow), without a pass over J.
  if (!all_finite(gradient) || !all_finite(out.H_yy) || !std::isfinite(gradient_scale)) {
    refuse(IftStatus::NonFinite, "non-finite gradient or second derivatives at the pose");
    return;
  }
  const double threshold = options.max_gradient_norm * (options.relative_gradient_test ? gradient_scale : 1.0);
  if (!(out.gradient_norm <= threshold)) {
    refuse(IftStatus::NotStationary, "gradient norm " + to_string(out.gradient_norm) + " exceeds " +
                                         to_string(threshold) + " (max_gradient_norm " +
                                         to_string(options.max_gradient_norm) +
                                         (options.relative_gradient_test ? " x gradient_scale " + to_string(gradient_scale) : "") +
                                         "): the pose is not a stationary point of the objective");
    return;
  }
  // Symmetrise against rounding in the accumulation, then equilibrate so that the condition
  // number does not depend on the units of delta and t.
  out.H_yy = (0.5 * (out.H_yy + out.H_yy.transpose())).eval();
  Deferred<U, Vector6d> dinv;
  for (int i = 0; i < 6; ++i) {
    const double h = out.H_yy(i, i);
    if (!(h > 0.0)) {
      refuse(IftStatus::IllConditioned, "H_yy has a non-positive diagonal entry " + to_string(h) + " (index " +
                                            to_string(i) + "): singular or not a minimum; condition number inf");
      return;
    }
    dinv(i) = 1.0 / std::sqrt(h);
  }
  const M6 S = dinv.asDiagonal() * out.H_yy * dinv.asDiagonal();
  double lmin = 0.0, lmax = 0.0;
  M6 S_inv;
  const bool pd = spd_inverse6(S, S_inv);
  if (pd && !options.exact_condition_number) {
    extreme_eigenvalues_spd(S, S_inv, lmin, lmax);
  } else {
    Vector6d values;
    Matrix6d vectors;
    symmetric_eigen_jacobi<double, 6>(S, values, vectors);
    lmin = values(0);
    lmax = values(5);
  }
  out.condition_number = lmin > 0.0 ? lmax / lmin : std::numeric_limits<double>::infinity();
  if (!pd) out.condition_number = std::numeric_limits<double>::infinity();
  if (!(out.condition_number <= options.max_condition_number)) {
    refuse(IftStatus::IllConditioned,
           "H_yy is ill-conditioned: condition number " + to_string(out.condition_number) + " (max " +
               to_string(options.max_condition_number) + ", smallest equilibrated eigenvalue " + to_string(lmin) +
               "); degenerate geometry or not a minimum");
    return;
  }
  // H^-1 = D^-1/2 S^-1 D^-1/2; J = -H^-1 H_yx two columns at a time in fixed size (a
  // dynamic-size triangular solve costs more than the whole accumulation at small N).
  out.H_inv = dinv.asDiagonal() * S_inv * dinv.asDiagonal();
  if (!all_finite(out.H_inv)) {
    refuse(IftStatus::NonFinite, "non-finite inverse Hessian");
    return;
  }
  out.status = IftStatus::Success;
  out.message.clear();
  if (options.jacobian) {
    out.form_jacobian();
    // |J_ij| <= (sum_k |H_inv_ik|) max |H_yx| <= that row sum times gradient_scale, which sums |H_yx|
    // entrywise: while the bound is below overflow J is finite, and only an overflowing bound
    // costs a pass over the 6 x 2N J.
    const double bound = out.H_inv.cwiseAbs().rowwise().sum().maxCoeff() * gradient_scale;
    if (!(bound <= 0.5 * std::numeric_limits<double>::max()) && !all_finite(out.J_pose_keypoints))
      refuse(IftStatus::NonFinite, "non-finite Jacobian after the solve (H_yy^-1 H_yx overflows)");
  }
}

/// J sized for an IFT call on n correspondences: 6 x 2n when the options form it, 0 columns otherwise.
inline void size_jacobian(IftResult& out, std::size_t n, const IftOptions& options) {
  const Eigen::Index cols = options.jacobian ? static_cast<Eigen::Index>(2 * n) : 0;
  if (out.J_pose_keypoints.cols() != cols) out.J_pose_keypoints.resize(6, cols);
}

inline bool pose_and_keypoints_finite(const Pose<double>& pose, const Eigen::Vector2d* keypoints, std::size_t n) {
  if (!all_finite(pose.R) || !all_finite(pose.t)) return false;
  for (std::size_t i = 0; i < n; ++i)
    if (!all_finite(keypoints[i])) return false;
  return true;
}

inline void ift_refuse_non_finite_input(IftResult& out, std::size_t n, const IftOptions& options) {
  size_jacobian(out, n, options);
  if (out.H_yx.cols() != static_cast<Eigen::Index>(2 * n)) out.H_yx.resize(6, static_cast<Eigen::Index>(2 * n));
  out.reset(IftStatus::NonFinite, "non-finite pose or keypoint");
}

}  // namespace detail

/// J = -H_yy^-1 H_yx from a linearization at the pose (objective/linearization.hpp), with the
/// refusals above. `lin` must hold H_yx (with_H_yx) and an Exact or GaussNewton H_yy (the
/// RobustGaussNewton model is a solver aid, not a derivative: invalid_argument). The H_yx storage
/// is MOVED into out.H_yx (swapped with its old storage, no allocation): lin.H_yx holds out's old
/// H_yx storage afterwards (any size, any values). J is formed into out.J_pose_keypoints (its
/// storage reused) unless options.jacobian is false.
/// @param lin linearization at the pose; its H_yx is swapped out (see above).
/// @param out result, overwritten; out.status: Success, NotStationary, IllConditioned, NonFinite or
///   PointBehindCamera, with out.message saying why.
/// @param options refusal thresholds, and whether to form J.
template <class = void>
void ift_from_linearization(Linearization& lin, IftResult& out, const IftOptions& options = {}) {
  if (lin.kind == HessianKind::RobustGaussNewton)
    detail::throw_invalid("ift_from_linearization: the robust Gauss-Newton model is not a Hessian of the objective");
  if (!lin.with_H_yx) detail::throw_invalid("ift_from_linearization: the linearization holds no H_yx (set with_H_yx)");
  out.H_yx.swap(lin.H_yx);  // lin.H_yx now holds out's old H_yx storage, resized by its next prepare() if needed
  detail::size_jacobian(out, static_cast<std::size_t>(out.H_yx.cols() / 2), options);
  if (!lin.ok()) {
    if (lin.status == LinearizationStatus::PointBehindCamera)
      out.reset(IftStatus::PointBehindCamera, "point " + detail::to_string(lin.bad_index) + " has depth " +
                                                  detail::to_string(lin.bad_depth) + " <= 0 under the pose");
    else
      out.reset(IftStatus::NonFinite, "non-finite objective or derivatives at the pose (" +
                                          std::string(to_string(lin.status)) + ")");
    return;
  }
  out.H_yy = lin.H_yy;
  detail::ift_finish(out, lin.gradient, lin.gradient_scale, options);
}

/// The IFT on any PoseObjective at `pose_hat`: one linearization of the requested kind (Exact, or
/// GaussNewton where the objective has it), then the solve. Reuses out's J storage.
/// @tparam Objective a PoseObjective (is_pose_objective), observed at the keypoints x.
/// @param objective the objective O(y; x) the pose minimises (the SAME one, or the refusals fire).
/// @param pose_hat the pose y*, normally refine_pose's result; non-finite gives NonFinite.
/// @param out result, overwritten; out.status: Success, NotStationary, IllConditioned, NonFinite or
///   PointBehindCamera, with out.message saying why.
/// @param options refusal thresholds, and whether to form J.
/// @param kind Exact or GaussNewton H_yy; RobustGaussNewton throws invalid_argument.
template <class Objective, class = std::enable_if_t<is_pose_objective<Objective>::value>>
void ift_jacobian(const Objective& objective, const Pose<double>& pose_hat, IftResult& out, const IftOptions& options = {},
                  HessianKind kind = HessianKind::Exact) {
  if (kind == HessianKind::RobustGaussNewton)
    detail::throw_invalid("ift_jacobian: HessianKind::RobustGaussNewton is not a Hessian of the objective");
  if (!all_finite(pose_hat.R) || !all_finite(pose_hat.t)) {
    detail::ift_refuse_non_finite_input(out, objective.size(), options);
    return;
  }
  Linearization lin;
  lin.with_H_yx = true;
  lin.H_yx.swap(out.H_yx);  // reuse out's H_yx storage
  objective.linearize(pose_hat, kind, lin);
  ift_from_linearization(lin, out, options);
}

/// Closed-form IFT for the built-in pinhole terms on arrays (terms[n] pairs with keypoints[n]),
/// Exact or GaussNewton H_yy. Refusals as above, plus PointBehindCamera.
/// @param terms n pinhole reprojection terms (object point, weight, camera, loss).
/// @param keypoints n observed keypoints, px; any non-finite one gives NonFinite.
/// @param n number of correspondences (J is 6 x 2n).
/// @param pose_hat the pose minimising these terms at these keypoints; non-finite gives NonFinite.
/// @param out result, overwritten; out.status: Success, NotStationary, IllConditioned, NonFinite or
///   PointBehindCamera, with out.message saying why.
/// @param options refusal thresholds, and whether to form J.
/// @param kind Exact or GaussNewton H_yy; RobustGaussNewton throws invalid_argument.
template <class Loss>
void ift_jacobian_fast(const PinholeReprojectionTerm<Loss>* terms, const Eigen::Vector2d* keypoints, std::size_t n,
                       const Pose<double>& pose_hat, IftResult& out, const IftOptions& options = {},
                       HessianKind kind = HessianKind::Exact) {
  if (!detail::pose_and_keypoints_finite(pose_hat, keypoints, n)) {
    detail::ift_refuse_non_finite_input(out, n, options);
    return;
  }
  ift_jacobian(PinholeTermsView<Loss>{terms, keypoints, n}, pose_hat, out, options, kind);
}

/// Closed-form pinhole IFT on vectors, writing into `out`; sizes must match (else invalid_argument).
/// @param terms pinhole reprojection terms, one per keypoint.
/// @param keypoints observed keypoints, px, same size as `terms`.
/// @param pose_hat the pose minimising these terms at these keypoints.
/// @param out result, overwritten; out.status: Success, NotStationary, IllConditioned, NonFinite or
///   PointBehindCamera, with out.message saying why.
/// @param options refusal thresholds, and whether to form J.
/// @param kind Exact or GaussNewton H_yy; RobustGaussNewton throws invalid_argument.
template <class Loss>
void ift_jacobian_fast(const std::vector<PinholeReprojectionTerm<Loss>>& terms, const std::vector<Eigen::Vector2d>& keypoints,
                       const Pose<double>& pose_hat, IftResult& out, const IftOptions& options = {},
                       HessianKind kind = HessianKind::Exact) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("ift_jacobian_fast: terms and keypoints differ in size; keypoints.size()", keypoints.size());
  ift_jacobian_fast(terms.data(), keypoints.data(), terms.size(), pose_hat, out, options, kind);
}

/// Closed-form pinhole IFT on vectors, returning a fresh result (allocates; in a loop prefer the
/// overload with `out`). Sizes must match (else invalid_argument).
/// @param terms pinhole reprojection terms, one per keypoint.
/// @param keypoints observed keypoints, px, same size as `terms`.
/// @param pose_hat the pose minimising these terms at these keypoints.
/// @param options refusal thresholds, and whether to form J.
/// @param kind Exact or GaussNewton H_yy; RobustGaussNewton throws invalid_argument.
/// @return the result; status Success, NotStationary, IllConditioned, NonFinite or PointBehindCamera.
template <class Loss>
IftResult ift_jacobian_fast(const std::vector<PinholeReprojectionTerm<Loss>>& terms,
                            const std::vector<Eigen::Vector2d>& keypoints, const Pose<double>& pose_hat,
                            const IftOptions& options = {}, HessianKind kind = HessianKind::Exact) {
  IftResult out;
  ift_jacobian_fast(terms, keypoints, pose_hat, out, options, kind);
  return out;
}

/// Generic IFT for any objective-term type (objective/reprojection_term.hpp) through the autodiff
/// adapter; writes into `out`, reusing its J storage (no allocation in a hot loop).
/// @tparam Term an objective-term type (checked by CONFORMAL_POSE_CHECK_OBJECTIVE_TERM).
/// @param terms n terms.
/// @param keypoints n observed keypoints, px; any non-finite one gives NonFinite.
/// @param n number of correspondences (J is 6 x 2n).
/// @param pose_hat the pose minimising these terms at these keypoints; non-finite gives NonFinite.
/// @param out result, overwritten; status Success, NotStationary, IllConditioned or NonFinite.
/// @param options refusal thresholds, and whether to form J.
template <class Term>
void ift_jacobian(const Term* terms, const Eigen::Vector2d* keypoints, std::size_t n, const Pose<double>& pose_hat,
                  IftResult& out, const IftOptions& options = {}) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, double);
  if (!detail::pose_and_keypoints_finite(pose_hat, keypoints, n)) {
    detail::ift_refuse_non_finite_input(out, n, options);
    return;
  }
  ift_jacobian(TermObjectiveView<Term>{terms, keypoints, n}, pose_hat, out, options);
}

/// Vector form (terms, keypoints, pose); throws invalid_argument when the sizes differ.
/// @param terms terms, one per keypoint.
/// @param keypoints observed keypoints, px, same size as `terms`.
/// @param pose_hat the pose minimising these terms at these keypoints.
/// @param out result, overwritten; status Success, NotStationary, IllConditioned or NonFinite.
/// @param options refusal thresholds, and whether to form J.
template <class Term>
void ift_jacobian(const std::vector<Term>& terms, const std::vector<Eigen::Vector2d>& keypoints,
                  const Pose<double>& pose_hat, IftResult& out, const IftOptions& options = {}) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("ift_jacobian: terms and keypoints differ in size; keypoints.size()", keypoints.size());
  ift_jacobian(terms.data(), keypoints.data(), terms.size(), pose_hat, out, options);
}

/// Vector form returning a fresh result (allocates; in a loop prefer the overload with `out`).
/// Throws invalid_argument when the sizes differ.
/// @param terms terms, one per keypoint.
/// @param keypoints observed keypoints, px, same size as `terms`.
/// @param pose_hat the pose minimising these terms at these keypoints.
/// @param options refusal thresholds, and whether to form J.
/// @return the result; status Success, NotStationary, IllConditioned or NonFinite.
template <class Term>
IftResult ift_jacobian(const std::vector<Term>& terms, const std::vector<Eigen::Vector2d>& keypoints,
                       const Pose<double>& pose_hat, const IftOptions& options = {}) {
  IftResult out;
  ift_jacobian(terms, keypoints, pose_hat, out, options);
  return out;
}

/// The compiled mode's instances of this header (core/common.hpp), defined in src/ift.cpp:
/// `prefix` is `extern` for the declarations a file linking conformal_pose::compiled sees, and
/// empty for the definitions.
#define CONFORMAL_POSE_IFT_INSTANCES(prefix)                                                              \
  prefix template void detail::ift_finish<>(IftResult&, const Vector6d&, double, const IftOptions&); \
  prefix template void ift_from_linearization<>(Linearization&, IftResult&, const IftOptions&);
/// The compiled mode's ift_jacobian on the pinhole objective of one loss, defined by
/// src/pinhole_estimator.cpp with the estimator of that loss (`prefix` as above).
#define CONFORMAL_POSE_IFT_PINHOLE_INSTANCE(prefix, Loss)                                               \
  prefix template void ift_jacobian<PinholeObjective<Loss>, void>(const PinholeObjective<Loss>&,       \
                                                                  const Pose<double>&, IftResult&,    \
                                                                  const IftOptions&, HessianKind);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_IFT_INSTANCES(extern)
CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH(CONFORMAL_POSE_IFT_PINHOLE_INSTANCE, extern)
#endif

}  // namespace conformal_pose
