/// @file
/// Rotation parameterizations (docs/design.md 2.5): the coordinates in which the 3x3 rotation block of
/// the pose covariance is reported, as policy types EulerZYX, Tangent, AxisAngle.
///
/// The IFT works in the LEFT tangent chart, R = Exp(delta) R_hat, delta in radians. A
/// parameterization P maps that to its own coordinates c (degrees) through its Jacobian at delta = 0:
///   c(Exp(delta) R_hat) = P::center(R_hat) + J delta_deg + O(|delta|^2),  J = P::J_param_tangent(R_hat)
///   Sigma_c = J Sigma_delta_deg J^T = (180/pi)^2 J Sigma_delta_rad J^T.
/// Coverage checks use P::error(R_gt, R_hat), the same coordinates differenced so that it is the
/// quantity J linearises (error(Exp(delta) R_hat, R_hat) = J delta_deg + O(|delta|^2)).
///
/// Contract (checked by CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION):
/// \code
///   struct MyParameterization {
///     static constexpr const char* name = "my-name";               // the CLI's --rotation value
///     template <class Scalar> static Eigen::Matrix<Scalar,3,1> center(const Eigen::Matrix<Scalar,3,3>& R_hat);
///     template <class Scalar> static Eigen::Matrix<Scalar,3,1> error(const Eigen::Matrix<Scalar,3,3>& R,
///                                                                    const Eigen::Matrix<Scalar,3,3>& R_hat);
///     template <class Scalar> static Eigen::Matrix<Scalar,3,3> J_param_tangent(const Eigen::Matrix<Scalar,3,3>&
/// R_hat);
///     template <class Scalar> static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar,3,3>& R_hat);
///   };
/// \endcode
/// J_param_tangent is d c / d delta with both in degrees. Near a chart's singularity (Euler ZYX's
/// pitch = +-90, axis-angle's cut at 180) it is huge or not finite, or the chart jumps, so check
/// singularity_margin_deg (and report a status) before propagating.
///
/// Volume element (why no code is needed): region volumes are reported in the chart's own
/// coordinates (deg^3), as the paper does. They are not Haar volumes of SO(3): the Haar density is
/// |cos(pitch)| in Euler ZYX coordinates and 2 (1 - cos th) / th^2 in tangent and axis-angle
/// coordinates (th = |w| in radians). Within a few degrees of pitch = +-90 the Euler volume is
/// therefore meaningless as a size, which is what the margin flags.
///
/// Read next: `propagation/pose_covariance.hpp` (where J_param_tangent maps the tangent covariance),
/// `propagation/pose_region.hpp` (the pose region templated on a parameterization).
#pragma once

#include <cmath>
#include <limits>
#include <tuple>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/rotation/axis_angle.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// (yaw, pitch, roll) in degrees, R = Rz(yaw) Ry(pitch) Rx(roll) (the paper's output, scipy's
/// intrinsic 'ZYX'). Singular at pitch = +-90.
struct EulerZYX {
  static constexpr const char* name = "euler-zyx";  ///< CLI `--rotation` value.

  /// Coordinates of the estimate itself: matrix_to_euler_zyx(R_hat).
  /// @param R_hat estimated rotation (3x3).
  /// @return (yaw, pitch, roll) of R_hat, degrees.
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return matrix_to_euler_zyx(R_hat);
  }

  /// Component-wise wrap(euler(R) - euler(R_hat)) into (-180, 180].
  /// @param R rotation to compare (e.g. ground truth), 3x3.
  /// @param R_hat estimated rotation, 3x3.
  /// @return (dyaw, dpitch, droll), degrees, each in (-180, 180].
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> error(const Eigen::Matrix<Scalar, 3, 3>& R, const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return euler_zyx_difference(matrix_to_euler_zyx(R), matrix_to_euler_zyx(R_hat));
  }

  /// The ZYX kinematics: a left increment delta is a space-frame angular velocity,
  ///   delta = ez dyaw + Rz(yaw) ey dpitch + Rz(yaw) Ry(pitch) ex droll = E (dyaw, dpitch, droll),
  ///   E = [0 -sy cy cp; 0 cy sy cp; 1 0 -sp],
  /// so J = E^-1 = [tp cy  tp sy  1; -sy  cy  0; cy/cp  sy/cp  0] (c = cos, s = sin, t = tan,
  /// y = yaw, p = pitch). With cp cy = R(0,0), cp sy = R(1,0), sp = -R(2,0) no angle is needed.
  /// Rows 0 and 2 grow as 1/cos(pitch); at |pitch| = 90 exactly the entries are not finite.
  /// @param R_hat chart centre rotation, 3x3.
  /// @return 3x3 J = d(yaw, pitch, roll) / d delta, deg per deg.
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 3> J_param_tangent(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    using std::sqrt;
    const Scalar a = R_hat(0, 0), b = R_hat(1, 0), sp = -R_hat(2, 0);
    const Scalar cp2 = a * a + b * b;
    const Scalar cp = sqrt(cp2);
    Eigen::Matrix<Scalar, 3, 3> J;
    J << sp * a / cp2, sp * b / cp2, Scalar(1),  //
        -b / cp, a / cp, Scalar(0),              //
        a / cp2, b / cp2, Scalar(0);
    return J;
  }

  /// 90 - |pitch| in degrees, computed as atan2(|cos pitch|, |sin pitch|) to keep digits near 0.
  /// @param R_hat chart centre rotation, 3x3.
  /// @return distance to gimbal lock, degrees in [0, 90].
  template <class Scalar>
  static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    using std::abs;
    using std::atan2;
    using std::sqrt;
    const Scalar cp = sqrt(R_hat(0, 0) * R_hat(0, 0) + R_hat(1, 0) * R_hat(1, 0));
    const Scalar sp = abs(R_hat(2, 0));
    return Scalar(atan2(cp, sp) * Constants<Scalar>::deg_per_rad());
  }
};

/// The left tangent chart itself, delta = Log(R R_hat^T) in degrees (recommended: no singularity
/// within the 180-degree ball, J = I).
struct Tangent {
  static constexpr const char* name = "tangent";  ///< CLI `--rotation` value.

  /// The chart is centred at the estimate, so the centre is always 0.
  /// @return the zero 3-vector (the R_hat argument is ignored).
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>&) {
    return Eigen::Matrix<Scalar, 3, 1>::Zero();
  }
  /// Log(R R_hat^T) in degrees.
  /// @param R rotation to compare (e.g. ground truth), 3x3.
  /// @param R_hat estimated rotation, 3x3.
  /// @return left tangent offset, degrees, norm in [0, 180].
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> error(const Eigen::Matrix<Scalar, 3, 3>& R, const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    const Eigen::Matrix<Scalar, 3, 3> dR = R * R_hat.transpose();
    return Eigen::Matrix<Scalar, 3, 1>(so3_log(dR) * Constants<Scalar>::deg_per_rad());
  }
  /// The chart is the tangent itself.
  /// @return the 3x3 identity (the R_hat argument is ignored).
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 3> J_param_tangent(const Eigen::Matrix<Scalar, 3, 3>&) {
    return Eigen::Matrix<Scalar, 3, 3>::Identity();
  }
  /// No singularity at any R_hat.
  /// @return +infinity (the R_hat argument is ignored).
  template <class Scalar>
  static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar, 3, 3>&) {
    return Scalar(std::numeric_limits<double>::infinity());
  }
};

/// Rotation vector w = Log(R) in degrees, |w| <= 180 (BPnP's choice). The chart is smooth inside the
/// 180-degree ball; on its boundary w and -w are the same rotation, so Log jumps there.
struct AxisAngle {
  static constexpr const char* name = "axis-angle";  ///< CLI `--rotation` value.

  /// Rotation vector of the estimate.
  /// @param R_hat estimated rotation, 3x3.
  /// @return w(R_hat) = Log(R_hat), degrees, |w| <= 180.
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> center(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return matrix_to_axis_angle(R_hat);
  }

  /// w(R) - w(R_hat) in degrees, where w(R) is taken on the branch nearest w(R_hat): the rotation
  /// vectors of R are w + 360 k w/|w|, and for |w|, |w(R_hat)| <= 180 only k = 0 and k = -1 can be
  /// nearest. Near 180 degrees this keeps the error continuous when R and R_hat sit on opposite
  /// sides of the Log's cut (the plain difference would jump by ~360 degrees there), so that it
  /// stays the quantity J_param_tangent linearises. The result can exceed 180 in norm only when
  /// R is far (~180 deg) from R_hat; the branch choice flips where both are equally near.
  /// @param R rotation to compare (e.g. ground truth), 3x3.
  /// @param R_hat estimated rotation, 3x3.
  /// @return rotation-vector difference, degrees.
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 1> error(const Eigen::Matrix<Scalar, 3, 3>& R, const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    using std::sqrt;
    const Eigen::Matrix<Scalar, 3, 1> w = matrix_to_axis_angle(R);
    const Eigen::Matrix<Scalar, 3, 1> w_hat = matrix_to_axis_angle(R_hat);
    const Eigen::Matrix<Scalar, 3, 1> e0 = w - w_hat;
    const Scalar th2 = w.squaredNorm();
    if (!(th2 > Scalar(0))) return e0;  // identity: no other branch within reach
    const Scalar th = sqrt(th2);
    const Eigen::Matrix<Scalar, 3, 1> e1 = e0 - (Scalar(360) / th) * w;
    return e1.squaredNorm() < e0.squaredNorm() ? e1 : e0;
  }

  /// d w(Exp(delta) R_hat) / d delta at 0 = J_l^-1(w), the inverse left Jacobian of SO(3)
  /// (Barfoot, State Estimation for Robotics, eq. 7.185; Exp(w + dw) = Exp(J_l(w) dw) Exp(w)):
  ///   J_l^-1(w) = I - 1/2 [w]x + c(th) [w]x^2,  c = 1/th^2 - cot(th/2) / (2 th),  th = |w| (rad).
  /// cot(th/2) keeps c accurate up to th = pi (the (1 + cos)/sin form loses digits there); below
  /// th^2 = 1e-4 the two terms cancel, so use c = 1/12 + th^2/720 + th^4/30240 (next term th^6/1209600).
  /// @param R_hat chart centre rotation, 3x3.
  /// @return 3x3 J = dw / d delta, deg per deg; finite up to |w| = 180 (it diverges only towards
  ///   360); the chart itself jumps from w to -w at 180 (see singularity_margin_deg).
  template <class Scalar>
  static Eigen::Matrix<Scalar, 3, 3> J_param_tangent(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    const Eigen::Matrix<Scalar, 3, 1> w = so3_log(R_hat);
    const Scalar th2 = w.squaredNorm();
    Scalar c;
    if (th2 < Scalar(1e-4)) {
      c = Scalar(1) / Scalar(12) + th2 / Scalar(720) + th2 * th2 / Scalar(30240);
    } else {
      const Scalar th = sqrt(th2);
      const Scalar half = th / Scalar(2);
      c = Scalar(1) / th2 - cos(half) / (Scalar(2) * th * sin(half));
    }
    const Eigen::Matrix<Scalar, 3, 3> W = hat(w);
    return Eigen::Matrix<Scalar, 3, 3>(Eigen::Matrix<Scalar, 3, 3>::Identity() - Scalar(0.5) * W + c * (W * W));
  }

  /// 180 - |w| in degrees.
  /// @param R_hat chart centre rotation, 3x3.
  /// @return distance of w(R_hat) to the 180-degree cut, degrees in [0, 180].
  template <class Scalar>
  static Scalar singularity_margin_deg(const Eigen::Matrix<Scalar, 3, 3>& R_hat) {
    return Scalar(Scalar(180) - so3_log(R_hat).norm() * Constants<Scalar>::deg_per_rad());
  }
};

/// The built-in charts, the default first, as an X-macro (M(prefix, Chart) for each): the one list
/// that BuiltinCharts and the compiled mode's region instances (propagation/pose_region.hpp) are
/// made from.
#define CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART_WITH(M, prefix) M(prefix, Tangent) M(prefix, EulerZYX) M(prefix, AxisAngle)
/// The same list as X(Chart) for each.
#define CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART(X) CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART_WITH(CONFORMAL_POSE_APPLY, X)

/// The built-in charts, the default first: the list the front ends offer (pipeline/front_end.hpp).
using BuiltinCharts = detail::tuple_of_rest<void CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART(CONFORMAL_POSE_COMMA_THEN)>::type;

namespace detail {

// Return types are compared exactly: Eigen's Matrix has unconstrained converting constructors, so
// std::is_convertible<Matrix<double,3,1>, Matrix<double,3,3>> is true and would accept a wrong shape.
using RotationContractMatrix = Eigen::Matrix<double, 3, 3>;

template <class P, class = void>
struct has_parameterization_name : std::false_type {};
template <class P>
struct has_parameterization_name<P, std::void_t<decltype(P::name)>>
    : std::is_convertible<decltype(P::name), const char*> {};

template <class P, class = void>
struct has_parameterization_center : std::false_type {};
template <class P>
struct has_parameterization_center<
    P, std::void_t<decltype(P::template center<double>(std::declval<const RotationContractMatrix&>()))>>
    : std::is_same<std::decay_t<decltype(P::template center<double>(std::declval<const RotationContractMatrix&>()))>,
                   Eigen::Matrix<double, 3, 1>> {};

template <class P, class = void>
struct has_parameterization_error : std::false_type {};
template <class P>
struct has_parameterization_error<P, std::void_t<decltype(P::template error<double>(
                                         std::declval<const RotationContractMatrix&>(),
                                         std::declval<const RotationContractMatrix&>()))>>
    : std::is_same<std::decay_t<decltype(P::template error<double>(std::declval<const RotationContractMatrix&>(),
                                                                   std::declval<const RotationContractMatrix&>()))>,
                   Eigen::Matrix<double, 3, 1>> {};

template <class P, class = void>
struct has_parameterization_jacobian : std::false_type {};
template <class P>
struct has_parameterization_jacobian<
    P, std::void_t<decltype(P::template J_param_tangent<double>(std::declval<const RotationContractMatrix&>()))>>
    : std::is_same<
          std::decay_t<decltype(P::template J_param_tangent<double>(std::declval<const RotationContractMatrix&>()))>,
          Eigen::Matrix<double, 3, 3>> {};

template <class P, class = void>
struct has_parameterization_margin : std::false_type {};
template <class P>
struct has_parameterization_margin<
    P, std::void_t<decltype(P::template singularity_margin_deg<double>(std::declval<const RotationContractMatrix&>()))>>
    : std::is_same<std::decay_t<decltype(P::template singularity_margin_deg<double>(
                       std::declval<const RotationContractMatrix&>()))>,
                   double> {};

}  // namespace detail

/// True when P fulfils the parameterization contract of this file (checked with Scalar = double).
template <class P>
struct is_rotation_parameterization
    : std::integral_constant<bool, detail::has_parameterization_name<P>::value &&
                                       detail::has_parameterization_center<P>::value &&
                                       detail::has_parameterization_error<P>::value &&
                                       detail::has_parameterization_jacobian<P>::value &&
                                       detail::has_parameterization_margin<P>::value> {};

/// True when P fulfils the contract: `is_rotation_parameterization<P>::value`, for `static_assert`
/// and `if constexpr`.
template <class P>
constexpr bool is_rotation_parameterization_v = is_rotation_parameterization<P>::value;

}  // namespace conformal_pose

/// One static_assert per contract member, so the compiler names the missing one.
#define CONFORMAL_POSE_CHECK_ROTATION_PARAMETERIZATION(P)                                                       \
  static_assert(::conformal_pose::detail::has_parameterization_name<P>::value,                                  \
                "rotation parameterization is missing `static constexpr const char* name`");                    \
  static_assert(::conformal_pose::detail::has_parameterization_center<P>::value,                                \
                "rotation parameterization is missing `template <class Scalar> static "                         \
                "Eigen::Matrix<Scalar,3,1> center(const Eigen::Matrix<Scalar,3,3>& R_hat)`");                   \
  static_assert(::conformal_pose::detail::has_parameterization_error<P>::value,                                 \
                "rotation parameterization is missing `template <class Scalar> static "                         \
                "Eigen::Matrix<Scalar,3,1> error(const Eigen::Matrix<Scalar,3,3>& R, "                          \
                "const Eigen::Matrix<Scalar,3,3>& R_hat)`");                                                    \
  static_assert(::conformal_pose::detail::has_parameterization_jacobian<P>::value,                              \
                "rotation parameterization is missing `template <class Scalar> static "                         \
                "Eigen::Matrix<Scalar,3,3> J_param_tangent(const Eigen::Matrix<Scalar,3,3>& R_hat)`");          \
  static_assert(::conformal_pose::detail::has_parameterization_margin<P>::value,                                \
                "rotation parameterization is missing `template <class Scalar> static "                         \
                "Scalar singularity_margin_deg(const Eigen::Matrix<Scalar,3,3>& R_hat)` "                       \
                "(see rotation/parameterization.hpp)")
