/// @file
/// Lambda Twist P3P (Persson & Nordberg, ECCV 2018): all poses with positive depths from 3 rays.
///
/// Unknown depths L = (l1, l2, l3), camera points l_i y_i (y_i unit rays), object points x_i,
/// a_ij = |x_i - x_j|^2, b_ij = y_i . y_j. Rigidity gives three quadrics (paper eq. 3)
///   L^T M_ij L = a_ij,   L^T M_ij L = l_i^2 + l_j^2 - 2 b_ij l_i l_j.
/// Eliminating the right-hand sides leaves two homogeneous conics in P^2 (paper eq. 5)
///   D1 = a23 M12 - a12 M23,  D2 = a23 M13 - a13 M23,   L^T D1 L = L^T D2 L = 0.
/// Their pencil D1 + g D2 holds a degenerate member: det(D1 + g D2) = 0 is a cubic in g with
/// a real root (paper eq. 8). The degenerate D0 = E diag(s1, s2, 0) E^T (s1 s2 < 0) factors into
/// two planes through e3, p1 = +-sqrt(-s2/s1) p2 with p = E^T L (paper sec. 3.3); on each plane
/// the other conic is a binary quadratic whose roots give L up to scale, and the scale comes from
/// sum_ij L^T M_ij L = sum_ij a_ij. Newton on the three quadrics polishes L (paper sec. 3.5),
/// and the rotation maps the triad [x1-x2, x1-x3, (x1-x2)x(x1-x3)] onto its camera twin (sec. 3.6).
/// Everything is fixed-size and allocation-free; it is the inner loop of the sampling baselines.
///
/// Read next: `pnp/epnp.hpp` (the n-point solver, which also tries P3P given exactly four
/// non-coplanar points),
/// `baselines/ransag.hpp` (the sampling baseline built on solve_p3p).
#pragma once

#include <array>
#include <cmath>
#include <limits>

#include <Eigen/Core>
#include <Eigen/Geometry>  // cross products, determinants

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"

namespace conformal_pose {

namespace detail {

template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> adjugate_sym3(const Eigen::Matrix<Scalar, 3, 3>& A) {
  Eigen::Matrix<Scalar, 3, 3> C;
  C(0, 0) = A(1, 1) * A(2, 2) - A(1, 2) * A(1, 2);
  C(1, 1) = A(0, 0) * A(2, 2) - A(0, 2) * A(0, 2);
  C(2, 2) = A(0, 0) * A(1, 1) - A(0, 1) * A(0, 1);
  C(0, 1) = C(1, 0) = A(0, 2) * A(1, 2) - A(0, 1) * A(2, 2);
  C(0, 2) = C(2, 0) = A(0, 1) * A(1, 2) - A(0, 2) * A(1, 1);
  C(1, 2) = C(2, 1) = A(0, 1) * A(0, 2) - A(0, 0) * A(1, 2);
  return C;
}

/// Roots of x^3 + a x^2 + b x + c (Cardano for one real root, Viete's trigonometric form for
/// three), each polished by two Newton steps. Returns the number of real roots (1 or 3).
template <class Scalar>
int solve_monic_cubic(Scalar a, Scalar b, Scalar c, Scalar roots[3]) {
  using std::acos;
  using std::abs;
  using std::cbrt;
  using std::cos;
  using std::sqrt;
  const Scalar a3 = a / Scalar(3);
  const Scalar p = b - a * a3;                                      // x = t - a/3: t^3 + p t + q
  const Scalar q = Scalar(2) * a3 * a3 * a3 - a3 * b + c;
  const Scalar disc = Scalar(0.25) * q * q + p * p * p / Scalar(27);
  int n = 0;
  if (disc > Scalar(0)) {
    // The sign choice avoids cancellation in -q/2 -+ sqrt(disc).
    const Scalar A = cbrt(-Scalar(0.5) * q - (q >= Scalar(0) ? sqrt(disc) : -sqrt(disc)));
    roots[0] = (A != Scalar(0) ? A - p / (Scalar(3) * A) : Scalar(0)) - a3;
    n = 1;
  } else {
    const Scalar r = sqrt(-p / Scalar(3));
    Scalar cphi = r > Scalar(0) ? -Scalar(0.5) * q / (r * r * r) : Scalar(0);
    if (cphi > Scalar(1)) cphi = Scalar(1);
    if (cphi < Scalar(-1)) cphi = Scalar(-1);
    const Scalar phi = acos(cphi) / Scalar(3);
    const Scalar two_pi_3 = Scalar(2) * Constants<Scalar>::pi() / Scalar(3);
    for (int k = 0; k < 3; ++k) roots[k] = Scalar(2) * r * cos(phi - two_pi_3 * Scalar(k)) - a3;
    n = 3;
  }
  for (int k = 0; k < n; ++k) {
    for (int it = 0; it < 2; ++it) {
      const Scalar x = roots[k];
      const Scalar f = ((x + a) * x + b) * x + c;
      const Scalar df = (Scalar(3) * x + Scalar(2) * a) * x + b;
      if (df == Scalar(0)) break;
      roots[k] = x - f / df;
    }
  }
  return n;
}

/// Unit vector along the cross product of two rows of a rank-2 symmetric matrix: its null vector.
/// The largest of the three cross products is the best conditioned.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> null_vector_rank2(const Eigen::Matrix<Scalar, 3, 3>& A) {
  const Eigen::Matrix<Scalar, 3, 1> r0 = A.row(0).transpose(), r1 = A.row(1).transpose(), r2 = A.row(2).transpose();
  Eigen::Matrix<Scalar, 3, 1> c = r0.cross(r1);
  Scalar best = c.squaredNorm();
  const Eigen::Matrix<Scalar, 3, 1> c02 = r0.cross(r2), c12 = r1.cross(r2);
  const Scalar n02 = c02.squaredNorm(), n12 = c12.squaredNorm();
  if (n02 > best) {
    c = c02;
    best = n02;
  }
  if (n12 > best) {
    c = c12;
    best = n12;
  }
  using std::sqrt;
  return best > Scalar(0) ? Eigen::Matrix<Scalar, 3, 1>(c / sqrt(best)) : Eigen::Matrix<Scalar, 3, 1>::Zero();
}

/// The three rigidity residuals l_i^2 + l_j^2 - 2 b_ij l_i l_j - a_ij for (12), (13), (23),
/// written (l_i - l_j)^2 + 2 c_ij l_i l_j - a_ij with c_ij = 1 - b_ij = |y_i - y_j|^2 / 2: for
/// rays a few degrees apart b_ij ~ 1 and its rounding would swamp c_ij (float especially).
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> p3p_residual(const Eigen::Matrix<Scalar, 3, 1>& L, const Scalar c[3], const Scalar a[3]) {
  const Scalar d01 = L(0) - L(1), d02 = L(0) - L(2), d12 = L(1) - L(2);
  return Eigen::Matrix<Scalar, 3, 1>(d01 * d01 + Scalar(2) * c[0] * L(0) * L(1) - a[0],
                                     d02 * d02 + Scalar(2) * c[1] * L(0) * L(2) - a[1],
                                     d12 * d12 + Scalar(2) * c[2] * L(1) * L(2) - a[2]);
}

/// Newton on the three quadrics (square system, paper sec. 3.5), keeping the best iterate.
template <class Scalar>
void p3p_refine(Eigen::Matrix<Scalar, 3, 1>& L, const Scalar c[3], const Scalar a[3], int iterations) {
  using std::abs;
  Eigen::Matrix<Scalar, 3, 1> r = p3p_residual(L, c, a);
  Scalar err = r.cwiseAbs().sum();
  const Scalar a_scale = a[0] + a[1] + a[2];
  for (int it = 0; it < iterations; ++it) {
    if (err <= Scalar(4) * std::numeric_limits<Scalar>::epsilon() * a_scale) break;
    // Half the Jacobian: d r_ij / d l_i = 2 (l_i - l_j + c_ij l_j) = 2 (l_i - b_ij l_j).
    const Scalar j00 = L(0) - L(1) + c[0] * L(1), j01 = L(1) - L(0) + c[0] * L(0);
    const Scalar j10 = L(0) - L(2) + c[1] * L(2), j12 = L(2) - L(0) + c[1] * L(0);
    const Scalar j21 = L(1) - L(2) + c[2] * L(2), j22 = L(2) - L(1) + c[2] * L(1);
    // J = 2 [j00 j01 0; j10 0 j12; 0 j21 j22]; Cramer's rule on J d = r.
    const Scalar det = Scalar(2) * (j00 * (-j12 * j21) - j01 * (j10 * j22));
    if (!(abs(det) > Scalar(0))) break;
    const Scalar inv = Scalar(1) / det;
    const Eigen::Matrix<Scalar, 3, 1> d((-j12 * j21 * r(0) - j01 * j22 * r(1) + j01 * j12 * r(2)) * inv,
                                        (-j10 * j22 * r(0) + j00 * j22 * r(1) - j00 * j12 * r(2)) * inv,
                                        (j10 * j21 * r(0) - j00 * j21 * r(1) - j01 * j10 * r(2)) * inv);
    const Eigen::Matrix<Scalar, 3, 1> L_new = L - d;
    const Eigen::Matrix<Scalar, 3, 1> r_new = p3p_residual(L_new, c, a);
    const Scalar err_new = r_new.cwiseAbs().sum();
    if (!(err_new < err)) break;
    L = L_new;
    r = r_new;
    err = err_new;
  }
}

}  // namespace detail

/// All poses (p_cam = R p + t) that put the three object `points` on the three `bearings`
/// (unit rays in the camera frame; they are normalised here) at positive depths. Returns the
/// number of solutions (0..4) written to the front of `solutions`. Degenerate input (non-finite
/// values, zero rays, coincident or collinear points) returns 0. No heap allocation.
/// @tparam Scalar float or double.
/// @param bearings three rays in the camera frame, any non-zero length.
/// @param points three object points in the object frame (length unit of the result's t, e.g. m).
/// @param solutions output; entries [0, count) hold the solutions; entries from count on may be
///   overwritten by rejected candidates (their contents are unspecified).
/// @return number of solutions, 0..4 (0 on degenerate input).
template <class Scalar>
int solve_p3p(const std::array<Eigen::Matrix<Scalar, 3, 1>, 3>& bearings,
              const std::array<Eigen::Matrix<Scalar, 3, 1>, 3>& points, std::array<Pose<Scalar>, 4>& solutions) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  using Mat3 = Eigen::Matrix<Scalar, 3, 3>;
  using std::abs;
  using std::sqrt;
  const Scalar eps = std::numeric_limits<Scalar>::epsilon();

  std::array<Vec3, 3> y;
  for (int i = 0; i < 3; ++i) {
    if (!detail::all_finite(bearings[i]) || !detail::all_finite(points[i])) return 0;
    const Scalar n = bearings[i].norm();
    if (!(n > Scalar(0)) || !std::isfinite(static_cast<double>(n))) return 0;
    y[i] = bearings[i] / n;
  }
  const Vec3 d12 = points[0] - points[1], d13 = points[0] - points[2], d23 = points[1] - points[2];
  const Vec3 n_obj = d12.cross(d13);
  const Scalar a12 = d12.squaredNorm(), a13 = d13.squaredNorm(), a23 = d23.squaredNorm();
  // Collinear or coincident: the triad has no inverse. sin(angle at x1) below sqrt(eps).
  if (!(n_obj.squaredNorm() > eps * a12 * a13) || !(a23 > Scalar(0))) return 0;
  const Scalar a[3] = {a12, a13, a23};
  const Scalar c[3] = {Scalar(0.5) * (y[0] - y[1]).squaredNorm(), Scalar(0.5) * (y[0] - y[2]).squaredNorm(),
                       Scalar(0.5) * (y[1] - y[2]).squaredNorm()};
  const Scalar b[3] = {Scalar(1) - c[0], Scalar(1) - c[1], Scalar(1) - c[2]};

  // The conics are homogeneous: scale the a_ij to O(1) for conditioning (float especially).
  const Scalar a_sum = a12 + a13 + a23;
  const Scalar s12 = a12 / a_sum, s13 = a13 / a_sum, s23 = a23 / a_sum;
  // The conics in the coordinates m = (l1, l2 - l1, l3 - l1), L = T m: for rays a few degrees
  // apart the depths are nearly equal and M_ij = [1 -b; -b 1] with b ~ 1 is nearly singular;
  // T^T M_ij T has entries c_ij and 1 with no cancellation (same conics, det T = 1).
  //   T^T M12 T = [2c12 c12 0; c12 1 0; 0 0 0],  T^T M13 T = [2c13 0 c13; 0 0 0; c13 0 1],
  //   T^T M23 T = [2c23 c23 c23; c23 1 -b23; c23 -b23 1].
  Mat3 M12, M13, M23;
  M12 << Scalar(2) * c[0], c[0], Scalar(0), c[0], Scalar(1), Scalar(0), Scalar(0), Scalar(0), Scalar(0);
  M13 << Scalar(2) * c[1], Scalar(0), c[1], Scalar(0), Scalar(0), Scalar(0), c[1], Scalar(0), Scalar(1);
  M23 << Scalar(2) * c[2], c[2], c[2], c[2], Scalar(1), -b[2], c[2], -b[2], Scalar(1);
  const Mat3 D1 = s23 * M12 - s12 * M23;
  const Mat3 D2 = s23 * M13 - s13 * M23;

  // det(D1 + g D2) = c3 g^3 + c2 g^2 + c1 g + c0 (det(A + gB) = det A + g tr(adj(A) B) + ...).
  const Scalar c0 = D1.determinant(), c3 = D2.determinant();
  const Scalar c1 = (detail::adjugate_sym3(D1).cwiseProduct(D2)).sum();
  const Scalar c2 = (detail::adjugate_sym3(D2).cwiseProduct(D1)).sum();
  // Write the pencil as P + k Q with |det Q| >= |det P| so the monic cubic has bounded roots.
  const bool swap = abs(c0) > abs(c3);
  const Mat3& P = swap ? D2 : D1;
  const Mat3& Q = swap ? D1 : D2;
  Scalar roots[3] = {Scalar(0), Scalar(0), Scalar(0)};
  int n_roots = 1;
  const Scalar lead = swap ? c0 : c3;
  if (lead != Scalar(0)) {
    n_roots = swap ? detail::solve_monic_cubic(c1 / lead, c2 / lead, c3 / lead, roots)
                   : detail::solve_monic_cubic(c2 / lead, c1 / lead, c0 / lead, roots);
  }  // else both determinants vanish: k = 0, D0 = P is already degenerate.

  // Of the real roots take the one whose degenerate conic is the most clearly a line pair:
  // s1 s2 (the sum of principal 2x2 minors, the third eigenvalue being 0) most negative.
  Scalar kappa = roots[0];
  Mat3 D0 = P + kappa * Q;
  auto line_pair_quality = [](const Mat3& D) {
    const Scalar minors = D(0, 0) * D(1, 1) - D(0, 1) * D(0, 1) + D(0, 0) * D(2, 2) - D(0, 2) * D(0, 2) +
                          D(1, 1) * D(2, 2) - D(1, 2) * D(1, 2);
    return -minors / D.squaredNorm();
  };
  if (n_roots == 3) {
    Scalar best = line_pair_quality(D0);
    for (int k = 1; k < 3; ++k) {
      const Mat3 Dk = P + roots[k] * Q;
      const Scalar qk = line_pair_quality(Dk);
      if (qk > best) {
        best = qk;
        kappa = roots[k];
        D0 = Dk;
      }
    }
  }
  if (!detail::all_finite(D0)) return 0;

  // Eigen-structure of the rank-2 D0: e3 spans the null space, s1 is the eigenvalue of larger
  // magnitude, s1 s2 = sum of principal minors, s1 + s2 = trace.
  const Vec3 e3 = detail::null_vector_rank2(D0);
  const Scalar tr = D0.trace();
  const Scalar pm = D0(0, 0) * D0(1, 1) - D0(0, 1) * D0(0, 1) + D0(0, 0) * D0(2, 2) - D0(0, 2) * D0(0, 2) +
                    D0(1, 1) * D0(2, 2) - D0(1, 2) * D0(1, 2);
  // On each plane through e3 the other conic restricted there; P| = -k Q| on the planes, so
  // the better conditioned of the two is the one with the larger coefficient.
  const Mat3& Dq = abs(kappa) <= Scalar(1) ? Q : P;

  std::array<Vec3, 2> plane_dirs;
  int n_planes = 0;
  if (pm < Scalar(0)) {
    const Scalar disc = sqrt(Scalar(0.25) * tr * tr - pm);
    const Scalar s1 = Scalar(0.5) * tr + (tr >= Scalar(0) ? disc : -disc);
    const Scalar s2 = pm / s1;
    const Vec3 e1 = detail::null_vector_rank2(Mat3(D0 - s1 * Mat3::Identity()));
    const Vec3 e2 = e3.cross(e1);
    const Scalar s = sqrt(-s2 / s1);
    plane_dirs[0] = s * e1 + e2;
    plane_dirs[1] = s * e1 - e2;
    n_planes = 2;
  }

  // Candidate directions of L: on each plane span{e3, v}, roots of A al^2 + 2B al be + C be^2.
  std::array<Vec3, 5> dirs;
  int n_dirs = 0;
  for (int pl = 0; pl < n_planes; ++pl) {
    const Vec3& v = plane_dirs[pl];
    const Vec3 Dq_e3 = Dq * e3, Dq_v = Dq * v;
    const Scalar A = e3.dot(Dq_e3), B = e3.dot(Dq_v), C = v.dot(Dq_v);
    Scalar disc = B * B - A * C;
    if (disc < Scalar(0)) {
      // A tangency rounded to a tiny negative discriminant is still a (double) root.
      if (disc < -Scalar(16) * eps * (B * B + abs(A * C))) continue;
      disc = Scalar(0);
    }
    const Scalar sq = sqrt(disc);
    const Scalar qq = -(B + (B >= Scalar(0) ? sq : -sq));  // the non-cancelling root combination
    if (abs(A) >= abs(C)) {
      if (A == Scalar(0)) continue;  // A = B = C = 0: the whole plane, no isolated roots
      dirs[n_dirs++] = (qq / A) * e3 + v;  // al/be = qq / A
      // the other root (product C/A); a double root is reported once
      if (qq != Scalar(0) && sq > Scalar(0)) dirs[n_dirs++] = (C / qq) * e3 + v;
    } else {
      dirs[n_dirs++] = e3 + (qq / C) * v;  // be/al = qq / C
      if (qq != Scalar(0) && sq > Scalar(0)) dirs[n_dirs++] = e3 + (A / qq) * v;
    }
  }
  if (n_planes == 0) dirs[n_dirs++] = e3;  // a point conic: the only real line is e3 itself

  // Inverse of the object triad X = [d12 d13 n]: rows (d13 x n, n x d12, d12 x d13) / det.
  Mat3 X_inv;
  {
    const Scalar det = n_obj.squaredNorm();  // d12 . (d13 x n) = |n|^2
    X_inv.row(0) = d13.cross(n_obj).transpose() / det;
    X_inv.row(1) = n_obj.cross(d12).transpose() / det;
    X_inv.row(2) = n_obj.transpose() / det;
  }

  int count = 0;
  for (int k = 0; k < n_dirs && count < 4; ++k) {
    const Vec3 d(dirs[k](0), dirs[k](0) + dirs[k](1), dirs[k](0) + dirs[k](2));  // L = T m
    // sum_ij L^T M_ij L = sum_ij |l_i y_i - l_j y_j|^2, positive definite for distinct rays.
    const Scalar quad = dirs[k](1) * dirs[k](1) + dirs[k](2) * dirs[k](2) + (dirs[k](1) - dirs[k](2)) * (dirs[k](1) - dirs[k](2)) +
                        Scalar(2) * (c[0] * d(0) * d(1) + c[1] * d(0) * d(2) + c[2] * d(1) * d(2));
    if (!(quad > Scalar(0))) continue;
    Vec3 L = sqrt(a_sum / quad) * d;
    if (L.sum() < Scalar(0)) L = -L;
    if (!(L.minCoeff() > Scalar(0))) continue;
    detail::p3p_refine(L, c, a, 5);
    if (!(L.minCoeff() > Scalar(0)) || !detail::all_finite(L)) continue;
    // A candidate that Newton could not bring onto the three quadrics is not a solution.
    if (!(detail::p3p_residual(L, c, a).cwiseAbs().sum() <= Scalar(1000) * eps * a_sum)) continue;
    const Vec3 P1 = L(0) * y[0], P2 = L(1) * y[1], P3 = L(2) * y[2];
    const Vec3 c12 = P1 - P2, c13 = P1 - P3;
    Mat3 Y;
    Y.col(0) = c12;
    Y.col(1) = c13;
    Y.col(2) = c12.cross(c13);
    Pose<Scalar>& sol = solutions[static_cast<std::size_t>(count)];
    sol.R = Y * X_inv;
    sol.t = P1 - sol.R * points[0];
    if (!detail::all_finite(sol.R) || !detail::all_finite(sol.t)) continue;
    // The residual test above is relative to the largest squared side: with extreme side ratios
    // (found by fuzz_core_pose: one point 7e9 m away, two 5 cm apart) it admits depths that do not
    // fit the short sides, and Y X^-1 is then no rotation, hence no solution.
    if (!((sol.R.transpose() * sol.R - Mat3::Identity()).cwiseAbs().maxCoeff() <= Scalar(10) * sqrt(eps)) ||
        !(sol.R.determinant() > Scalar(0)))
      continue;
    ++count;
  }
  return count;
}

/// Convenience: pixels through a pinhole camera to unit rays, then solve_p3p.
/// @param cam pinhole intrinsics used to unproject the pixels.
/// @param pixels three image points, px.
/// @param points three object points in the object frame (length unit of the result's t, e.g. m).
/// @param solutions output; entries [0, count) hold the solutions; entries from count on may be
///   overwritten by rejected candidates (their contents are unspecified).
/// @return number of solutions, 0..4 (0 on degenerate input).
template <class Scalar>
int solve_p3p(const PinholeCamera<Scalar>& cam, const std::array<Eigen::Matrix<Scalar, 2, 1>, 3>& pixels,
              const std::array<Eigen::Matrix<Scalar, 3, 1>, 3>& points, std::array<Pose<Scalar>, 4>& solutions) {
  std::array<Eigen::Matrix<Scalar, 3, 1>, 3> bearings;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Matrix<Scalar, 2, 1> xy = cam.unproject(pixels[static_cast<std::size_t>(i)]);
    bearings[static_cast<std::size_t>(i)] = Eigen::Matrix<Scalar, 3, 1>(xy(0), xy(1), Scalar(1)).normalized();
  }
  return solve_p3p(bearings, points, solutions);
}

/// The compiled mode's P3P in double and float (core/common.hpp), defined in src/pnp.cpp and
/// src/pnp_float.cpp: `prefix` is `extern` for the declarations a file linking
/// conformal_pose::compiled sees, and empty for the definition.
#define CONFORMAL_POSE_P3P_INSTANCES(prefix) \
  CONFORMAL_POSE_P3P_INSTANCE(prefix, double) CONFORMAL_POSE_P3P_INSTANCE(prefix, float)
/// One scalar's P3P instance (see CONFORMAL_POSE_P3P_INSTANCES).
#define CONFORMAL_POSE_P3P_INSTANCE(prefix, Scalar)                                                 \
  prefix template int solve_p3p<Scalar>(const std::array<Eigen::Matrix<Scalar, 3, 1>, 3>&,           \
                                        const std::array<Eigen::Matrix<Scalar, 3, 1>, 3>&, std::array<Pose<Scalar>, 4>&);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_P3P_INSTANCES(extern)
#endif

}  // namespace conformal_pose
