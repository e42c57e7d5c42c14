/// @file
/// First-order propagation of the keypoint regions to the pose (paper eq. 13, docs/design.md 2.8).
///
/// Derivation. The IFT (ift/) gives J = dy*/dx at the estimate, rows (delta [rad], t [m]) of the
/// tangent chart R = Exp(delta) R_hat, columns (u1, v1, u2, v2, ...). The user's rotation coordinates
/// c (degrees) relate to delta by c = c_hat + P (180/pi) delta + O(delta^2), P = Param::J_param_tangent,
/// so with A = blockdiag(P 180/pi, I3)
///   J_param = A J,        Sigma_y = J_param Sigma_x J_param^T = sum_n J_n S_n J_n^T,
/// where Sigma_x = blockdiag(S_n) holds the calibrated keypoint regions' shapes (q^2 Sigma_n for
/// Mahalanobis ellipses, r_n^2 I for balls) and J_n is the 6x2 column block of keypoint n.
/// The sum over n is O(N) and never forms the 2N x 2N Sigma_x. Without J (IftOptions::jacobian =
/// false), J_n = -H_yy^-1 H_yx,n gives the same matrix as H_yy^-1 (sum_n H_yx,n S_n H_yx,n^T) H_yy^-1:
/// propagate_covariance computes either inner sum (make_pose_region from an IftResult uses H_yx).
///
/// Read next: `propagation/pose_region.hpp` (make_pose_region: this covariance scaled into a
/// calibrated region), `ift/ift.hpp` (where J and H_yx come from).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/rotation/parameterization.hpp"

namespace conformal_pose {

/// A = blockdiag(P (180/pi), I3) = d(Param degrees, m) / d(tangent rad, m) at R_hat.
/// @tparam Param a rotation parameterization (rotation/parameterization.hpp; checked).
/// @param R_hat estimated rotation, 3x3.
/// @return the 6x6 A; huge or not finite near Param's singularity (check singularity_margin_deg).
template <class Param>
Matrix6d J_pose_param_tangent(const Eigen::Matrix3d& R_hat) {
  CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(Param);
  Matrix6d A = Matrix6d::Identity();
  A.topLeftCorner<3, 3>() = Param::J_param_tangent(R_hat) * Constants<double>::deg_per_rad();
  return A;
}

/// J_param = A J_pose_keypoints (6 x 2N): the IFT Jacobian with rotation rows in Param degrees.
/// @tparam Param a rotation parameterization (rotation/parameterization.hpp).
/// @param J_pose_keypoints IftResult::J_pose_keypoints, 6 x 2N (rows delta [rad], t [m]).
/// @param R_hat estimated rotation, 3x3.
/// @return 6 x 2N, rows (Param [deg], t [m]) per px.
template <class Param>
Matrix6Xd to_parameterization(const Matrix6Xd& J_pose_keypoints, const Eigen::Matrix3d& R_hat) {
  return J_pose_param_tangent<Param>(R_hat) * J_pose_keypoints;
}

/// Sigma_y = sum_n J_n S_n J_n^T with S_n the keypoint regions' shapes (throws on a size mismatch
/// or an unbounded region: the infinite-quantile case has no finite pose covariance).
/// @param J 6 x 2N Jacobian (any row coordinates; the result is in the same ones).
/// @param regions N calibrated keypoint regions (px); a count other than J.cols() / 2 or an
///   unbounded region throws invalid_argument.
/// @return the symmetrised 6x6 Sigma_y, in the squared row units of J.
template <class U = void>
Matrix6d propagate_covariance(const detail::Deferred<U, Matrix6Xd>& J, const KeypointRegions<double>& regions) {
  using M6 = detail::Deferred<U, Matrix6d>;  // deferred to the call (core/common.hpp)
  if (J.cols() != 2 * static_cast<Eigen::Index>(regions.size()))
    detail::throw_invalid("Jacobian has " + detail::to_string(J.cols()) + " columns, expected 2 x regions =",
                          2 * regions.size());
  M6 S = M6::Zero();
  for (std::size_t n = 0; n < regions.size(); ++n) {
    if (!regions[n].bounded()) detail::throw_invalid("keypoint region is unbounded (infinite quantile)", n);
    const detail::Deferred<U, Eigen::Matrix<double, 6, 2>> Jn =
        J.template middleCols<2>(2 * static_cast<Eigen::Index>(n));
    S.noalias() += Jn * regions[n].shape() * Jn.transpose();
  }
  return M6(0.5 * (S + S.transpose()));
}

}  // namespace conformal_pose
