/// @file
/// EPnP (Lepetit, Moreno-Noguer & Fua, IJCV 2009): a closed-form pose from N >= 4 points, planar
/// case included, with optional per-correspondence row scales s_i (both equations of correspondence i
/// times s_i: a weight s_i^2 on its squared residual). Fixed-size, no heap allocation.
///
/// Object points are written in barycentric coordinates of C control points (4, or 3 when the
/// points are coplanar), p_i = sum_j a_ij c_j, sum_j a_ij = 1 (paper eq. 1-2), with c_1 the
/// centroid and c_{k+1} = c_1 + s_k e_k on the principal axes (s_k^2 = lambda_k / N). The camera
/// frame control points x = (c^c_1 .. c^c_C) satisfy two linear equations per point (paper eq. 5,
/// in pixels with w_i scaling both rows):
///   w_i sum_j a_ij [fx (X_j - u_i Z_j) + s (Y_j - v_i Z_j)] = 0,  w_i sum_j a_ij fy (Y_j - v_i Z_j) = 0,
/// (u_i, v_i) = K^-1 pixel. x lies near the null space of M (2N x 3C); x = sum_k beta_k v_k over
/// the eigenvectors of M^T M with the smallest eigenvalues (paper eq. 8).
///
/// Instead of a 3C x 3C eigen-decomposition (7 us in Eigen) we eliminate the X and Y columns
/// exactly: their block of M^T M is G (x) Kxy^T Kxy with G = sum w_i^2 a_i a_i^T, so for given
/// depths Z the least-squares X, Y are X = G^-1 Hu Z, Y = G^-1 Hv Z, Hu = sum w_i^2 u_i a_i a_i^T
/// (independent of K). The reduced C x C form S(Z) = min_{X,Y} |M x|^2 and the norm
/// N(Z) = |x|^2 give the generalised eigenproblem S z = mu N z, whose eigenvectors are the paper's
/// v_k up to O(mu / lambda_min(G fx^2)) (exact without noise; with the 12 x 12 eigenvectors
/// swapped in, the mean errors over 1000 noisy scenes agreed to 3 digits).
/// Then the paper's sec. 3.3: the betas for N = 1..4 (1..3 planar) from the control-point
/// distances |c^c_j - c^c_k| = |c_j - c_k| (linearised), a few Gauss-Newton steps on the betas
/// (sec. 3.4), and the rigid fit of the camera points to the object points (closest rotation,
/// det +1); the candidate with the least (weighted) reprojection error is returned.
/// Beyond the paper: a candidate whose control tetrahedron came out mirrored restarts from the
/// depth-reversed configuration (the weak-perspective Necker ambiguity, see below), candidates
/// that fall into an already-found minimum stop early, and with exactly four non-coplanar points
/// (where the distances alone must fix the pose and Gauss-Newton crawls) the P3P of three of them
/// joins the candidates.
///
/// Read next: `pnp/initializers.hpp` (EpnpInitializer, the per-object wrapper the estimator uses),
/// `pnp/refine.hpp` (the Levenberg-Marquardt refinement that follows EPnP).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include <Eigen/Core>
#include <Eigen/LU>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/spd_solve.hpp"
#include "conformal_pose/core/symmetric_eigen.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/pnp/p3p.hpp"
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// Tolerances and iteration limits of epnp(). The defaults suit float and double.
/// planar_tolerance, degenerate_tolerance and gauss_newton_iterations must be >= 0 (epnp() throws
/// invalid_argument otherwise); gauss_newton_step_tolerance is not checked.
/// @tparam Scalar float or double, as the points.
template <class Scalar>
struct EpnpOptions {
  /// Coplanar when sigma_3 < planar_tolerance * sigma_1 (singular values of the centred cloud).
  Scalar planar_tolerance = Scalar(100) * std::sqrt(std::numeric_limits<Scalar>::epsilon());
  /// Collinear or coincident when sigma_2 < degenerate_tolerance * sigma_1.
  Scalar degenerate_tolerance = Scalar(10) * std::sqrt(std::numeric_limits<Scalar>::epsilon());
  /// Gauss-Newton iterations on the betas per candidate (paper sec. 3.4).
  int gauss_newton_iterations = 5;
  /// ... ending early once a step is below this, relative to |beta|. Without noise Gauss-Newton
  /// converges quadratically, so the pose is then exact to ~tolerance^2 (4e-11 for double);
  /// with noise the remaining change is ~tolerance (6e-6 m at 1 m), far below the noise's
  /// effect (1e-3..1e-2 m at 1 px) and refined away by the LM that follows EPnP.
  /// For float, cbrt(eps) = 4.9e-3 stopped too early and the duplicate filter (10x this, relative to
  /// the depth-dominated control points) merged distinct minima 0.3 rad apart: 1e-5 at most
  /// (tests/test_properties.cpp, "float EPnP picks a candidate as good as double's").
  Scalar gauss_newton_step_tolerance = std::min(std::cbrt(std::numeric_limits<Scalar>::epsilon()), Scalar(1e-5));
};

/// Output of epnp(): the pose with diagnostics. Only `pose` of an ok() result is meaningful;
/// with PointBehindCamera it holds the best candidate found, which puts a point at depth <= 0.
/// @tparam Scalar float or double, as the points.
template <class Scalar>
struct EpnpResult {
  PnpStatus status = PnpStatus::DegenerateGeometry;  ///< Success, or why there is no pose.
  Pose<Scalar> pose;  ///< object-to-camera pose, p_cam = R p + t (t in the object points' unit).
  /// sqrt(sum w_i^2 |pi(R p_i + t) - x_i|^2 / sum w_i^2) (plain RMS without row scales; w_i = row_scales[i]), pixels.
  Scalar reprojection_rms_px = std::numeric_limits<Scalar>::quiet_NaN();
  /// Three control points were used (coplanar object points).
  bool planar = false;
  /// The null-space dimension (1..4) of the chosen candidate; 0 when, with exactly four points,
  /// the P3P of three of them (checked on the fourth) fitted best.
  int null_space_dimension = 0;
  /// Static text describing a failure ("" on success); never allocates.
  const char* message = "";
  /// @return true when status == PnpStatus::Success.
  bool ok() const { return status == PnpStatus::Success; }
};

namespace detail {

/// Keeps a parameter out of template deduction (so a `nullptr` row_scales deduces nothing).
template <class T>
struct non_deduced {
  using type = T;
};

/// The rotation R maximising tr(R^T H), H = sum a_i b_i^T, i.e. the best rigid fit R b_i ~ a_i
/// with det R = +1 (Kabsch with reflection correction). Horn's (1987) quaternion form:
/// sum a_i . R b_i = q^T N q with N the traceless symmetric 4x4 built from S = H^T, so q is the
/// eigenvector of N's largest eigenvalue. That eigenvalue is the largest root of
/// det(N - l I) = l^4 + c2 l^2 + c1 l + c0, c2 = -2 |S|_F^2, c1 = -8 det S, c0 = det N
/// (Theobald 2005), found by Newton from the upper bound sqrt(3) |S|_F where the quartic is
/// convex; q is the largest row of adj(N - l I). About 5x cheaper than a 3x3 SVD; falls back to
/// project_to_so3 (rotation/so3.hpp: Jacobi rotations on the same N) when the top eigenvalue is not
/// isolated.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> rotation_from_cross_covariance(const Eigen::Matrix<Scalar, 3, 3>& H) {
  using Mat3 = Eigen::Matrix<Scalar, 3, 3>;
  using Mat4 = Eigen::Matrix<Scalar, 4, 4>;
  using std::abs;
  using std::sqrt;
  const Scalar eps = std::numeric_limits<Scalar>::epsilon();
  const Scalar h = H.norm();
  if (!(h > Scalar(0))) return Mat3::Identity();
  Mat3 S;  // H^T / h (unit Frobenius norm) entrywise, as in project_to_so3 (g++ 12 -O1 warned otherwise)
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) S(r, c) = H(c, r) / h;
  const Mat4 N = horn_matrix(S);
  const Scalar c2 = Scalar(-2), c1 = Scalar(-8) * S.determinant(), c0 = N.determinant();
  Scalar l = sqrt(Scalar(3));
  for (int it = 0; it < 50; ++it) {
    const Scalar l2 = l * l;
    const Scalar f = (l2 + c2) * l2 + c1 * l + c0;
    const Scalar df = (Scalar(4) * l2 + Scalar(2) * c2) * l + c1;
    if (!(df > Scalar(0))) break;
    const Scalar step = f / df;
    l -= step;
    if (abs(step) <= Scalar(4) * eps * l) break;
  }
  // Null vector of A = N - l I: the rows of adj(A) are proportional to it; take the largest.
  Mat4 A = N - l * Mat4::Identity();
  Eigen::Matrix<Scalar, 4, 1> q = Eigen::Matrix<Scalar, 4, 1>::Zero();
  Scalar best = Scalar(0);
  for (int skip = 0; skip < 4; ++skip) {
    // Generalised cross product of the three other rows: q_k = (-1)^k det(rows, column k removed).
    int r[3], m = 0;
    for (int i = 0; i < 4; ++i)
      if (i != skip) r[m++] = i;
    Eigen::Matrix<Scalar, 4, 1> c;
    for (int k = 0; k < 4; ++k) {
      int cidx[3], n = 0;
      for (int j = 0; j < 4; ++j)
        if (j != k) cidx[n++] = j;
      const Scalar d = A(r[0], cidx[0]) * (A(r[1], cidx[1]) * A(r[2], cidx[2]) - A(r[1], cidx[2]) * A(r[2], cidx[1])) -
                       A(r[0], cidx[1]) * (A(r[1], cidx[0]) * A(r[2], cidx[2]) - A(r[1], cidx[2]) * A(r[2], cidx[0])) +
                       A(r[0], cidx[2]) * (A(r[1], cidx[0]) * A(r[2], cidx[1]) - A(r[1], cidx[1]) * A(r[2], cidx[0]));
      c(k) = (k % 2 == 0) ? d : -d;
    }
    const Scalar n2 = c.squaredNorm();
    if (n2 > best) {
      best = n2;
      q = c;
    }
  }
  // An isolated top eigenvalue leaves adj(A) of order gap^3; below that the top is (nearly)
  // degenerate and project_to_so3 decides.
  if (!(best > Scalar(1e6) * eps * eps)) return project_to_so3(H);
  q /= sqrt(best);
  return rotation_from_unit_quaternion(q(0), q(1), q(2), q(3));
}

/// Squared-distance equations on the betas for C control points: P = C(C-1)/2 pairs,
/// Q = C(C+1)/2 products beta_a beta_b (a <= b, row-major order 00, 01, .., 11, ..).
/// With d_p = sum_b beta_b delta_pb (delta_pb = v_b[j] - v_b[k] for pair p = (j, k)) and the
/// Gram matrices Gr_p(a, b) = delta_pa . delta_pb: |d_p|^2 = beta^T Gr_p beta, and the
/// residual's gradient is 2 Gr_p beta; nothing per iteration is 3-dimensional.
template <class Scalar, int C>
struct BetaSystem {
  static constexpr int P = C * (C - 1) / 2;
  static constexpr int Q = C * (C + 1) / 2;
  using VecC = Eigen::Matrix<Scalar, C, 1>;
  std::array<Eigen::Matrix<Scalar, C, C>, P> gram;
  Eigen::Matrix<Scalar, P, 1> rho;  // object-frame squared distances
  Eigen::Matrix<Scalar, P, Q> L;    // |d_p|^2 = L.row(p) * products (paper eq. 13)

  static int product_index(int a, int b) {  // a <= b
    return a * C - a * (a - 1) / 2 + (b - a);
  }

  void build_L() {
    for (int p = 0; p < P; ++p)
      for (int a = 0; a < C; ++a)
        for (int b = a; b < C; ++b)
          L(p, product_index(a, b)) = (a == b ? Scalar(1) : Scalar(2)) * gram[static_cast<std::size_t>(p)](a, b);
  }

  /// Least squares on the chosen product columns via the normal equations (the Gauss-Newton
  /// steps that follow restore full accuracy).
  template <int K>
  Eigen::Matrix<Scalar, K, 1> solve_columns(const std::array<int, K>& cols) const {
    Eigen::Matrix<Scalar, P, K> A;
    for (int k = 0; k < K; ++k) A.col(k) = L.col(cols[static_cast<std::size_t>(k)]);
    const Eigen::Matrix<Scalar, K, K> AtA = A.transpose() * A;
    const Eigen::Matrix<Scalar, K, 1> Atb = A.transpose() * rho;
    Eigen::Matrix<Scalar, K, 1> x;
    if (!solve_spd<Scalar, K>(AtA, Atb, x)) solve_symmetric_pivoted<Scalar, K>(AtA, Atb, x);  // semi-definite
    return x;
  }

  /// Gauss-Newton on r_p(beta) = beta^T Gr_p beta - rho_p (paper sec. 3.4), keeping the best
  /// iterate: a step that does not lower the residual ends the iteration, as does a step below
  /// `step_tolerance` relative to beta. An iterate within `merge_tolerance` (relative) of one of
  /// the `n_known` minima already found (or its negative, the same solution) is in that
  /// minimum's basin: beta becomes that minimum and the return value is true.
  bool gauss_newton(VecC& beta, int iterations, Scalar step_tolerance, const VecC* known, int n_known,
                    Scalar merge_tolerance) const {
    VecC best = beta;
    Scalar best_err = std::numeric_limits<Scalar>::infinity();
    for (int it = 0; it <= iterations; ++it) {
      for (int k = 0; k < n_known; ++k) {
        const Scalar tol2 = merge_tolerance * merge_tolerance * known[k].squaredNorm();
        if ((beta - known[k]).squaredNorm() <= tol2 || (beta + known[k]).squaredNorm() <= tol2) {
          beta = known[k];
          return true;
        }
      }
      Eigen::Matrix<Scalar, C, C> JtJ = Eigen::Matrix<Scalar, C, C>::Zero();
      VecC Jtr = VecC::Zero();
      Scalar err = Scalar(0);
      CONFORMAL_POSE_UNROLL for (int p = 0; p < P; ++p) {
        const VecC g = gram[static_cast<std::size_t>(p)] * beta;  // J row / 2
        const Scalar r = beta.dot(g) - rho(p);
        err += r * r;
        JtJ.noalias() += g * g.transpose();
        Jtr += r * g;
      }
      if (!(err < best_err)) {
        beta = best;
        return false;
      }
      best = beta;
      best_err = err;
      if (it == iterations) return false;
      // J = 2 G: (J^T J) s = J^T r  <=>  (G^T G) s = G^T r / 2
      VecC step;
      if (!solve_spd<Scalar, C>(JtJ, Jtr, step)) return false;
      step *= Scalar(0.5);
      beta -= step;
      if (step.squaredNorm() <= step_tolerance * step_tolerance * beta.squaredNorm()) return false;  // converged
    }
    return false;
  }
};

template <class Scalar>
Scalar signed_sqrt_abs(Scalar v, Scalar sign_of) {
  using std::abs;
  using std::sqrt;
  const Scalar r = sqrt(abs(v));
  return sign_of >= Scalar(0) ? r : -r;
}

/// EPnP with C control points on validated input (n >= 4, finite, row_scales >= 0).
/// axes: principal directions (columns, largest variance first), lambdas: their scatter.
template <class Scalar, int C>
EpnpResult<Scalar> epnp_with_control_points(const PinholeCamera<Scalar>& cam, const Eigen::Matrix<Scalar, 3, 1>* points,
                                            const Eigen::Matrix<Scalar, 2, 1>* pixels, std::size_t n, const Scalar* row_scales,
                                            const Eigen::Matrix<Scalar, 3, 1>& centroid,
                                            const Eigen::Matrix<Scalar, 3, 3>& scatter,
                                            const Eigen::Matrix<Scalar, 3, 3>& axes,
                                            const Eigen::Matrix<Scalar, 3, 1>& lambdas, std::size_t n_effective,
                                            const EpnpOptions<Scalar>& opt) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  using Mat3 = Eigen::Matrix<Scalar, 3, 3>;
  using VecC = Eigen::Matrix<Scalar, C, 1>;
  using MatC = Eigen::Matrix<Scalar, C, C>;
  using std::abs;
  using std::sqrt;
  constexpr int A = C - 1;  // number of axes
  const Scalar eps = std::numeric_limits<Scalar>::epsilon();

  EpnpResult<Scalar> res;
  res.planar = (C == 3);

  // Barycentric coordinates: a_k = (p - m) . e_k / s_k (k = 1..A), a_0 = 1 - sum.
  Eigen::Matrix<Scalar, A, 3> to_alpha;
  Eigen::Matrix<Scalar, 3, C> ctrl_obj;
  ctrl_obj.col(0) = centroid;
  for (int k = 0; k < A; ++k) {
    const Scalar s_k = sqrt(lambdas(k) / Scalar(n));
    to_alpha.row(k) = axes.col(k).transpose() / s_k;
    ctrl_obj.col(k + 1) = centroid + s_k * axes.col(k);
  }

  // One pass over the points: the weighted moments of a_i a_i^T with 1, u, v, uu, uv, vv
  // (upper triangles, plain arrays: Eigen's 4-vectors here stall on store forwarding).
  constexpr int NT = C * (C + 1) / 2;
  Scalar mG[NT] = {}, mU[NT] = {}, mV[NT] = {}, mUU[NT] = {}, mUV[NT] = {}, mVV[NT] = {};
  const Scalar ifx = Scalar(1) / cam.fx(), ify = Scalar(1) / cam.fy(), sk = cam.skew();
  Scalar ta[A][3];
  for (int k = 0; k < A; ++k)
    for (int c = 0; c < 3; ++c) ta[k][c] = to_alpha(k, c);
  for (std::size_t i = 0; i < n; ++i) {
    const Scalar w2 = row_scales ? row_scales[i] * row_scales[i] : Scalar(1);
    if (w2 == Scalar(0)) continue;
    const Scalar dx = points[i](0) - centroid(0), dy = points[i](1) - centroid(1), dz = points[i](2) - centroid(2);
    Scalar a[C];
    a[0] = Scalar(1);
    for (int k = 0; k < A; ++k) {
      a[k + 1] = ta[k][0] * dx + ta[k][1] * dy + ta[k][2] * dz;
      a[0] -= a[k + 1];
    }
    const Scalar v = (pixels[i](1) - cam.cy()) * ify;  // cam.unproject, inlined
    const Scalar u = (pixels[i](0) - cam.cx() - sk * v) * ifx;
    int e = 0;
    for (int r = 0; r < C; ++r) {
      const Scalar wr = w2 * a[r];
      for (int c = r; c < C; ++c, ++e) {
        const Scalar g = wr * a[c], gu = u * g, gv = v * g;
        mG[e] += g;
        mU[e] += gu;
        mV[e] += gv;
        mUU[e] += u * gu;
        mUV[e] += u * gv;
        mVV[e] += v * gv;
      }
    }
  }
  auto unpack = [](const Scalar* m) {
    MatC M;
    int e = 0;
    for (int r = 0; r < C; ++r)
      for (int c = r; c < C; ++c, ++e) M(r, c) = M(c, r) = m[e];
    return M;
  };
  const MatC G = unpack(mG), Hu = unpack(mU), Hv = unpack(mV);
  // G must be well conditioned: the weighted points have to span the control frame.
  const Scalar g_scale = G.trace() / Scalar(C);
  if (!(G.determinant() > Scalar(1e4) * eps * std::pow(g_scale, C))) {
    res.status = PnpStatus::DegenerateGeometry;
    res.message = "the weighted object points do not span the control-point frame";
    return res;
  }
  const MatC G_inv = G.inverse();
  const MatC Au = G_inv * Hu, Av = G_inv * Hv;

  // Reduced form: with e_u = X_i - u_i Z_i = a_i^T (Au - u_i) z (and e_v alike), the pixel
  // residuals are fx e_u + s e_v and fy e_v, so S = fx^2 Suu + fx s (Suv + Suv^T) + (s^2 + fy^2) Svv
  // with the Schur complements Suu = Quu - Hu G^-1 Hu, Suv = Quv - Hu G^-1 Hv, Svv = Qvv - Hv G^-1 Hv.
  // Rounding in the subtraction perturbs the eigenvectors by eps |Q| / (eigenvalue gap), small
  // for a 0.1 m object at 1 m (exact scenes come out to 1e-14); besides, the Gauss-Newton on the
  // distances works in the full z space, so the eigenvectors only seed it.
  const MatC Suu = unpack(mUU) - Hu * Au, Suv = unpack(mUV) - Hu * Av, Svv = unpack(mVV) - Hv * Av;
  const Scalar fx = cam.fx(), fy = cam.fy();
  const MatC S = fx * fx * Suu + fx * sk * (Suv + Suv.transpose()) + (sk * sk + fy * fy) * Svv;

  // Generalised eigenproblem S z = mu N z, N = I + Au^T Au + Av^T Av (|x|^2 for x(z)).
  const MatC Nrm = MatC::Identity() + Au.transpose() * Au + Av.transpose() * Av;
  MatC Lc, Linv;
  cholesky_lower<Scalar, C>(Nrm, Lc, Linv);  // Nrm >= I: positive unless not finite (then NaN, caught below)
  const MatC T = Linv * S * Linv.transpose();
  VecC mu;
  MatC Qv;
  symmetric_eigen_jacobi<Scalar, C>(MatC(Scalar(0.5) * (T + T.transpose())), mu, Qv);
  const MatC Z = Linv.transpose() * Qv;  // columns z_b, ascending mu

  // Basis vectors v_b as 3 x C blocks (camera coordinates of the control points).
  std::array<Eigen::Matrix<Scalar, 3, C>, C> V;
  for (int b = 0; b < C; ++b) {
    const VecC z = Z.col(b);
    V[static_cast<std::size_t>(b)].row(0) = (Au * z).transpose();
    V[static_cast<std::size_t>(b)].row(1) = (Av * z).transpose();
    V[static_cast<std::size_t>(b)].row(2) = z.transpose();
  }

  BetaSystem<Scalar, C> sys;
  {
    int p = 0;
    for (int j = 0; j < C; ++j)
      for (int k = j + 1; k < C; ++k, ++p) {
        sys.rho(p) = (ctrl_obj.col(j) - ctrl_obj.col(k)).squaredNorm();
        Eigen::Matrix<Scalar, 3, C> D;
        for (int b = 0; b < C; ++b) D.col(b) = V[static_cast<std::size_t>(b)].col(j) - V[static_cast<std::size_t>(b)].col(k);
        sys.gram[static_cast<std::size_t>(p)] = D.transpose() * D;
      }
  }
  sys.build_L();

  // B = sum_i a_i (p_i - m)^T: the rigid fit's cross-covariance is H = C_cam B (see below).
  // Row k >= 1 is e_k^T Scatter / s_k; row 0 is minus their sum because sum (p_i - m) = 0.
  Eigen::Matrix<Scalar, C, 3> Bc;
  Bc.row(0).setZero();
  for (int k = 0; k < A; ++k) {
    Bc.row(k + 1) = to_alpha.row(k) * scatter;
    Bc.row(0) -= Bc.row(k + 1);
  }

  // Candidates: linearised betas for N = 1..C (paper sec. 3.3), each refined by Gauss-Newton.
  std::array<VecC, C> candidates;
  for (auto& c : candidates) c.setZero();
  {  // N = 1: beta = sum |v^[j] - v^[k]| |c_j - c_k| / sum |v^[j] - v^[k]|^2
    Scalar num = Scalar(0), den = Scalar(0);
    for (int p = 0; p < sys.P; ++p) {
      const Scalar dn = sys.gram[static_cast<std::size_t>(p)](0, 0);
      num += sqrt(dn * sys.rho(p));
      den += dn;
    }
    candidates[0](0) = den > Scalar(0) ? num / den : Scalar(0);
  }
  {  // N = 2: beta_11, beta_12, beta_22
    const Eigen::Matrix<Scalar, 3, 1> b = sys.template solve_columns<3>({0, 1, C});
    candidates[1](0) = sqrt(abs(b(0)));
    candidates[1](1) = signed_sqrt_abs(b(2), b(1));
  }
  if constexpr (C == 4) {
    // N = 3: the six products of beta_1..3 from the six distances.
    const Eigen::Matrix<Scalar, 6, 1> b = sys.template solve_columns<6>({0, 1, 2, 4, 5, 7});
    candidates[2](0) = sqrt(abs(b(0)));
    candidates[2](1) = signed_sqrt_abs(b(3), b(1));
    candidates[2](2) = signed_sqrt_abs(b(5), b(2));
    // N = 4: the paper's linearisation on beta_11 .. beta_14.
    const Eigen::Matrix<Scalar, 4, 1> c = sys.template solve_columns<4>({0, 1, 2, 3});
    const Scalar b1 = sqrt(abs(c(0)));
    candidates[3] << b1, b1 > Scalar(0) ? c(1) / b1 : Scalar(0), b1 > Scalar(0) ? c(2) / b1 : Scalar(0),
        b1 > Scalar(0) ? c(3) / b1 : Scalar(0);
  } else {
    // N = 3 (planar): three distances only, so linearise on beta_11 .. beta_13.
    const Eigen::Matrix<Scalar, 3, 1> c = sys.template solve_columns<3>({0, 1, 2});
    const Scalar b1 = sqrt(abs(c(0)));
    candidates[2] << b1, b1 > Scalar(0) ? c(1) / b1 : Scalar(0), b1 > Scalar(0) ? c(2) / b1 : Scalar(0);
  }

  Scalar w2_sum = Scalar(0);
  for (std::size_t i = 0; i < n; ++i) w2_sum += row_scales ? row_scales[i] * row_scales[i] : Scalar(1);

  auto control_points_of = [&](const VecC& beta) {
    Eigen::Matrix<Scalar, 3, C> ctrl = Eigen::Matrix<Scalar, 3, C>::Zero();
    for (int b = 0; b < C; ++b) ctrl += beta(b) * V[static_cast<std::size_t>(b)];
    return ctrl;
  };
  // Orientation of the control frame relative to the object's, insensitive to the sign of x
  // (the depth sign is fixed afterwards, which negates the 3x3 determinant and the depth alike).
  const Scalar object_orientation = C == 4 ? axes.determinant() : Scalar(1);
  auto same_handedness = [&](const Eigen::Matrix<Scalar, 3, C>& ctrl) {
    if constexpr (C == 4) {
      Mat3 D;
      for (int k = 0; k < 3; ++k) D.col(k) = ctrl.col(k + 1) - ctrl.col(0);
      const Scalar depth_sign = ctrl(2, 0) < Scalar(0) ? Scalar(-1) : Scalar(1);
      return D.determinant() * depth_sign * object_orientation > Scalar(0);
    } else {
      (void)ctrl;
      return true;
    }
  };

  bool have_best = false;
  bool best_in_front = false;
  Scalar best_err = std::numeric_limits<Scalar>::infinity();
  auto consider = [&](const Pose<Scalar>& pose, int null_dim) {
    if (!all_finite(pose.R) || !all_finite(pose.t)) return;
    Scalar err = Scalar(0);
    bool in_front = true;
    for (std::size_t i = 0; i < n; ++i) {
      const Vec3 pc = pose.R * points[i] + pose.t;
      if (!(pc(2) > Scalar(0))) in_front = false;
      const Scalar w2 = row_scales ? row_scales[i] * row_scales[i] : Scalar(1);
      err += w2 * (cam(pc) - pixels[i]).squaredNorm();
    }
    if (!(err == err)) return;  // NaN
    if (!have_best || (in_front && !best_in_front) || (in_front == best_in_front && err < best_err)) {
      have_best = true;
      best_in_front = in_front;
      best_err = err;
      res.pose = pose;
      res.null_space_dimension = null_dim;
    }
  };
  std::array<Eigen::Matrix<Scalar, 3, C>, C> done;
  int n_done = 0;
  // Minima found so far; a later candidate whose iterate comes within 1e-3 (relative) of one is
  // in the same basin and would only converge to it again (distinct minima, e.g. the mirror
  // solutions below, lie 1e-1 apart). This halves the Gauss-Newton work at N >= 6.
  std::array<VecC, 2 * C> minima;
  int n_minima = 0;
  const Scalar merge = Scalar(1e-3);
  for (int N = 0; N < C; ++N) {
    VecC beta = candidates[static_cast<std::size_t>(N)];
    if (!all_finite(beta)) continue;
    if (sys.gauss_newton(beta, opt.gauss_newton_iterations, opt.gauss_newton_step_tolerance, minima.data(), n_minima, merge))
      continue;
    minima[static_cast<std::size_t>(n_minima++)] = beta;
    Eigen::Matrix<Scalar, 3, C> ctrl_cam = control_points_of(beta);
    if constexpr (C == 4) {
      // The six distances fix the control tetrahedron only up to reflection, and under weak
      // perspective the mirrored one (depth relief reversed, the Necker ambiguity) is a second
      // basin of the Gauss-Newton above; no rotation maps it onto the object, so its rigid fit
      // is poor (measured: 3% of N = 6 scenes at 1 px noise off by > 0.3 rad). Restart from the
      // control depths reflected about the centroid's depth, z' = 2 z_0 - z, which the reduced
      // basis represents exactly (beta' = Z^-1 z').
      if (!same_handedness(ctrl_cam)) {
        const VecC z = Z * beta;
        const VecC z_flip = VecC::Constant(Scalar(2) * z(0)) - z;
        VecC beta_flip = Qv.transpose() * (Lc.transpose() * z_flip);
        if (sys.gauss_newton(beta_flip, opt.gauss_newton_iterations, opt.gauss_newton_step_tolerance, minima.data(),
                             n_minima, merge))
          continue;  // its mirror was found (and scored) already
        minima[static_cast<std::size_t>(n_minima++)] = beta_flip;
        const Eigen::Matrix<Scalar, 3, C> ctrl_flip = control_points_of(beta_flip);
        if (all_finite(ctrl_flip) && same_handedness(ctrl_flip)) ctrl_cam = ctrl_flip;
      }
    }
    // x and -x satisfy every equation; the centroid (control point 0) must be in front.
    if (ctrl_cam(2, 0) < Scalar(0)) ctrl_cam = -ctrl_cam;
    // Candidates often converge to the same minimum (to within the Gauss-Newton tolerance):
    // fit and score each distinct one once.
    const Scalar same = Scalar(10) * opt.gauss_newton_step_tolerance;
    bool seen = false;
    for (int k = 0; k < n_done; ++k)
      seen = seen || (done[static_cast<std::size_t>(k)] - ctrl_cam).squaredNorm() <= same * same * ctrl_cam.squaredNorm();
    if (seen) continue;
    done[static_cast<std::size_t>(n_done++)] = ctrl_cam;
    // Rigid fit of p_i^c = ctrl_cam a_i to p_i: H = sum (p_i^c - m^c)(p_i - m)^T = ctrl_cam B,
    // m^c = ctrl_cam mean(a_i) = ctrl_cam e_0 since the mean of a_i is (1, 0, .., 0).
    const Mat3 H = ctrl_cam * Bc;
    Pose<Scalar> pose;
    pose.R = rotation_from_cross_covariance(H);
    pose.t = ctrl_cam.col(0) - pose.R * centroid;
    consider(pose, N + 1);
  }
  if (C == 4 && n_effective == 4) {
    // Four points, four control points: S = 0 exactly (8 equations, 8 eliminated unknowns), so
    // every z fits the image, the eigenvectors are an arbitrary basis and the six distances
    // alone fix the pose; at 0.1 m seen from 1 m Gauss-Newton on them crawls (measured: 98% of
    // exact scenes not converged in 5 steps). The P3P of the best-conditioned triple, checked
    // on all four points, is exact: its solutions join the candidates.
    std::array<std::size_t, 4> idx{};
    std::size_t m = 0;
    for (std::size_t i = 0; i < n && m < 4; ++i)
      if (!row_scales || row_scales[i] > Scalar(0)) idx[m++] = i;
    int drop = 0;
    Scalar best_area = Scalar(-1);
    for (int d = 0; d < 4; ++d) {
      const std::size_t i0 = idx[static_cast<std::size_t>((d + 1) % 4)], i1 = idx[static_cast<std::size_t>((d + 2) % 4)],
                        i2 = idx[static_cast<std::size_t>((d + 3) % 4)];
      const Scalar area = (points[i1] - points[i0]).cross(points[i2] - points[i0]).squaredNorm();
      if (area > best_area) {
        best_area = area;
        drop = d;
      }
    }
    std::array<Vec3, 3> rays, obj;
    for (int k = 0; k < 3; ++k) {
      const std::size_t i = idx[static_cast<std::size_t>((drop + 1 + k) % 4)];
      const Eigen::Matrix<Scalar, 2, 1> uv = cam.unproject(pixels[i]);
      rays[static_cast<std::size_t>(k)] = Vec3(uv(0), uv(1), Scalar(1));
      obj[static_cast<std::size_t>(k)] = points[i];
    }
    std::array<Pose<Scalar>, 4> p3p;
    const int n_p3p = solve_p3p(rays, obj, p3p);
    for (int k = 0; k < n_p3p; ++k) consider(p3p[static_cast<std::size_t>(k)], 0);
  }
  if (!have_best) {
    res.status = PnpStatus::DegenerateGeometry;
    res.message = "no finite EPnP candidate";
    return res;
  }
  res.reprojection_rms_px = sqrt(best_err / w2_sum);
  if (!std::isfinite(static_cast<double>(res.reprojection_rms_px))) {
    // Found by fuzz_core_pose: reprojection errors (or the row scales) so large that their weighted
    // sum of squares overflows. The pose cannot be judged, so it is no success.
    res.status = PnpStatus::NonFiniteInput;
    res.message = "EPnP reprojection error is not finite (pixel or weight magnitudes overflow)";
    return res;
  }
  res.status = best_in_front ? PnpStatus::Success : PnpStatus::PointBehindCamera;
  res.message = best_in_front ? "" : "an object point has non-positive depth under the EPnP pose";
  return res;
}

}  // namespace detail

namespace detail {

/// The object's half of EPnP: centroid, scatter and principal axes of the object points (any
/// orthonormal frame gives valid control points). They do not change from image to image, so
/// EpnpInitializer computes them once per object; epnp() computes them per call. Either way the
/// arithmetic is the same, and so are the results, to the bit.
template <class Scalar>
struct EpnpObjectFrame {
  Eigen::Matrix<Scalar, 3, 1> centroid = Eigen::Matrix<Scalar, 3, 1>::Zero();
  Eigen::Matrix<Scalar, 3, 3> scatter = Eigen::Matrix<Scalar, 3, 3>::Zero();
  /// Principal directions (columns), largest variance first.
  Eigen::Matrix<Scalar, 3, 3> axes = Eigen::Matrix<Scalar, 3, 3>::Identity();
  /// Their scatter, the smallest floored at 0.
  Eigen::Matrix<Scalar, 3, 1> lambdas = Eigen::Matrix<Scalar, 3, 1>::Zero();
  std::size_t n = 0;  ///< the number of points it was computed from
};

/// The frame of n finite points (all zero, so degenerate, for n = 0).
template <class Scalar>
EpnpObjectFrame<Scalar> epnp_object_frame(const Eigen::Matrix<Scalar, 3, 1>* points, std::size_t n) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  using Mat3 = Eigen::Matrix<Scalar, 3, 3>;
  EpnpObjectFrame<Scalar> f;
  f.n = n;
  if (n == 0) return f;
  f.centroid = Vec3::Zero();
  for (std::size_t i = 0; i < n; ++i) f.centroid += points[i];
  f.centroid /= Scalar(n);
  f.scatter = Mat3::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 d = points[i] - f.centroid;
    f.scatter.noalias() += d * d.transpose();
  }
  Vec3 lambdas;  // ascending
  Mat3 vecs;
  symmetric_eigen_jacobi<Scalar, 3>(f.scatter, lambdas, vecs);
  f.lambdas = Vec3(lambdas(2), lambdas(1), lambdas(0) > Scalar(0) ? lambdas(0) : Scalar(0));
  f.axes << vecs.col(2), vecs.col(1), vecs.col(0);
  return f;
}

/// The row scales' check of epnp() (each finite and >= 0, else invalid_argument naming it) and the
/// number of positive ones (n without row scales).
template <class Scalar>
std::size_t epnp_check_row_scales(const Scalar* row_scales, std::size_t n) {
  if (!row_scales) return n;
  std::size_t positive = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!(row_scales[i] >= Scalar(0)) || !std::isfinite(static_cast<double>(row_scales[i])))
      detail::throw_invalid("epnp: row_scales[" + std::to_string(i) + "] must be finite and >= 0", row_scales[i]);
    positive += row_scales[i] > Scalar(0) ? 1 : 0;
  }
  return positive;
}

/// The checks of epnp() on its arguments: misuse throws invalid_argument; too few points and
/// non-finite input are a status in `res` (false returned). `positive` counts the points with
/// positive weight.
template <class Scalar>
bool epnp_check_input(const Eigen::Matrix<Scalar, 3, 1>* points, const Eigen::Matrix<Scalar, 2, 1>* pixels,
                      std::size_t n, const Scalar* row_scales, const EpnpOptions<Scalar>& options, EpnpResult<Scalar>& res,
                      std::size_t& positive) {
  if (n > 0 && (points == nullptr || pixels == nullptr)) detail::throw_invalid("epnp: points / pixels must not be null");
  positive = epnp_check_row_scales(row_scales, n);
  if (!(options.planar_tolerance >= Scalar(0)) || !(options.degenerate_tolerance >= Scalar(0)) ||
      options.gauss_newton_iterations < 0)
    detail::throw_invalid("epnp: options must be non-negative");
  if (n < 4) {
    res.status = PnpStatus::TooFewPoints;
    res.message = "EPnP needs at least 4 correspondences";
    return false;
  }
  for (std::size_t i = 0; i < n; ++i) {
    if (!detail::all_finite(points[i]) || !detail::all_finite(pixels[i])) {
      res.status = PnpStatus::NonFiniteInput;
      res.message = "non-finite object point or pixel";
      return false;
    }
  }
  if (row_scales && positive < 4) {
    res.status = PnpStatus::TooFewPoints;
    res.message = "EPnP needs at least 4 correspondences with positive weight";
    return false;
  }
  return true;
}

/// EPnP on checked input (epnp_check_input) with the frame of `points` (epnp_object_frame of the
/// same n points: the caller's promise, n is checked).
template <class Scalar>
EpnpResult<Scalar> epnp_in_frame(const PinholeCamera<Scalar>& cam, const EpnpObjectFrame<Scalar>& frame,
                                 const Eigen::Matrix<Scalar, 3, 1>* points, const Eigen::Matrix<Scalar, 2, 1>* pixels,
                                 std::size_t n, const Scalar* row_scales, std::size_t positive,
                                 const EpnpOptions<Scalar>& options) {
  using std::sqrt;
  if (frame.n != n) detail::throw_invalid("epnp: the object frame was computed from a different number of points", frame.n);
  const auto& lam = frame.lambdas;
  const Scalar s1 = sqrt(lam(0)), s2 = sqrt(lam(1) > Scalar(0) ? lam(1) : Scalar(0)), s3 = sqrt(lam(2));
  if (!(s1 > Scalar(0)) || !(s2 > options.degenerate_tolerance * s1)) {
    EpnpResult<Scalar> res;
    res.status = PnpStatus::DegenerateGeometry;
    res.message = "object points are collinear or coincident";
    return res;
  }
  // Every weighted keypoint on one pixel: the object would have to be infinitely far, and no depth
  // follows. Unchecked, the solve went on with a rank-deficient system and returned whatever its
  // rounding gave, a success as often as a failure.
  const Eigen::Matrix<Scalar, 2, 1>* first = nullptr;
  bool spread = false;
  for (std::size_t i = 0; i < n && !spread; ++i) {
    if (row_scales && !(row_scales[i] > Scalar(0))) continue;
    if (!first) first = &pixels[i];
    else spread = pixels[i] != *first;
  }
  if (!spread) {
    EpnpResult<Scalar> res;
    res.status = PnpStatus::DegenerateGeometry;
    res.message = "all keypoints are on one pixel: no depth can be recovered";
    return res;
  }
  if (s3 < options.planar_tolerance * s1)
    return epnp_with_control_points<Scalar, 3>(cam, points, pixels, n, row_scales, frame.centroid, frame.scatter,
                                               frame.axes, lam, positive, options);
  return epnp_with_control_points<Scalar, 4>(cam, points, pixels, n, row_scales, frame.centroid, frame.scatter, frame.axes,
                                             lam, positive, options);
}

}  // namespace detail

/// EPnP on raw arrays: n correspondences points[i] <-> pixels[i], optional row_scales[i] >= 0 that
/// scale both equations of correspondence i (so s_i^2 is the weight of its squared residual).
/// Misuse (null arrays with n > 0, negative or non-finite row scales) throws invalid_argument;
/// too few points, non-finite input, degenerate geometry and points behind the camera are
/// reported in the result's status.
/// @tparam Scalar float or double (deduced from the camera and the points).
/// @param cam pinhole intrinsics (distorted cameras: undistort the pixels first).
/// @param points n object points in the object frame (length unit of the pose's t, e.g. m);
///   may be null only when n == 0.
/// @param pixels n image points, px; may be null only when n == 0.
/// @param n number of correspondences; fewer than 4 gives TooFewPoints.
/// @param row_scales null (all 1) or n finite scales >= 0; fewer than 4 positive gives TooFewPoints.
/// @param options tolerances; a negative planar or degenerate tolerance or iteration count throws
///   invalid_argument.
/// @return the pose and status (Success, TooFewPoints, NonFiniteInput, DegenerateGeometry or
///   PointBehindCamera) with a static failure message.
template <class Scalar>
EpnpResult<Scalar> epnp(const PinholeCamera<Scalar>& cam, const Eigen::Matrix<Scalar, 3, 1>* points,
                        const Eigen::Matrix<Scalar, 2, 1>* pixels, std::size_t n,
                        const typename detail::non_deduced<Scalar>::type* row_scales = nullptr,
                        const EpnpOptions<typename detail::non_deduced<Scalar>::type>& options = {}) {
  EpnpResult<Scalar> res;
  std::size_t positive = 0;
  if (!detail::epnp_check_input(points, pixels, n, row_scales, options, res, positive)) return res;
  return detail::epnp_in_frame(cam, detail::epnp_object_frame(points, n), points, pixels, n, row_scales, positive, options);
}

/// EPnP on vectors (sizes must match; `row_scales`, if given, has one entry per point).
/// @tparam Camera must be PinholeCamera<Scalar> (static_assert): EPnP is linear only through K.
/// @param cam pinhole intrinsics.
/// @param points object points in the object frame (length unit of the pose's t, e.g. m).
/// @param pixels image points, px, same size as `points` (else invalid_argument).
/// @param row_scales null (all 1) or one finite scale >= 0 per point (else invalid_argument).
/// @param options tolerances; a negative planar or degenerate tolerance or iteration count throws
///   invalid_argument.
/// @return as the array overload.
template <class Scalar, class Camera = PinholeCamera<Scalar>>
EpnpResult<Scalar> epnp(const PinholeCamera<Scalar>& cam, const std::vector<Eigen::Matrix<Scalar, 3, 1>>& points,
                        const std::vector<Eigen::Matrix<Scalar, 2, 1>>& pixels,
                        const std::vector<typename detail::non_deduced<Scalar>::type>* row_scales = nullptr,
                        const EpnpOptions<typename detail::non_deduced<Scalar>::type>& options = {}) {
  // EPnP's equations are linear in the camera frame only through K; other models first undistort.
  static_assert(std::is_same<Camera, PinholeCamera<Scalar>>::value,
                "epnp needs a pinhole camera: undistort the pixels first for other models");
  if (points.size() != pixels.size())
    detail::throw_invalid("epnp: points and pixels differ in size (" + std::to_string(points.size()) + " vs " +
                          std::to_string(pixels.size()) + ")");
  if (row_scales && row_scales->size() != points.size())
    detail::throw_invalid("epnp: row_scales size differs from points size", row_scales->size());
  return epnp(cam, points.data(), pixels.data(), points.size(), row_scales ? row_scales->data() : nullptr, options);
}

/// The compiled mode's EPnP in double and float (core/common.hpp), defined in src/pnp.cpp and
/// src/pnp_float.cpp: the object frame and the solve, which epnp() and the EPnP initializers call
/// (the checks around them stay inline). `prefix` is `extern` or empty, as in
/// CONFORMAL_POSE_P3P_INSTANCES.
#define CONFORMAL_POSE_EPNP_INSTANCES(prefix) \
  CONFORMAL_POSE_EPNP_INSTANCE(prefix, double) CONFORMAL_POSE_EPNP_INSTANCE(prefix, float)
/// One scalar's EPnP instances (see CONFORMAL_POSE_EPNP_INSTANCES).
#define CONFORMAL_POSE_EPNP_INSTANCE(prefix, Scalar)                                                              \
  prefix template detail::EpnpObjectFrame<Scalar> detail::epnp_object_frame<Scalar>(const Eigen::Matrix<Scalar, 3, 1>*, \
                                                                                    std::size_t);                    \
  prefix template EpnpResult<Scalar> detail::epnp_in_frame<Scalar>(                                                \
      const PinholeCamera<Scalar>&, const detail::EpnpObjectFrame<Scalar>&, const Eigen::Matrix<Scalar, 3, 1>*,       \
      const Eigen::Matrix<Scalar, 2, 1>*, std::size_t, const Scalar*, std::size_t, const EpnpOptions<Scalar>&);
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_EPNP_INSTANCES(extern)
#endif

}  // namespace conformal_pose
