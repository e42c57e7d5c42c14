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

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/propagation/ellipsoid.hpp"

namespace conformal_pose {

/// {d : (d - center)^T shape^-1 (d - center) <= scale}, d = (rotation chart [deg], t [m]).
/// Default: unbounded (scale = +inf), i.e. all of R^6.
struct Ellipsoid6 {
  Vector6d center = Vector6d::Zero();  ///< rotation chart centre (deg), then t (m)
  Matrix6d shape = Matrix6d::Identity();  ///< SPD shape, blocks in deg^2, deg m, m^2
  /// c; +inf: all of R^6.
  double scale = std::numeric_limits<double>::infinity();

  /// @return false when scale is +inf (the region is all of R^6).
  bool bounded() const { return std::isfinite(scale); }

  /// d^T Shape^-1 d for an offset from the centre; +inf when the shape is not positive definite.
  /// @param offset d - center: rotation (deg), then translation (m).
  /// @return the squared Mahalanobis distance (unitless), or +inf.
  double mahalanobis_squared(const Vector6d& offset) const {
    const Eigen::LLT<Matrix6d> llt(shape);
    if (llt.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    return offset.dot(llt.solve(offset));
  }
  /// Membership of an offset from the centre.
  /// @param offset d - center: rotation (deg), then translation (m).
  /// @return true when mahalanobis_squared(offset) <= scale; always true when unbounded.
  bool contains_offset(const Vector6d& offset) const { return !bounded() || mahalanobis_squared(offset) <= scale; }

  /// pi^3/6 c^3 sqrt(det Shape), in logarithms from the eigenvalues of the correlation-normalised
  /// shape (the blocks are in deg^2 and m^2, ~6 decades apart), so that it is +inf only if the
  /// volume itself overflows; 0 for a shape that is not positive definite.
  /// @return volume in deg^3 m^3 (+inf when unbounded, NaN for a non-finite shape).
  double volume() const {
    if (!bounded()) return std::numeric_limits<double>::infinity();
    if (!detail::all_finite(shape)) return std::numeric_limits<double>::quiet_NaN();
    const Vector6d diag = shape.diagonal();
    if (!(diag.minCoeff() > 0.0)) return 0.0;
    const Vector6d inv_sd = diag.cwiseSqrt().cwiseInverse();
    const Matrix6d corr = inv_sd.asDiagonal() * shape * inv_sd.asDiagonal();
    const Eigen::SelfAdjointEigenSolver<Matrix6d> es(corr, Eigen::EigenvaluesOnly);
    if (!(es.eigenvalues().minCoeff() > 0.0)) return 0.0;
    if (scale == 0.0) return 0.0;
    const double pi = Constants<double>::pi();
    const double log_v = std::log(pi * pi * pi / 6.0) + 3.0 * std::log(scale) +
                         0.5 * (diag.array().log().sum() + es.eigenvalues().array().log().sum());
    return std::exp(log_v);
  }

  /// The shadow on the rotation (block 0) or translation (block 1) coordinates.
  /// @param block 0 (rotation, deg) or 1 (translation, m); other values are not checked.
  /// @return the 3-D ellipsoid with that block's centre and shape and the same scale.
  Ellipsoid3 projection(int block) const {
    Ellipsoid3 e;
    e.center = center.segment<3>(3 * block);
    e.shape = shape.block<3, 3>(3 * block, 3 * block);
    e.scale = scale;
    return e;
  }
};

/// Whether a 6x6 is symmetric positive definite with its correlation matrix's smallest eigenvalue
/// above rel_floor (the blocks' units differ, so the raw eigenvalue ratio would mislead).
/// @param m 6x6 matrix (lower triangle read by the eigen-solver).
/// @param rel_floor smallest allowed eigenvalue of the correlation matrix, default 1e-12.
/// @return true when m is finite with positive diagonal and correlation eigenvalues > rel_floor.
inline bool is_positive_definite(const Matrix6d& m, double rel_floor = 1e-12) {
  if (!all_finite(m)) return false;
  const Vector6d diag = m.diagonal();
  if (!(diag.minCoeff() > 0.0)) return false;
  const Vector6d inv_sd = diag.cwiseSqrt().cwiseInverse();
  const Matrix6d corr = inv_sd.asDiagonal() * m * inv_sd.asDiagonal();
  const Eigen::SelfAdjointEigenSolver<Matrix6d> es(corr, Eigen::EigenvaluesOnly);
  return es.eigenvalues().minCoeff() > rel_floor;
}

}  // namespace conformal_pose
