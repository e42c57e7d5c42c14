/// @file
/// Fixed-size Eigen types of the 6-dimensional pose chart y = (delta, t) (rotation first).
///
/// Read next: `core/pose.hpp` (the pose the chart is about) and `rotation/tangent_chart.hpp`
/// (delta).
#pragma once

#include <Eigen/Core>

namespace conformal_pose {

/// A pose 6-vector, rotation part first: in the tangent chart y = (delta [rad], t [m]) (a gradient
/// dO/dy, a step), or in a parameterization's (deg, m) (a region's centre or an error).
using Vector6d = Eigen::Matrix<double, 6, 1>;
/// 6 x 6 over a pose 6-vector, rotation block first: H_yy in the tangent chart, or a pose
/// covariance Sigma_y in a parameterization's (deg, m).
using Matrix6d = Eigen::Matrix<double, 6, 6>;
/// 6 x 2N: one column pair per keypoint (u_n, v_n), as J_pose_keypoints and H_yx.
using Matrix6Xd = Eigen::Matrix<double, 6, Eigen::Dynamic>;

}  // namespace conformal_pose
