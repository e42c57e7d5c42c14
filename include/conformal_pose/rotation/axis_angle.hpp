/// @file
/// Rotation vectors in degrees, w = theta * axis with |w| = theta in [0, 180] (BPnP's and OpenCV's
/// rvec, scaled to degrees): R = Exp(w * pi / 180). Used by the AxisAngle parameterization.
///
/// Read next: `rotation/parameterization.hpp` (the AxisAngle chart built on these two functions),
/// `rotation/so3.hpp` (the radian Exp/Log underneath).
#pragma once

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// R = Exp(w_deg * pi / 180). Any w is accepted (|w| > 180 wraps around, as Exp does).
/// @tparam Scalar double or an autodiff scalar.
/// @param w_deg rotation vector, degrees (axis * angle).
/// @return the 3x3 rotation matrix.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> axis_angle_to_matrix(const Eigen::Matrix<Scalar, 3, 1>& w_deg) {
  return so3_exp(Eigen::Matrix<Scalar, 3, 1>(w_deg * Constants<Scalar>::rad_per_deg()));
}

/// Log(R) in degrees, |w| in [0, 180]. At exactly 180 deg both w and -w are valid; so3_log picks
/// one. Precondition: R is a rotation (not checked).
/// @param R 3x3 rotation matrix.
/// @return rotation vector w in degrees, |w| in [0, 180].
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> matrix_to_axis_angle(const Eigen::Matrix<Scalar, 3, 3>& R) {
  return Eigen::Matrix<Scalar, 3, 1>(so3_log(R) * Constants<Scalar>::deg_per_rad());
}

}  // namespace conformal_pose
