/// @file
/// The left local chart y = (delta, t) around a pose, and closed-form first and second derivatives
/// of the pinhole reprojection residual in it (shared by pnp/refine.hpp and ift/ift_fast.hpp).
///
/// Chart (design.md 2.5, 2.7): R = Exp(delta) R_hat, t = t_hat + dt, delta in RADIANS. For first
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
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

/// R(delta) = (I + [delta]x + 1/2 [delta]x^2) R_hat, written entry by entry so that an autodiff
/// delta multiplies only plain doubles of R_hat ([d]x^2 = d d^T - |d|^2 I).
template <class T>
Eigen::Matrix<T, 3, 3> chart_rotation(const Eigen::Matrix<T, 3, 1>& d, const Eigen::Matrix3d& R_hat) {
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
/// exponential, so the result stays a rotation (the polynomial chart is for derivatives only).
template <class Scalar>
Pose<Scalar> chart_retract(const Pose<Scalar>& pose, const Eigen::Matrix<Scalar, 6, 1>& dy) {
  Pose<Scalar> out;
  out.R = so3_exp(Eigen::Matrix<Scalar, 3, 1>(dy.template head<3>())) * pose.R;
  out.t = pose.t + dy.template tail<3>();
  return out;
}

/// Chart coordinates of `pose` around `pose_hat`: (Log(R R_hat^T) [rad], t - t_hat [m]).
template <class Scalar>
Eigen::Matrix<Scalar, 6, 1> chart_difference(const Pose<Scalar>& pose, const Pose<Scalar>& pose_hat) {
  Eigen::Matrix<Scalar, 6, 1> y;
  y.template head<3>() = so3_log(Eigen::Matrix<Scalar, 3, 3>(pose.R * pose_hat.R.transpose()));
  y.template tail<3>() = pose.t - pose_hat.t;
  return y;
}

namespace detail {

/// One pinhole reprojection at the chart origin: p-space pieces only (the chart enters through
/// G = dp/dy = [-[q]x | I], applied by ChartHessianAccumulator and chart_pullback).
struct PinholePoint {
  Eigen::Vector3d q;  ///< R z
  Eigen::Vector3d p;  ///< q + t (camera frame)
  Eigen::Vector2d r;  ///< pi(p) - x (pixels)
  Eigen::Matrix<double, 2, 3> J_pi_p;
};

/// Fills `pt`; returns false (derivatives unset) when the point is not in front of the camera.
inline bool project_pinhole(const PinholeCamera<double>& cam, const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
                            const Eigen::Vector3d& z, const Eigen::Vector2d& x, PinholePoint& pt) {
  pt.q.noalias() = R * z;
  pt.p = pt.q + t;
  if (!(pt.p(2) > 0.0)) return false;
  const double iz = 1.0 / pt.p(2);
  const double xn = pt.p(0) * iz, yn = pt.p(1) * iz;
  const double u = cam.fx() * xn + cam.skew() * yn;
  pt.r = Eigen::Vector2d(u + cam.cx() - x(0), cam.fy() * yn + cam.cy() - x(1));
  pt.J_pi_p << cam.fx() * iz, cam.skew() * iz, -u * iz, 0.0, cam.fy() * iz, -cam.fy() * yn * iz;
  return true;
}

/// sum_k w_k d2 pi_k / dp2 (3x3, symmetric) at p; formula in the file header.
inline Eigen::Matrix3d pinhole_projection_curvature(const PinholeCamera<double>& cam, const Eigen::Vector3d& p,
                                                    const Eigen::Vector2d& w) {
  const double iz = 1.0 / p(2);
  const double iz2 = iz * iz;
  const double a0 = cam.fx() * p(0) + cam.skew() * p(1);
  const double a1 = cam.fy() * p(1);
  // gamma = w0 alpha_0 + w1 alpha_1, alpha_0 = (fx, s, 0), alpha_1 = (0, fy, 0)
  const double g0 = w(0) * cam.fx();
  const double g1 = w(0) * cam.skew() + w(1) * cam.fy();
  Eigen::Matrix3d M;
  M << 0.0, 0.0, -g0 * iz2, 0.0, 0.0, -g1 * iz2, -g0 * iz2, -g1 * iz2, 2.0 * (w(0) * a0 + w(1) * a1) * iz2 * iz;
  return M;
}

/// G^T v for v in p-space: (q x v, v), with G = dp/dy = [-[q]x | I] (so (-[q]x)^T v = q x v).
inline Vector6d chart_pullback(const Eigen::Vector3d& q, const Eigen::Vector3d& v) {
  Vector6d out;
  out.head<3>() = q.cross(v);
  out.tail<3>() = v;
  return out;
}

/// Accumulates sum_n G_n^T Q_n G_n + sum_n sum_j a_nj d2p_j/ddelta2 block by block (3x3 each),
/// Q_n a p-space Hessian and a_n a p-space gradient (d2p/ddelta2 in the file header).
struct ChartHessianAccumulator {
  Eigen::Matrix3d dd = Eigen::Matrix3d::Zero(), dt = Eigen::Matrix3d::Zero(), tt = Eigen::Matrix3d::Zero();

  void clear() {
    dd.setZero();
    dt.setZero();
    tt.setZero();
  }
  void add(const Eigen::Vector3d& q, const Eigen::Matrix3d& Q) {
    Eigen::Matrix3d A;  // -[q]x
    A << 0.0, q(2), -q(1), -q(2), 0.0, q(0), q(1), -q(0), 0.0;
    const Eigen::Matrix3d QA = Q * A;
    dd.noalias() += A.transpose() * QA;
    dt.noalias() += QA.transpose();
    tt += Q;
  }
  /// sum_j a_j d2 p_j / d delta2 = 1/2 (a q^T + q a^T) - (a.q) I
  void add_rotation_curvature(const Eigen::Vector3d& q, const Eigen::Vector3d& a) {
    const double aq = a.dot(q);
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) dd(i, j) += 0.5 * (a(i) * q(j) + q(i) * a(j));
    dd.diagonal().array() -= aq;
  }
  void store(Matrix6d& H) const {
    H.block<3, 3>(0, 0) = 0.5 * (dd + dd.transpose());
    H.block<3, 3>(0, 3) = dt;
    H.block<3, 3>(3, 0) = dt.transpose();
    H.block<3, 3>(3, 3) = 0.5 * (tt + tt.transpose());
  }
};

}  // namespace detail
}  // namespace conformal_pose
