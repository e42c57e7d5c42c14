/// @file
/// Initializer policies of the estimator (pipeline/pose_estimator.hpp): where the refiner starts.
///
/// Contract:
/// \code
///   struct MyInitializer {
///     // keypoints[n] (pixels) and row_scales[n] >= 0 (1 / equivalent std, px^-1) of the n
///     // correspondences; writes the start pose and returns Success, or a failure status with
///     // `message` (static text) saying why. May keep workspace (not const).
///     PnpStatus initialize(const Eigen::Vector2d* keypoints, const double* row_scales, std::size_t n,
///                          Pose<double>& pose, const char*& message);
///   };
/// \endcode
/// - EpnpInitializer: weighted EPnP on a pinhole camera (pnp/epnp.hpp).
/// - UndistortedEpnpInitializer: a radial-tangential camera; keypoints are undistorted (Newton on
///   the distortion map, camera/radial_tangential.hpp) into the pinhole image, then EPnP.
/// - GivenPoseInitializer: a pose you set (tracking, a detector's own pose, a test).
///
/// Read next: `pipeline/pose_estimator.hpp` (the estimator that calls initialize() and then
/// refines), `pnp/epnp.hpp` (the solver behind the EPnP initializers).
#pragma once

#include <cstddef>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// Correspondences EpnpInitializer uses at most (dense input): an evenly spaced subset. The start
/// only has to lie in the LM's basin: on the 20 cm object of bench_region, 64 of 1024 points start
/// 7 mm from the optimum instead of 3 mm, the LM takes the same 5 linearizations and lands on the
/// same pose to 1e-11, and EPnP costs 4.4 us instead of 35 us.
constexpr std::size_t kEpnpInitializerMaxPoints = 64;

/// EPnP as the estimator's initializer. With more than `max_points` correspondences it solves on the
/// evenly spaced subset i = floor(j N / max_points), j < max_points (with their row scales), and on all of
/// them if that subset holds less than half its share of the positive row scales or fails (degenerate).
/// No allocation per call. A template on the scalar, so that a file that includes this header and
/// does not use it compiles none of EPnP; EpnpInitializer is the double one, the estimators' contract.
template <class Scalar>
class BasicEpnpInitializer {
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

 public:
  /// Stores the object and precomputes its EPnP frame (and that of the subset, if one is used).
  /// @param camera pinhole intrinsics of the images to come.
  /// @param object_points model points in the object frame (length unit of the pose's t, e.g. m);
  ///   a non-finite point throws invalid_argument.
  /// @param options EPnP tolerances, passed to every solve.
  /// @param max_points subset size for dense input, >= 4 (else invalid_argument).
  BasicEpnpInitializer(const PinholeCamera<Scalar>& camera, std::vector<Vector3> object_points,
                       const EpnpOptions<Scalar>& options = {}, std::size_t max_points = kEpnpInitializerMaxPoints)
      : camera_(camera), points_(std::move(object_points)), options_(options), max_points_(max_points) {
    for (std::size_t n = 0; n < points_.size(); ++n)
      if (!all_finite(points_[n])) detail::throw_invalid("object point " + detail::to_string(n) + " is not finite");
    if (max_points_ < 4) detail::throw_invalid("EpnpInitializer: max_points must be at least 4", max_points_);
    if (points_.size() > max_points_) {
      sub_points_.resize(max_points_);
      sub_keypoints_.resize(max_points_);
      sub_row_scales_.resize(max_points_);
      for (std::size_t j = 0; j < max_points_; ++j) sub_points_[j] = points_[subset_index(j)];
      sub_frame_ = detail::epnp_object_frame(sub_points_.data(), max_points_);
    }
    frame_ = detail::epnp_object_frame(points_.data(), points_.size());
  }
  /// Weighted EPnP start pose for one image.
  /// @param keypoints n detected keypoints, px, in the order of the object points.
  /// @param row_scales null (all 1) or n finite scales >= 0, px^-1 (a bad one throws
  ///   invalid_argument, as in epnp()).
  /// @param n number of keypoints; must equal object_points().size() (else invalid_argument).
  /// @param pose output; written only on Success.
  /// @param message output; static text saying why on failure, "" on success.
  /// @return the EpnpResult status of the solve that was used (subset, or all points).
  PnpStatus initialize(const Vector2* keypoints, const Scalar* row_scales, std::size_t n, Pose<Scalar>& pose,
                       const char*& message) {
    if (n != points_.size()) detail::throw_invalid("EpnpInitializer: keypoint count differs from the object's points", n);
    if (n > max_points_) {
      // Every row scale is checked as epnp() would (the subset must not hide a bad one), and the subset
      // is used only if it keeps at least half its share of the positive row scales.
      const std::size_t positive = detail::epnp_check_row_scales(row_scales, n);
      std::size_t sub_positive = 0;
      for (std::size_t j = 0; j < max_points_; ++j) {
        sub_keypoints_[j] = keypoints[subset_index(j)];
        sub_row_scales_[j] = row_scales ? row_scales[subset_index(j)] : Scalar(1);
        sub_positive += sub_row_scales_[j] > Scalar(0) ? 1 : 0;
      }
      if (2 * sub_positive * n >= positive * max_points_) {
        const EpnpResult<Scalar> e =
            run(sub_frame_, sub_points_.data(), sub_keypoints_.data(), max_points_, sub_row_scales_.data());
        if (e.ok()) {
          message = e.message;
          pose = e.pose;
          return e.status;
        }
      }
    }
    const EpnpResult<Scalar> e = run(frame_, points_.data(), keypoints, n, row_scales);
    message = e.message;
    if (e.ok()) pose = e.pose;
    return e.status;
  }
  /// @return the pinhole intrinsics given at construction.
  const PinholeCamera<Scalar>& camera() const { return camera_; }
  /// @return all object points (not the subset), object frame.
  const std::vector<Vector3>& object_points() const { return points_; }
  /// @return the subset size used when there are more correspondences than this.
  std::size_t max_points() const { return max_points_; }

 private:
  std::size_t subset_index(std::size_t j) const { return j * points_.size() / max_points_; }
  /// epnp() with the object's frame computed once (the same result to the bit).
  EpnpResult<Scalar> run(const detail::EpnpObjectFrame<Scalar>& frame, const Vector3* points, const Vector2* keypoints,
                         std::size_t n, const Scalar* row_scales) const {
    EpnpResult<Scalar> res;
    std::size_t positive = 0;
    if (!detail::epnp_check_input(points, keypoints, n, row_scales, options_, res, positive)) return res;
    return detail::epnp_in_frame(camera_, frame, points, keypoints, n, row_scales, positive, options_);
  }

  PinholeCamera<Scalar> camera_;
  std::vector<Vector3> points_;
  EpnpOptions<Scalar> options_;
  std::size_t max_points_;
  std::vector<Vector3> sub_points_;
  std::vector<Vector2> sub_keypoints_;
  std::vector<Scalar> sub_row_scales_;
  detail::EpnpObjectFrame<Scalar> frame_, sub_frame_;  ///< of points_ and of sub_points_
};

/// The estimators' EPnP initializer (double, the initializer contract's scalar).
using EpnpInitializer = BasicEpnpInitializer<double>;

/// EPnP for a radial-tangential camera: each keypoint is undistorted into the camera's pinhole
/// image, then BasicEpnpInitializer runs on those pixels (EPnP itself needs a pinhole model). A
/// template on the scalar for the reason BasicEpnpInitializer is.
template <class Scalar>
class BasicUndistortedEpnpInitializer {
  using Vector2 = Eigen::Matrix<Scalar, 2, 1>;
  using Vector3 = Eigen::Matrix<Scalar, 3, 1>;

 public:
  /// Builds the inner BasicEpnpInitializer on camera.pinhole().
  /// @param camera distorted camera of the images to come.
  /// @param object_points model points in the object frame (e.g. m); non-finite throws invalid_argument.
  /// @param options EPnP tolerances, passed to every solve.
  BasicUndistortedEpnpInitializer(const RadialTangentialCamera<Scalar>& camera, const std::vector<Vector3>& object_points,
                                  const EpnpOptions<Scalar>& options = {})
      : camera_(camera), epnp_(camera.pinhole(), object_points, options), pixels_(object_points.size()) {}
  /// Undistorted, weighted EPnP start pose for one image.
  /// @param keypoints n detected (distorted) keypoints, px, in the order of the object points.
  /// @param row_scales null (all 1) or n finite scales >= 0, px^-1.
  /// @param n number of keypoints; must equal the number of object points (else invalid_argument).
  /// @param pose output; written only on Success.
  /// @param message output; static text saying why on failure, "" on success.
  /// @return Success; NonFiniteInput for a non-finite keypoint; DegenerateGeometry when a keypoint
  ///   cannot be undistorted; otherwise the EPnP status.
  PnpStatus initialize(const Vector2* keypoints, const Scalar* row_scales, std::size_t n, Pose<Scalar>& pose,
                       const char*& message) {
    if (n != pixels_.size())
      detail::throw_invalid("UndistortedEpnpInitializer: keypoint count differs from the object's points", n);
    for (std::size_t i = 0; i < n; ++i) {
      if (!all_finite(keypoints[i])) {
        message = "non-finite keypoint";
        return PnpStatus::NonFiniteInput;
      }
      Vector2 m;
      if (!camera_.undistort(keypoints[i], m)) {
        message = "a keypoint cannot be undistorted (outside the distortion model's monotonic zone)";
        return PnpStatus::DegenerateGeometry;
      }
      pixels_[i] = camera_.pinhole()(Vector3(m(0), m(1), Scalar(1)));
    }
    return epnp_.initialize(pixels_.data(), row_scales, n, pose, message);
  }
  /// @return the distorted camera given at construction.
  const RadialTangentialCamera<Scalar>& camera() const { return camera_; }

 private:
  RadialTangentialCamera<Scalar> camera_;
  BasicEpnpInitializer<Scalar> epnp_;
  std::vector<Vector2> pixels_;  ///< workspace: the undistorted keypoints in the pinhole image
};

/// The estimators' undistorting EPnP initializer (double).
using UndistortedEpnpInitializer = BasicUndistortedEpnpInitializer<double>;

/// Returns a pose set by the caller, ignoring the keypoints: tracking (last frame's pose), a
/// detector's own pose estimate, or a test. Until a pose is set, initialize() reports NotRun.
class GivenPoseInitializer {
 public:
  /// No pose yet: initialize() returns NotRun until set_pose() is called.
  GivenPoseInitializer() = default;
  /// Starts with `pose` set (same checks as set_pose()).
  /// @param pose start pose; R must be a rotation (is_rotation) and t finite, else invalid_argument.
  template <class U = void>
  explicit GivenPoseInitializer(const detail::Deferred<U, Pose<double>>& pose) {
    set_pose(pose);
  }
  /// Throws invalid_argument unless pose.R is a rotation and t is finite.
  /// @param pose the start pose for every following initialize() call.
  template <class U = void>
  void set_pose(const detail::Deferred<U, Pose<double>>& pose) {
    if (!is_rotation(pose.R) || !all_finite(pose.t))
      detail::throw_invalid("GivenPoseInitializer: pose.R is not a rotation or t is not finite; max |R^T R - I|",
                            orthonormality_error(pose.R));
    pose_ = pose;
    has_pose_ = true;
  }
  /// Copies the stored pose; the keypoints, row scales and count are ignored.
  /// @param pose output; written only on Success.
  /// @param message output; "" on success, static text when no pose was set.
  /// @return Success, or NotRun when no pose was set.
  PnpStatus initialize(const Eigen::Vector2d*, const double*, std::size_t, Pose<double>& pose, const char*& message) {
    if (!has_pose_) {
      message = "GivenPoseInitializer: no pose was set";
      return PnpStatus::NotRun;
    }
    pose = pose_;
    message = "";
    return PnpStatus::Success;
  }

 private:
  Pose<double> pose_;
  bool has_pose_ = false;
};

/// True when I has the initializer member of this file's contract (exact return type PnpStatus).
template <class I, class = void>
struct is_initializer : std::false_type {};
template <class I>
struct is_initializer<I, std::void_t<decltype(std::declval<I&>().initialize(
                             std::declval<const Eigen::Vector2d*>(), std::declval<const double*>(), std::size_t(0),
                             std::declval<Pose<double>&>(), std::declval<const char*&>()))>>
    : std::is_same<decltype(std::declval<I&>().initialize(std::declval<const Eigen::Vector2d*>(),
                                                          std::declval<const double*>(), std::size_t(0),
                                                          std::declval<Pose<double>&>(), std::declval<const char*&>())),
                   PnpStatus> {};

}  // namespace conformal_pose

/// static_assert that I fulfils the initializer contract, naming the required signature if not.
#define CONFORMAL_POSE_CHECK_INITIALIZER(I)                                                                  \
  static_assert(::conformal_pose::is_initializer<I>::value,                                                  \
                "initializer is missing `PnpStatus initialize(const Eigen::Vector2d* keypoints, const double* " \
                "row_scales, std::size_t n, Pose<double>& pose, const char*& message)` (see pnp/initializers.hpp)")
