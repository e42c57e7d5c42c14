/// @file
/// Nested autodiff at the tangent chart's origin: the scalar types and the closed-form
/// second-order jet of the rotation, shared by the term adapter (objective/term_objective.hpp) and
/// the whole-objective IFT (ift/ift_dynamic.hpp). Internal (namespace detail): no public API.
///
/// Read next: `conformal_pose/objective/term_objective.hpp` (the term adapter that seeds these jets),
/// `conformal_pose/rotation/tangent_chart.hpp` (the chart the jet is taken in).
#pragma once

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {
namespace detail {

/// One term: inner derivatives over the 6 chart variables and the term's 2 keypoint coordinates,
/// outer over the 6 chart variables.
using JetInner = Eigen::AutoDiffScalar<Eigen::Matrix<double, 8, 1>>;
using JetOuter = Eigen::AutoDiffScalar<Eigen::Matrix<JetInner, 6, 1>>;

/// The second-order jet of R(delta) = (I + [delta]x + 1/2 [delta]x^2) R_hat at delta = 0, as a
/// nested autodiff matrix (outer: 6 chart variables, delta first; inner: `inner_size` variables,
/// delta first), written in closed form instead of evaluated through tangent_rotation_polynomial
/// (rotation/tangent_chart.hpp):
///   R = R_hat,  dR/ddelta_a = [e_a]x R_hat,
///   d2R/ddelta_a ddelta_b = (1/2 (e_a e_b^T + e_b e_a^T) - [a == b] I) R_hat   ([d]x^2 = d d^T - |d|^2 I).
/// Identical numbers (test_ift compares them with the evaluated polynomial); it saves the 45
/// nested products of chart_rotation, about a third of a reprojection term's cost.
template <class Outer>
Eigen::Matrix<Outer, 3, 3> seed_chart_rotation(const Eigen::Matrix3d& R_hat, Eigen::Index inner_size) {
  using Inner = typename Outer::Scalar;
  using InnerDer = typename Inner::DerType;
  static_assert(Outer::DerType::RowsAtCompileTime == 6, "outer derivatives are the 6 chart variables");
  Eigen::Matrix3d dR[3];
  for (int a = 0; a < 3; ++a) dR[a] = hat(Eigen::Vector3d(Eigen::Vector3d::Unit(a))) * R_hat;
  Eigen::Matrix<Outer, 3, 3> R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      Outer& o = R(i, j);
      o.value().value() = R_hat(i, j);
      o.value().derivatives() = InnerDer::Zero(inner_size);
      for (int a = 0; a < 3; ++a) o.value().derivatives()(a) = dR[a](i, j);
      for (int a = 0; a < 6; ++a) {
        Inner& d = o.derivatives()(a);
        d.derivatives() = InnerDer::Zero(inner_size);
        d.value() = a < 3 ? dR[a](i, j) : 0.0;
        if (a >= 3) continue;
        for (int b = 0; b < 3; ++b)
          d.derivatives()(b) = 0.5 * ((i == a ? R_hat(b, j) : 0.0) + (i == b ? R_hat(a, j) : 0.0)) -
                               (a == b ? R_hat(i, j) : 0.0);
      }
    }
  return R;
}

}  // namespace detail
}  // namespace conformal_pose
