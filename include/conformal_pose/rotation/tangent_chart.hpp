/// @file
/// The tangent chart y = (delta, t) around a pose, LEFT perturbation: R = Exp(delta) R_hat,
/// t = t_hat + dt. Retraction, difference, and the rotation's second-order polynomial that every
/// derivative at the chart origin is taken through. "Tangent" is the one name of this chart in the
/// library (the Tangent parameterization of rotation/parameterization.hpp reports it in degrees).
///
/// Chart (docs/design.md 2.5, 2.7): R = Exp(delta) R_hat, t = t_hat + dt, delta in RADIANS. For first
/// and second derivatives at delta = 0 the rotation is evaluated as the polynomial
///   R(delta) = (I + [delta]x + 1/2 [delta]x^2) R_hat,
/// which agrees with Exp(delta) R_hat to second order: no trigonometry, no division by |delta|.
///
/// Derivatives of p(y) = R(delta) q' + t with q = R_hat z (object point z) at y = 0:
///   dp/ddelta = -[q]x,  dp/dt = I,
///   d2 p_j / ddelta2 = 1/2 (e_j q^T + q e_j^T) - q_j I   (from [d]x^2 q = d (d.q) - q |d|^2),
///   all other second derivatives of p vanish.
/// Pinhole pi(p) = ((fx X + s Y)/Z + cx, fy Y/Z + cy): with a_k the numerator of row k and alpha_k
/// its gradient, d2 pi_k / dp2 = -(alpha_k e3^T + e3 alpha_k^T)/Z^2 + 2 a_k / Z^3 e3 e3^T.
///
/// Read next: `ift/ift.hpp` (the pose Jacobian taken in this chart), `rotation/parameterization.hpp`
/// (how the chart's delta is mapped to the reported rotation coordinates).
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// R(delta) = (I + [delta]x + 1/2 [delta]x^2) R_hat, written entry by entry so that an autodiff
/// delta multiplies only plain doubles of R_hat ([d]x^2 = d d^T - |d|^2 I).
/// @tparam T double or an autodiff scalar (the differentiation variable).
/// @param d rotation increment delta, radians.
/// @param R_hat chart centre rotation (3x3, plain double).
/// @return the second-order polynomial R(delta); not exactly orthonormal for delta != 0.
template <class T>
Eigen::Matrix<T, 3, 3> tangent_rotation_polynomial(const Eigen::Matrix<T, 3, 1>& d, const Eigen::Matrix3d& R_hat) {
  const T half(0.5);
  const T d00 = d(0) * d(0), d11 = d(1) * d(1), d22 = d(2) * d(2);
  const T d01 = d(0) * d(1), d02 = d(0) * d(2), d12 = d(1) * d(2);
  Eigen::Matrix<T, 3, 3> A;
  A(0, 0) = T(1) - half * (d11 + d22);
  A(1, 1) = T(1) - half * (d00 + d22);
  A(2, 2) = T(1) - half * (d00 + d11);
  A(0, 1) = half * d01 - d(2);
  A(1, 0) = half * d01 + d(2);
  A(0, 2) = half * d02 + d(1);
  A(2, 0) = half * d02 - d(1);
  A(1, 2) = half * d12 - d(0);
  A(2, 1) = half * d12 + d(0);
  Eigen::Matrix<T, 3, 3> R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R(i, j) = A(i, 0) * R_hat(0, j) + A(i, 1) * R_hat(1, j) + A(i, 2) * R_hat(2, j);
  return R;
}

/// The pose at chart coordinates dy = (delta, dt) around `pose`: (Exp(delta) R, t + dt). Exact
/// exponential, so the result stays a rotation (the polynomial is for derivatives only).
/// @param pose chart centre (R_hat, t_hat).
/// @param dy chart coordinates (delta [rad], dt [m]), a 6-vector.
/// @return the retracted pose (Exp(delta) R_hat, t_hat + dt).
template <class Scalar>
Pose<Scalar> tangent_retract(const Pose<Scalar>& pose, const Eigen::Matrix<Scalar, 6, 1>& dy) {
  Pose<Scalar> out;
  out.R = so3_exp(Eigen::Matrix<Scalar, 3, 1>(dy.template head<3>())) * pose.R;
  out.t = pose.t + dy.template tail<3>();
  return out;
}

/// Chart coordinates of `pose` around `pose_hat`: (Log(R R_hat^T) [rad], t - t_hat [m]).
/// Inverse of tangent_retract for rotation offsets below pi.
/// @param pose the pose to express.
/// @param pose_hat chart centre.
/// @return 6-vector (delta [rad], dt [m]).
template <class Scalar>
Eigen::Matrix<Scalar, 6, 1> tangent_difference(const Pose<Scalar>& pose, const Pose<Scalar>& pose_hat) {
  Eigen::Matrix<Scalar, 6, 1> y;
  y.template head<3>() = so3_log(Eigen::Matrix<Scalar, 3, 3>(pose.R * pose_hat.R.transpose()));
  y.template tail<3>() = pose.t - pose_hat.t;
  return y;
}

}  // namespace conformal_pose
