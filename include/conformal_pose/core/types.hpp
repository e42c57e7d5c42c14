/// @file
/// Fixed-size Eigen types of the 6-dimensional pose chart y = (delta, t) (rotation first).
#pragma once

#include <Eigen/Core>

namespace conformal_pose {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;
/// 6 x 2N: one column pair per keypoint (u_n, v_n), e.g. J_pose_keypoints and H_yx.
using Matrix6Xd = Eigen::Matrix<double, 6, Eigen::Dynamic>;

}  // namespace conformal_pose
