/// @file
/// The projection-functor contract, checked at compile time. A camera model is any type with
/// \code
///   template <class T>
///   Eigen::Matrix<T, 2, 1> operator()(const Eigen::Matrix<T, 3, 1>& p_cam) const;  // pixels
/// \endcode
/// usable with T = double and T = an Eigen::AutoDiffScalar (the IFT differentiates through it).
/// Only the call signature is checked; positive depth is the caller's job (`in_front()`).
///
/// Read next: `conformal_pose/camera/pinhole.hpp` (the reference model),
/// `conformal_pose/objective/reprojection_term.hpp` (where a camera is plugged into a cost term).
#pragma once

#include <type_traits>
#include <utility>

#include <Eigen/Core>

namespace conformal_pose {

/// Trait: true iff `const Camera&` is callable with `const Eigen::Matrix<T,3,1>&` and returns
/// exactly `Eigen::Matrix<T,2,1>` (after decay). False (no hard error) otherwise.
/// @tparam Camera camera model type to test.
/// @tparam T scalar the call is tried with (double, or an autodiff scalar).
template <class Camera, class T, class = void>
struct is_camera_model : std::false_type {};

/// Specialisation picked when the call expression is well-formed: compares its return type.
template <class Camera, class T>
struct is_camera_model<Camera, T,
                       std::void_t<decltype(std::declval<const Camera&>()(std::declval<const Eigen::Matrix<T, 3, 1>&>()))>>
    : std::is_same<std::decay_t<decltype(std::declval<const Camera&>()(std::declval<const Eigen::Matrix<T, 3, 1>&>()))>,
                   Eigen::Matrix<T, 2, 1>> {};

/// `is_camera_model<Camera, T>::value`.
template <class Camera, class T>
constexpr bool is_camera_model_v = is_camera_model<Camera, T>::value;

}  // namespace conformal_pose

/// Compile-time check that `Camera` satisfies the camera contract for scalar `T`; expands to a
/// static_assert whose message names the missing operator. Use at namespace or block scope.
#define CONFORMAL_POSE_CHECK_CAMERA(Camera, T)                                                        \
  static_assert(::conformal_pose::is_camera_model_v<Camera, T>,                                       \
                "camera model is missing `template <class T> Eigen::Matrix<T,2,1> operator()("      \
                "const Eigen::Matrix<T,3,1>& p_cam) const` (see camera/camera_contract.hpp)")
