/// @file
/// Euler ZYX angles in degrees, (yaw, pitch, roll) with R = Rz(yaw) Ry(pitch) Rx(roll): the paper's
/// output and scipy's `Rotation.as_euler('ZYX', degrees=True)` (intrinsic ZYX), same order and ranges.
///
/// Ranges of matrix_to_euler_zyx (scipy's): yaw, roll in (-180, 180], pitch in [-90, 90]. At gimbal
/// lock (|cos(pitch)| < 1e-7) only yaw - roll (pitch = +90) or yaw + roll (pitch = -90) is
/// determined; like scipy we set roll = 0 and put everything in yaw.
///
/// Every function is templated on Scalar so that Eigen::AutoDiffScalar passes through.
///
/// Read next: `rotation/parameterization.hpp` (the EulerZYX chart and its Jacobian),
/// `rotation/axis_angle.hpp` (the other degree-valued conversion).
#pragma once

#include <cmath>
#include <type_traits>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {

namespace detail {

/// Plain double value of a scalar, through any number of autodiff layers (`.value()`); used only
/// to decide branches and integer shifts, never to compute a differentiated result.
template <class Scalar>
double angle_value(const Scalar& x) {
  if constexpr (std::is_arithmetic<Scalar>::value) {
    return static_cast<double>(x);
  } else {
    return angle_value(x.value());
  }
}

}  // namespace detail

/// a + 360 k in (-180, 180] (degrees). Values already in range are returned unchanged (bit-exact,
/// derivative 1 for autodiff); a non-finite input gives NaN.
/// @param a angle, degrees (any value).
/// @return the equivalent angle in (-180, 180] degrees, or NaN for a non-finite `a`.
template <class Scalar>
Scalar wrap_degrees(const Scalar& a) {
  const double v = detail::angle_value(a);
  if (v > -180.0 && v <= 180.0) return a;
  // k = ceil((v - 180) / 360) maps (-180 + 360 k, 180 + 360 k] to k; the two fix-ups absorb the
  // rounding of the subtraction at the interval ends.
  const double k = std::ceil((v - 180.0) / 360.0);
  Scalar r = a - Scalar(360.0 * k);
  if (detail::angle_value(r) <= -180.0) r = r + Scalar(360);
  if (detail::angle_value(r) > 180.0) r = r - Scalar(360);
  return r;
}

/// R = Rz(yaw) Ry(pitch) Rx(roll) from v = (yaw, pitch, roll) in degrees. Any real angles are
/// accepted (no range requirement on the input).
/// @param v_deg (yaw, pitch, roll), degrees.
/// @return the 3x3 rotation matrix.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> euler_zyx_to_matrix(const Eigen::Matrix<Scalar, 3, 1>& v_deg) {
  using std::cos;
  using std::sin;
  const Scalar k = Constants<Scalar>::rad_per_deg();
  const Scalar y = v_deg(0) * k, p = v_deg(1) * k, r = v_deg(2) * k;
  const Scalar cy = cos(y), sy = sin(y), cp = cos(p), sp = sin(p), cr = cos(r), sr = sin(r);
  Eigen::Matrix<Scalar, 3, 3> R;
  R << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,  //
      sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,   //
      -sp, cp * sr, cp * cr;
  return R;
}

/// (yaw, pitch, roll) in degrees from a rotation matrix, scipy's ranges and gimbal-lock rule (see
/// the file comment). Precondition: R is a rotation (orthonormal, det +1); not checked here.
///
/// Why this route: pitch = atan2(-R(2,0), |cos(pitch)|) is accurate at every pitch (asin is not near
/// +-90). With yaw known, R' = Rz(yaw)^T R = Ry(pitch) Rx(roll) has R'(1,1) = cos(roll) and
/// R'(1,2) = -sin(roll) of unit scale even when cos(pitch) is tiny, where atan2(R(2,1), R(2,2))
/// would divide two round-off-sized numbers.
/// @param R 3x3 rotation matrix.
/// @return (yaw, pitch, roll) in degrees: yaw, roll in (-180, 180], pitch in [-90, 90]; roll = 0
///   at gimbal lock.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> matrix_to_euler_zyx(const Eigen::Matrix<Scalar, 3, 3>& R) {
  using std::atan2;
  using std::sqrt;
  const Scalar cp_abs = sqrt(R(0, 0) * R(0, 0) + R(1, 0) * R(1, 0));  // |cos(pitch)|
  // Gimbal lock below |cos(pitch)| = 1e-7 (pitch within 1e-7 rad of +-90, scipy's threshold):
  // there yaw and roll are split by round-off alone, and putting roll into yaw moves only the
  // four cos(pitch)-sized entries, by at most 2 |cos(pitch)| < 2e-7.
  const bool locked = cp_abs < Scalar(1e-7);
  // Locked, roll = 0: R(0,1) = -sin(yaw), R(1,1) = cos(yaw) for pitch = +90 and -90 alike.
  const Scalar yaw = locked ? Scalar(atan2(-R(0, 1), R(1, 1))) : Scalar(atan2(R(1, 0), R(0, 0)));
  // cp_abs >= 0 keeps pitch in [-90, 90] by construction.
  const Scalar pitch = atan2(-R(2, 0), cp_abs);
  Scalar roll(0);
  if (!locked) {
    using std::cos;
    using std::sin;
    const Scalar cy = cos(yaw), sy = sin(yaw);
    const Scalar rp11 = -sy * R(0, 1) + cy * R(1, 1);
    const Scalar rp12 = -sy * R(0, 2) + cy * R(1, 2);
    roll = atan2(-rp12, rp11);
  }
  const Scalar d = Constants<Scalar>::deg_per_rad();
  Scalar pitch_deg = pitch * d;
  // (pi/2) * (180/pi) can round to 90 + 1 ulp.
  if (detail::angle_value(pitch_deg) > 90.0) pitch_deg = Scalar(90);
  if (detail::angle_value(pitch_deg) < -90.0) pitch_deg = Scalar(-90);
  return Eigen::Matrix<Scalar, 3, 1>(wrap_degrees(Scalar(yaw * d)), pitch_deg, wrap_degrees(Scalar(roll * d)));
}

/// Component-wise wrap_degrees(a - b): the rotation difference used for coverage (docs/design.md 2.5).
/// @param a (yaw, pitch, roll), degrees.
/// @param b (yaw, pitch, roll), degrees.
/// @return a - b with each component wrapped into (-180, 180] degrees.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> euler_zyx_difference(const Eigen::Matrix<Scalar, 3, 1>& a, const Eigen::Matrix<Scalar, 3, 1>& b) {
  return Eigen::Matrix<Scalar, 3, 1>(wrap_degrees(Scalar(a(0) - b(0))), wrap_degrees(Scalar(a(1) - b(1))),
                                     wrap_degrees(Scalar(a(2) - b(2))));
}

}  // namespace conformal_pose
