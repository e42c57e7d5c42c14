/// @file
/// Not public API. The blocked per-keypoint kernel of PinholeObjective (objective/pinhole_objective.hpp):
/// the terms in blocks of four, linearized in Eigen packets four keypoints at a time with the loss's
/// branch-free evaluate4, every HessianKind, the single-precision passes, and the AVX2 (and, opted
/// in, AVX2 and FMA) copies that core/kernel_isa.hpp chooses at run time. One flattened function
/// per (mode, precision, lanes): with the per-term kernel called out of line it ran at half the speed.
#pragma once

#include <cmath>
#include <cstddef>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>  // with EIGEN_VECTORIZE_AVX, also the AVX intrinsics (immintrin.h)

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/kernel_isa.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/scalar.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"

#include "conformal_pose/objective/detail/lanes.hpp"

namespace conformal_pose {

namespace detail {

/// Sums over terms of one linearization at the chart origin: cost, gradient, the upper triangle
/// of H_yy in 3x3 blocks (dd: delta-delta, dt: delta-t, tt: t-t) and the gradient scale. V is
/// double (ChartSums, the result) or Eigen::Array4d (LaneSums: lane l sums terms 4b + l, kept in
/// packets and reduced once at the end).
template <class V>
struct TermSums {
  V cost, scale;
  V g[6];
  V dd[6];  ///< (00, 01, 02, 11, 12, 22)
  V dt[9];  ///< row-major, rows delta, columns t
  V tt[6];  ///< (00, 01, 02, 11, 12, 22)
  TermSums() { clear(); }
  void clear() {
    using S = typename base_scalar<V>::type;
    cost = scale = V(S(0));
    for (auto& a : g) a = V(S(0));
    for (auto& a : dd) a = V(S(0));
    for (auto& a : dt) a = V(S(0));
    for (auto& a : tt) a = V(S(0));
  }
};

struct ChartSums : TermSums<double> {
  void store(Vector6d& gradient, Matrix6d& H) const {
    for (int k = 0; k < 6; ++k) gradient(k) = g[k];
    const int up[3][3] = {{0, 1, 2}, {1, 3, 4}, {2, 4, 5}};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        H(i, j) = dd[up[i][j]];
        H(3 + i, 3 + j) = tt[up[i][j]];
        H(i, 3 + j) = H(3 + j, i) = dt[3 * i + j];
      }
  }
};

inline double lane_sum(const Eigen::Array4d& x) { return x.sum(); }
#if CONFORMAL_POSE_DISPATCH_AVX2
inline double lane_sum(const Lanes4d& x) { return to_eigen(x).sum(); }  // Eigen's order of the four
#endif

/// Lane sums of four-double packets (A4: Eigen::Array4d, or Lanes4d in the AVX2 kernel).
template <class A4>
struct LaneSumsOf : TermSums<A4> {
  void reduce_into(ChartSums& s) const {
    s.cost += lane_sum(this->cost);
    s.scale += lane_sum(this->scale);
    for (int k = 0; k < 6; ++k) {
      s.g[k] += lane_sum(this->g[k]);
      s.dd[k] += lane_sum(this->dd[k]);
      s.tt[k] += lane_sum(this->tt[k]);
    }
    for (int k = 0; k < 9; ++k) s.dt[k] += lane_sum(this->dt[k]);
  }
};
using LaneSums = LaneSumsOf<Eigen::Array4d>;

inline double lane_abs(double x) { return std::abs(x); }
template <class S, int L>
inline Eigen::Array<S, L, 1> lane_abs(const Eigen::Array<S, L, 1>& x) {
  return x.abs();
}
/// c < 0 ? a : b, per lane.
inline double lane_if_negative(double c, double a, double b) { return c < 0.0 ? a : b; }
template <class S, int L>
inline Eigen::Array<S, L, 1> lane_if_negative(const Eigen::Array<S, L, 1>& c, const Eigen::Array<S, L, 1>& a,
                                              const Eigen::Array<S, L, 1>& b) {
  return (c < S(0)).select(a, b);
}

/// The derivatives of one term (V = double) or four (V = Array4d) from the projection, the weight
/// and the loss derivatives: gradient, H_yx columns h (6x2, column-major), H_yy blocks and the
/// gradient scale, added to S. One body for both, so the packet kernel cannot drift from the
/// scalar one. Closed form in the camera's normalized plane, m = (X/Z, Y/Z):
///   pixel r = K2 m + c - x, K2 = [fx s; 0 fy], w = W r, w' = K2^T w (= dO/dm / 2 rho'),
///   N = dm/dp = 1/Z [1 0 -m0; 0 1 -m1], p-space gradient a = 2 rho' N^T w',
///   p-space Hessian Q = N^T (K2^T M K2) N + 2 rho' sum_k w'_k d2m_k/dp2, M = 2 rho' W + c w w^T,
///   and with G = dp/dy = [-[q]x | I] (q = R z): dO_n/dy = G^T a,
///   d2O_n/dy2 = G^T Q G + sum_j a_j d2p_j/ddelta2 (rotation/tangent_chart.hpp),
///   d2O_n/dy dx_n = -G^T N^T K2^T (2 rho' W + 4 rho'' w w^T).
/// sum_k w'_k d2m_k/dp2 = -(gamma e3^T + e3 gamma^T)/Z^2 + 2 (w'.m)/Z^2 e3 e3^T, gamma = (w', 0),
/// i.e. its entries (0,2), (1,2), (2,2) are -a0/Z, -a1/Z, -2 a2/Z after the factor 2 rho'.
/// Everything is written out in scalars (or packets): small Eigen products cost more than the
/// arithmetic here.
/// The gradient part of term_derivatives (k = 2 rho'): the p-space gradient a and G^T a = (q x a, a),
/// added to g_sums[0..5]. Also called alone, in double, by the single-precision-Hessian path.
template <class V>
CONFORMAL_POSE_ALWAYS_INLINE void add_term_gradient(const V& q0, const V& q1, const V& q2, const V& iz, const V& m0,
                                                    const V& m1, const V& w0, const V& w1, const V& fx, const V& fy,
                                                    const V& sk, const V& k, V g_sums[6], V a[3], V g[3]) {
  const V wp0 = fx * w0, wp1 = sk * w0 + fy * w1;  // w' = K2^T w
  const V wm = wp0 * m0 + wp1 * m1;
  a[0] = k * iz * wp0;  // p-space gradient
  a[1] = k * iz * wp1;
  a[2] = -k * iz * wm;
  // Gradient: G^T a = (q x a, a).
  g[0] = q1 * a[2] - q2 * a[1];
  g[1] = q2 * a[0] - q0 * a[2];
  g[2] = q0 * a[1] - q1 * a[0];
  g_sums[0] += g[0];
  g_sums[1] += g[1];
  g_sums[2] += g[2];
  g_sums[3] += a[0];
  g_sums[4] += a[1];
  g_sums[5] += a[2];
}

template <HessianKind kMode, class V>
CONFORMAL_POSE_ALWAYS_INLINE void term_derivatives(const V& q0, const V& q1, const V& q2, const V& iz, const V& m0, const V& m1, const V& w0,
                             const V& w1, const V& W00, const V& W01, const V& W11, const V& fx, const V& fy,
                             const V& sk, const V& rho1, const V& rho2, TermSums<V>& sums, V h[12]) {
  using S = typename base_scalar<V>::type;
  const V k = S(2) * rho1;
  V a[3], g[3];
  add_term_gradient(q0, q1, q2, iz, m0, m1, w0, w1, fx, fy, sk, k, sums.g, a, g);
  const V &a0 = a[0], &a1 = a[1], &a2 = a[2], &g0 = g[0], &g1 = g[1], &g2 = g[2];
  V scale = lane_abs(g0) + lane_abs(g1) + lane_abs(g2) + lane_abs(a0) + lane_abs(a1) + lane_abs(a2);

  // Mixed block: C = N^T K2^T Mx (3x2), Mx = 2 rho' W + 4 rho'' w w^T; d2O/dy dx = -(q x C_j, C_j).
  const V c_true = S(4) * rho2;
  const V Mx00 = k * W00 + c_true * w0 * w0, Mx01 = k * W01 + c_true * w0 * w1, Mx11 = k * W11 + c_true * w1 * w1;
  {
    // P = K2^T Mx, C = N^T P.
    const V P00 = fx * Mx00, P01 = fx * Mx01;
    const V P10 = sk * Mx00 + fy * Mx01, P11 = sk * Mx01 + fy * Mx11;
    for (int j = 0; j < 2; ++j) {
      const V c0 = iz * (j == 0 ? P00 : P01), c1 = iz * (j == 0 ? P10 : P11);
      const V c2 = -(m0 * c0 + m1 * c1);
      V* col = h + 6 * j;
      col[0] = -(q1 * c2 - q2 * c1);
      col[1] = -(q2 * c0 - q0 * c2);
      col[2] = -(q0 * c1 - q1 * c0);
      col[3] = -c0;
      col[4] = -c1;
      col[5] = -c2;
    }
    for (int e = 0; e < 12; ++e) scale += lane_abs(h[e]);
  }
  sums.scale += scale;

  // Hessian middle in the normalized plane: Mn = K2^T M K2, M = Mx (exact rho'') or clamped.
  V M00 = Mx00, M01 = Mx01, M11 = Mx11;
  if (kMode == HessianKind::RobustGaussNewton) {
    M00 = lane_if_negative(c_true, V(k * W00), Mx00);
    M01 = lane_if_negative(c_true, V(k * W01), Mx01);
    M11 = lane_if_negative(c_true, V(k * W11), Mx11);
  }
  const V Mn00 = fx * fx * M00;
  const V Mn01 = fx * (sk * M00 + fy * M01);
  const V Mn11 = sk * sk * M00 + S(2) * sk * fy * M01 + fy * fy * M11;
  // Q = N^T Mn N = 1/Z^2 [Mn, -Mn m; -(Mn m)^T, m^T Mn m] (symmetric), plus the curvature.
  const V iz2 = iz * iz;
  const V b0 = Mn00 * m0 + Mn01 * m1, b1 = Mn01 * m0 + Mn11 * m1;
  V Q00 = iz2 * Mn00, Q01 = iz2 * Mn01, Q11 = iz2 * Mn11;
  V Q02 = -iz2 * b0, Q12 = -iz2 * b1, Q22 = iz2 * (m0 * b0 + m1 * b1);
  if (kMode == HessianKind::Exact) {
    Q02 -= a0 * iz;
    Q12 -= a1 * iz;
    Q22 -= S(2) * a2 * iz;
  }
  sums.tt[0] += Q00;
  sums.tt[1] += Q01;
  sums.tt[2] += Q02;
  sums.tt[3] += Q11;
  sums.tt[4] += Q12;
  sums.tt[5] += Q22;
  // dt = [q]x Q (column j = q x Q_j); dd = [q]x Q [q]x^T, entry (i, j) = (q x P_i)_j with P = dt
  // (rows P_i).
  const V P00 = q1 * Q02 - q2 * Q01, P01 = q1 * Q12 - q2 * Q11, P02 = q1 * Q22 - q2 * Q12;
  const V P10 = q2 * Q00 - q0 * Q02, P11 = q2 * Q01 - q0 * Q12, P12 = q2 * Q02 - q0 * Q22;
  const V P20 = q0 * Q01 - q1 * Q00, P21 = q0 * Q11 - q1 * Q01, P22 = q0 * Q12 - q1 * Q02;
  sums.dt[0] += P00;
  sums.dt[1] += P01;
  sums.dt[2] += P02;
  sums.dt[3] += P10;
  sums.dt[4] += P11;
  sums.dt[5] += P12;
  sums.dt[6] += P20;
  sums.dt[7] += P21;
  sums.dt[8] += P22;
  V d00 = q1 * P02 - q2 * P01, d01 = q2 * P00 - q0 * P02, d02 = q0 * P01 - q1 * P00;
  V d11 = q2 * P10 - q0 * P12, d12 = q0 * P11 - q1 * P10, d22 = q0 * P21 - q1 * P20;
  if (kMode == HessianKind::Exact) {
    // sum_j a_j d2p_j/ddelta2 = 1/2 (a q^T + q a^T) - (a.q) I
    const V aq = a0 * q0 + a1 * q1 + a2 * q2;
    d00 += a0 * q0 - aq;
    d11 += a1 * q1 - aq;
    d22 += a2 * q2 - aq;
    d01 += S(0.5) * (a0 * q1 + q0 * a1);
    d02 += S(0.5) * (a0 * q2 + q0 * a2);
    d12 += S(0.5) * (a1 * q2 + q1 * a2);
  }
  sums.dd[0] += d00;
  sums.dd[1] += d01;
  sums.dd[2] += d02;
  sums.dd[3] += d11;
  sums.dd[4] += d12;
  sums.dd[5] += d22;
}

inline double lane_inverse(double x) { return 1.0 / x; }
inline Eigen::Array4d lane_inverse(const Eigen::Array4d& x) { return x.inverse(); }

/// q = R z, one point (V = double) or four (Array4d).
template <class V>
inline void rotate_point(const Eigen::Matrix3d& R, const V& z0, const V& z1, const V& z2, V& q0, V& q1, V& q2) {
  q0 = R(0, 0) * z0 + R(0, 1) * z1 + R(0, 2) * z2;
  q1 = R(1, 0) * z0 + R(1, 1) * z1 + R(1, 2) * z2;
  q2 = R(2, 0) * z0 + R(2, 1) * z1 + R(2, 2) * z2;
}

/// rho, rho', rho'' at s: the loss's scalar functions; for four s its evaluate4 when it has one,
/// the scalar functions lane by lane otherwise.
template <class Loss>
inline void loss_values(const Loss& loss, double s, double& rho, double& d1, double& d2) {
  rho = loss(s);
  d1 = loss.d1(s);
  d2 = loss.d2(s);
}
template <class Loss>
CONFORMAL_POSE_ALWAYS_INLINE void loss_values(const Loss& loss, const Eigen::Array4d& s, Eigen::Array4d& rho,
                                              Eigen::Array4d& d1, Eigen::Array4d& d2) {
  if constexpr (has_evaluate4_v<Loss>) {
    loss.evaluate4(s, rho, d1, d2);
  } else {
    for (int l = 0; l < 4; ++l) loss_values(loss, s(l), rho(l), d1(l), d2(l));
  }
}
#if CONFORMAL_POSE_DISPATCH_AVX2
/// The AVX2 kernel's lanes through the loss's own evaluate4 (its interface is Eigen's).
template <class Loss>
CONFORMAL_POSE_ALWAYS_INLINE void loss_values(const Loss& loss, const Lanes4d& s, Lanes4d& rho, Lanes4d& d1,
                                              Lanes4d& d2) {
  Eigen::Array4d r, a, b;
  loss_values(loss, to_eigen(s), r, a, b);
  rho = from_eigen(r);
  d1 = from_eigen(a);
  d2 = from_eigen(b);
}
#endif

/// What term_derivatives needs of four terms besides the point and the weight: inverse depth,
/// normalized point, w = W r, and the loss at s = r^T W r.
template <class V>
struct TermResidual {
  V iz, m0, m1, w0, w1, rho, rho1, rho2;
};

/// The first half of pinhole_term (projection, residual, loss) for the single-precision path,
/// which rounds its results to float before term_derivatives. The same operations in the same
/// order as pinhole_term, so the cost is the same to the bit (to rounding where the compiler
/// contracts products into FMAs, which it may do differently in the two; test_ift); pinhole_term
/// keeps its own copy because sharing this function (or passing the derivatives in as a lambda)
/// made GCC schedule the double kernel worse (bench_kernel).
template <class V, class LossAt>
CONFORMAL_POSE_ALWAYS_INLINE void pinhole_residual(const V& q0, const V& q1, const V& Z, const Eigen::Vector3d& t,
                                                   const V& x0, const V& x1, const V& W00, const V& W01, const V& W11,
                                                   const V& fx, const V& fy, const V& sk, const V& cx, const V& cy,
                                                   const LossAt& loss_at, TermResidual<V>& e) {
  e.iz = lane_inverse(Z);
  e.m0 = (q0 + t(0)) * e.iz;
  e.m1 = (q1 + t(1)) * e.iz;
  const V r0 = fx * e.m0 + sk * e.m1 + cx - x0, r1 = fy * e.m1 + cy - x1;
  e.w0 = W00 * r0 + W01 * r1;
  e.w1 = W01 * r0 + W11 * r1;
  const V s = r0 * e.w0 + r1 * e.w1;
  loss_at(s, e.rho, e.rho1, e.rho2);
}

/// One term (V = double) or four (V = Array4d) whose rotated point q = R z has depth Z = q2 + t2 > 0
/// (the caller checks): projection, residual, the loss (loss_at(s, rho, rho', rho'')), then
/// term_derivatives; cost and derivatives are added to `sums`, the H_yx columns written to h.
/// Every double-precision loader below ends here, so the scalar, the packet, the gathered and the
/// blocked paths do the same arithmetic.
template <HessianKind kMode, class V, class LossAt>
CONFORMAL_POSE_ALWAYS_INLINE void pinhole_term(const V& q0, const V& q1, const V& q2, const V& Z, const Eigen::Vector3d& t, const V& x0,
                         const V& x1, const V& W00, const V& W01, const V& W11, const V& fx, const V& fy, const V& sk,
                         const V& cx, const V& cy, const LossAt& loss_at, TermSums<V>& sums, V h[12]) {
  const V iz = lane_inverse(Z);
  const V m0 = (q0 + t(0)) * iz, m1 = (q1 + t(1)) * iz;
  const V r0 = fx * m0 + sk * m1 + cx - x0, r1 = fy * m1 + cy - x1;
  const V w0 = W00 * r0 + W01 * r1, w1 = W01 * r0 + W11 * r1;
  const V s = r0 * w0 + r1 * w1;
  V rho, rho1, rho2;
  loss_at(s, rho, rho1, rho2);
  sums.cost += rho;
  term_derivatives<kMode>(q0, q1, q2, iz, m0, m1, w0, w1, W00, W01, W11, fx, fy, sk, rho1, rho2, sums, h);
}

/// Adds term (z, W) with keypoint x at pose (R, t) to `sums`; writes d2O_n/dy dx_n (6x2,
/// column-major) to `hyx` unless null. Returns false (nothing added) if the point is not in front
/// of the camera.
template <HessianKind kMode, class Loss>
inline bool add_reprojection_term(const PinholeReprojectionTerm<Loss>& term, const Eigen::Matrix3d& R,
                                  const Eigen::Vector3d& t, const Eigen::Vector2d& x, ChartSums& sums, double* hyx,
                                  double* depth = nullptr) {
  const PinholeCamera<double>& cam = term.camera;
  double q0, q1, q2;
  rotate_point(R, term.z(0), term.z(1), term.z(2), q0, q1, q2);
  const double Z = q2 + t(2);
  if (depth) *depth = Z;
  if (!(Z > 0.0)) return false;
  double h[12];
  pinhole_term<kMode>(q0, q1, q2, Z, t, x(0), x(1), term.W(0, 0), 0.5 * (term.W(0, 1) + term.W(1, 0)), term.W(1, 1),
                      cam.fx(), cam.fy(), cam.skew(), cam.cx(), cam.cy(),
                      [&](double v, double& rho, double& d1, double& d2) { loss_values(term.loss, v, rho, d1, d2); },
                      sums, h);
  if (hyx)
    for (int e = 0; e < 12; ++e) hyx[e] = h[e];
  return true;
}

/// The first lane of Z not in front of the camera (depth in `bad_depth`), or -1.
template <class A4>
inline int first_behind(const A4& Z, double& bad_depth) {
  for (int l = 0; l < 4; ++l)
    if (!(Z(l) > 0.0)) {
      bad_depth = Z(l);
      return l;
    }
  return -1;
}

template <class A4>
inline void store_hyx4(const A4 h[12], double* hyx) {
  if (hyx)
    for (int l = 0; l < 4; ++l)
      for (int e = 0; e < 12; ++e) hyx[12 * l + e] = h[e](l);
}

/// add_reprojection_term on four terms at once, in Eigen packets (Array4d: two SSE2 packets, one
/// AVX packet), their fields gathered lane by lane: the same pinhole_term, so each lane's
/// contribution equals the scalar kernel's to the last bit (unless the compiler contracts products
/// into FMAs differently in the two, e.g. with -march=x86-64-v3: then to rounding); only the order
/// of the final sums differs. Returns -1, or the first lane whose point is not in front of the
/// camera (its depth in `bad_depth`; nothing is added then).
template <HessianKind kMode, class Loss>
inline int add_reprojection_terms4(const PinholeReprojectionTerm<Loss>* T, const Eigen::Vector2d* x,
                                   const Eigen::Matrix3d& R, const Eigen::Vector3d& t, LaneSums& S, double* hyx,
                                   double& bad_depth) {
  using A4 = Eigen::Array4d;
  const auto lanes = [&](auto&& f) { return A4(f(0), f(1), f(2), f(3)); };
  A4 q0, q1, q2;
  rotate_point(R, lanes([&](int l) { return T[l].z(0); }), lanes([&](int l) { return T[l].z(1); }),
               lanes([&](int l) { return T[l].z(2); }), q0, q1, q2);
  const A4 Z = q2 + t(2);
  const int bad = first_behind(Z, bad_depth);
  if (bad >= 0) return bad;
  A4 h[12];
  // A view's terms may each have their own loss (and camera): the loss is called lane by lane.
  const auto loss_at = [&](const A4& v, A4& rho, A4& d1, A4& d2) {
    for (int l = 0; l < 4; ++l) loss_values(T[l].loss, v(l), rho(l), d1(l), d2(l));
  };
  pinhole_term<kMode>(q0, q1, q2, Z, t, lanes([&](int l) { return x[l](0); }), lanes([&](int l) { return x[l](1); }),
                      lanes([&](int l) { return T[l].W(0, 0); }),
                      lanes([&](int l) { return 0.5 * (T[l].W(0, 1) + T[l].W(1, 0)); }),
                      lanes([&](int l) { return T[l].W(1, 1); }), lanes([&](int l) { return T[l].camera.fx(); }),
                      lanes([&](int l) { return T[l].camera.fy(); }), lanes([&](int l) { return T[l].camera.skew(); }),
                      lanes([&](int l) { return T[l].camera.cx(); }), lanes([&](int l) { return T[l].camera.cy(); }),
                      loss_at, S, h);
  store_hyx4(h, hyx);
  return -1;
}

/// One linearization over terms the caller loads: `packet(i, lanes, hyx, depth)` adds terms
/// i..i+3 (returns -1, or the first lane behind the camera), `single(i, sums, hyx, depth)` adds term
/// i (returns false if it is behind). Four at a time in packets, the remainder (n mod 4) by the
/// scalar kernel; lane sums reduced once.
template <HessianKind kMode, class Lanes = LaneSums, class Packet, class Single>
bool linearize_in_packets(std::size_t n, Linearization& out, const Packet& packet, const Single& single) {
  out.prepare(n, kMode);
  ChartSums sums;
  double* hyx = out.with_H_yx ? out.H_yx.data() : nullptr;
  const std::size_t packed = n - n % 4;
  if (packed > 0) {
    Lanes lanes;
    for (std::size_t i = 0; i < packed; i += 4) {
      double depth = 0.0;
      const int bad = packet(i, lanes, hyx ? hyx + 12 * i : nullptr, depth);
      if (bad >= 0) return out.fail_behind_camera(i + static_cast<std::size_t>(bad), depth);
    }
    lanes.reduce_into(sums);
  }
  for (std::size_t i = packed; i < n; ++i) {
    double depth = 0.0;
    if (!single(i, sums, hyx ? hyx + 12 * i : nullptr, depth)) return out.fail_behind_camera(i, depth);
  }
  out.cost = sums.cost;
  out.gradient_scale = sums.scale;
  sums.store(out.gradient, out.H_yy);
  return out.finish();
}

/// All terms of a view at (R, t) with the Hessian kind fixed at compile time.
template <HessianKind kMode, class Loss>
CONFORMAL_POSE_FLATTEN bool linearize_pinhole_terms(const PinholeReprojectionTerm<Loss>* terms, const Eigen::Vector2d* keypoints, std::size_t n,
                             const Pose<double>& pose, Linearization& out) {
  return linearize_in_packets<kMode>(
      n, out,
      [&](std::size_t i, LaneSums& lanes, double* hyx, double& depth) {
        return add_reprojection_terms4<kMode>(terms + i, keypoints + i, pose.R, pose.t, lanes, hyx, depth);
      },
      [&](std::size_t i, ChartSums& sums, double* hyx, double& depth) {
        return add_reprojection_term<kMode>(terms[i], pose.R, pose.t, keypoints[i], sums, hyx, &depth);
      });
}

/// The terms of one camera and one loss in blocks of four, structure of arrays within a block
/// (field f of term i at data[32 (i / 4) + 4 f + i % 4]): the packet kernel loads each field of
/// four terms with one aligned-size load instead of gathering it from four terms.
struct PinholeTermBlocks {
  enum Field { Z0, Z1, Z2, X0, X1, W00, W01, W11, kFields };
  std::vector<double> data;
  std::size_t n = 0;

  void resize(std::size_t count) {
    n = count;
    data.assign(4 * kFields * ((count + 3) / 4), 0.0);
  }
  double& at(std::size_t i, Field f) { return data[4 * kFields * (i / 4) + 4 * f + i % 4]; }
  double at(std::size_t i, Field f) const { return data[4 * kFields * (i / 4) + 4 * f + i % 4]; }
  /// Fields f of terms i..i+3 (i a multiple of 4), contiguous.
  const double* lanes(std::size_t i, Field f) const { return data.data() + 4 * kFields * (i / 4) + 4 * f; }
  void set_point(std::size_t i, const Eigen::Vector3d& z) {
    at(i, Z0) = z(0);
    at(i, Z1) = z(1);
    at(i, Z2) = z(2);
  }
  /// Keypoint x and weight W (stored symmetrised, as the kernel uses it).
  void set_observation(std::size_t i, const Eigen::Vector2d& x, const Eigen::Matrix2d& W) {
    at(i, X0) = x(0);
    at(i, X1) = x(1);
    at(i, W00) = W(0, 0);
    at(i, W01) = 0.5 * (W(0, 1) + W(1, 0));
    at(i, W11) = W(1, 1);
  }
};

/// The float lanes of the single-precision path: one SSE register of four floats, or with AVX one
/// register of eight (two blocks of four terms; Eigen 3.4 has no vectorized double-to-float cast
/// for AVX, so to_single converts with the intrinsic). Eight floats in two SSE registers ran the
/// SSE2 float pass slower (bench_kernel), so an SSE2 build keeps four.
#ifdef EIGEN_VECTORIZE_AVX
constexpr int kSingleLanes = 8;
#else
constexpr int kSingleLanes = 4;
#endif
using SingleLanes = Eigen::Array<float, kSingleLanes, 1>;

/// Four doubles as floats (lanes 0-3).
inline Eigen::Array4f to_single(const Eigen::Array4d& a) { return a.cast<float>(); }
/// Two blocks' doubles as eight floats: lo in lanes 0-3, hi in 4-7.
inline Eigen::Array<float, 8, 1> to_single(const Eigen::Array4d& lo, const Eigen::Array4d& hi) {
  Eigen::Array<float, 8, 1> r;
#ifdef EIGEN_VECTORIZE_AVX
  const __m256 v = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm256_cvtpd_ps(_mm256_loadu_pd(lo.data()))),
                                        _mm256_cvtpd_ps(_mm256_loadu_pd(hi.data())), 1);
  _mm256_storeu_ps(r.data(), v);
#else
  r << lo.cast<float>(), hi.cast<float>();
#endif
  return r;
}

/// Lanes l and l + 4 of an eight-float sum fall on double lane l.
inline Eigen::Array4d to_double_lanes(const Eigen::Array4f& a) { return a.cast<double>(); }
inline Eigen::Array4d to_double_lanes(const Eigen::Array<float, 8, 1>& a) {
  return a.head<4>().cast<double>() + a.tail<4>().cast<double>();
}

/// The lane types of a blocked linearization: four doubles (D) and the float lanes of the
/// single-precision path (F, kFloatLanes of them). EigenLanes: the build's Eigen packets;
/// AvxLanes (objective/detail/lanes.hpp): GCC vectors, for the copy compiled for AVX2.
struct EigenLanes {
  using D = Eigen::Array4d;
  using F = SingleLanes;
  static constexpr int kFloatLanes = kSingleLanes;
  static D load(const double* p) { return D(Eigen::Map<const D>(p)); }
};
#if CONFORMAL_POSE_DISPATCH_AVX2
/// Eight floats, as an AVX build of Eigen: with four, the AVX2 copy's float pass was no faster than
/// the SSE2 one (bench_kernel). The float sums then round in another order than the SSE2 build's
/// four lanes: the single-precision passes agree with the SSE2 kernel's to float rounding, not to
/// the bit (test_ift).
struct AvxLanes {
  using D = Lanes4d;
  using F = Lanes8f;
  static constexpr int kFloatLanes = 8;
  static D load(const double* p) { return D::load(p); }
};
#endif

/// Derivative sums of single-precision packets (float lane l of block b: term 4b + l; with eight
/// lanes, lanes 4-7 hold the odd block of a pair), added into the double lane sums and cleared
/// every kSingleFlushBlocks blocks, so no float sum runs over more than 64 terms: its rounding
/// stays near float epsilon of the terms' magnitudes whatever N (at N = 1024, gradient 1.3e-8 of
/// gradient_scale with the flushes, 2e-8 without; test_ift).
template <class FL>
struct SingleLaneSums : TermSums<FL> {
  /// with_gradient false: the float gradient is dropped (the caller summed it in double).
  template <class A4>
  void flush_into(LaneSumsOf<A4>& d, bool with_gradient) {
    d.scale += to_double_lanes(this->scale);
    for (int k = 0; k < 6; ++k) {
      if (with_gradient) d.g[k] += to_double_lanes(this->g[k]);
      d.dd[k] += to_double_lanes(this->dd[k]);
      d.tt[k] += to_double_lanes(this->tt[k]);
    }
    for (int k = 0; k < 9; ++k) d.dt[k] += to_double_lanes(this->dt[k]);
    this->clear();
  }
};

/// What term_derivatives takes of four terms, in double: with eight float lanes the even block of
/// a pair waits here for the odd one (or for zeros, if it is the last: zero terms add nothing).
template <class A4>
struct SingleInputs {
  A4 q0{0.0}, q1{0.0}, q2{0.0}, iz{0.0}, m0{0.0}, m1{0.0};
  A4 w0{0.0}, w1{0.0}, W00{0.0}, W01{0.0}, W11{0.0};
  A4 rho1{0.0}, rho2{0.0};
};
constexpr std::size_t kSingleFlushBlocks = 16;
static_assert(kSingleFlushBlocks % 2 == 0, "with eight float lanes a flush must fall after the odd block of a pair");

/// The precision of a blocked linearization (Linearization::allow_single_precision and
/// allow_single_precision_hessian).
enum class KernelPrecision { Double, Single, SingleHessian };

/// All terms of `blocks` at (R, t) on one camera and one loss (its evaluate4 when it has one), in
/// the lanes of `Lanes` (EigenLanes or AvxLanes), inlined into linearize_pinhole_blocks and its
/// AVX2 copy. Flattened itself and not always_inline: as an always_inline body of the flattened
/// wrapper, GCC left the loss's evaluate4 and a dozen Eigen assignments out of line in the SSE2
/// kernel, which then ran much slower (bench_region).
/// kSingle (KernelPrecision::Single): the packets' derivatives (gradient, H_yy, gradient scale; no H_yx) in single
/// precision, four terms per SSE register instead of two (with AVX eight instead of four, two
/// blocks at a time: the even block waits in SingleInputs): the rotation, projection, residual,
/// loss and cost stay double, then q, 1/Z, m, w, W and rho', rho'' are rounded to float for
/// term_derivatives. KernelPrecision::SingleHessian: the same, but each packet's gradient is also
/// summed in double (add_term_gradient, the double kernel's own arithmetic) and the float one is
/// dropped. The n mod 4 remainder is double either way.
template <HessianKind kMode, KernelPrecision kPrecision, class Lanes, class Loss>
CONFORMAL_POSE_FLATTEN inline bool linearize_blocks_in(const PinholeTermBlocks& blocks, const PinholeCamera<double>& cam,
                                                      const Loss& loss, const Pose<double>& pose, Linearization& out) {
  constexpr bool kSingle = kPrecision != KernelPrecision::Double;
  constexpr bool kDoubleGradient = kPrecision == KernelPrecision::SingleHessian;
  using A4 = typename Lanes::D;
  using FL = typename Lanes::F;
  using F = PinholeTermBlocks;
  const Eigen::Matrix3d& R = pose.R;
  const Eigen::Vector3d& t = pose.t;
  const A4 fx(cam.fx()), fy(cam.fy()), sk(cam.skew());
  const A4 cx(cam.cx()), cy(cam.cy());
  const FL fx_f(float(cam.fx())), fy_f(float(cam.fy())), sk_f(float(cam.skew()));
  const std::size_t packed = blocks.n - blocks.n % 4;
  std::conditional_t<kSingle, SingleLaneSums<FL>, int> single{};
  std::conditional_t<kSingle && Lanes::kFloatLanes == 8, SingleInputs<A4>, int> waiting{};
  const auto load = [&](std::size_t i, F::Field f) { return Lanes::load(blocks.lanes(i, f)); };
  const auto loss_at = [&](const A4& v, A4& rho, A4& d1, A4& d2) { loss_values(loss, v, rho, d1, d2); };
  const bool ok = linearize_in_packets<kMode, LaneSumsOf<A4>>(
      blocks.n, out,
      [&](std::size_t i, LaneSumsOf<A4>& lanes, double* hyx, double& depth) {
        A4 q0, q1, q2;
        rotate_point(R, load(i, F::Z0), load(i, F::Z1), load(i, F::Z2), q0, q1, q2);
        const A4 Z = q2 + t(2);
        const int bad = first_behind(Z, depth);
        if (bad >= 0) return bad;
        if constexpr (kSingle) {
          const A4 W00 = load(i, F::W00), W01 = load(i, F::W01), W11 = load(i, F::W11);
          TermResidual<A4> e;
          pinhole_residual(q0, q1, Z, t, load(i, F::X0), load(i, F::X1), W00, W01, W11, fx, fy, sk, cx, cy, loss_at, e);
          lanes.cost += e.rho;
          if constexpr (kDoubleGradient) {
            A4 a[3], g[3];
            add_term_gradient(q0, q1, q2, e.iz, e.m0, e.m1, e.w0, e.w1, fx, fy, sk, A4(2.0 * e.rho1), lanes.g, a, g);
          }
          const bool last = i + 4 == packed;
          if constexpr (Lanes::kFloatLanes == 4) {
            FL h[12];
            term_derivatives<kMode>(to_single(q0), to_single(q1), to_single(q2), to_single(e.iz), to_single(e.m0),
                                    to_single(e.m1), to_single(e.w0), to_single(e.w1), to_single(W00),
                                    to_single(W01), to_single(W11), fx_f, fy_f, sk_f, to_single(e.rho1),
                                    to_single(e.rho2), single, h);
          } else {
            // The even block of a pair waits for the odd one; a last even block is paired with zeros.
            const bool pair = (i / 4) % 2 == 1;
            if (!pair) {
              waiting = SingleInputs<A4>{q0, q1, q2, e.iz, e.m0, e.m1, e.w0, e.w1, W00, W01, W11, e.rho1, e.rho2};
              if (!last) return -1;
            }
            const SingleInputs<A4>& p = waiting;
            const A4 z(0.0);
            const auto hi = [&](const A4& v) -> const A4& { return pair ? v : z; };
            FL h[12];
            term_derivatives<kMode>(to_single(p.q0, hi(q0)), to_single(p.q1, hi(q1)), to_single(p.q2, hi(q2)),
                                    to_single(p.iz, hi(e.iz)), to_single(p.m0, hi(e.m0)), to_single(p.m1, hi(e.m1)),
                                    to_single(p.w0, hi(e.w0)), to_single(p.w1, hi(e.w1)), to_single(p.W00, hi(W00)),
                                    to_single(p.W01, hi(W01)), to_single(p.W11, hi(W11)), fx_f, fy_f, sk_f,
                                    to_single(p.rho1, hi(e.rho1)), to_single(p.rho2, hi(e.rho2)), single, h);
          }
          if ((i / 4 + 1) % kSingleFlushBlocks == 0 || last) single.flush_into(lanes, !kDoubleGradient);
        } else {
          // Its own loads and loss lambda, and no float sums in this instantiation: sharing them
          // with the branch above ran the double kernel slower (bench_kernel).
          A4 h[12];
          pinhole_term<kMode>(q0, q1, q2, Z, t, Lanes::load(blocks.lanes(i, F::X0)), Lanes::load(blocks.lanes(i, F::X1)),
                              Lanes::load(blocks.lanes(i, F::W00)), Lanes::load(blocks.lanes(i, F::W01)),
                              Lanes::load(blocks.lanes(i, F::W11)), fx, fy, sk, cx, cy,
                              [&](const A4& v, A4& rho, A4& d1, A4& d2) { loss_values(loss, v, rho, d1, d2); }, lanes,
                              h);
          store_hyx4(h, hyx);
        }
        return -1;
      },
      [&](std::size_t i, ChartSums& sums, double* hyx, double& depth) {
        double q0, q1, q2;
        rotate_point(R, blocks.at(i, F::Z0), blocks.at(i, F::Z1), blocks.at(i, F::Z2), q0, q1, q2);
        const double Z = q2 + t(2);
        depth = Z;
        if (!(Z > 0.0)) return false;
        double h[12];
        pinhole_term<kMode>(q0, q1, q2, Z, t, blocks.at(i, F::X0), blocks.at(i, F::X1), blocks.at(i, F::W00),
                            blocks.at(i, F::W01), blocks.at(i, F::W11), cam.fx(), cam.fy(), cam.skew(), cam.cx(),
                            cam.cy(), [&](double v, double& rho, double& d1, double& d2) { loss_values(loss, v, rho, d1, d2); },
                            sums, h);
        if (hyx)
          for (int e = 0; e < 12; ++e) hyx[e] = h[e];
        return true;
      });
  out.single_precision = kSingle && !kDoubleGradient;
  out.single_precision_hessian = kDoubleGradient;
  return ok;
}

/// linearize_blocks_in in the build's Eigen packets.
template <HessianKind kMode, KernelPrecision kPrecision, class Loss>
CONFORMAL_POSE_FLATTEN bool linearize_pinhole_blocks(const PinholeTermBlocks& blocks, const PinholeCamera<double>& cam,
                                                     const Loss& loss, const Pose<double>& pose, Linearization& out) {
  return linearize_blocks_in<kMode, kPrecision, EigenLanes>(blocks, cam, loss, pose, out);
}

#if CONFORMAL_POSE_DISPATCH_AVX2
/// The same, compiled for AVX2 (without FMA: the same operations, so the same bits) in GCC vectors.
/// Everything it calls is inlined into it (flatten), so it all runs in AVX registers; the loss's
/// evaluate4 and the final reductions go through Eigen's arrays, in Eigen's order. GCC does not
/// inline a default-target function with floating point into a target("avx2") one unless it is
/// always_inline: the built-in losses' evaluate4 are; a user's loss whose evaluate4 is not runs
/// out of line here (the same numbers, a call per four terms).
template <HessianKind kMode, KernelPrecision kPrecision, class Loss>
__attribute__((target("avx2"), flatten)) bool linearize_pinhole_blocks_avx2(const PinholeTermBlocks& blocks,
                                                                            const PinholeCamera<double>& cam,
                                                                            const Loss& loss, const Pose<double>& pose,
                                                                            Linearization& out) {
  return linearize_blocks_in<kMode, kPrecision, AvxLanes>(blocks, cam, loss, pose, out);
}
#endif
#if CONFORMAL_POSE_DISPATCH_AVX2_FMA
/// The same again with FMA allowed (CONFORMAL_POSE_FAST_MATH): the compiler contracts a * b + c into
/// one instruction, rounded once, wherever it likes, so the bits differ from the copies above.
template <HessianKind kMode, KernelPrecision kPrecision, class Loss>
__attribute__((target("avx2,fma"), flatten)) bool linearize_pinhole_blocks_avx2_fma(const PinholeTermBlocks& blocks,
                                                                                    const PinholeCamera<double>& cam,
                                                                                    const Loss& loss,
                                                                                    const Pose<double>& pose,
                                                                                    Linearization& out) {
  return linearize_blocks_in<kMode, kPrecision, AvxLanes>(blocks, cam, loss, pose, out);
}
#endif

/// The kernel copy of instruction set kIsa as a type, so PinholeObjective picks the HessianKind
/// in one place for all copies. A copy this build lacks is never asked for (kernel_isa() does not
/// return it); it falls through to the baseline so every instance compiles.
template <KernelIsa kIsa>
struct KernelCopy {
  template <HessianKind kMode, KernelPrecision kPrecision, class Loss>
  static bool run(const PinholeTermBlocks& blocks, const PinholeCamera<double>& cam, const Loss& loss,
                  const Pose<double>& pose, Linearization& out) {
#if CONFORMAL_POSE_DISPATCH_AVX2_FMA
    if constexpr (kIsa == KernelIsa::Avx2Fma)
      return linearize_pinhole_blocks_avx2_fma<kMode, kPrecision>(blocks, cam, loss, pose, out);
#endif
#if CONFORMAL_POSE_DISPATCH_AVX2
    if constexpr (kIsa == KernelIsa::Avx2)
      return linearize_pinhole_blocks_avx2<kMode, kPrecision>(blocks, cam, loss, pose, out);
#endif
    return linearize_pinhole_blocks<kMode, kPrecision>(blocks, cam, loss, pose, out);
  }
};

}  // namespace detail

}  // namespace conformal_pose
