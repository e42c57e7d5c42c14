/// @file
/// The PnP objective O(y; x) = sum_n rho(r_n^T W_n r_n), r_n = pi(R z_n + t) - x_n (design.md 2.6,
/// the paper's supplementary "Single-shot PnP" eq. weighted Huber), written as per-correspondence
/// terms so that the IFT can differentiate one term at a time.
///
/// Objective-term contract (what ift/ and the generic refiner call):
/// \code
///   struct MyTerm {
///     // cost of one correspondence for pose (R, t) and keypoint x (pixels)
///     template <class T>
///     T operator()(const Eigen::Matrix<T,3,3>& R, const Eigen::Matrix<T,3,1>& t,
///                  const Eigen::Matrix<T,2,1>& x) const;
///   };
/// \endcode
/// R is handed in as (I + [d]x + 1/2 [d]x^2) R_hat with d the (autodiff) tangent increment: it is
/// orthogonal to second order, which is all the first and second derivatives at d = 0 need. A term
/// must therefore not rely on R being exactly orthogonal (no R^T as R^-1 tricks). Speed: multiply
/// by plain constants with times_constant(x, c) (core/scalar.hpp) and divide as 1.0 / x; under the
/// IFT's nested autodiff `x * T(c)` pays a full product rule for c (bench_ift measures both).
///
/// Loss contract: `template <class T> T operator()(const T& s) const` on the squared whitened norm
/// s >= 0, plus `double d1(double s)` and `double d2(double s)` (rho', rho'') for the fast path.
#pragma once

#include <cmath>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/camera/pinhole.hpp"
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

/// One correspondence: object point z (metres), weight W = Sigma^-1 (1/px^2, SPD), camera, loss.
template <class Camera = PinholeCamera<double>, class Loss = HuberLoss>
struct ReprojectionTerm {
  Eigen::Vector3d z = Eigen::Vector3d::Zero();
  Eigen::Matrix2d W = Eigen::Matrix2d::Identity();
  Camera camera{};
  Loss loss{};

  template <class T>
  T operator()(const Eigen::Matrix<T, 3, 3>& R, const Eigen::Matrix<T, 3, 1>& t, const Eigen::Matrix<T, 2, 1>& x) const {
    CONFORMAL_POSE_CHECK_CAMERA(Camera, T);
    // Constants enter through times_constant (core/scalar.hpp): plain scaling, not the full
    // product rule of x * T(c), which is what makes this term cheap under nested autodiff.
    Eigen::Matrix<T, 3, 1> p;
    for (int i = 0; i < 3; ++i)
      p(i) = times_constant(R(i, 0), z(0)) + times_constant(R(i, 1), z(1)) + times_constant(R(i, 2), z(2)) + t(i);
    const Eigen::Matrix<T, 2, 1> r = camera(p) - x;
    // r^T W r = r0 (W00 r0 + (W01 + W10) r1) + W11 r1^2: two full products instead of three.
    const T s = r(0) * (times_constant(r(0), W(0, 0)) + times_constant(r(1), W(0, 1) + W(1, 0))) +
                times_constant(r(1) * r(1), W(1, 1));
    return loss(s);
  }
};

/// Detector for the objective-term contract.
template <class Term, class T, class = void>
struct is_objective_term : std::false_type {};
template <class Term, class T>
struct is_objective_term<Term, T,
                         std::void_t<decltype(std::declval<const Term&>()(std::declval<const Eigen::Matrix<T, 3, 3>&>(),
                                                                            std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                                                                            std::declval<const Eigen::Matrix<T, 2, 1>&>()))>>
    : std::is_convertible<decltype(std::declval<const Term&>()(std::declval<const Eigen::Matrix<T, 3, 3>&>(),
                                                               std::declval<const Eigen::Matrix<T, 3, 1>&>(),
                                                               std::declval<const Eigen::Matrix<T, 2, 1>&>())),
                          T> {};

}  // namespace conformal_pose

#define CONFORMAL_POSE_CHECK_OBJECTIVE_TERM(Term, T)                                                   \
  static_assert(::conformal_pose::is_objective_term<Term, T>::value,                                   \
                "objective term is missing `template <class T> T operator()(const Eigen::Matrix<T,3,3>& R, " \
                "const Eigen::Matrix<T,3,1>& t, const Eigen::Matrix<T,2,1>& x) const` (see pnp/objective.hpp)")
