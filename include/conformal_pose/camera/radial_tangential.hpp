/// @file
/// Pinhole K plus the 5-parameter radial-tangential (Brown-Conrady) distortion, OpenCV's
/// (k1, k2, p1, p2, k3), on normalized coordinates. Same functor contract as PinholeCamera:
/// \code
///   template <class T> Eigen::Matrix<T,2,1> operator()(const Eigen::Matrix<T,3,1>& p_cam) const;
/// \endcode
/// The model (OpenCV calib3d documentation, "Detailed Description"; Brown 1966):
///   x = X/Z, y = Y/Z, r2 = x^2 + y^2, L = 1 + k1 r2 + k2 r2^2 + k3 r2^3
///   x' = x L + 2 p1 x y + p2 (r2 + 2 x^2),  y' = y L + p1 (r2 + 2 y^2) + 2 p2 x y
///   u = fx x' + skew y' + cx,  v = fy y' + cy.
/// With skew = 0 this is cv::projectPoints with distCoeffs = (k1, k2, p1, p2, k3). The polynomial
/// is only a valid camera inside the radius where it is monotonic; points far outside the
/// calibrated field of view fold back, which this functor does not detect.
///
/// Read next: `conformal_pose/objective/reprojection_term.hpp` (plug it into a cost term; there is
/// no closed-form fast objective for it), `conformal_pose/pnp/initializers.hpp`
/// (UndistortedEpnpInitializer, which uses undistort()).
#pragma once

#include <cmath>
#include <string>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

/// Pinhole intrinsics plus (k1, k2, p1, p2, k3) radial-tangential distortion; the model is in the
/// file description. Immutable after construction; constructors throw
/// conformal_pose::invalid_argument on invalid K or a non-finite coefficient.
/// @tparam Scalar_ storage type of intrinsics and coefficients (double by default).
template <class Scalar_ = double>
class RadialTangentialCamera {
 public:
  using Scalar = Scalar_;  ///< Scalar type of intrinsics and coefficients.
  using Matrix3 = Eigen::Matrix<Scalar, 3, 3>;  ///< 3x3 matrix type, used for K.
  /// (k1, k2, p1, p2, k3), OpenCV's order.
  using Coefficients = Eigen::Matrix<Scalar, 5, 1>;

  /// Identity K, no distortion.
  RadialTangentialCamera() = default;
  /// From an already validated pinhole part and the distortion coefficients.
  /// @param pinhole intrinsics K (px).
  /// @param k1_k2_p1_p2_k3 distortion coefficients in OpenCV's order (unitless); each must be
  ///        finite, else conformal_pose::invalid_argument naming the coefficient.
  RadialTangentialCamera(const PinholeCamera<Scalar>& pinhole, const Coefficients& k1_k2_p1_p2_k3)
      : pinhole_(pinhole), d_(k1_k2_p1_p2_k3) {
    validate();
  }
  /// K must be upper triangular with K(2,2) = 1 (validated by PinholeCamera).
  /// @param K intrinsic matrix (px), checked as in PinholeCamera(const Matrix3&).
  /// @param k1_k2_p1_p2_k3 distortion coefficients in OpenCV's order (unitless); each must be finite.
  /// @throws conformal_pose::invalid_argument if K or a coefficient is invalid.
  RadialTangentialCamera(const Matrix3& K, const Coefficients& k1_k2_p1_p2_k3)
      : pinhole_(K), d_(k1_k2_p1_p2_k3) {
    validate();
  }

  /// Projects a camera-frame point to distorted pixels (the camera contract).
  /// @tparam T double or an Eigen::AutoDiffScalar (possibly nested).
  /// @param p point in the camera frame; Z must be > 0 (not checked, see in_front()).
  /// @return pixel (u, v) (px). Outside the monotonic zone of the polynomial the result is the
  ///         folded-back value, not an error.
  template <class T>
  Eigen::Matrix<T, 2, 1> operator()(const Eigen::Matrix<T, 3, 1>& p) const {
    // Constants by times_constant and 1.0 / z (see core/scalar.hpp): cheap under nested autodiff.
    const T iz = 1.0 / p(2);
    const T x = p(0) * iz, y = p(1) * iz;
    const T x2 = x * x, y2 = y * y, xy = x * y;
    const T r2 = x2 + y2;
    const T L = T(1) + r2 * (T(d_(0)) + r2 * (T(d_(1)) + times_constant(r2, d_(4))));
    const T xd = x * L + times_constant(xy, Scalar(2) * d_(2)) + times_constant(r2 + times_constant(x2, 2.0), d_(3));
    const T yd = y * L + times_constant(r2 + times_constant(y2, 2.0), d_(2)) + times_constant(xy, Scalar(2) * d_(3));
    return Eigen::Matrix<T, 2, 1>(times_constant(xd, pinhole_.fx()) + times_constant(yd, pinhole_.skew()) + T(pinhole_.cx()),
                                  times_constant(yd, pinhole_.fy()) + T(pinhole_.cy()));
  }

  /// d pi / d p_cam at p (2x3), closed form: d(u,v)/d(x',y') * d(x',y')/d(x,y) * d(x,y)/dp.
  /// @param p camera-frame point; Z must be > 0 (not checked).
  /// @return 2x3 Jacobian d(u, v)/d(X, Y, Z) (px per unit of p).
  Eigen::Matrix<Scalar, 2, 3> jacobian(const Eigen::Matrix<Scalar, 3, 1>& p) const {
    const Scalar k1 = d_(0), k2 = d_(1), p1 = d_(2), p2 = d_(3), k3 = d_(4);
    const Scalar iz = Scalar(1) / p(2);
    const Scalar x = p(0) * iz, y = p(1) * iz;
    const Scalar r2 = x * x + y * y;
    const Scalar L = Scalar(1) + r2 * (k1 + r2 * (k2 + r2 * k3));
    const Scalar dL = k1 + r2 * (Scalar(2) * k2 + Scalar(3) * k3 * r2);  // dL/dr2
    Eigen::Matrix<Scalar, 2, 2> J_d_n;  // d(x', y') / d(x, y)
    J_d_n << L + Scalar(2) * x * x * dL + Scalar(2) * p1 * y + Scalar(6) * p2 * x,
        Scalar(2) * x * y * dL + Scalar(2) * p1 * x + Scalar(2) * p2 * y,
        Scalar(2) * x * y * dL + Scalar(2) * p1 * x + Scalar(2) * p2 * y,
        L + Scalar(2) * y * y * dL + Scalar(6) * p1 * y + Scalar(2) * p2 * x;
    Eigen::Matrix<Scalar, 2, 2> J_uv_d;
    J_uv_d << pinhole_.fx(), pinhole_.skew(), Scalar(0), pinhole_.fy();
    Eigen::Matrix<Scalar, 2, 3> J_n_p;
    J_n_p << iz, Scalar(0), -x * iz, Scalar(0), iz, -y * iz;
    return J_uv_d * J_d_n * J_n_p;
  }

  /// The undistorted normalized point (x, y) = (X/Z, Y/Z) whose projection is `pixel`: Newton on
  /// the 2x2 distortion map from the distorted normalized point, started at it. Returns false (and
  /// leaves the last iterate) if it does not converge to 1e-12 relative within `max_iterations` or
  /// leaves the monotonic zone (det of the distortion Jacobian <= 0): that pixel has no unique
  /// undistortion. Same map as cv::undistortPoints, solved to convergence (tests/test_camera.cpp).
  /// @param pixel distorted pixel (u, v) (px).
  /// @param normalized output: undistorted (x, y) (unitless); always written. On false it holds
  ///        the last iterate: the distorted start point if no step was taken, possibly non-finite.
  /// @param max_iterations Newton step limit (default 20); <= 0 returns false at the start point.
  /// @return true on convergence; false otherwise (see above). Never throws.
  bool undistort(const Eigen::Matrix<Scalar, 2, 1>& pixel, Eigen::Matrix<Scalar, 2, 1>& normalized,
                 int max_iterations = 20) const {
    using std::abs;
    const Scalar k1 = d_(0), k2 = d_(1), p1 = d_(2), p2 = d_(3), k3 = d_(4);
    // Distorted normalized point from the pixel: invert the upper-triangular K2 = [fx s; 0 fy].
    const Scalar yd = (pixel(1) - pinhole_.cy()) / pinhole_.fy();
    const Scalar xd = (pixel(0) - pinhole_.cx() - pinhole_.skew() * yd) / pinhole_.fx();
    Scalar x = xd, y = yd;
    for (int it = 0; it < max_iterations; ++it) {
      const Scalar r2 = x * x + y * y;
      const Scalar L = Scalar(1) + r2 * (k1 + r2 * (k2 + r2 * k3));
      const Scalar dL = k1 + r2 * (Scalar(2) * k2 + Scalar(3) * k3 * r2);
      const Scalar fx_ = x * L + Scalar(2) * p1 * x * y + p2 * (r2 + Scalar(2) * x * x) - xd;
      const Scalar fy_ = y * L + p1 * (r2 + Scalar(2) * y * y) + Scalar(2) * p2 * x * y - yd;
      const Scalar a = L + Scalar(2) * x * x * dL + Scalar(2) * p1 * y + Scalar(6) * p2 * x;
      const Scalar b = Scalar(2) * x * y * dL + Scalar(2) * p1 * x + Scalar(2) * p2 * y;
      const Scalar d = L + Scalar(2) * y * y * dL + Scalar(6) * p1 * y + Scalar(2) * p2 * x;
      const Scalar det = a * d - b * b;
      if (!(det > Scalar(0))) break;
      const Scalar sx = (d * fx_ - b * fy_) / det, sy = (a * fy_ - b * fx_) / det;
      x -= sx;
      y -= sy;
      normalized << x, y;
      if (!std::isfinite(static_cast<double>(x)) || !std::isfinite(static_cast<double>(y))) return false;
      if (abs(sx) + abs(sy) <= Scalar(1e-12) * (Scalar(1) + abs(x) + abs(y))) return true;
    }
    normalized << x, y;
    return false;
  }

  /// Cheirality test to run before projecting.
  /// @param p camera-frame point.
  /// @return true iff Z > 0 (false for NaN depth).
  template <class T>
  static bool in_front(const Eigen::Matrix<T, 3, 1>& p) {
    return p(2) > T(0);
  }

  /// @return the undistorted pinhole part (K only).
  const PinholeCamera<Scalar>& pinhole() const { return pinhole_; }
  /// @return K = [fx s cx; 0 fy cy; 0 0 1] (px).
  Matrix3 K() const { return pinhole_.K(); }
  /// @return (k1, k2, p1, p2, k3), OpenCV's order.
  const Coefficients& coefficients() const { return d_; }
  /// @return first radial coefficient (multiplies r^2).
  Scalar k1() const { return d_(0); }
  /// @return second radial coefficient (multiplies r^4).
  Scalar k2() const { return d_(1); }
  /// @return first tangential coefficient.
  Scalar p1() const { return d_(2); }
  /// @return second tangential coefficient.
  Scalar p2() const { return d_(3); }
  /// @return third radial coefficient (multiplies r^6).
  Scalar k3() const { return d_(4); }

 private:
  void validate() const {
    static const char* const names[5] = {"k1", "k2", "p1", "p2", "k3"};
    for (int i = 0; i < 5; ++i)
      if (!std::isfinite(static_cast<double>(d_(i))))
        detail::throw_invalid(std::string("distortion coefficient ") + names[i] + " must be finite", d_(i));
  }

  PinholeCamera<Scalar> pinhole_;
  Coefficients d_ = Coefficients::Zero();
};

}  // namespace conformal_pose
