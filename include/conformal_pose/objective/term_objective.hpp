/// @file
/// The autodiff adapter: any per-correspondence term (objective/reprojection_term.hpp contract)
/// becomes a PoseObjective, differentiated twice by nested fixed-size Eigen autodiff, one term at
/// a time, without allocating.
///
/// Per term, AutoDiffScalar<Matrix<AutoDiffScalar<Matrix<double,8,1>>,6,1>> (inner: 6 chart + 2
/// keypoint variables, outer: the 6 chart variables) yields value, gradient and the 6x8 block
/// [d2O_n/dy2 | d2O_n/dy dx_n] at the chart origin (docs/design.md 2.7). The rotation enters as its exact
/// second-order jet at delta = 0 (objective/autodiff_jet.hpp), so only the term itself runs in
/// nested arithmetic. Always the exact Hessian: there is no Gauss-Newton model of an opaque term.
///
/// Usage:
/// \code
///   std::vector<MyTerm> terms = ...;                  // one per correspondence
///   TermObjective<MyTerm> objective(terms);
///   objective.observe(n, x_n, W_n);                   // sets term n's `W` member if it has one
///   PoseEstimator<TermObjective<MyTerm>, UndistortedEpnpInitializer> estimator(objective, init);
/// \endcode
///
/// Read next: `conformal_pose/objective/reprojection_term.hpp` (the term contract and the built-in
/// term), `conformal_pose/pnp/refine.hpp` (the refiner that steps on it).
#pragma once

#include <cstddef>
#include <vector>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/objective/autodiff_jet.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"

namespace conformal_pose {

namespace detail {

/// Value, gradient (8: y then x_n) and the 6x8 rows [d2/dy2 | d2/dy dx_n] of one term at the
/// chart origin around (R_hat, t_hat).
template <class Term>
CONFORMAL_POSE_FLATTEN void term_second_derivatives(const Term& term, const Eigen::Matrix3d& R_hat, const Eigen::Vector3d& t_hat,
                             const Eigen::Vector2d& x, double& value, Eigen::Matrix<double, 8, 1>& grad,
                             Eigen::Matrix<double, 6, 8>& hess_rows) {
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, JetOuter);
  // Deferred: the nested autodiff types are built only in a file that calls this (core/common.hpp).
  using Outer = Deferred<Term, JetOuter>;
  using Inner = Deferred<Term, JetInner>;
  Eigen::Matrix<Outer, 3, 1> t;
  Eigen::Matrix<Outer, 2, 1> xv;
  for (int i = 0; i < 3; ++i) {
    t(i).value() = Inner(t_hat(i), 8, 3 + i);
    t(i).derivatives().setZero();
    t(i).derivatives()(3 + i) = Inner(1.0);
  }
  for (int j = 0; j < 2; ++j) {
    xv(j).value() = Inner(x(j), 8, 6 + j);
    xv(j).derivatives().setZero();
  }
  const Eigen::Matrix<Outer, 3, 3> R = seed_chart_rotation<Outer>(R_hat, 8);
  const Outer o = term(R, t, xv);
  value = o.value().value();
  grad = o.value().derivatives();
  for (int i = 0; i < 6; ++i) hess_rows.row(i) = o.derivatives()(i).derivatives().transpose();
}


/// All terms, exact Hessian; H_yx column pair n from the term's mixed block.
template <class Term>
bool linearize_terms_autodiff(const Term* terms, const Eigen::Vector2d* keypoints, std::size_t n, const Pose<double>& pose,
                              Deferred<Term, Linearization>& out) {
  out.prepare(n, HessianKind::Exact);
  double value = 0.0;
  Deferred<Term, Eigen::Matrix<double, 8, 1>> g;  // deferred to the call (core/common.hpp)
  Deferred<Term, Eigen::Matrix<double, 6, 8>> h;
  for (std::size_t i = 0; i < n; ++i) {
    term_second_derivatives(terms[i], pose.R, pose.t, keypoints[i], value, g, h);
    out.cost += value;
    out.gradient += g.template head<6>();
    out.gradient_scale += g.template head<6>().cwiseAbs().sum() + h.template rightCols<2>().cwiseAbs().sum();
    out.H_yy += h.template leftCols<6>();
    if (out.with_H_yx) out.H_yx.template middleCols<2>(static_cast<Eigen::Index>(2 * i)) = h.template rightCols<2>();
  }
  out.H_yy = (0.5 * (out.H_yy + out.H_yy.transpose())).eval();
  return out.finish();
}

}  // namespace detail

/// Non-owning view of user terms and their keypoints (terms[n] pairs with keypoints[n]).
/// Cheap to copy; the pointed-to arrays must outlive it and hold at least n elements.
/// @tparam Term a type meeting the objective-term contract (objective/reprojection_term.hpp).
template <class Term>
struct TermObjectiveView {
  /// Compile-time check that Term meets the objective-term contract with T = double.
  CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, double);
  const Term* terms = nullptr;  ///< n terms, not owned
  const Eigen::Vector2d* keypoints = nullptr;  ///< n keypoints (px), not owned; keypoints[i] pairs with terms[i]
  std::size_t n = 0;  ///< number of correspondences N
  static constexpr bool has_gauss_newton = false;  ///< no Gauss-Newton model: every request gets the exact Hessian

  /// @return number of correspondences N.
  std::size_t size() const { return n; }
  /// Linearizes sum_n term_n at the chart origin around `pose` (objective/linearization.hpp).
  /// `kind` is ignored: always the exact Hessian (out.kind == Exact).
  /// @param pose the linearization point (object-to-camera).
  /// @param out filled in place; H_yx too when out.with_H_yx.
  /// @return out.ok(): false with out.status = NonFinite if any sum is not finite. Terms do no
  ///         depth check, so PointBehindCamera is never reported.
  bool linearize(const Pose<double>& pose, HessianKind /*kind*/, Linearization& out) const {
    return detail::linearize_terms_autodiff(terms, keypoints, n, pose, out);
  }
};

/// Owning adapter: the terms and the current keypoints.
/// A PoseObjective (objective/pose_objective.hpp) with the optional observe(); exact Hessian only.
/// @tparam Term a type meeting the objective-term contract (objective/reprojection_term.hpp).
template <class Term>
class TermObjective {
 public:
  static constexpr bool has_gauss_newton = false;  ///< no Gauss-Newton model: every request gets the exact Hessian

  /// Takes the terms; all keypoints start at (0, 0), set them with observe().
  /// @param terms one term per correspondence (moved in).
  explicit TermObjective(std::vector<Term> terms)
      : terms_(std::move(terms)), keypoints_(terms_.size(), Eigen::Vector2d::Zero()) {}
  /// Takes the terms and their keypoints.
  /// @param terms one term per correspondence (moved in).
  /// @param keypoints observed keypoints (px), keypoints[i] pairing with terms[i].
  /// @throws conformal_pose::invalid_argument if keypoints.size() != terms.size().
  TermObjective(std::vector<Term> terms, std::vector<Eigen::Vector2d> keypoints)
      : terms_(std::move(terms)), keypoints_(std::move(keypoints)) {
    if (keypoints_.size() != terms_.size())
      detail::throw_invalid("TermObjective: keypoints.size() differs from terms.size() " + detail::to_string(terms_.size()),
                            keypoints_.size());
  }

  /// @return number of correspondences N.
  std::size_t size() const { return terms_.size(); }
  /// Keypoint n; with a weight, the term must have a member `Eigen::Matrix2d W` to take it.
  /// @param n correspondence index; std::out_of_range if n >= size().
  /// @param x observed keypoint (px).
  void observe(std::size_t n, const Eigen::Vector2d& x) { keypoints_.at(n) = x; }
  /// Keypoint n and its weight; compiles only if Term has a member `Eigen::Matrix2d W`.
  /// @param n correspondence index; std::out_of_range if n >= size() (nothing is changed then).
  /// @param x observed keypoint (px).
  /// @param W weight Sigma_n^-1 (1/px^2, SPD; not checked), stored in terms()[n].W.
  void observe(std::size_t n, const Eigen::Vector2d& x, const Eigen::Matrix2d& W) {
    static_assert(has_weight_member<Term>::value,
                  "TermObjective::observe with a weight needs a member `Eigen::Matrix2d W` in the term, which the "
                  "estimator sets to the prediction's Sigma^-1; give the term one or call observe(n, x)");
    keypoints_.at(n) = x;
    terms_[n].W = W;
  }
  /// Linearizes at `pose`; same as view().linearize(pose, kind, out).
  /// @param pose the linearization point (object-to-camera).
  /// @param kind requested H_yy model; ignored (always Exact).
  /// @param out filled in place; H_yx too when out.with_H_yx.
  /// @return out.ok(): false with out.status = NonFinite if any sum is not finite.
  bool linearize(const Pose<double>& pose, HessianKind kind, Linearization& out) const { return view().linearize(pose, kind, out); }

  /// @return a non-owning view, valid until the terms or keypoints are resized or destroyed.
  TermObjectiveView<Term> view() const { return {terms_.data(), keypoints_.data(), terms_.size()}; }
  /// @return the terms, in correspondence order.
  const std::vector<Term>& terms() const { return terms_; }
  /// @return the terms, mutable (edit members in place; do not change the size, keypoints would no
  ///         longer pair up).
  std::vector<Term>& terms() { return terms_; }
  /// @return the current keypoints (px), in correspondence order.
  const std::vector<Eigen::Vector2d>& keypoints() const { return keypoints_; }

 private:
  std::vector<Term> terms_;
  std::vector<Eigen::Vector2d> keypoints_;
};

}  // namespace conformal_pose
