/// @file
/// A 3D confidence ellipsoid {d : (d - center)^T Shape^-1 (d - center) <= scale} with its volume.
/// The rotation and translation blocks of a pose region are each one of these.
///
/// Read next: `propagation/pose_region.hpp` (the pose region made of two Ellipsoid3),
/// `propagation/joint_region.hpp` (the 6-D ellipsoid of the Joint rule and its 3-D shadows).
#pragma once

#include <cmath>
#include <limits>

#include <Eigen/Core>
#include <Eigen/LU>  // determinant

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/spd_solve.hpp"
#include "conformal_pose/core/symmetric_eigen.hpp"

namespace conformal_pose {

/// {d : (d - center)^T shape^-1 (d - center) <= scale} in rotation coordinates (deg) or
/// translation (m). Default: the unit ball at 0. A template on the scalar, so that a file that
/// includes this header and does not use it compiles none of Eigen's solvers; Ellipsoid3 is the
/// double one, the one the pose regions hold.
template <class Scalar>
struct BasicEllipsoid3 {
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;  ///< a point or offset
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;  ///< the shape

  Vector3 center = Vector3::Zero();  ///< centre, same coordinates as `shape` (deg or m)
  /// SPD shape (e.g. the propagated covariance block, deg^2 or m^2).
  Matrix3 shape = Matrix3::Identity();
  /// c: the region is shape scaled by c (a Mahalanobis radius of sqrt(c)). +inf: all of R^3.
  Scalar scale = Scalar(1);

  /// @return false when scale is +inf (the region is all of R^3).
  bool bounded() const { return std::isfinite(scale); }

  /// (d - center)^T Shape^-1 (d - center), for an offset d in the same coordinates.
  /// @param d_minus_center offset from the centre (deg or m, as `shape`).
  /// @return the squared Mahalanobis distance (unitless). For a singular shape it is a finite
  ///   pseudo-inverse value (0 along the null space): test the shape with is_positive_definite
  ///   first (a PoseRegion with such a shape is Degenerate and contains nothing).
  Scalar mahalanobis_squared(const Vector3& d_minus_center) const {
    Vector3 x;
    detail::solve_symmetric_pivoted<Scalar, 3>(shape, d_minus_center, x);
    return d_minus_center.dot(x);
  }
  /// Membership of an offset from the centre (what the pose-region `error()` functions give).
  /// @param offset d - center (deg or m, as `shape`).
  /// @return true when mahalanobis_squared(offset) <= scale; always true when unbounded.
  bool contains_offset(const Vector3& offset) const {
    if (!bounded()) return true;
    return mahalanobis_squared(offset) <= scale;
  }
  /// 4/3 pi c^(3/2) sqrt(det Shape); 0 for a singular shape or one with det < 0 (an indefinite
  /// shape with det > 0 gets a meaningless positive value). When c^(3/2) or det
  /// Shape leaves the double range on its own (c = 1e300, entries of 1e-120) the product is formed
  /// in logarithms from the eigenvalues, so the result is +inf only if the volume itself is.
  /// @return volume in deg^3 or m^3 (+inf when unbounded, 0 when det Shape <= 0, NaN for a
  ///   non-finite shape).
  Scalar volume() const {
    if (!bounded()) return std::numeric_limits<Scalar>::infinity();
    const Scalar k = Scalar(4) / Scalar(3) * Constants<Scalar>::pi();
    const Scalar det = shape.determinant();
    const Scalar c32 = std::pow(scale, Scalar(1.5));
    if (std::isnormal(det) && std::isnormal(c32)) {
      if (det < Scalar(0)) return Scalar(0);
      const Scalar v = k * c32 * std::sqrt(det);
      if (std::isnormal(v)) return v;
    }
    if (!detail::all_finite(shape)) return std::numeric_limits<Scalar>::quiet_NaN();
    const Vector3 values = eigenvalues();
    if (!(values.minCoeff() > Scalar(0))) return Scalar(0);
    const Scalar log_v = std::log(k) + Scalar(1.5) * std::log(scale) + Scalar(0.5) * values.array().log().sum();
    return std::exp(log_v);
  }
  /// Semi-axis lengths sqrt(c lambda_i), ascending.
  /// @return the three semi-axes, in the units of `center` (negative eigenvalues clamped to 0).
  Vector3 semi_axes() const { return (eigenvalues().cwiseMax(Scalar(0)) * scale).cwiseSqrt(); }

 private:
  Vector3 eigenvalues() const {  // of the shape, ascending
    Vector3 values;
    Matrix3 vectors;
    detail::symmetric_eigen_jacobi<Scalar, 3>(shape, values, vectors);
    return values;
  }
};

/// The rotation or translation block of a pose region (double).
using Ellipsoid3 = BasicEllipsoid3<double>;

/// Whether a 3x3 is symmetric positive definite to within a relative eigenvalue floor (finite,
/// largest eigenvalue positive, smallest above rel_floor times the largest): a usable ellipsoid shape.
/// Like the eigen-solvers, reads the lower triangle. A Cholesky factor L answers first when it
/// proves the floor: lambda_min / lambda_max >= 1 / (tr(m) tr(m^-1)), tr(m^-1) = |L^-1|_F^2, so a
/// product below 1e-2 / rel_floor (a margin far above rounding) settles it; the eigenvalues decide
/// otherwise.
/// @param m 3x3 matrix (lower triangle read).
/// @param rel_floor smallest allowed lambda_min / lambda_max, default 1e-14.
/// @return true when m is finite and SPD with lambda_min > rel_floor * lambda_max.
template <class Scalar>
bool is_positive_definite(const Eigen::Matrix<Scalar, 3, 3>& m, Scalar rel_floor = Scalar(1e-14)) {
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  if (!all_finite(m)) return false;
  Matrix3 L, L_inv;
  if (detail::cholesky_lower<Scalar, 3>(m, L, L_inv)) {
    const Scalar bound = m.trace() * L_inv.squaredNorm();
    if (std::isfinite(bound) && bound * rel_floor < Scalar(1e-2)) return true;
  }
  Eigen::Matrix<Scalar, 3, 1> values;
  detail::symmetric_eigen_jacobi<Scalar, 3>(m, values, L);
  const Scalar hi = values(2), lo = values(0);
  return hi > Scalar(0) && lo > rel_floor * hi;
}

}  // namespace conformal_pose
