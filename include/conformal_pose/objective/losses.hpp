/// @file
/// Robust losses rho(s) on the squared whitened residual s = r^T W r >= 0 (design.md 2.6).
///
/// Loss contract (what the objectives call):
/// \code
///   struct MyLoss {
///     template <class T> T operator()(const T& s) const;  // rho(s), any scalar (autodiff passes through)
///     double d1(double s) const;                          // rho'(s)
///     double d2(double s) const;                          // rho''(s)
///   };
/// \endcode
/// d1 and d2 feed the closed-form pinhole kernel (objective/pinhole_objective.hpp);
/// check_loss (testing/numeric_diff.hpp) compares them with central differences of rho.
#pragma once

#include <cmath>
#include <type_traits>
#include <utility>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/scalar.hpp"

namespace conformal_pose {

/// rho(s) = s / 2: the classical weighted least squares (scaled to match Huber's quadratic zone).
struct QuadraticLoss {
  template <class T>
  T operator()(const T& s) const {
    return times_constant(s, 0.5);
  }
  double d1(double) const { return 0.5; }
  double d2(double) const { return 0.0; }
};

/// Huber on the whitened norm e = sqrt(s): rho = e^2/2 for e <= delta, delta (e - delta/2) beyond
/// (paper supplementary eq. huber). C^1 in s; rho'' jumps at e = delta.
struct HuberLoss {
  double delta = 1.345;
  HuberLoss() = default;
  explicit HuberLoss(double d) : delta(d) {
    if (!(d > 0.0) || !std::isfinite(d)) detail::throw_invalid("huber delta must be positive and finite", d);
  }
  template <class T>
  T operator()(const T& s) const {
    using std::sqrt;
    if (s <= T(delta * delta)) return times_constant(s, 0.5);
    return times_constant(sqrt(s) - T(delta / 2), delta);
  }
  double d1(double s) const { return s <= delta * delta ? 0.5 : delta / (2.0 * std::sqrt(s)); }
  double d2(double s) const { return s <= delta * delta ? 0.0 : -delta / (4.0 * s * std::sqrt(s)); }
};

/// Cauchy: rho = c^2/2 log(1 + s/c^2). Smooth everywhere; a user-style loss for the examples.
struct CauchyLoss {
  double c = 2.0;
  CauchyLoss() = default;
  explicit CauchyLoss(double cc) : c(cc) {
    if (!(cc > 0.0) || !std::isfinite(cc)) detail::throw_invalid("cauchy scale must be positive and finite", cc);
  }
  template <class T>
  T operator()(const T& s) const {
    using std::log;
    return times_constant(log(T(1) + times_constant(s, 1.0 / (c * c))), c * c / 2);
  }
  double d1(double s) const { return 0.5 / (1.0 + s / (c * c)); }
  double d2(double s) const {
    const double a = 1.0 + s / (c * c);
    return -0.5 / (c * c * a * a);
  }
};

/// Detector for the loss contract.
template <class Loss, class = void>
struct is_loss : std::false_type {};
template <class Loss>
struct is_loss<Loss, std::void_t<decltype(std::declval<const Loss&>()(1.0)), decltype(std::declval<const Loss&>().d1(1.0)),
                                 decltype(std::declval<const Loss&>().d2(1.0))>>
    : std::is_convertible<decltype(std::declval<const Loss&>().d1(1.0)), double> {};

}  // namespace conformal_pose

#define CONFORMAL_POSE_CHECK_LOSS(Loss)                                                                  \
  static_assert(::conformal_pose::is_loss<Loss>::value,                                                  \
                "loss is missing `template <class T> T operator()(const T& s) const`, `double d1(double) " \
                "const` or `double d2(double) const` (see objective/losses.hpp)")
