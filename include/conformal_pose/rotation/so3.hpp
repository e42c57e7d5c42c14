/// @file
/// SO(3) essentials: hat, Exp, Log (radians), projection of a 3x3 matrix onto SO(3), geodesic angle.
/// Exp/Log switch to series below Constants::small_angle() so that they are smooth at 0 and
/// safe for autodiff scalars.
///
/// Read next: `rotation/tangent_chart.hpp` (the left chart R = Exp(delta) R_hat built on Exp/Log),
/// `rotation/parameterization.hpp` (the coordinates rotations are reported in).
#pragma once

#include <cmath>
#include <limits>

#include <Eigen/Core>
#include <Eigen/Geometry>  // cross products, determinants

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/symmetric_eigen.hpp"

namespace conformal_pose {

/// [w]x, so that hat(w) * v == w.cross(v).
/// @param w 3-vector (any unit).
/// @return the 3x3 skew-symmetric matrix [w]x.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> hat(const Eigen::Matrix<Scalar, 3, 1>& w) {
  Eigen::Matrix<Scalar, 3, 3> m;
  m << Scalar(0), -w(2), w(1), w(2), Scalar(0), -w(0), -w(1), w(0), Scalar(0);
  return m;
}

/// Rodrigues: Exp(w) = I + sin(th)/th [w]x + (1 - cos th)/th^2 [w]x^2, th = |w| (radians).
/// @param w rotation vector, radians (any norm; |w| > pi wraps around).
/// @return the 3x3 rotation matrix Exp(w).
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> so3_exp(const Eigen::Matrix<Scalar, 3, 1>& w) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  const Scalar th2 = w.squaredNorm();
  const Eigen::Matrix<Scalar, 3, 3> W = hat(w);
  Scalar a, b;
  if (th2 < Constants<Scalar>::small_angle() * Constants<Scalar>::small_angle()) {
    a = Scalar(1) - th2 / Scalar(6);
    b = Scalar(0.5) - th2 / Scalar(24);
  } else {
    const Scalar th = sqrt(th2);
    a = sin(th) / th;
    b = (Scalar(1) - cos(th)) / th2;
  }
  return Eigen::Matrix<Scalar, 3, 3>::Identity() + a * W + b * (W * W);
}

/// Log(R) in radians, |w| in [0, pi]. Accurate near 0 and near pi.
/// @param R 3x3 rotation matrix (precondition, not checked; cos(theta) is clamped to [-1, 1]).
/// @return rotation vector w, radians, with Exp(w) = R. Just short of pi the sign follows the
///   residual skew part; at exactly pi (no skew part) it is the sign of the symmetric part's
///   largest column.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 1> so3_log(const Eigen::Matrix<Scalar, 3, 3>& R) {
  using std::acos;
  using std::atan2;
  using std::sqrt;
  const Eigen::Matrix<Scalar, 3, 1> v(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const Scalar s = Scalar(0.5) * sqrt(v.squaredNorm());  // sin(theta)
  Scalar c = Scalar(0.5) * (R.trace() - Scalar(1));      // cos(theta)
  if (c > Scalar(1)) c = Scalar(1);
  if (c < Scalar(-1)) c = Scalar(-1);
  const Scalar theta = atan2(s, c);
  if (s < Constants<Scalar>::small_angle()) {
        // theta^2 ~ 2 (1 - c): keeps the series differentiable at the identity (no sqrt(0) in its derivative)
    if (c > Scalar(0)) return Scalar(0.5) * (Scalar(1) + (Scalar(1) - c) / Scalar(3)) * v;
    // theta ~ pi: axis from the symmetric part, R + I = 2 a a^T (1 - cos) / ... use the largest column.
    const Eigen::Matrix<Scalar, 3, 3> B = Scalar(0.5) * (R + R.transpose()) - c * Eigen::Matrix<Scalar, 3, 3>::Identity();
    Eigen::Index k = 0;
    B.diagonal().maxCoeff(&k);
    Eigen::Matrix<Scalar, 3, 1> axis = B.col(k) / sqrt(B(k, k));
    axis.normalize();
    // sign: keep consistent with the (tiny) skew part when it is informative
    if (axis.dot(v) < Scalar(0)) axis = -axis;
    return theta * axis;
  }
  return (theta / (Scalar(2) * s)) * v;
}

/// Geodesic angle between two rotations, radians in [0, pi].
/// @param Ra first rotation (3x3).
/// @param Rb second rotation (3x3).
/// @return |Log(Ra Rb^T)|, radians in [0, pi].
template <class Scalar>
Scalar rotation_angle(const Eigen::Matrix<Scalar, 3, 3>& Ra, const Eigen::Matrix<Scalar, 3, 3>& Rb) {
  return so3_log(Eigen::Matrix<Scalar, 3, 3>(Ra * Rb.transpose())).norm();
}

namespace detail {
/// Horn's (1987) symmetric 4x4 N(S) of S = H^T: for unit quaternions q, q^T N q = tr(R(q)^T H), so
/// the rotation maximising tr(R^T H) is R(q) for an eigenvector q of N's largest eigenvalue. N is
/// traceless, and |N|_F = 2 |S|_F.
template <class Scalar>
Eigen::Matrix<Scalar, 4, 4> horn_matrix(const Eigen::Matrix<Scalar, 3, 3>& S) {
  const Scalar sxx = S(0, 0), sxy = S(0, 1), sxz = S(0, 2), syx = S(1, 0), syy = S(1, 1), syz = S(1, 2), szx = S(2, 0),
               szy = S(2, 1), szz = S(2, 2);
  Eigen::Matrix<Scalar, 4, 4> N;
  N << sxx + syy + szz, syz - szy, szx - sxz, sxy - syx,  //
      syz - szy, sxx - syy - szz, sxy + syx, szx + sxz,   //
      szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy,  //
      sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz;
  return N;
}
/// The rotation of the unit quaternion (w, x, y, z).
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> rotation_from_unit_quaternion(Scalar w, Scalar x, Scalar y, Scalar z) {
  Eigen::Matrix<Scalar, 3, 3> R;
  R << w * w + x * x - y * y - z * z, Scalar(2) * (x * y - w * z), Scalar(2) * (x * z + w * y),  //
      Scalar(2) * (x * y + w * z), w * w - x * x + y * y - z * z, Scalar(2) * (y * z - w * x),   //
      Scalar(2) * (x * z - w * y), Scalar(2) * (y * z + w * x), w * w - x * x - y * y + z * z;
  return R;
}
}  // namespace detail

/// Closest rotation in Frobenius norm, argmax tr(R^T M) over proper rotations (the SVD answer
/// U diag(1, 1, det(U V^T)) V^T), from the top eigenvector of Horn's 4x4 (detail::horn_matrix),
/// found by Jacobi rotations: no reflection to correct, and no SVD to instantiate. Used for
/// averaging rotations and for EPnP's degenerate rigid fits. Where the closest rotation is not
/// unique (M of rank <= 1, or its two smallest singular values equal with det M < 0), one of
/// them is returned.
/// @param M any 3x3 matrix (e.g. a sum of rotations).
/// @return the closest proper rotation; the identity for M = 0, NaN entries for a non-finite M.
template <class Scalar>
Eigen::Matrix<Scalar, 3, 3> project_to_so3(const Eigen::Matrix<Scalar, 3, 3>& M) {
  using Mat3 = Eigen::Matrix<Scalar, 3, 3>;
  const Scalar h = M.norm();
  if (!std::isfinite(static_cast<double>(h))) return Mat3::Constant(std::numeric_limits<Scalar>::quiet_NaN());
  if (!(h > Scalar(0))) return Mat3::Identity();
  Mat3 S;  // M^T / h entrywise: as an Eigen expression, g++ 12 -O1 saw its aliasing check read it uninitialized
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) S(r, c) = M(c, r) / h;
  Eigen::Matrix<Scalar, 4, 1> values;
  Eigen::Matrix<Scalar, 4, 4> vectors;
  detail::symmetric_eigen_jacobi<Scalar, 4>(detail::horn_matrix(S), values, vectors);
  const Eigen::Matrix<Scalar, 4, 1> q = vectors.col(3).normalized();  // largest eigenvalue last
  return detail::rotation_from_unit_quaternion(q(0), q(1), q(2), q(3));
}

/// max |R^T R - I| (entrywise): how far a matrix is from orthonormal.
/// @param R 3x3 matrix.
/// @return max entry of |R^T R - I| (0 for an exact rotation or reflection).
template <class Scalar>
Scalar orthonormality_error(const Eigen::Matrix<Scalar, 3, 3>& R) {
  return (R.transpose() * R - Eigen::Matrix<Scalar, 3, 3>::Identity()).cwiseAbs().maxCoeff();
}

/// A rotation to within `tolerance`: finite, orthonormal to max |R^T R - I| <= tolerance, det > 0.
/// The one test every entry point that takes a pose applies (refiner, estimator, CLI).
/// @param R 3x3 matrix to test.
/// @param tolerance bound on max |R^T R - I| (dimensionless), default 1e-6.
/// @return true when R is finite, orthonormal within `tolerance`, and det(R) > 0.
template <class Scalar>
bool is_rotation(const Eigen::Matrix<Scalar, 3, 3>& R, Scalar tolerance = Scalar(1e-6)) {
  return all_finite(R) && orthonormality_error(R) <= tolerance && R.determinant() > Scalar(0);
}

}  // namespace conformal_pose
