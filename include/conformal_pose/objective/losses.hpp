/// @file
/// Robust losses rho(s) on the squared whitened residual s = r^T W r >= 0 (docs/design.md 2.6).
///
/// Loss contract (what the objectives call):
/// \code
///   struct MyLoss {
///     template <class T> T operator()(const T& s) const;  // rho(s), any scalar (autodiff passes through)
///     double d1(double s) const;                          // rho'(s)
///     double d2(double s) const;                          // rho''(s)
///     // optional: rho, rho', rho'' of four s at once, equal lane by lane to the three above
///     void evaluate4(const Eigen::Array4d& s, Eigen::Array4d& rho, Eigen::Array4d& d1, Eigen::Array4d& d2) const;
///   };
/// \endcode
/// d1 and d2 feed the closed-form pinhole kernel (objective/pinhole_objective.hpp), which runs four
/// terms at a time and calls evaluate4 when the loss has it (branch-free selects instead of a
/// mispredicted branch per term: the built-in losses have it), the scalar functions lane by lane
/// otherwise. check_loss (testing/numeric_diff.hpp) compares d1 and d2 with central differences of
/// rho, and evaluate4 with the scalar functions bit for bit.
///
/// Read next: `conformal_pose/objective/reprojection_term.hpp` (where rho is applied),
/// `conformal_pose/pipeline/front_end.hpp` (how front ends pick a loss by name).
#pragma once

#include <cmath>
#include <tuple>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/scalar.hpp"

namespace conformal_pose {

namespace detail {
/// Four lanes of a built-in loss's evaluate4: Eigen::Array4d, spelled to depend on U so that the
/// three evaluate4 are built only in a file that runs the kernel (core/common.hpp: Deferred).
template <class U>
using LossLanes = Deferred<U, Eigen::Array4d>;
}  // namespace detail

/// rho(s) = s / 2: the classical weighted least squares (scaled to match Huber's quadratic zone).
struct QuadraticLoss {
  static constexpr const char* name = "quadratic";  ///< front-end name (see BuiltinLosses)
  static constexpr const char* parameter = nullptr;  ///< none (see BuiltinLosses)
  /// rho(s) = s / 2.
  /// @param s squared whitened residual r^T W r (>= 0).
  /// @return s / 2.
  template <class T>
  T operator()(const T& s) const {
    return times_constant(s, 0.5);
  }
  /// rho'(s), independent of s.
  /// @return 0.5.
  double d1(double) const { return 0.5; }
  /// rho''(s), independent of s.
  /// @return 0.
  double d2(double) const { return 0.0; }
  /// rho, rho' and rho'' of four s at once (same values as the scalar functions).
  /// @param s four squared whitened residuals (>= 0).
  /// @param rho output: s / 2.
  /// @param d1 output: 0.5 in every lane.
  /// @param d2 output: 0 in every lane.
  template <class U = void>
  CONFORMAL_POSE_ALWAYS_INLINE void evaluate4(const detail::LossLanes<U>& s, detail::LossLanes<U>& rho,
                                              detail::LossLanes<U>& d1, detail::LossLanes<U>& d2) const {
    rho = s * 0.5;
    d1.setConstant(0.5);
    d2.setZero();
  }
};

/// Huber on the whitened norm e = sqrt(s): rho = e^2/2 for e <= delta, delta (e - delta/2) beyond
/// (paper supplementary eq. huber). C^1 in s; rho'' jumps at e = delta.
struct HuberLoss {
  static constexpr const char* name = "huber";  ///< front-end name (see BuiltinLosses)
  static constexpr const char* parameter = "delta";  ///< front-end name of the threshold (`--huber-delta`, `huber_delta`)
  /// Threshold on the whitened norm e = sqrt(r^T W r) (whitened units, i.e. in standard
  /// deviations), > 0; the default 1.345 gives 95% efficiency under Gaussian noise.
  double delta = 1.345;
  /// delta = 1.345.
  HuberLoss() = default;
  /// @param d threshold delta (whitened units); must be > 0 and finite.
  /// @throws conformal_pose::invalid_argument otherwise.
  explicit HuberLoss(double d) : delta(d) {
    if (!(d > 0.0) || !std::isfinite(d)) detail::throw_invalid("huber delta must be positive and finite", d);
  }
  /// @return delta, the value the front ends show for `parameter`.
  double parameter_value() const { return delta; }
  /// rho(s): s / 2 for s <= delta^2, delta (sqrt(s) - delta / 2) beyond.
  /// @param s squared whitened residual r^T W r (>= 0).
  /// @return rho(s) (whitened, unitless).
  template <class T>
  T operator()(const T& s) const {
    using std::sqrt;
    if (s <= T(delta * delta)) return times_constant(s, 0.5);
    return times_constant(sqrt(s) - T(delta / 2), delta);
  }
  /// rho'(s).
  /// @param s squared whitened residual (>= 0).
  /// @return 0.5 for s <= delta^2, delta / (2 sqrt(s)) beyond.
  double d1(double s) const { return s <= delta * delta ? 0.5 : delta / (2.0 * std::sqrt(s)); }
  /// rho''(s) (discontinuous at s = delta^2).
  /// @param s squared whitened residual (>= 0).
  /// @return 0 for s <= delta^2, -delta / (4 s^(3/2)) beyond.
  double d2(double s) const { return s <= delta * delta ? 0.0 : -delta / (4.0 * s * std::sqrt(s)); }
  /// The three above on four s, one square root each and the same operations (so the same bits).
  /// @param s four squared whitened residuals (>= 0).
  /// @param rho output: rho(s) per lane.
  /// @param d1 output: rho'(s) per lane.
  /// @param d2 output: rho''(s) per lane.
  template <class U = void>
  CONFORMAL_POSE_ALWAYS_INLINE void evaluate4(const detail::LossLanes<U>& s, detail::LossLanes<U>& rho,
                                              detail::LossLanes<U>& d1, detail::LossLanes<U>& d2) const {
    const auto inner = s <= delta * delta;
    const detail::LossLanes<U> e = s.sqrt();
    rho = inner.select(s * 0.5, (e - delta / 2) * delta);
    d1 = inner.select(detail::LossLanes<U>::Constant(0.5), delta / (2.0 * e));
    d2 = inner.select(detail::LossLanes<U>::Zero(), -delta / (4.0 * s * e));
  }
};

/// Cauchy: rho = c^2/2 log(1 + s/c^2). Smooth everywhere; a user-style loss for the examples.
struct CauchyLoss {
  static constexpr const char* name = "cauchy";  ///< front-end name (see BuiltinLosses)
  static constexpr const char* parameter = "scale";  ///< front-end name of c (`--cauchy-scale`, `cauchy_scale`)
  /// Scale c on the whitened norm (whitened units), > 0: rho ~ s / 2 for s << c^2.
  double c = 2.0;
  /// c = 2.
  CauchyLoss() = default;
  /// @param cc scale c (whitened units); must be > 0 and finite.
  /// @throws conformal_pose::invalid_argument otherwise.
  explicit CauchyLoss(double cc) : c(cc) {
    if (!(cc > 0.0) || !std::isfinite(cc)) detail::throw_invalid("cauchy scale must be positive and finite", cc);
  }
  /// @return c, the value the front ends show for `parameter`.
  double parameter_value() const { return c; }
  /// rho(s) = c^2/2 log(1 + s/c^2).
  /// @param s squared whitened residual r^T W r (>= 0).
  /// @return rho(s) (whitened, unitless).
  template <class T>
  T operator()(const T& s) const {
    using std::log;
    return times_constant(log(T(1) + times_constant(s, 1.0 / (c * c))), c * c / 2);
  }
  /// rho'(s).
  /// @param s squared whitened residual (>= 0).
  /// @return 1 / (2 (1 + s/c^2)).
  double d1(double s) const { return 0.5 / (1.0 + s / (c * c)); }
  /// rho''(s) (< 0 everywhere).
  /// @param s squared whitened residual (>= 0).
  /// @return -1 / (2 c^2 (1 + s/c^2)^2).
  double d2(double s) const {
    const double a = 1.0 + s / (c * c);
    return -0.5 / (c * c * a * a);
  }
  /// The three above on four s: rho by std::log lane by lane (a packet log rounds differently).
  /// @param s four squared whitened residuals (>= 0).
  /// @param rho output: rho(s) per lane.
  /// @param d1 output: rho'(s) per lane.
  /// @param d2 output: rho''(s) per lane.
  template <class U = void>
  CONFORMAL_POSE_ALWAYS_INLINE void evaluate4(const detail::LossLanes<U>& s, detail::LossLanes<U>& rho,
                                              detail::LossLanes<U>& d1, detail::LossLanes<U>& d2) const {
    const detail::LossLanes<U> a = 1.0 + s / (c * c);
    d1 = 0.5 / a;
    d2 = -0.5 / (c * c * a * a);
    for (int l = 0; l < 4; ++l) rho(l) = (*this)(s(l));
  }
};

/// The built-in losses, the default first, as an X-macro (M(prefix, Loss) for each): the one list
/// that BuiltinLosses and the compiled mode's instances (`M` is an instance macro, `prefix` is
/// `extern` or empty; CMakeLists.txt reads this line) are made from. Keep it on one line.
#define CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH(M, prefix) M(prefix, HuberLoss) M(prefix, QuadraticLoss) M(prefix, CauchyLoss)
/// The same list as X(Loss) for each.
#define CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS(X) CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH(CONFORMAL_POSE_APPLY, X)

/// The built-in losses, the default first: the list the front ends offer (pipeline/front_end.hpp:
/// with_loss). `name` is the loss's front-end name; `parameter`, when not null, names its one
/// parameter (whitened units), which the loss takes as its constructor's argument and returns from
/// parameter_value(): a front end calls it "<name>-<parameter>" (the CLI's --huber-delta) or
/// "<name>_<parameter>" (Python's huber_delta).
using BuiltinLosses = detail::tuple_of_rest<void CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS(CONFORMAL_POSE_COMMA_THEN)>::type;

namespace detail {
template <class Loss, class = void>
struct has_evaluate4 : std::false_type {};
template <class Loss>
struct has_evaluate4<Loss, std::void_t<decltype(std::declval<const Loss&>().evaluate4(
                               std::declval<const Eigen::Array4d&>(), std::declval<Eigen::Array4d&>(),
                               std::declval<Eigen::Array4d&>(), std::declval<Eigen::Array4d&>()))>> : std::true_type {};
}  // namespace detail

/// Whether a loss has the optional packet form evaluate4.
template <class Loss>
inline constexpr bool has_evaluate4_v = detail::has_evaluate4<Loss>::value;

/// Detector for the loss contract: true iff `const Loss&` has operator()(double), d1(double) and
/// d2(double), with d1 convertible to double (evaluate4 is optional: has_evaluate4_v).
template <class Loss, class = void>
struct is_loss : std::false_type {};
/// Specialisation picked when the three calls are well-formed.
template <class Loss>
struct is_loss<Loss, std::void_t<decltype(std::declval<const Loss&>()(1.0)), decltype(std::declval<const Loss&>().d1(1.0)),
                                 decltype(std::declval<const Loss&>().d2(1.0))>>
    : std::is_convertible<decltype(std::declval<const Loss&>().d1(1.0)), double> {};

}  // namespace conformal_pose

/// Compile-time check that `Loss` meets the loss contract (is_loss); expands to a static_assert
/// whose message names the required members.
#define CONFORMAL_POSE_CHECK_LOSS(Loss)                                                                  \
  static_assert(::conformal_pose::is_loss<Loss>::value,                                                  \
                "loss is missing `template <class T> T operator()(const T& s) const`, `double d1(double) " \
                "const` or `double d2(double) const` (see objective/losses.hpp)")
