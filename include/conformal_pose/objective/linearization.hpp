/// @file
/// One linearization of a PnP objective at a pose: what the LM refiner (pnp/refine.hpp) steps on
/// and what the IFT (ift/ift.hpp) differentiates, so that both see the same numbers.
///
/// At the tangent chart's origin around a pose (rotation/tangent_chart.hpp: R = Exp(delta) R_hat,
/// t = t_hat + dt, delta in radians), for O(y; x) = sum_n O_n(y, x_n):
///   cost = O,  gradient = dO/dy (6),  H_yy = d2O/dy2 (6x6, or a model of it: `kind`),
///   H_yx = d2O/dy dx (6 x 2N, column pair n = d2O_n/dy dx_n), filled only when `with_H_yx`,
///   gradient_scale = sum_n (|dO_n/dy|_1 + |d2O_n/dy dx_n|_1 * 1 px)  (entrywise 1-norms),
/// the scale of the relative stationarity tests of both the refiner and the IFT. The gradient and
/// H_yx are always exact (in double unless `single_precision`); only H_yy depends on `kind`.
///
/// Precision: a caller that needs only a step (the refiner, far from the minimum) may set
/// `allow_single_precision`; an objective that can (PinholeObjective, with enough terms) then sums
/// the gradient, H_yy and gradient_scale in single precision and says so in `single_precision`.
/// Such a gradient is accurate to about 1e-7 gradient_scale (test_ift sees 1e-8; the cost stays
/// double): good for a step while |gradient| is well above that, never for a stationarity test
/// or the IFT. It holds no H_yx: an objective that makes one clears `with_H_yx`.
/// Closer to the minimum, `allow_single_precision_hessian` asks for less: H_yy and gradient_scale
/// in single precision, the cost and the gradient in double (`single_precision_hessian` says it
/// was done). Such a gradient is the double pass's (to the bit, unless the compiler contracts
/// products into FMAs differently: then to rounding), so a step from it shrinks the gradient as
/// an exact one does whatever its size; H_yy's ~1e-7 relative rounding only perturbs the step
/// (test_ift). Still not for a stationarity test or the IFT, and no H_yx either.
///
/// Read next: `conformal_pose/objective/pose_objective.hpp` (the objective contract that fills a
/// Linearization), `conformal_pose/pnp/refine.hpp` (the refiner that consumes it).
#pragma once

#include <cmath>
#include <cstddef>
#include <limits>

#include <Eigen/Core>

#include "conformal_pose/core/types.hpp"

namespace conformal_pose {

/// Which H_yy a linearization holds.
enum class HessianKind {
  Exact,              ///< d2O/dy2
  GaussNewton,        ///< without the residual curvature 2 rho' sum_k w_k d2r_k/dy2 (exact at zero residual)
  RobustGaussNewton,  ///< Gauss-Newton with rho'' clamped at 0 (IRLS): PSD, the refiner's model far from the minimum
};
/// Display name of a HessianKind.
/// @param k the kind.
/// @return "exact", "gauss-newton" or "robust gauss-newton"; "unknown" for an out-of-range value.
inline const char* to_string(HessianKind k) {
  switch (k) {
    case HessianKind::Exact: return "exact";
    case HessianKind::GaussNewton: return "gauss-newton";
    case HessianKind::RobustGaussNewton: return "robust gauss-newton";
  }
  return "unknown";
}

/// Outcome of a linearize() call, stored in Linearization::status.
enum class LinearizationStatus {
  Success,            ///< every output is finite; the linearization is usable
  PointBehindCamera,  ///< correspondence `bad_index` has depth <= 0 under the pose (`bad_depth`)
  NonFinite,          ///< a cost, derivative or scale is NaN or inf (overflow, a point at depth ~0)
  NotRun,             ///< never linearized (a fresh object)
};
/// Display name of a LinearizationStatus.
/// @param s the status.
/// @return "success", "point behind camera", "non-finite" or "not run"; "unknown" for an
///         out-of-range value.
inline const char* to_string(LinearizationStatus s) {
  switch (s) {
    case LinearizationStatus::Success: return "success";
    case LinearizationStatus::PointBehindCamera: return "point behind camera";
    case LinearizationStatus::NonFinite: return "non-finite";
    case LinearizationStatus::NotRun: return "not run";
  }
  return "unknown";
}

/// Cost, gradient and Hessian blocks of an objective O(y; x) at a pose, in the tangent chart
/// y = (delta [rad], dt [m]) around it (see the file description for the definitions). Filled by an
/// objective's linearize() (prepare(), accumulate, then finish() or fail_behind_camera());
/// reusable across calls without reallocation. Only meaningful when ok().
struct Linearization {
  LinearizationStatus status = LinearizationStatus::NotRun;  ///< outcome of the last linearize(); NotRun when fresh
  HessianKind kind = HessianKind::Exact;  ///< the H_yy model held (set by prepare() from the request)
  double cost = 0.0;  ///< O = sum_n rho(s_n) at the pose (whitened, unitless; always double)
  Vector6d gradient = Vector6d::Zero();  ///< dO/dy, (rotation [1/rad], translation [1/m])
  Matrix6d H_yy = Matrix6d::Zero();  ///< d2O/dy2 or its model per `kind` (6x6, symmetric)
  double gradient_scale = 0.0;  ///< sum_n (|dO_n/dy|_1 + |d2O_n/dy dx_n|_1 * 1 px): scale of the stationarity tests
  /// Set by the caller: fill H_yx (sized 6 x 2N by `prepare`). Cleared by an objective that makes
  /// a single-precision linearization (which holds no H_yx).
  bool with_H_yx = false;
  /// Set by the caller: single precision is acceptable (see the file header); objectives may ignore it.
  bool allow_single_precision = false;
  /// Set by the objective after prepare() (which clears it): gradient, H_yy and gradient_scale are
  /// single-precision sums.
  bool single_precision = false;
  /// Set by the caller: H_yy and gradient_scale in single precision are acceptable, the gradient
  /// double (see the file header; allow_single_precision, when also set, takes precedence).
  bool allow_single_precision_hessian = false;
  /// Set by the objective after prepare() (which clears it): H_yy and gradient_scale are
  /// single-precision sums, cost and gradient double.
  bool single_precision_hessian = false;
  /// d2O/dy dx, 6 x 2N (column pair n = d2O_n/dy dx_n, per px); valid only when `with_H_yx` was
  /// set and still is after linearize(), left unsized/stale otherwise.
  Matrix6Xd H_yx;
  std::size_t bad_index = 0;  ///< with PointBehindCamera: the correspondence
  double bad_depth = std::numeric_limits<double>::quiet_NaN();  ///< with PointBehindCamera: its depth Z (<= 0 or NaN); NaN otherwise

  /// @return true iff status == Success.
  bool ok() const { return status == LinearizationStatus::Success; }
  /// @return true iff H_yy is the exact Hessian (kind == Exact).
  bool exact() const { return kind == HessianKind::Exact; }

  /// Resets the sums for n correspondences and the requested kind (no allocation when H_yx already
  /// has the size). Every objective's linearize() starts with this.
  /// @param n number of correspondences N (sizes H_yx to 6 x 2N when `with_H_yx`).
  /// @param k the H_yy model requested; stored in `kind`.
  void prepare(std::size_t n, HessianKind k) {
    kind = k;
    status = LinearizationStatus::NotRun;
    single_precision = single_precision_hessian = false;
    cost = 0.0;
    gradient.setZero();
    H_yy.setZero();
    gradient_scale = 0.0;
    bad_index = 0;
    bad_depth = std::numeric_limits<double>::quiet_NaN();
    if (with_H_yx) size_H_yx(n);
  }
  /// H_yx sized 6 x 2N for n correspondences (no allocation when it has the size already).
  /// Contents are not cleared.
  /// @param n number of correspondences N.
  void size_H_yx(std::size_t n) {
    if (H_yx.cols() != static_cast<Eigen::Index>(2 * n)) H_yx.resize(6, static_cast<Eigen::Index>(2 * n));
  }

  /// Ends a linearization: Success only if everything is finite (a finite cost can still have an
  /// overflowing gradient or Hessian: a point at depth 1e-300).
  /// Checks cost, gradient_scale, gradient and H_yy (not H_yx).
  /// @return true and status = Success if all are finite; false and status = NonFinite otherwise.
  bool finish() {
    const bool finite = std::isfinite(cost) && std::isfinite(gradient_scale) && gradient.allFinite() && H_yy.allFinite();
    status = finite ? LinearizationStatus::Success : LinearizationStatus::NonFinite;
    return finite;
  }
  /// Ends a linearization with PointBehindCamera.
  /// @param index the offending correspondence (stored in bad_index).
  /// @param depth its camera-frame depth Z (stored in bad_depth).
  /// @return false, so that linearize() can `return out.fail_behind_camera(n, z);`.
  bool fail_behind_camera(std::size_t index, double depth) {
    status = LinearizationStatus::PointBehindCamera;
    bad_index = index;
    bad_depth = depth;
    return false;
  }
};

}  // namespace conformal_pose
