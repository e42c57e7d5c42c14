/// @file
/// Implicit-function-theorem Jacobian of the PnP solution w.r.t. the keypoints (design.md 2.7),
/// for any objective: nested fixed-size autodiff per term, or dynamic autodiff for a whole objective.
///
/// Derivation. The solver returns y* = argmin_y O(y; x), y = (delta, t) in the left chart
/// R = Exp(delta) R_hat, t = t_hat + dt (ift/local_chart.hpp), x = (u1, v1, u2, v2, ..) in pixels.
/// At the minimum f(y*, x) := dO/dy (y*, x) = 0. If H_yy = d2O/dy2 is nonsingular, the implicit
/// function theorem gives a smooth y*(x) near x with
///   df/dy dy*/dx + df/dx = 0   =>   J = dy*/dx = -H_yy^-1 H_yx,   H_yx = d2O/dy dx  (6 x 2N).
/// For O = sum_n O_n(y, x_n) each term touches only its own x_n, so H_yx is block-diagonal in
/// columns: block n = d2 O_n / dy dx_n (6x2), and H_yy = sum_n d2 O_n / dy2. One term at a time,
/// AutoDiffScalar<Matrix<AutoDiffScalar<Matrix<double,8,1>>,6,1>> (inner: 6 pose + 2 keypoint
/// variables, outer: the 6 pose variables) yields the 6x8 block [d2O_n/dy2 | d2O_n/dy dx_n]. The
/// rotation enters as its exact second-order jet at delta = 0 (detail::seed_chart_rotation), so
/// only the term itself is evaluated in nested arithmetic; terms should scale by plain constants
/// with times_constant (core/scalar.hpp), which is several times cheaper than x * T(c) here.
/// The theorem holds only at a stationary point of the SAME O with H_yy nonsingular, so the
/// result refuses (status) when |dO/dy| is not small, H_yy is ill-conditioned (or indefinite:
/// not a minimum), or anything is non-finite. Rows of J: delta (rad) then t (m); columns
/// u1, v1, u2, v2, ... Closed-form fast path for the built-in pinhole terms: ift/ift_fast.hpp.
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
#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/ift/local_chart.hpp"
#include "conformal_pose/pnp/objective.hpp"

namespace conformal_pose {

struct IftOptions {
  /// Refuse (NotStationary) when |dO/dy|_2 > max_gradient_norm * IftResult::gradient_scale:
  /// the pose is off the stationary point by more than a ~1e-6 px keypoint shift would move it.
  /// Relative, like RefineOptions::gradient_tolerance (1e-10), so that any N and weights pass
  /// after refine_pose. Set relative_gradient_test = false for an absolute test.
  double max_gradient_norm = 1e-6;
  bool relative_gradient_test = true;
  /// Refuse (IllConditioned) above this condition number of the equilibrated H_yy (see IftResult).
  double max_condition_number = 1e12;
  /// Full symmetric eigen-decomposition for the condition number instead of the power-iteration
  /// estimate (see detail::extreme_eigenvalues_spd); slower, same decision in practice.
  bool exact_condition_number = false;
};

enum class IftStatus {
  Success,
  NotStationary,   ///< gradient at the given pose is not ~0: the theorem does not apply
  IllConditioned,  ///< H_yy singular, indefinite or with condition number above the option
  NonFinite,       ///< NaN/inf in the pose, keypoints, derivatives or the solution
  PointBehindCamera,  ///< fast path only: a point has depth <= 0 under the pose
};

inline const char* to_string(IftStatus s) {
  switch (s) {
    case IftStatus::Success: return "success";
    case IftStatus::NotStationary: return "not stationary";
    case IftStatus::IllConditioned: return "ill-conditioned";
    case IftStatus::NonFinite: return "non-finite";
    case IftStatus::PointBehindCamera: return "point behind camera";
  }
  return "unknown";
}

struct IftResult {
  IftStatus status = IftStatus::NonFinite;
  std::string message;  ///< empty on success
  /// dy*/dx, 6 x 2N. Rows: delta (rad) then t (m); columns u1, v1, u2, v2, ... Filled with NaN
  /// unless status == Success.
  Eigen::Matrix<double, 6, Eigen::Dynamic> J_pose_keypoints;
  /// d2O/dy2 at the pose (symmetric).
  Matrix6d H_yy = Matrix6d::Zero();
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
  bool ok() const { return status == IftStatus::Success; }
};

namespace detail {

using IftInner = Eigen::AutoDiffScalar<Eigen::Matrix<double, 8, 1>>;
using IftOuter = Eigen::AutoDiffScalar<Eigen::Matrix<IftInner, 6, 1>>;

/// Value, gradient (8: y then x_n) and the 6x8 rows [d2/dy2 | d2/dy dx_n] of one term at the
/// chart origin around (R_hat, t_hat).
template <class Term>
CONFORMAL_POSE_FLATTEN void term_second_derivatives(const Term& term, const Eigen::Matrix3d& R_hat, const Eigen::Vector3d& t_hat,
                             const Eigen::Vector2d& x, double& value, Eigen::Matrix<double, 8, 1>& grad,
                             Eigen::Matrix<double, 6, 8>& hess_rows) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, IftOuter);
  using Outer = IftOuter;
  using Inner = IftInner;
  Eigen::Matrix<Outer, 3, 1> t;
  Eigen::Matrix<Outer, 2, 1> xv;
  for (int i = 0; i < 3; ++i) {
    t(i).value() = Inner(t_hat(i), 8, 3 + i);
    t(i).derivatives().setZero();
    t(i).derivatives()(3 + i) = Inner(1.0);
  }
  for (int j = 0; j < 2; ++j) {
    xv(j).value() = Inner(x(j), 8, 6 + j);
    xv(j).derivatives().setZero();
  }
  const Eigen::Matrix<Outer, 3, 3> R = seed_chart_rotation<Outer>(R_hat, 8);
  const Outer o = term(R, t, xv);
  value = o.value().value();
  grad = o.value().derivatives();
  for (int i = 0; i < 6; ++i) hess_rows.row(i) = o.derivatives()(i).derivatives().transpose();
}

/// Inverse of an SPD 6x6 matrix by Cholesky, S = L L^T, S^-1 = L^-T L^-1, in plain fixed
/// loops (Eigen's matrix-RHS triangular solve takes its blocked path even at 6x6). Returns false
/// if S is not numerically positive definite.
inline bool spd_inverse6(const Matrix6d& S, Matrix6d& S_inv) {
  double L[6][6] = {};
  double inv_diag[6];  // 1 / L_jj: multiplications instead of 21 divisions on the critical path
  for (int j = 0; j < 6; ++j) {
    double d = S(j, j);
    for (int k = 0; k < j; ++k) d -= L[j][k] * L[j][k];
    if (!(d > 0.0)) return false;
    L[j][j] = std::sqrt(d);
    inv_diag[j] = 1.0 / L[j][j];
    for (int i = j + 1; i < 6; ++i) {
      double v = S(i, j);
      for (int k = 0; k < j; ++k) v -= L[i][k] * L[j][k];
      L[i][j] = v * inv_diag[j];
    }
  }
  double Li[6][6] = {};  // L^-1, lower triangular
  for (int j = 0; j < 6; ++j) {
    Li[j][j] = inv_diag[j];
    for (int i = j + 1; i < 6; ++i) {
      double v = 0.0;
      for (int k = j; k < i; ++k) v -= L[i][k] * Li[k][j];
      Li[i][j] = v * inv_diag[i];
    }
  }
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j <= i; ++j) {
      double v = 0.0;
      for (int k = i; k < 6; ++k) v += Li[k][i] * Li[k][j];
      S_inv(i, j) = S_inv(j, i) = v;
    }
  return true;
}

/// Extreme eigenvalues of an SPD 6x6 S by power iteration on S and on S^-1, each started from
/// its largest column. A Rayleigh quotient never exceeds the eigenvalue it converges to, so the
/// estimate lmax / lmin is a lower bound of the condition number; S has unit diagonal here, so
/// 1 <= lmax <= 6 and even the start is within 6x. For degenerate geometry lambda_min is far
/// below lambda_2 and inverse iteration converges in one or two steps. About 0.1 us, against
/// several for SelfAdjointEigenSolver (IftOptions::exact_condition_number).
inline void extreme_eigenvalues_spd(const Matrix6d& S, const Matrix6d& S_inv, double& lmin, double& lmax) {
  // Both iterations run in one loop: two independent dependency chains, so the latency of one
  // matrix-vector product hides the other's. No rescaling per step: S^-1 is first divided by its
  // largest entry m (a diagonal entry, since |a_ij| <= sqrt(a_ii a_jj) for SPD), after which both
  // matrices have entries in [-1, 1], largest eigenvalue in [1, 6], and six products grow a vector
  // by at most 6^6. The Rayleigh quotient at the end is scale-free.
  constexpr int kStepsS = 3, kStepsInv = 5;
  double a[6][6], b[6][6];
  double m = 0.0;
  for (int c = 0; c < 6; ++c) m = std::max(m, S_inv(c, c));
  const double im = m > 0.0 ? 1.0 / m : 1.0;
  int ka = 0, kb = 0;
  double best_a = -1.0, best_b = -1.0;
  for (int c = 0; c < 6; ++c) {
    double na = 0.0, nb = 0.0;
    for (int r = 0; r < 6; ++r) {
      a[r][c] = S(r, c);
      b[r][c] = S_inv(r, c) * im;
      na += a[r][c] * a[r][c];
      nb += b[r][c] * b[r][c];
    }
    if (na > best_a) best_a = na, ka = c;
    if (nb > best_b) best_b = nb, kb = c;
  }
  double v[6], u[6], w[6], z[6];
  for (int r = 0; r < 6; ++r) {
    v[r] = a[r][ka];
    u[r] = b[r][kb];
  }
  for (int it = 0; it <= kStepsInv; ++it) {
    for (int r = 0; r < 6; ++r)
      z[r] = b[r][0] * u[0] + b[r][1] * u[1] + b[r][2] * u[2] + b[r][3] * u[3] + b[r][4] * u[4] + b[r][5] * u[5];
    if (it <= kStepsS)
      for (int r = 0; r < 6; ++r)
        w[r] = a[r][0] * v[0] + a[r][1] * v[1] + a[r][2] * v[2] + a[r][3] * v[3] + a[r][4] * v[4] + a[r][5] * v[5];
    if (it < kStepsInv)
      for (int r = 0; r < 6; ++r) u[r] = z[r];
    if (it < kStepsS)
      for (int r = 0; r < 6; ++r) v[r] = w[r];
  }
  auto rayleigh = [](const double* x, const double* Ax) {
    double xy = 0.0, xx = 0.0;
    for (int r = 0; r < 6; ++r) {
      xy += x[r] * Ax[r];
      xx += x[r] * x[r];
    }
    return xy / xx;
  };
  lmax = rayleigh(v, w);
  const double inv_min = rayleigh(u, z) * m;
  lmin = inv_min > 0.0 && std::isfinite(inv_min) ? 1.0 / inv_min : 0.0;
}

/// Shared tail of every path: `out.H_yy` set and `out.J_pose_keypoints` holding H_yx on entry;
/// on exit either J = -H_yy^-1 H_yx with Success, or a refusal status with NaN in J.
inline void ift_finish(IftResult& out, const Vector6d& gradient, double gradient_scale, const IftOptions& options) {
  auto refuse = [&out](IftStatus s, std::string msg) {
    out.status = s;
    out.message = std::move(msg);
    out.J_pose_keypoints.setConstant(std::numeric_limits<double>::quiet_NaN());
  };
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
  Vector6d dinv;
  for (int i = 0; i < 6; ++i) {
    const double h = out.H_yy(i, i);
    if (!(h > 0.0)) {
      refuse(IftStatus::IllConditioned, "H_yy has a non-positive diagonal entry " + to_string(h) + " (index " +
                                            to_string(i) + "): singular or not a minimum; condition number inf");
      return;
    }
    dinv(i) = 1.0 / std::sqrt(h);
  }
  const Matrix6d S = dinv.asDiagonal() * out.H_yy * dinv.asDiagonal();
  double lmin = 0.0, lmax = 0.0;
  Matrix6d S_inv;
  const bool pd = spd_inverse6(S, S_inv);
  if (pd && !options.exact_condition_number) {
    extreme_eigenvalues_spd(S, S_inv, lmin, lmax);
  } else {
    const Eigen::SelfAdjointEigenSolver<Matrix6d> eig(S, Eigen::EigenvaluesOnly);
    lmin = eig.eigenvalues()(0);
    lmax = eig.eigenvalues()(5);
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
  // J = -H^-1 H_yx with H^-1 = D^-1/2 S^-1 D^-1/2, two columns at a time in fixed size (a
  // dynamic-size triangular solve costs more than the whole accumulation at small N).
  const Matrix6d minus_H_inv = -(dinv.asDiagonal() * S_inv * dinv.asDiagonal());
  for (Eigen::Index c = 0; c + 1 < out.J_pose_keypoints.cols(); c += 2) {
    const Eigen::Matrix<double, 6, 2> block = out.J_pose_keypoints.middleCols<2>(c);
    out.J_pose_keypoints.middleCols<2>(c).noalias() = minus_H_inv * block;
  }
  if (!all_finite(out.J_pose_keypoints)) {
    refuse(IftStatus::NonFinite, "non-finite Jacobian after the solve");
    return;
  }
  out.status = IftStatus::Success;
  out.message.clear();
}

inline bool pose_and_keypoints_finite(const Pose<double>& pose, const Eigen::Vector2d* keypoints, std::size_t n) {
  if (!all_finite(pose.R) || !all_finite(pose.t)) return false;
  for (std::size_t i = 0; i < n; ++i)
    if (!all_finite(keypoints[i])) return false;
  return true;
}

/// zero_jacobian = false for the paths that write every H_yx block anyway.
inline void ift_prepare(IftResult& out, std::size_t n, bool zero_jacobian = true) {
  const Eigen::Index cols = static_cast<Eigen::Index>(2 * n);
  if (out.J_pose_keypoints.cols() != cols) out.J_pose_keypoints.resize(6, cols);
  if (zero_jacobian) out.J_pose_keypoints.setZero();
  out.H_yy.setZero();
}

inline void ift_refuse_non_finite_input(IftResult& out) {
  out.status = IftStatus::NonFinite;
  out.message = "non-finite pose or keypoint";
  out.gradient_norm = std::numeric_limits<double>::infinity();
  out.condition_number = std::numeric_limits<double>::infinity();
  out.J_pose_keypoints.setConstant(std::numeric_limits<double>::quiet_NaN());
}

}  // namespace detail

/// Generic IFT for any objective-term type (contract in pnp/objective.hpp); writes into `out`,
/// reusing its J storage when the size matches (no allocation on success in a hot loop).
/// `terms[n]` pairs with `keypoints[n]`.
template <class Term>
void ift_jacobian(const Term* terms, const Eigen::Vector2d* keypoints, std::size_t n, const Pose<double>& pose_hat,
                  IftResult& out, const IftOptions& options = {}) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, double);
  detail::ift_prepare(out, n, false);
  if (!detail::pose_and_keypoints_finite(pose_hat, keypoints, n)) {
    detail::ift_refuse_non_finite_input(out);
    return;
  }
  Vector6d gradient = Vector6d::Zero();
  double value = 0.0, scale = 0.0;
  Eigen::Matrix<double, 8, 1> g;
  Eigen::Matrix<double, 6, 8> h;
  for (std::size_t i = 0; i < n; ++i) {
    detail::term_second_derivatives(terms[i], pose_hat.R, pose_hat.t, keypoints[i], value, g, h);
    gradient += g.head<6>();
    scale += g.head<6>().cwiseAbs().sum() + h.rightCols<2>().cwiseAbs().sum();
    out.H_yy += h.leftCols<6>();
    out.J_pose_keypoints.middleCols<2>(static_cast<Eigen::Index>(2 * i)) = h.rightCols<2>();
  }
  detail::ift_finish(out, gradient, scale, options);
}

/// Vector form writing into a caller-provided result (storage reused). Throws
/// conformal_pose::invalid_argument when the sizes differ.
template <class Term>
void ift_jacobian(const std::vector<Term>& terms, const Pose<double>& pose_hat,
                  const std::vector<Eigen::Vector2d>& keypoints, IftResult& out, const IftOptions& options = {}) {
  if (terms.size() != keypoints.size())
    detail::throw_invalid("ift_jacobian: terms and keypoints differ in size; keypoints.size()", keypoints.size());
  ift_jacobian(terms.data(), keypoints.data(), terms.size(), pose_hat, out, options);
}

template <class Term>
IftResult ift_jacobian(const std::vector<Term>& terms, const Pose<double>& pose_hat,
                       const std::vector<Eigen::Vector2d>& keypoints, const IftOptions& options = {}) {
  IftResult out;
  ift_jacobian(terms, pose_hat, keypoints, out, options);
  return out;
}

/// Whole-objective contract for objectives that do not split into per-keypoint terms:
/// \code
///   struct MyObjective {
///     template <class T>
///     T operator()(const Eigen::Matrix<T,3,3>& R, const Eigen::Matrix<T,3,1>& t,
///                  const Eigen::Matrix<T,Eigen::Dynamic,1>& x_all) const;  // x_all = (u1,v1,u2,v2,..)
///   };
/// \endcode
/// Differentiated with dynamic-size autodiff over all 6 + 2N variables: O(N^2) per call and
/// allocating; about two orders of magnitude slower than the per-term path.
template <class Objective, class T, class = void>
struct is_whole_objective : std::false_type {};
template <class Objective, class T>
struct is_whole_objective<
    Objective, T,
    std::void_t<decltype(std::declval<const Objective&>()(std::declval<const Eigen::Matrix<T, 3, 3>&>(),
                                                         std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                                                         std::declval<const Eigen::Matrix<T, Eigen::Dynamic, 1>&>()))>>
    : std::is_convertible<decltype(std::declval<const Objective&>()(
                              std::declval<const Eigen::Matrix<T, 3, 3>&>(), std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                              std::declval<const Eigen::Matrix<T, Eigen::Dynamic, 1>&>())),
                          T> {};

namespace detail {
using IftDynInner = Eigen::AutoDiffScalar<Eigen::VectorXd>;
using IftDynOuter = Eigen::AutoDiffScalar<Eigen::Matrix<IftDynInner, 6, 1>>;
}  // namespace detail

}  // namespace conformal_pose

#define CONFORMAL_POSE_CHECK_WHOLE_OBJECTIVE(Objective, T)                                              \
  static_assert(::conformal_pose::is_whole_objective<Objective, T>::value,                              \
                "whole objective is missing `template <class T> T operator()(const Eigen::Matrix<T,3,3>& R, " \
                "const Eigen::Matrix<T,3,1>& t, const Eigen::Matrix<T,Eigen::Dynamic,1>& x_all) const` "  \
                "(see ift/ift.hpp)")

namespace conformal_pose {

/// Dynamic-size fallback for a whole objective (contract above). Same result layout and refusals.
template <class Objective>
void ift_jacobian_dynamic(const Objective& objective, const Pose<double>& pose_hat,
                          const std::vector<Eigen::Vector2d>& keypoints, IftResult& out,
                          const IftOptions& options = {}) {
  CONFORMAL_POSE_CHECK_WHOLE_OBJECTIVE(Objective, double);
  CONFORMAL_POSE_CHECK_WHOLE_OBJECTIVE(Objective, detail::IftDynOuter);
  using Outer = detail::IftDynOuter;
  using Inner = detail::IftDynInner;
  const std::size_t n = keypoints.size();
  detail::ift_prepare(out, n);
  if (!detail::pose_and_keypoints_finite(pose_hat, keypoints.data(), n)) {
    detail::ift_refuse_non_finite_input(out);
    return;
  }
  const int nv = static_cast<int>(6 + 2 * n);
  Eigen::Matrix<Outer, 3, 1> t;
  for (int i = 0; i < 3; ++i) {
    t(i).value() = Inner(pose_hat.t(i), nv, 3 + i);
    for (int k = 0; k < 6; ++k) t(i).derivatives()(k) = Inner(k == 3 + i ? 1.0 : 0.0, Eigen::VectorXd::Zero(nv));
  }
  Eigen::Matrix<Outer, Eigen::Dynamic, 1> x_all(static_cast<Eigen::Index>(2 * n));
  for (std::size_t j = 0; j < 2 * n; ++j) {
    Outer v;
    v.value() = Inner(keypoints[j / 2](static_cast<Eigen::Index>(j % 2)), nv, static_cast<int>(6 + j));
    for (int k = 0; k < 6; ++k) v.derivatives()(k) = Inner(0.0, Eigen::VectorXd::Zero(nv));
    x_all(static_cast<Eigen::Index>(j)) = v;
  }
  const Eigen::Matrix<Outer, 3, 3> R = detail::seed_chart_rotation<Outer>(pose_hat.R, nv);
  const Outer o = objective(R, t, x_all);
  Vector6d gradient;
  const Eigen::VectorXd& g = o.value().derivatives();
  if (g.size() != nv) {
    // The objective ignored every variable (a constant): derivatives are all zero.
    gradient.setZero();
  } else {
    gradient = g.head<6>();
  }
  for (int i = 0; i < 6; ++i) {
    const Eigen::VectorXd& row = o.derivatives()(i).derivatives();
    if (row.size() != nv) continue;  // zero row
    out.H_yy.row(i) = row.head<6>().transpose();
    out.J_pose_keypoints.row(i) = row.tail(nv - 6).transpose();
  }
  const double scale = gradient.cwiseAbs().sum() + out.J_pose_keypoints.cwiseAbs().sum();
  detail::ift_finish(out, gradient, scale, options);
}

template <class Objective>
IftResult ift_jacobian_dynamic(const Objective& objective, const Pose<double>& pose_hat,
                               const std::vector<Eigen::Vector2d>& keypoints, const IftOptions& options = {}) {
  IftResult out;
  ift_jacobian_dynamic(objective, pose_hat, keypoints, out, options);
  return out;
}

}  // namespace conformal_pose
