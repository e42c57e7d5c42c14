/// @file
/// A small symmetric positive definite solve in plain fixed loops, for the 4x4 to 6x6 systems of
/// EPnP (pnp/epnp.hpp) and the LM refiner (pnp/refine.hpp): at these sizes Eigen's LLT and its
/// solve are calls with loop overhead that cost more than the arithmetic. Internal (namespace
/// detail): no public API.
///
/// Read next: `pnp/refine.hpp` (the LM step that solves with it) and `core/common.hpp`
/// (CONFORMAL_POSE_UNROLL).
#pragma once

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

}  // namespace detail
}  // namespace conformal_pose
