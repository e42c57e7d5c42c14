/// @file
/// The backward of the IFT without J: for a loss L(y*) with upstream gradient g = dL/dy at the
/// solution, the gradient of L w.r.t. each pinhole term's keypoint x_n and weight W_n, in closed
/// form and one pass over the terms. What a training loop needs, at O(N) and without the 6 x 2N J.
///
/// Derivation. The IFT (ift/ift.hpp) gives dy* = -H_yy^-1 d(grad_y O) for any change of the data,
/// so dL = g . dy* = -v . d(grad_y O) with v = H_yy^-1 g, solved once per item. For the pinhole
/// objective grad_y O = sum_n 2 rho'(s_n) J_n^T W_n r_n, with r_n = pi(R z_n + t) - x_n,
/// s_n = r_n^T W_n r_n and J_n = dr_n/dy. With a_n = J_n v (the change of the residual along v)
/// and c_n = a_n^T W_n r_n, each term contributes L_n = -2 rho'(s_n) c_n, whose derivatives are
///   dL/dx_n = 2 rho' W a + 4 rho'' c W r                 (= J^T g restricted to x_n),
///   dL/dW_n = -2 rho' sym(a r^T) - 2 rho'' c r r^T      (on symmetric changes of W).
/// J_n depends on the pose, z_n and the camera only, which is why x_n and W_n need no second
/// derivative of the projection. Chart: y = (delta, t), R = Exp(delta) R_hat, so the point moves by
/// delta x (R_hat z) + dt.
/// The geometry (pinhole_term_adjoint<true>) moves r and a both. With v = (omega, tau), q = R z,
/// p = q + t, u = omega x q + tau (so a = J_pi(p) u), w = W r and alpha = dL/dx_n / 2:
///   dL = -2 alpha . dr - 2 rho' w . da,
/// and for the object point (dp = dq = R dz; da = d2pi(p)[R dz, u] + J_pi(p) (omega x R dz))
///   dL/dz_n = R^T (-2 J_pi^T alpha - 2 rho' (h + (J_pi^T w) x omega)),  h = d2(w . pi)/dp2 u,
/// the one second derivative of the projection these need (pinhole: d2/dX dZ, dY dZ, dZ2 only).
/// For the intrinsics, r = (fx x + s y + cx, fy y + cy) - x_n and a = (fx e_x + s e_y, fy e_y) with
/// (x, y) = (X, Y) / Z and e = (u_xy - (x, y) u_Z) / Z are linear in them, so each gradient is
/// -2 alpha_k times r's coefficient minus 2 rho' w_k times a's.
///
/// Usage:
/// \code
///   Vector6d v;
///   if (!ift_adjoint_direction(H_yy, g, v)) { /* H_yy not positive definite */ }
///   for (n...) { const PinholeTermAdjoint a = pinhole_term_adjoint(terms[n], pose, x[n], v); }
/// \endcode
///
/// Read next: `pipeline/correspondence_batch.hpp` (correspondence_batch_backward: this over a
/// batch, with the gradients of the covariances and weights), `ift/ift.hpp` (the forward).
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"

namespace conformal_pose {

/// v = H_yy^-1 g for the adjoint, by the Cholesky factor of the equilibrated H_yy, as the IFT
/// inverts it (detail::spd_inverse6), so that v is the forward's H_inv g to rounding.
/// @param H_yy the objective's Hessian at the solution (symmetric; the IFT's IftResult::H_yy).
/// @param g upstream gradient dL/dy, rows delta (rad) then t (m).
/// @param v output: H_yy^-1 g; unchanged when false is returned.
/// @return false when H_yy is not positive definite or anything is non-finite.
template <class U = void>
bool ift_adjoint_direction(const detail::Deferred<U, Matrix6d>& H_yy, const detail::Deferred<U, Vector6d>& g,
                           detail::Deferred<U, Vector6d>& v) {
  using M6 = detail::Deferred<U, Matrix6d>;  // deferred to the call (core/common.hpp)
  using V6 = detail::Deferred<U, Vector6d>;
  if (!all_finite(H_yy) || !all_finite(g)) return false;
  V6 dinv;
  for (int i = 0; i < 6; ++i) {
    if (!(H_yy(i, i) > 0.0)) return false;
    dinv(i) = 1.0 / std::sqrt(H_yy(i, i));
  }
  const M6 S = dinv.asDiagonal() * (0.5 * (H_yy + H_yy.transpose())) * dinv.asDiagonal();
  M6 S_inv;
  if (!detail::spd_inverse6(S, S_inv)) return false;
  const V6 out = dinv.asDiagonal() * (S_inv * dinv.asDiagonal() * g);
  if (!all_finite(out)) return false;
  v = out;
  return true;
}

/// One term's share of the adjoint: dL/dx_n and dL/dW_n (symmetric) for v = H_yy^-1 dL/dy.
struct PinholeTermAdjoint {
  /// The object point is in front of the camera under the pose (PinholeCamera::in_front). When
  /// false, x and W are zero and not gradients: the forward fails such an item.
  bool in_front = false;
  double depth = 0.0;                           ///< the point's depth under the pose (m)
  Eigen::Vector2d x = Eigen::Vector2d::Zero();  ///< dL/dx_n (per px)
  Eigen::Matrix2d W = Eigen::Matrix2d::Zero();  ///< dL/dW_n on symmetric changes of W (per 1/px^2), symmetric
  /// dL/dz_n, the object point (per m, object frame); filled by pinhole_term_adjoint<true> only.
  Eigen::Vector3d z = Eigen::Vector3d::Zero();
  /// dL/dK of the term's camera (per px) in K's five intrinsics (0,0) fx, (0,1) skew, (0,2) cx,
  /// (1,1) fy, (1,2) cy; its constant entries are 0. Filled by pinhole_term_adjoint<true> only.
  Eigen::Matrix3d K = Eigen::Matrix3d::Zero();
};

/// The adjoint of one pinhole term at the solution (see the file comment).
/// @tparam kGeometry also dL/dz_n and dL/dK (z and K of the result), for x3d and K requiring grad.
/// @tparam Loss the term's loss (d1 and d2 of the losses.hpp contract).
/// @param term the term as the objective held it (object point, W, camera, loss).
/// @param pose the solution (R_hat, t_hat) the IFT was taken at.
/// @param x the term's keypoint (px).
/// @param v H_yy^-1 dL/dy (ift_adjoint_direction).
/// @return dL/dx_n and dL/dW_n (and the geometry's), or in_front false (and zeros) for a point at
///   depth <= 0.
template <bool kGeometry = false, class Loss>
CONFORMAL_POSE_ALWAYS_INLINE PinholeTermAdjoint pinhole_term_adjoint(const PinholeReprojectionTerm<Loss>& term,
                                                                     const detail::Deferred<Loss, Pose<double>>& pose,
                                                                     const detail::Deferred<Loss, Eigen::Vector2d>& x,
                                                                     const detail::Deferred<Loss, Vector6d>& v) {
  // The fixed types deferred to the call (core/common.hpp): this header is in the umbrella.
  using Vec2 = detail::Deferred<Loss, Eigen::Vector2d>;
  using Vec3 = detail::Deferred<Loss, Eigen::Vector3d>;
  using Mat23 = detail::Deferred<Loss, Eigen::Matrix<double, 2, 3>>;
  const Vec3 q = pose.R * term.z;  // the rotated point; p = q + t
  const Vec3 p = q + pose.t;
  PinholeTermAdjoint out;
  out.depth = p(2);
  // Behind the camera the projection is mirrored or infinite, and so would the gradients be.
  if (!term.camera.in_front(p)) return out;
  out.in_front = true;
  const Vec3 dp = v.template head<3>().cross(q) + v.template tail<3>();
  const Mat23 Jp = term.camera.jacobian(p);
  const Vec2 a = Jp * dp;
  const Vec2 r = term.camera(p) - x;
  const Vec2 Wr = term.W * r;
  const double s = r.dot(Wr), c = a.dot(Wr);
  const double d1 = term.loss.d1(s), d2 = term.loss.d2(s);
  out.x = 2.0 * d1 * (term.W * a) + 4.0 * d2 * c * Wr;
  // sym(a r^T) entry by entry, so that W is symmetric to the bit.
  const double e = 2.0 * d2 * c;
  out.W(0, 0) = -2.0 * d1 * a(0) * r(0) - e * r(0) * r(0);
  out.W(1, 1) = -2.0 * d1 * a(1) * r(1) - e * r(1) * r(1);
  out.W(0, 1) = out.W(1, 0) = -d1 * (a(0) * r(1) + a(1) * r(0)) - e * r(0) * r(1);
  if constexpr (kGeometry) {
    const PinholeCamera<double>& cam = term.camera;
    const Vec2 alpha = 0.5 * out.x;
    const double iz = 1.0 / p(2), nx = p(0) * iz, ny = p(1) * iz;
    const Vec3 Jw = Jp.transpose() * Wr;
    // h = d2(w . pi)/dp2 u: w . pi = (c0 X + c1 Y) / Z + const, c = (w0 fx, w0 skew + w1 fy).
    const double c0 = Wr(0) * cam.fx(), c1 = Wr(0) * cam.skew() + Wr(1) * cam.fy();
    const double iz2 = iz * iz, num = c0 * nx + c1 * ny;  // (c0 X + c1 Y) / Z
    const Vec3 h(-c0 * dp(2) * iz2, -c1 * dp(2) * iz2,
                 -(c0 * dp(0) + c1 * dp(1)) * iz2 + 2.0 * num * dp(2) * iz2);
    const Vec3 omega = v.template head<3>();
    out.z = pose.R.transpose() * (-2.0 * (Jp.transpose() * alpha) - 2.0 * d1 * (h + Jw.cross(omega)));
    const double ex = (dp(0) - nx * dp(2)) * iz, ey = (dp(1) - ny * dp(2)) * iz;
    out.K(0, 0) = -2.0 * (alpha(0) * nx + d1 * Wr(0) * ex);
    out.K(0, 1) = -2.0 * (alpha(0) * ny + d1 * Wr(0) * ey);
    out.K(0, 2) = -2.0 * alpha(0);
    out.K(1, 1) = -2.0 * (alpha(1) * ny + d1 * Wr(1) * ey);
    out.K(1, 2) = -2.0 * alpha(1);
  }
  return out;
}

}  // namespace conformal_pose
