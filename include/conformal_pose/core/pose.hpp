/// @file
/// A rigid pose with the one convention used everywhere: p_cam = R p_obj + t.
///
/// Read next: `core/types.hpp` (the 6-D chart y = (delta, t) poses are perturbed in) and
/// `rotation/so3.hpp` (exp / log of the rotation part).
#pragma once

#include <Eigen/Core>

namespace conformal_pose {

/// Object-to-camera rigid transform: a point p_obj in the object frame is at p_cam = R p_obj + t
/// in the camera frame (z > 0 in front of the camera). Default-constructed: the identity.
/// @tparam Scalar_ double, float or an autodiff scalar.
template <class Scalar_>
struct Pose {
  using Scalar = Scalar_;                        ///< the element type
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;  ///< type of R
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;  ///< type of t and of points

  /// Rotation object -> camera, in SO(3) (not checked here; the library checks user poses with
  /// is_rotation). Identity by default.
  Matrix3 R = Matrix3::Identity();
  /// Position of the object origin in the camera frame, in the unit of the object points (the
  /// library's docs write metres). Zero by default.
  Vector3 t = Vector3::Zero();

  /// Maps an object-frame point into the camera frame.
  /// @param p_obj point in the object frame.
  /// @return R p_obj + t.
  Vector3 transform(const Vector3& p_obj) const { return R * p_obj + t; }
  /// The same pose with its entries converted element-wise (Eigen's cast).
  /// @tparam NewScalar the target scalar type.
  /// @return a Pose<NewScalar> with R and t cast.
  template <class NewScalar>
  Pose<NewScalar> cast() const {
    return Pose<NewScalar>{R.template cast<NewScalar>(), t.template cast<NewScalar>()};
  }
};

}  // namespace conformal_pose
