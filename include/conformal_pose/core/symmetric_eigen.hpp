/// @file
/// The eigen-decomposition of a small symmetric matrix by cyclic Jacobi rotations, in plain fixed
/// loops: EPnP's reduced eigenproblem and object frame (pnp/epnp.hpp), the closest rotation
/// (rotation/so3.hpp, Horn's 4x4), and the eigenvalues of the IFT's exact condition number and of
/// the 3-D and 6-D ellipsoids. Eigen's SelfAdjointEigenSolver would do, but each instantiation of
/// it costs seconds of compile time in every file that reaches it, where these loops cost a
/// fraction of one. Internal (namespace detail): no public API.
///
/// Read next: `core/spd_solve.hpp` (the small solves beside it).
#pragma once

#include <cmath>
#include <limits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"

namespace conformal_pose {
namespace detail {

/// Cyclic Jacobi eigen-decomposition of a small symmetric matrix (Golub & Van Loan, Alg. 8.5.2,
/// with Rutishauser's update of the rotated entries). Eigenvalues ascending, eigenvectors in the
/// columns. Accurate small eigenvectors of the PSD matrices here, and faster than Eigen's
/// tridiagonal QR at D = 3, 4. Reads the lower triangle, as Eigen's solvers do.
template <class Scalar, int D>
void symmetric_eigen_jacobi(const Eigen::Matrix<Scalar, D, D>& A_in, Eigen::Matrix<Scalar, D, 1>& values,
                            Eigen::Matrix<Scalar, D, D>& vectors) {
  using std::abs;
  using std::sqrt;
  Scalar a[D][D];
  CONFORMAL_POSE_UNROLL for (int i = 0; i < D; ++i)
    CONFORMAL_POSE_UNROLL for (int j = 0; j < D; ++j) a[i][j] = i >= j ? A_in(i, j) : A_in(j, i);
  Scalar v[D][D];
  CONFORMAL_POSE_UNROLL for (int i = 0; i < D; ++i)
    CONFORMAL_POSE_UNROLL for (int j = 0; j < D; ++j) v[i][j] = i == j ? Scalar(1) : Scalar(0);
  const Scalar eps = std::numeric_limits<Scalar>::epsilon();
  for (int sweep = 0; sweep < 30; ++sweep) {
    bool rotated = false;
    CONFORMAL_POSE_UNROLL for (int p = 0; p < D - 1; ++p) {
      CONFORMAL_POSE_UNROLL for (int q = p + 1; q < D; ++q) {
        const Scalar apq = a[p][q];
        // Negligible against the diagonal (the relative criterion of Demmel & Veselic 1992).
        if (abs(apq) <= eps * sqrt(abs(a[p][p] * a[q][q])) || apq == Scalar(0)) {
          a[p][q] = a[q][p] = Scalar(0);
          continue;
        }
        rotated = true;
        // t = tan of the rotation angle = sign(th) / (|th| + sqrt(1 + th^2)), th = (a_qq - a_pp) / (2 a_pq),
        // multiplied through by |2 a_pq|: one division and one root fewer on the critical path.
        const Scalar diff = a[q][q] - a[p][p];
        const Scalar t = (diff >= Scalar(0) ? Scalar(2) : Scalar(-2)) * apq /
                         (abs(diff) + sqrt(diff * diff + Scalar(4) * apq * apq));
        const Scalar c = Scalar(1) / sqrt(Scalar(1) + t * t), s = t * c;
        a[p][p] -= t * apq;
        a[q][q] += t * apq;
        a[p][q] = a[q][p] = Scalar(0);
        CONFORMAL_POSE_UNROLL for (int r = 0; r < D; ++r) {
          if (r == p || r == q) continue;
          const Scalar arp = a[r][p], arq = a[r][q];
          a[r][p] = a[p][r] = c * arp - s * arq;
          a[r][q] = a[q][r] = s * arp + c * arq;
        }
        CONFORMAL_POSE_UNROLL for (int r = 0; r < D; ++r) {
          const Scalar vrp = v[r][p], vrq = v[r][q];
          v[r][p] = c * vrp - s * vrq;
          v[r][q] = s * vrp + c * vrq;
        }
      }
    }
    if (!rotated) break;
  }
  int order[D];
  CONFORMAL_POSE_UNROLL for (int i = 0; i < D; ++i) order[i] = i;
  CONFORMAL_POSE_UNROLL for (int i = 1; i < D; ++i)  // insertion sort of the indices, ascending eigenvalue
    for (int j = i; j > 0 && a[order[j]][order[j]] < a[order[j - 1]][order[j - 1]]; --j) std::swap(order[j], order[j - 1]);
  CONFORMAL_POSE_UNROLL for (int k = 0; k < D; ++k) {
    values(k) = a[order[k]][order[k]];
    CONFORMAL_POSE_UNROLL for (int r = 0; r < D; ++r) vectors(r, k) = v[r][order[k]];
  }
}

}  // namespace detail
}  // namespace conformal_pose
