/// @file
/// The projection-functor contract, checked at compile time. A camera model is any type with
/// \code
///   template <class T>
///   Eigen::Matrix<T, 2, 1> operator()(const Eigen::Matrix<T, 3, 1>& p_cam) const;  // pixels
/// \endcode
/// usable with T = double and T = an Eigen::AutoDiffScalar (the IFT differentiates through it).
#pragma once

#include <type_traits>
#include <utility>

#include <Eigen/Core>

namespace conformal_pose {

template <class Camera, class T, class = void>
struct is_camera_model : std::false_type {};

template <class Camera, class T>
struct is_camera_model<Camera, T,
                       std::void_t<decltype(std::declval<const Camera&>()(std::declval<const Eigen::Matrix<T, 3, 1>&>()))>>
    : std::is_same<std::decay_t<decltype(std::declval<const Camera&>()(std::declval<const Eigen::Matrix<T, 3, 1>&>()))>,
                   Eigen::Matrix<T, 2, 1>> {};

template <class Camera, class T>
constexpr bool is_camera_model_v = is_camera_model<Camera, T>::value;

}  // namespace conformal_pose

#define CONFORMAL_POSE_CHECK_CAMERA(Camera, T)                                                        \
  static_assert(::conformal_pose::is_camera_model_v<Camera, T>,                                       \
                "camera model is missing `template <class T> Eigen::Matrix<T,2,1> operator()("      \
                "const Eigen::Matrix<T,3,1>& p_cam) const` (see camera/camera_contract.hpp)")
