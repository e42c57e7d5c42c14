/// @file
/// The IFT for a whole objective that does not split into per-keypoint terms: dynamic-size
/// autodiff over all 6 + 2N variables, O(N^2) per call and allocating, about two orders of
/// magnitude slower than the per-term paths (bench_ift). Same result layout and refusals as
/// ift/ift.hpp.
///
/// Read next: `ift/ift.hpp` (IftResult, IftOptions and the refusal rules shared with this path),
/// `objective/autodiff_jet.hpp` (the chart seeding of the rotation used here).
#pragma once

#include <cstddef>
#include <type_traits>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/objective/autodiff_jet.hpp"

namespace conformal_pose {

/// Whole-objective contract for objectives that do not split into per-keypoint terms:
/// \code
///   struct MyObjective {
///     template <class T>
///     T operator()(const Eigen::Matrix<T,3,3>& R, const Eigen::Matrix<T,3,1>& t,
///                  const Eigen::Matrix<T,Eigen::Dynamic,1>& x_all) const;  // x_all = (u1,v1,u2,v2,..)
///   };
/// \endcode
/// Differentiated with dynamic-size autodiff over all 6 + 2N variables: O(N^2) per call and
/// allocating; about two orders of magnitude slower than the per-term path.
template <class Objective, class T, class = void>
struct is_whole_objective : std::false_type {};
template <class Objective, class T>
struct is_whole_objective<
    Objective, T,
    std::void_t<decltype(std::declval<const Objective&>()(std::declval<const Eigen::Matrix<T, 3, 3>&>(),
                                                         std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                                                         std::declval<const Eigen::Matrix<T, Eigen::Dynamic, 1>&>()))>>
    : std::is_convertible<decltype(std::declval<const Objective&>()(
                              std::declval<const Eigen::Matrix<T, 3, 3>&>(), std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                              std::declval<const Eigen::Matrix<T, Eigen::Dynamic, 1>&>())),
                          T> {};

namespace detail {
using IftDynInner = Eigen::AutoDiffScalar<Eigen::VectorXd>;
using IftDynOuter = Eigen::AutoDiffScalar<Eigen::Matrix<IftDynInner, 6, 1>>;
}  // namespace detail

}  // namespace conformal_pose

/// static_assert that Objective fulfils the whole-objective contract for scalar T, naming the
/// required operator() if not.
#define CONFORMAL_POSE_CHECK_WHOLE_OBJECTIVE(Objective, T)                                              \
  static_assert(::conformal_pose::is_whole_objective<Objective, T>::value,                              \
                "whole objective is missing `template <class T> T operator()(const Eigen::Matrix<T,3,3>& R, " \
                "const Eigen::Matrix<T,3,1>& t, const Eigen::Matrix<T,Eigen::Dynamic,1>& x_all) const` "  \
                "(see ift/ift_dynamic.hpp)")

namespace conformal_pose {

/// Dynamic-size fallback for a whole objective (contract above). Same result layout and refusals.
/// @tparam Objective a whole objective (is_whole_objective for double and the nested autodiff
///   scalar; checked at compile time).
/// @param objective O(R, t, x_all), the objective the pose minimises.
/// @param keypoints N observed keypoints, px (x_all = (u1, v1, u2, v2, ...)); any non-finite one
///   gives NonFinite.
/// @param pose_hat the pose minimising `objective` at `keypoints`; non-finite gives NonFinite.
/// @param out result, overwritten; status Success, NotStationary, IllConditioned or NonFinite,
///   with out.message saying why.
/// @param options refusal thresholds, and whether to form J.
template <class Objective>
void ift_jacobian_dynamic(const Objective& objective, const std::vector<Eigen::Vector2d>& keypoints,
                          const Pose<double>& pose_hat, IftResult& out,
                          const IftOptions& options = {}) {
  CONFORMAL_POSE_CHECK_WHOLE_OBJECTIVE(Objective, double);
  CONFORMAL_POSE_CHECK_WHOLE_OBJECTIVE(Objective, detail::IftDynOuter);
  // Deferred: the nested autodiff types are built only in a file that calls this (core/common.hpp).
  using Outer = detail::Deferred<Objective, detail::IftDynOuter>;
  using Inner = detail::Deferred<Objective, detail::IftDynInner>;
  using VectorXd = detail::Deferred<Objective, Eigen::VectorXd>;
  const std::size_t n = keypoints.size();
  if (!detail::pose_and_keypoints_finite(pose_hat, keypoints.data(), n)) {
    detail::ift_refuse_non_finite_input(out, n, options);
    return;
  }
  detail::size_jacobian(out, n, options);
  if (out.H_yx.cols() != static_cast<Eigen::Index>(2 * n)) out.H_yx.resize(6, static_cast<Eigen::Index>(2 * n));
  out.H_yx.setZero();
  out.H_yy.setZero();
  const int nv = static_cast<int>(6 + 2 * n);
  Eigen::Matrix<Outer, 3, 1> t;
  for (int i = 0; i < 3; ++i) {
    t(i).value() = Inner(pose_hat.t(i), nv, 3 + i);
    for (int k = 0; k < 6; ++k) t(i).derivatives()(k) = Inner(k == 3 + i ? 1.0 : 0.0, VectorXd::Zero(nv));
  }
  Eigen::Matrix<Outer, Eigen::Dynamic, 1> x_all(static_cast<Eigen::Index>(2 * n));
  for (std::size_t j = 0; j < 2 * n; ++j) {
    Outer v;
    v.value() = Inner(keypoints[j / 2](static_cast<Eigen::Index>(j % 2)), nv, static_cast<int>(6 + j));
    for (int k = 0; k < 6; ++k) v.derivatives()(k) = Inner(0.0, VectorXd::Zero(nv));
    x_all(static_cast<Eigen::Index>(j)) = v;
  }
  const Eigen::Matrix<Outer, 3, 3> R = detail::seed_chart_rotation<Outer>(pose_hat.R, nv);
  const Outer o = objective(R, t, x_all);
  detail::Deferred<Objective, Vector6d> gradient;
  const VectorXd& g = o.value().derivatives();
  if (g.size() != nv) {
    // The objective ignored every variable (a constant): derivatives are all zero.
    gradient.setZero();
  } else {
    gradient = g.template head<6>();
  }
  for (int i = 0; i < 6; ++i) {
    const VectorXd& row = o.derivatives()(i).derivatives();
    if (row.size() != nv) continue;  // zero row
    out.H_yy.row(i) = row.template head<6>().transpose();
    out.H_yx.row(i) = row.tail(nv - 6).transpose();
  }
  const double scale = gradient.cwiseAbs().sum() + out.H_yx.cwiseAbs().sum();
  detail::ift_finish(out, gradient, scale, options);
}

/// Dynamic-size fallback returning a fresh result.
/// @param objective O(R, t, x_all), the objective the pose minimises.
/// @param keypoints N observed keypoints, px.
/// @param pose_hat the pose minimising `objective` at `keypoints`.
/// @param options refusal thresholds, and whether to form J.
/// @return the result; status Success, NotStationary, IllConditioned or NonFinite.
template <class Objective>
IftResult ift_jacobian_dynamic(const Objective& objective, const std::vector<Eigen::Vector2d>& keypoints,
                               const Pose<double>& pose_hat, const IftOptions& options = {}) {
  IftResult out;
  ift_jacobian_dynamic(objective, keypoints, pose_hat, out, options);
  return out;
}

}  // namespace conformal_pose
