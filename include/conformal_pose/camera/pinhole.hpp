/// @file
/// Pinhole projection functor from K. The camera contract (see camera/camera_contract.hpp):
/// \code
///   template <class T> Eigen::Matrix<T,2,1> operator()(const Eigen::Matrix<T,3,1>& p_cam) const;
/// \endcode
/// Depth must be positive; callers check with `in_front()` and report a status otherwise.
/// Also gives the closed-form 2x3 Jacobian used by the fast pinhole objective, and unproject().
///
/// Read next: `conformal_pose/camera/radial_tangential.hpp` (the same model plus lens distortion),
/// `conformal_pose/objective/pinhole_objective.hpp` (the least-squares objective built on it).
#pragma once

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/scalar.hpp"

namespace conformal_pose {

/// Pinhole camera with intrinsics K = [fx s cx; 0 fy cy; 0 0 1] (px): u = fx x + s y + cx,
/// v = fy y + cy with (x, y) = (X/Z, Y/Z). No distortion. Immutable after construction; the
/// constructors validate and throw conformal_pose::invalid_argument on bad intrinsics.
/// @tparam Scalar_ storage type of the intrinsics (double by default).
template <class Scalar_ = double>
class PinholeCamera {
 public:
  using Scalar = Scalar_;  ///< Scalar type of the intrinsics.
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;  ///< 3x3 matrix type, used for K.

  /// Identity K: fx = fy = 1, cx = cy = 0, skew = 0 (pixels = normalised coordinates).
  PinholeCamera() = default;
  /// From the individual intrinsics.
  /// @param fx focal length along u (px); must be > 0 and finite.
  /// @param fy focal length along v (px); must be > 0 and finite.
  /// @param cx principal point u (px); must be finite.
  /// @param cy principal point v (px); must be finite.
  /// @param skew K(0,1) (px); must be finite; 0 (default) for square-axis sensors.
  /// @throws conformal_pose::invalid_argument if a check above fails.
  PinholeCamera(Scalar fx, Scalar fy, Scalar cx, Scalar cy, Scalar skew = Scalar(0))
      : fx_(fx), fy_(fy), cx_(cx), cy_(cy), skew_(skew) {
    validate();
  }
  /// From an upper-triangular K = [fx s cx; 0 fy cy; 0 0 1].
  /// @param K intrinsic matrix (px); all entries finite, K(1,0) = K(2,0) = K(2,1) = 0 and
  ///          K(2,2) = 1 exactly, fx, fy > 0.
  /// @throws conformal_pose::invalid_argument if K is non-finite, not of that form, or fx/fy <= 0.
  explicit PinholeCamera(const Matrix3& K) : fx_(K(0, 0)), fy_(K(1, 1)), cx_(K(0, 2)), cy_(K(1, 2)), skew_(K(0, 1)) {
    if (!detail::all_finite(K)) detail::throw_invalid("camera_K has a non-finite entry");
    using std::abs;
    if (abs(K(1, 0)) > Scalar(0) || abs(K(2, 0)) > Scalar(0) || abs(K(2, 1)) > Scalar(0) || K(2, 2) != Scalar(1))
      detail::throw_invalid("camera_K must be upper triangular with K(2,2) = 1");
    validate();
  }

  /// Projects a camera-frame point to pixels (the camera contract).
  /// @tparam T double or an Eigen::AutoDiffScalar (possibly nested).
  /// @param p point in the camera frame (m, or any unit: only ratios matter); Z must be > 0,
  ///          which is not checked here (Z = 0 gives inf, Z < 0 a mirrored point).
  /// @return pixel (u, v) (px).
  template <class T>
  Eigen::Matrix<T, 2, 1> operator()(const Eigen::Matrix<T, 3, 1>& p) const {
    // 1.0 / z, not T(1) / z: autodiff then applies d(1/z) = -dz / z^2 without a quotient rule.
    const T iz = 1.0 / p(2);
    const T x = p(0) * iz, y = p(1) * iz;
    return Eigen::Matrix<T, 2, 1>(times_constant(x, fx_) + times_constant(y, skew_) + T(cx_),
                                  times_constant(y, fy_) + T(cy_));
  }
  /// d pi / d p_cam at p (2x3). Closed form for the fast path.
  /// @param p camera-frame point; Z must be > 0 (not checked).
  /// @return 2x3 Jacobian d(u, v)/d(X, Y, Z) (px per unit of p).
  Eigen::Matrix<Scalar, 2, 3> jacobian(const Eigen::Matrix<Scalar, 3, 1>& p) const {
    const Scalar iz = Scalar(1) / p(2), x = p(0) * iz, y = p(1) * iz;
    Eigen::Matrix<Scalar, 2, 3> J;
    J << fx_ * iz, skew_ * iz, -(fx_ * x + skew_ * y) * iz, Scalar(0), fy_ * iz, -fy_ * y * iz;
    return J;
  }
  /// Cheirality test to run before projecting.
  /// @param p camera-frame point.
  /// @return true iff Z > 0 (false for NaN depth).
  template <class T>
  static bool in_front(const Eigen::Matrix<T, 3, 1>& p) {
    return p(2) > T(0);
  }

  /// Normalised image coordinates (K^-1 [u v 1])_xy.
  /// @param uv pixel (px).
  /// @return (x, y) = (X/Z, Y/Z) of the ray through uv (unitless).
  Eigen::Matrix<Scalar, 2, 1> unproject(const Eigen::Matrix<Scalar, 2, 1>& uv) const {
    const Scalar y = (uv(1) - cy_) / fy_;
    return Eigen::Matrix<Scalar, 2, 1>((uv(0) - cx_ - skew_ * y) / fx_, y);
  }

  /// @return K = [fx s cx; 0 fy cy; 0 0 1] (px).
  Matrix3 K() const {
    Matrix3 k;
    k << fx_, skew_, cx_, Scalar(0), fy_, cy_, Scalar(0), Scalar(0), Scalar(1);
    return k;
  }
  /// @return focal length along u (px), > 0.
  Scalar fx() const { return fx_; }
  /// @return focal length along v (px), > 0.
  Scalar fy() const { return fy_; }
  /// @return principal point u (px).
  Scalar cx() const { return cx_; }
  /// @return principal point v (px).
  Scalar cy() const { return cy_; }
  /// @return skew K(0,1) (px); 0 unless constructed with one.
  Scalar skew() const { return skew_; }

 private:
  void validate() const {
    using std::isfinite;
    if (!(fx_ > Scalar(0)) || !(fy_ > Scalar(0)) || !isfinite(double(fx_)) || !isfinite(double(fy_)))
      detail::throw_invalid("camera focal lengths must be positive and finite", fx_ > Scalar(0) ? fy_ : fx_);
    if (!isfinite(double(cx_)) || !isfinite(double(cy_)) || !isfinite(double(skew_)))
      detail::throw_invalid("camera principal point / skew must be finite");
  }

  Scalar fx_ = Scalar(1), fy_ = Scalar(1), cx_ = Scalar(0), cy_ = Scalar(0), skew_ = Scalar(0);
};

}  // namespace conformal_pose
