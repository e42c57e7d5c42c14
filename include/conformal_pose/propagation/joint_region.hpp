/// @file
/// The 6-D pose ellipsoid of the Joint rule (docs/design.md 9): {d : d^T Shape^-1 d <= scale}, d = (rotation
/// chart offset [deg], translation offset [m]), with its volume and its projections onto the blocks.
///
/// Projection (why the blocks need no optimisation): the support function of {d^T S^-1 d <= c} in a
/// direction u is sqrt(c u^T S u); for u inside one block that is sqrt(c u_b^T S_bb u_b), the support
/// function of {d_b^T S_bb^-1 d_b <= c}. So the shadow of the 6-D ellipsoid on a block is the block
/// ellipsoid with the same c, and the pose lies in the 6-D region only if both blocks lie in theirs
/// (not conversely: the product of the shadows is larger than the ellipsoid).
/// Volume: V = pi^3/6 c^3 sqrt(det Shape) (the unit 6-ball has volume pi^3/6), in deg^3 m^3.
///
/// Read next: `propagation/pose_region.hpp` (PoseRegion, which holds an Ellipsoid6 under
/// RegionRule::Joint), `propagation/ellipsoid.hpp` (the 3-D block ellipsoids).
#pragma once

#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/spd_solve.hpp"
#include "conformal_pose/core/symmetric_eigen.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/propagation/ellipsoid.hpp"

namespace conformal_pose {

/// {d : (d - center)^T shape^-1 (d - center) <= scale}, d = (rotation chart [deg], t [m]).
/// Default: unbounded (scale = +inf), i.e. all of R^6. A template on the scalar for the reason
/// BasicEllipsoid3 is; Ellipsoid6 is the double one.
template <class Scalar>
struct BasicEllipsoid6 {
  using Vector6 = Eigen::Matrix<Scalar, 6, 1>;  ///< a point or offset: rotation chart (deg), t (m)
  using Matrix6 = Eigen::Matrix<Scalar, 6, 6>;  ///< the shape

  Vector6 center = Vector6::Zero();  ///< rotation chart centre (deg), then t (m)
  Matrix6 shape = Matrix6::Identity();  ///< SPD shape, blocks in deg^2, deg m, m^2
  /// c; +inf: all of R^6.
  Scalar scale = std::numeric_limits<Scalar>::infinity();

  /// @return false when scale is +inf (the region is all of R^6).
  bool bounded() const { return std::isfinite(scale); }

  /// d^T Shape^-1 d for an offset from the centre; +inf when the shape is not positive definite.
  /// @param offset d - center: rotation (deg), then translation (m).
  /// @return the squared Mahalanobis distance (unitless), or +inf.
  Scalar mahalanobis_squared(const Vector6& offset) const {
    Matrix6 L, L_inv;
    if (!detail::cholesky_lower<Scalar, 6>(shape, L, L_inv)) return std::numeric_limits<Scalar>::infinity();
    return (L_inv * offset).squaredNorm();
  }
  /// Membership of an offset from the centre.
  /// @param offset d - center: rotation (deg), then translation (m).
  /// @return true when mahalanobis_squared(offset) <= scale; always true when unbounded.
  bool contains_offset(const Vector6& offset) const { return !bounded() || mahalanobis_squared(offset) <= scale; }

  /// pi^3/6 c^3 sqrt(det Shape), in logarithms from the eigenvalues of the correlation-normalised
  /// shape (the blocks are in deg^2 and m^2, ~6 decades apart), so that it is +inf only if the
  /// volume itself overflows; 0 for a shape that is not positive definite.
  /// @return volume in deg^3 m^3 (+inf when unbounded, NaN for a non-finite shape).
  Scalar volume() const {
    if (!bounded()) return std::numeric_limits<Scalar>::infinity();
    if (!detail::all_finite(shape)) return std::numeric_limits<Scalar>::quiet_NaN();
    const Vector6 diag = shape.diagonal();
    if (!(diag.minCoeff() > Scalar(0))) return Scalar(0);
    const Vector6 inv_sd = diag.cwiseSqrt().cwiseInverse();
    const Matrix6 corr = inv_sd.asDiagonal() * shape * inv_sd.asDiagonal();
    Vector6 values;
    Matrix6 vectors;
    detail::symmetric_eigen_jacobi<Scalar, 6>(corr, values, vectors);
    if (!(values(0) > Scalar(0))) return Scalar(0);
    if (scale == Scalar(0)) return Scalar(0);
    const Scalar pi = Constants<Scalar>::pi();
    const Scalar log_v = std::log(pi * pi * pi / Scalar(6)) + Scalar(3) * std::log(scale) +
                         Scalar(0.5) * (diag.array().log().sum() + values.array().log().sum());
    return std::exp(log_v);
  }

  /// The shadow on the rotation (block 0) or translation (block 1) coordinates.
  /// @param block 0 (rotation, deg) or 1 (translation, m); other values are not checked.
  /// @return the 3-D ellipsoid with that block's centre and shape and the same scale.
  BasicEllipsoid3<Scalar> projection(int block) const {
    BasicEllipsoid3<Scalar> e;
    e.center = center.template segment<3>(3 * block);
    e.shape = shape.template block<3, 3>(3 * block, 3 * block);
    e.scale = scale;
    return e;
  }
};

/// The joint region's 6-D ellipsoid (double).
using Ellipsoid6 = BasicEllipsoid6<double>;

/// Whether a 6x6 is symmetric positive definite with its correlation matrix's smallest eigenvalue
/// above rel_floor (the blocks' units differ, so the raw eigenvalue ratio would mislead).
/// @param m 6x6 matrix (lower triangle read by the eigen-solver).
/// @param rel_floor smallest allowed eigenvalue of the correlation matrix, default 1e-12.
/// @return true when m is finite with positive diagonal and correlation eigenvalues > rel_floor.
template <class Scalar>
bool is_positive_definite(const Eigen::Matrix<Scalar, 6, 6>& m, Scalar rel_floor = Scalar(1e-12)) {
  using Vector6 = Eigen::Matrix<Scalar, 6, 1>;
  using Matrix6 = Eigen::Matrix<Scalar, 6, 6>;
  if (!all_finite(m)) return false;
  const Vector6 diag = m.diagonal();
  if (!(diag.minCoeff() > Scalar(0))) return false;
  const Vector6 inv_sd = diag.cwiseSqrt().cwiseInverse();
  const Matrix6 corr = inv_sd.asDiagonal() * m * inv_sd.asDiagonal();
  Vector6 values;
  Matrix6 vectors;
  detail::symmetric_eigen_jacobi<Scalar, 6>(corr, values, vectors);
  return values(0) > rel_floor;
}

}  // namespace conformal_pose
