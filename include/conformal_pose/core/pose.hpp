/// @file
/// A rigid pose with the one convention used everywhere: p_cam = R p_obj + t.
#pragma once

#include <Eigen/Core>

namespace conformal_pose {

template <class Scalar_>
struct Pose {
  using Scalar = Scalar_;
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

  Matrix3 R = Matrix3::Identity();
  Vector3 t = Vector3::Zero();

  Vector3 transform(const Vector3& p_obj) const { return R * p_obj + t; }
  template <class NewScalar>
  Pose<NewScalar> cast() const {
    return Pose<NewScalar>{R.template cast<NewScalar>(), t.template cast<NewScalar>()};
  }
};

}  // namespace conformal_pose
