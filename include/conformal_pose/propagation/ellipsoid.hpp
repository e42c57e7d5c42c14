/// @file
/// A 3D confidence ellipsoid {d : (d - center)^T Shape^-1 (d - center) <= scale} with its volume.
/// The rotation and translation blocks of a pose region are each one of these.
///
/// Read next: `propagation/pose_region.hpp` (the pose region made of two Ellipsoid3),
/// `propagation/joint_region.hpp` (the 6-D ellipsoid of the Joint rule and its 3-D shadows).
#pragma once

#include <cmath>
#include <limits>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

/// {d : (d - center)^T shape^-1 (d - center) <= scale} in rotation coordinates (deg) or
/// translation (m). Default: the unit ball at 0.
struct Ellipsoid3 {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();  ///< centre, same coordinates as `shape` (deg or m)
  /// SPD shape (e.g. the propagated covariance block, deg^2 or m^2).
  Eigen::Matrix3d shape = Eigen::Matrix3d::Identity();
  /// c: the region is shape scaled by c (a Mahalanobis radius of sqrt(c)). +inf: all of R^3.
  double scale = 1.0;

  /// @return false when scale is +inf (the region is all of R^3).
  bool bounded() const { return std::isfinite(scale); }

  /// (d - center)^T Shape^-1 (d - center), for an offset d in the same coordinates.
  /// @param d_minus_center offset from the centre (deg or m, as `shape`).
  /// @return the squared Mahalanobis distance (unitless). For a singular shape it is a finite
  ///   pseudo-inverse value (0 along the null space): test the shape with is_positive_definite
  ///   first (a PoseRegion with such a shape is Degenerate and contains nothing).
  double mahalanobis_squared(const Eigen::Vector3d& d_minus_center) const {
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(shape);
    return d_minus_center.dot(ldlt.solve(d_minus_center));
  }
  /// Membership of an offset from the centre (what the pose-region `error()` functions give).
  /// @param offset d - center (deg or m, as `shape`).
  /// @return true when mahalanobis_squared(offset) <= scale; always true when unbounded.
  bool contains_offset(const Eigen::Vector3d& offset) const {
    if (!bounded()) return true;
    return mahalanobis_squared(offset) <= scale;
  }
  /// 4/3 pi c^(3/2) sqrt(det Shape); 0 for a singular shape or one with det < 0 (an indefinite
  /// shape with det > 0 gets a meaningless positive value). When c^(3/2) or det
  /// Shape leaves the double range on its own (c = 1e300, entries of 1e-120) the product is formed
  /// in logarithms from the eigenvalues, so the result is +inf only if the volume itself is.
  /// @return volume in deg^3 or m^3 (+inf when unbounded, 0 when det Shape <= 0, NaN for a
  ///   non-finite shape).
  double volume() const {
    if (!bounded()) return std::numeric_limits<double>::infinity();
    const double k = 4.0 / 3.0 * Constants<double>::pi();
    const double det = shape.determinant();
    const double c32 = std::pow(scale, 1.5);
    if (std::isnormal(det) && std::isnormal(c32)) {
      if (det < 0.0) return 0.0;
      const double v = k * c32 * std::sqrt(det);
      if (std::isnormal(v)) return v;
    }
    if (!detail::all_finite(shape)) return std::numeric_limits<double>::quiet_NaN();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(shape, Eigen::EigenvaluesOnly);
    if (!(es.eigenvalues().minCoeff() > 0.0)) return 0.0;
    const double log_v = std::log(k) + 1.5 * std::log(scale) + 0.5 * es.eigenvalues().array().log().sum();
    return std::exp(log_v);
  }
  /// Semi-axis lengths sqrt(c lambda_i), ascending.
  /// @return the three semi-axes, in the units of `center` (negative eigenvalues clamped to 0).
  Eigen::Vector3d semi_axes() const;
};

inline Eigen::Vector3d Ellipsoid3::semi_axes() const {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(shape, Eigen::EigenvaluesOnly);
  return (es.eigenvalues().cwiseMax(0.0) * scale).cwiseSqrt();
}

/// Whether a 3x3 is symmetric positive definite to within a relative eigenvalue floor (finite,
/// largest eigenvalue positive, smallest above rel_floor times the largest): a usable ellipsoid shape.
/// Like the eigen-solvers, reads the lower triangle. A Cholesky factor L answers first when it
/// proves the floor: lambda_min / lambda_max >= 1 / (tr(m) tr(m^-1)), tr(m^-1) = |L^-1|_F^2, so a
/// product below 1e-2 / rel_floor (a margin far above rounding) settles it; the eigenvalues decide
/// otherwise.
/// @param m 3x3 matrix (lower triangle read).
/// @param rel_floor smallest allowed lambda_min / lambda_max, default 1e-14.
/// @return true when m is finite and SPD with lambda_min > rel_floor * lambda_max.
inline bool is_positive_definite(const Eigen::Matrix3d& m, double rel_floor = 1e-14) {
  if (!all_finite(m)) return false;
  const Eigen::LLT<Eigen::Matrix3d> llt(m);
  if (llt.info() == Eigen::Success) {
    const Eigen::Matrix3d L_inv = llt.matrixL().solve(Eigen::Matrix3d::Identity());
    const double bound = m.trace() * L_inv.squaredNorm();
    if (std::isfinite(bound) && bound * rel_floor < 1e-2) return true;
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(m, Eigen::EigenvaluesOnly);
  const double hi = es.eigenvalues().maxCoeff(), lo = es.eigenvalues().minCoeff();
  return hi > 0.0 && lo > rel_floor * hi;
}

}  // namespace conformal_pose
