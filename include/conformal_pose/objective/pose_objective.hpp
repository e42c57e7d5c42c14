/// @file
/// The PoseObjective concept: anything that can linearize a PnP objective at a pose. The LM
/// refiner (pnp/refine.hpp), the IFT (ift/ift.hpp) and the estimator (pipeline/pose_estimator.hpp)
/// take any type that meets it; neither pnp/ nor ift/ knows how the numbers are made.
///
/// Contract:
/// \code
///   struct MyObjective {
///     std::size_t size() const;  // N correspondences (H_yx has 2N columns)
///     // Fill `out` at the tangent chart's origin around `pose` (objective/linearization.hpp):
///     // call out.prepare(size(), kind_used) first, finish with out.finish() or
///     // out.fail_behind_camera(n, depth); return out.ok().
///     bool linearize(const Pose<double>& pose, HessianKind kind, Linearization& out) const;
///     // optional: true when RobustGaussNewton / GaussNewton requests are honoured; without it
///     // every request is answered with the exact Hessian (out.kind says which was made).
///     static constexpr bool has_gauss_newton = true;
///     // optional, for the estimator: set keypoint n and its weight W = Sigma_n^-1.
///     void observe(std::size_t n, const Eigen::Vector2d& x, const Eigen::Matrix2d& W);
///   };
/// \endcode
/// Two implementations ship: PinholeObjective (objective/pinhole_objective.hpp: the built-in
/// pinhole reprojection term in closed form, every HessianKind) and TermObjective
/// (objective/term_objective.hpp: any per-correspondence term, by nested autodiff, exact only).
///
/// Read next: `conformal_pose/objective/linearization.hpp` (what linearize() must fill),
/// `conformal_pose/objective/pinhole_objective.hpp` (the built-in implementation).
#pragma once

#include <cmath>
#include <cstddef>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/objective/linearization.hpp"

namespace conformal_pose {

/// Detector for the PoseObjective contract: true iff `const O&` has `size()` and
/// `linearize(const Pose<double>&, HessianKind, Linearization&)` returning something convertible
/// to bool. The optional members are detected separately (has_gauss_newton_v,
/// is_observable_objective).
template <class O, class = void>
struct is_pose_objective : std::false_type {};
/// Specialisation picked when both calls are well-formed: checks linearize()'s return type.
template <class O>
struct is_pose_objective<O, std::void_t<decltype(std::declval<const O&>().size()),
                                        decltype(std::declval<const O&>().linearize(
                                            std::declval<const Pose<double>&>(), HessianKind::Exact,
                                            std::declval<Linearization&>()))>>
    : std::is_convertible<decltype(std::declval<const O&>().linearize(std::declval<const Pose<double>&>(),
                                                                      HessianKind::Exact,
                                                                      std::declval<Linearization&>())),
                          bool> {};

namespace detail {
template <class O, class = void>
struct gauss_newton_flag : std::false_type {};
template <class O>
struct gauss_newton_flag<O, std::void_t<decltype(O::has_gauss_newton)>> : std::integral_constant<bool, O::has_gauss_newton> {};
}  // namespace detail

/// Whether objective O makes the Gauss-Newton models itself (otherwise it always linearizes exactly).
template <class O>
inline constexpr bool has_gauss_newton_v = detail::gauss_newton_flag<O>::value;

/// W = S^-1 of a covariance or region shape S by the 2x2 adjugate: the weight every objective and
/// the IFT's backward take from S. Nothing is checked: S must be SPD.
/// @param S covariance or region shape (px^2), 2x2 SPD.
/// @return S^-1 (1/px^2).
inline Eigen::Matrix2d weight_of_covariance(const Eigen::Matrix2d& S) {
  const double det = S(0, 0) * S(1, 1) - S(0, 1) * S(1, 0);
  Eigen::Matrix2d W;
  W << S(1, 1), -S(0, 1), -S(1, 0), S(0, 0);
  W /= det;
  return W;
}

/// Weight of a prediction or region with covariance / shape S: W = S^-1, and EPnP's row scale
/// 1 / (equivalent std) = det(S)^(-1/4). Closed form (2x2 adjugate).
/// Nothing is checked: S must be SPD. Otherwise the outputs mean nothing: row_scale is NaN for
/// det < 0, W and row_scale are inf or NaN for det == 0, and a non-SPD S with det > 0 (such as -I)
/// gives finite values.
/// @param S covariance or region shape (px^2), 2x2 SPD.
/// @param W output: S^-1 (1/px^2).
/// @param row_scale output: det(S)^(-1/4) (1/px).
inline void weight_from_covariance(const Eigen::Matrix2d& S, Eigen::Matrix2d& W, double& row_scale) {
  W = weight_of_covariance(S);
  row_scale = 1.0 / std::sqrt(std::sqrt(S(0, 0) * S(1, 1) - S(0, 1) * S(1, 0)));
}

/// Whether objective O takes observations (keypoint and weight) through observe(n, x, W).
template <class O, class = void>
struct is_observable_objective : std::false_type {};
/// Specialisation picked when `O&` has observe(std::size_t, const Vector2d&, const Matrix2d&).
template <class O>
struct is_observable_objective<O, std::void_t<decltype(std::declval<O&>().observe(
                                      std::size_t(0), std::declval<const Eigen::Vector2d&>(),
                                      std::declval<const Eigen::Matrix2d&>()))>> : std::true_type {};

}  // namespace conformal_pose

/// Compile-time check that `O` meets the PoseObjective contract (is_pose_objective); expands to a
/// static_assert whose message names the required members.
#define CONFORMAL_POSE_CHECK_POSE_OBJECTIVE(O)                                                             \
  static_assert(::conformal_pose::is_pose_objective<O>::value,                                             \
                "pose objective is missing `std::size_t size() const` or `bool linearize(const "           \
                "Pose<double>&, HessianKind, Linearization&) const` (see objective/pose_objective.hpp)")
