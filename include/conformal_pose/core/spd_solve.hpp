/// @file
/// Small symmetric solves in plain fixed loops: solve_spd for the positive definite 4x4 to 6x6
/// systems of EPnP (pnp/epnp.hpp) and the LM refiner (pnp/refine.hpp), where Eigen's LLT and its
/// solve are calls with loop overhead that cost more than the arithmetic; cholesky_lower for a
/// factor and its inverse, and solve_symmetric_pivoted for semi-definite systems, in place of
/// Eigen's LLT and LDLT, whose instantiations cost seconds of compile time in every file that
/// reached them. Internal (namespace detail): no public API.
///
/// Read next: `pnp/refine.hpp` (the LM step that solves with it) and `core/common.hpp`
/// (CONFORMAL_POSE_UNROLL).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {
namespace detail {

/// LDL^T solve of a small SPD system without pivoting or square roots (latency, not flops,
/// is the cost at D = 4); false if a pivot is not positive, then x is untouched.
template <class Scalar, int D>
bool solve_spd(const Eigen::Matrix<Scalar, D, D>& A, const Eigen::Matrix<Scalar, D, 1>& b, Eigen::Matrix<Scalar, D, 1>& x) {
  Scalar L[D][D], dg[D], d_inv[D];
  CONFORMAL_POSE_UNROLL for (int j = 0; j < D; ++j) {
    Scalar LD[D];  // L(j, k) D(k)
    Scalar d = A(j, j);
    CONFORMAL_POSE_UNROLL for (int k = 0; k < j; ++k) {
      LD[k] = L[j][k] * dg[k];
      d -= LD[k] * L[j][k];
    }
    if (!(d > Scalar(0))) return false;
    dg[j] = d;
    d_inv[j] = Scalar(1) / d;
    CONFORMAL_POSE_UNROLL for (int i = j + 1; i < D; ++i) {
      Scalar e = A(i, j);
      CONFORMAL_POSE_UNROLL for (int k = 0; k < j; ++k) e -= L[i][k] * LD[k];
      L[i][j] = e * d_inv[j];
    }
  }
  Scalar y[D];
  CONFORMAL_POSE_UNROLL for (int i = 0; i < D; ++i) {
    Scalar e = b(i);
    CONFORMAL_POSE_UNROLL for (int k = 0; k < i; ++k) e -= L[i][k] * y[k];
    y[i] = e;
  }
  CONFORMAL_POSE_UNROLL for (int i = D - 1; i >= 0; --i) {
    Scalar e = y[i] * d_inv[i];
    CONFORMAL_POSE_UNROLL for (int k = i + 1; k < D; ++k) e -= L[k][i] * x(k);
    x(i) = e;
  }
  return true;
}

/// Cholesky factor A = L L^T of a small symmetric positive definite A, and L^-1, in plain loops
/// (the lower triangle of A is read). A pivot that is not positive (A not positive definite, or
/// not finite) gives NaN entries from there on.
/// @return true when every pivot was positive.
template <class Scalar, int D>
bool cholesky_lower(const Eigen::Matrix<Scalar, D, D>& A, Eigen::Matrix<Scalar, D, D>& L, Eigen::Matrix<Scalar, D, D>& L_inv) {
  using std::sqrt;
  L.setZero();
  L_inv.setZero();
  bool positive = true;
  for (int j = 0; j < D; ++j) {
    Scalar d = A(j, j);
    for (int k = 0; k < j; ++k) d -= L(j, k) * L(j, k);
    positive = positive && d > Scalar(0);
    const Scalar l = d > Scalar(0) ? sqrt(d) : std::numeric_limits<Scalar>::quiet_NaN();
    L(j, j) = l;
    for (int i = j + 1; i < D; ++i) {
      Scalar e = A(i, j);
      for (int k = 0; k < j; ++k) e -= L(i, k) * L(j, k);
      L(i, j) = e / l;
    }
  }
  for (int j = 0; j < D; ++j) {  // L L_inv = I, column by column
    L_inv(j, j) = Scalar(1) / L(j, j);
    for (int i = j + 1; i < D; ++i) {
      Scalar e = Scalar(0);
      for (int k = j; k < i; ++k) e -= L(i, k) * L_inv(k, j);
      L_inv(i, j) = e / L(i, i);
    }
  }
  return positive;
}

/// A x = b for a small symmetric A that may be singular or indefinite: LDL^T with symmetric
/// pivoting (the largest remaining |diagonal| first), in plain loops. A pivot of magnitude at most
/// D eps max|A_ii| is taken as zero: its component of x is 0 and its column of L is dropped, so a
/// semi-definite A gives a finite x that solves the system on A's range (0 along the null
/// space); a non-finite A or b gives a NaN x. The fallback where solve_spd refuses, and the
/// ellipsoids' Mahalanobis distance; Eigen's LDLT would do the same job, but instantiating it cost
/// a third of a one-region file's compile time (bench/compile_cost).
template <class Scalar, int D>
void solve_symmetric_pivoted(const Eigen::Matrix<Scalar, D, D>& A, const Eigen::Matrix<Scalar, D, 1>& b,
                             Eigen::Matrix<Scalar, D, 1>& x) {
  using std::abs;
  if (!all_finite(A) || !all_finite(b)) {  // a NaN pivot would otherwise count as zero
    x.setConstant(std::numeric_limits<Scalar>::quiet_NaN());
    return;
  }
  Scalar a[D][D], dg[D];
  int perm[D];
  Scalar largest = Scalar(0);
  for (int i = 0; i < D; ++i) {
    perm[i] = i;
    largest = std::max(largest, abs(A(i, i)));
    for (int j = 0; j < D; ++j) a[i][j] = A(i, j);
  }
  const Scalar tiny = Scalar(D) * std::numeric_limits<Scalar>::epsilon() * largest;
  for (int k = 0; k < D; ++k) {
    int p = k;
    for (int i = k + 1; i < D; ++i)
      if (abs(a[i][i]) > abs(a[p][p])) p = i;
    if (p != k) {  // swap row and column k with p
      for (int j = 0; j < D; ++j) std::swap(a[k][j], a[p][j]);
      for (int i = 0; i < D; ++i) std::swap(a[i][k], a[i][p]);
      std::swap(perm[k], perm[p]);
    }
    const Scalar d = a[k][k];
    dg[k] = d;
    const bool pivot = abs(d) > tiny;
    for (int i = k + 1; i < D; ++i) a[i][k] = pivot ? a[i][k] / d : Scalar(0);  // L(i, k)
    for (int i = k + 1; i < D; ++i)
      for (int j = k + 1; j <= i; ++j) a[i][j] = a[j][i] = a[i][j] - a[i][k] * d * a[j][k];
  }
  Scalar y[D];
  for (int i = 0; i < D; ++i) {
    Scalar e = b(perm[i]);
    for (int k = 0; k < i; ++k) e -= a[i][k] * y[k];
    y[i] = e;
  }
  for (int i = 0; i < D; ++i) y[i] = abs(dg[i]) > tiny ? y[i] / dg[i] : Scalar(0);
  for (int i = D - 1; i >= 0; --i) {
    Scalar e = y[i];
    for (int k = i + 1; k < D; ++k) e -= a[k][i] * y[k];
    y[i] = e;
  }
  for (int i = 0; i < D; ++i) x(perm[i]) = y[i];
}

}  // namespace detail
}  // namespace conformal_pose
