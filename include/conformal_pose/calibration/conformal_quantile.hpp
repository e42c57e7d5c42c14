/// @file
/// Split (inductive) conformal quantile with exact finite-sample rank arithmetic (docs/design.md 2.3).
///
/// Exact rule (Vovk et al. 2005; Angelopoulos & Bates 2021, eq. 1): with calibration scores
/// a_1..a_n and error rate eps, q = a_(k), the k-th smallest, k = ceil((n+1)(1-eps)). For a new
/// exchangeable score a_{n+1}: P(a_{n+1} <= q) >= 1-eps, and < 1-eps + 1/(n+1) without ties.
/// k > n means no finite quantile works: the region is the whole plane (finite == false).
/// Paper rule (sec. 3.2): the floor(n eps)-th largest score, i.e. k = n - floor(n eps) + 1; it is
/// never less conservative than the exact rule and is infinite when floor(n eps) == 0.
///
/// Read next: `conformal_pose/calibration/keypoint_calibrator.hpp` (keypoint scores -> this
/// quantile -> regions) and `conformal_pose/calibration/pose_scale_calibration.hpp` (the same
/// quantile on pose errors).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/names.hpp"

namespace conformal_pose {

/// Which rank of the sorted calibration scores becomes the quantile (see the file comment).
/// Exact: k = ceil((n+1)(1-eps)), the smallest rank with the 1 - eps guarantee (front-end name "exact").
/// Paper: k = n - floor(n eps) + 1, the paper's floor(n eps)-th largest; never less conservative,
/// infinite when n eps < 1 ("paper").
enum class QuantileRule { Exact, Paper };
/// The front ends' names (core/names.hpp: from_string<QuantileRule>, enum_choices<QuantileRule>).
/// The unnamed parameter is a tag that selects this overload by argument-dependent lookup.
/// @return {value, name} table: {Exact, "exact"}, {Paper, "paper"}.
constexpr std::array<EnumName<QuantileRule>, 2> enum_names(QuantileRule) {
  return {{{QuantileRule::Exact, "exact"}, {QuantileRule::Paper, "paper"}}};
}
/// Front-end name of a quantile rule.
/// @param r the rule.
/// @return "exact" or "paper"; "unknown" for a value outside the enum.
inline const char* to_string(QuantileRule r) { return name_in(enum_names(r), r); }

/// A calibrated split-conformal quantile: q, the rank it came from and the coverage band it gives.
/// Produced by conformal_quantile(); a default-constructed one is infinite (no calibration).
/// @tparam Scalar_ type of the scores and of q (double, float).
template <class Scalar_ = double>
struct ConformalQuantile {
  using Scalar = Scalar_;  ///< type of the scores and of quantile
  double epsilon = 0.1;    ///< target error rate eps in (0, 1): coverage target 1 - eps
  QuantileRule rule = QuantileRule::Exact;  ///< the rank rule that chose `rank`
  std::size_t n = 0;                        ///< calibration set size (number of scores)
  /// 1-based rank in ascending order of the chosen score; n + 1 when infinite.
  std::size_t rank = 0;
  /// q: the rank-th smallest score, in the score's unit; +inf when rank > n (whole-plane regions).
  Scalar quantile = std::numeric_limits<Scalar>::infinity();
  bool finite = false;  ///< quantile is finite, so regions are bounded; false: every region is the whole plane
  /// The marginal coverage band of the regions: P(covered) in [coverage_lower, coverage_upper)
  /// for continuous scores. coverage_lower = 1 - eps; exact rule: coverage_upper = 1 - eps + 1/(n+1).
  /// (For continuous scores the coverage is exactly rank/(n+1).)
  double coverage_lower = 0.0;
  /// Upper end of the coverage band (exclusive): exact rule min(1, 1 - eps + 1/(n+1)), paper rule
  /// min(1, (rank + 1)/(n+1)); 1 when rank > n.
  double coverage_upper = 1.0;
};

namespace detail {

/// ceil/floor of a real that is an integer up to rounding: (1 - 0.9) * 10 is 0.99999999999999978,
/// and must count as 1. Snap to the nearest integer within 1e-9 (plus the rounding of the product).
inline double snap_to_integer(double v) {
  const double r = std::round(v);
  const double tol = 1e-9 + 8.0 * std::numeric_limits<double>::epsilon() * std::abs(v);
  return std::abs(v - r) <= tol ? r : v;
}

}  // namespace detail

/// Validates an error rate; every calibration entry point calls it.
/// @param eps error rate; must satisfy 0 < eps < 1 (NaN fails).
/// @throws conformal_pose::invalid_argument unless 0 < eps < 1.
inline void check_epsilon(double eps) {
  if (!(eps > 0.0 && eps < 1.0)) detail::throw_invalid("epsilon must lie in (0, 1)", eps);
}

/// The 1-based ascending rank k that the rule selects among n scores; n + 1 means infinite.
/// @param n number of calibration scores, 1 <= n < 2^53 (exact double rank arithmetic).
/// @param epsilon error rate in (0, 1).
/// @param rule Exact: k = ceil((n+1)(1-eps)), clamped to [1, n+1]; Paper: k = n - floor(n eps) + 1,
///   or n + 1 when floor(n eps) == 0. Products within 1e-9 of an integer snap to it.
/// @return k in [1, n + 1]; n + 1 means no finite quantile (the region is the whole plane).
/// @throws conformal_pose::invalid_argument for eps outside (0, 1), n == 0 or n >= 2^53.
inline std::size_t conformal_rank(std::size_t n, double epsilon, QuantileRule rule = QuantileRule::Exact) {
  check_epsilon(epsilon);
  if (n == 0) detail::throw_invalid("calibration set is empty (n = 0)");
  // The rank arithmetic is in double: exact for n + 1 <= 2^53 only. Beyond, (n+1)(1-eps) rounds and
  // the rank could exceed n + 1 (or overflow size_t). No calibration set is that large.
  if (n >= (std::size_t(1) << 53)) detail::throw_invalid("calibration set too large for exact ranks (n >= 2^53)", n);
  const double n1 = static_cast<double>(n) + 1.0;
  if (rule == QuantileRule::Exact) {
    // (n+1)(1-eps) = (n+1) - (n+1) eps: the second form keeps eps's digits.
    const double v = detail::snap_to_integer(n1 - n1 * epsilon);
    const double k = std::ceil(v);
    return k < 1.0 ? std::size_t(1) : static_cast<std::size_t>(std::min(k, n1));
  }
  const double m = std::floor(detail::snap_to_integer(static_cast<double>(n) * epsilon));
  if (m < 1.0) return n + 1;
  return n - static_cast<std::size_t>(m) + 1;
}

/// The fewest calibration scores that give a finite quantile: the smallest n with
/// conformal_rank(n, epsilon, rule) <= n (Exact: n >= 1/eps - 1, so 9 at eps = 0.1).
/// @param epsilon error rate in (0, 1).
/// @param rule rank rule.
/// @return that n (>= 1).
/// @throws conformal_pose::invalid_argument for eps outside (0, 1), or when no n below 2^53 will do.
inline std::size_t fewest_calibration_scores(double epsilon, QuantileRule rule = QuantileRule::Exact) {
  check_epsilon(epsilon);
  // Both rules' rank - n is non-increasing in n (up to snapping): a doubling then a bisection.
  std::size_t hi = 1;
  while (conformal_rank(hi, epsilon, rule) > hi) {
    if (hi >= (std::size_t(1) << 52)) detail::throw_invalid("no calibration set below 2^53 gives a finite quantile at eps", epsilon);
    hi *= 2;
  }
  std::size_t lo = hi / 2;  // conformal_rank(lo) > lo, or lo == 0
  while (hi - lo > 1) {
    const std::size_t mid = lo + (hi - lo) / 2;
    (conformal_rank(mid, epsilon, rule) <= mid ? hi : lo) = mid;
  }
  return hi;
}

/// q from the scores (copied; O(n) selection with nth_element). Throws on an empty set, NaN scores
/// or eps outside (0, 1).
/// @param scores calibration scores, one per calibration instance, any order; +inf allowed (a
///   failed instance, scored conservatively), NaN rejected. Taken by value and reordered.
/// @param epsilon error rate in (0, 1).
/// @param rule rank rule (conformal_rank()).
/// @return the quantile with its rank and coverage band; finite == false when the rank exceeds n
///   or the selected score is +inf.
/// @throws conformal_pose::invalid_argument for an empty `scores`, a NaN score (the message names
///   its index) or eps outside (0, 1).
template <class Scalar>
ConformalQuantile<Scalar> conformal_quantile(std::vector<Scalar> scores, double epsilon,
                                             QuantileRule rule = QuantileRule::Exact) {
  check_epsilon(epsilon);
  if (scores.empty()) detail::throw_invalid("calibration set is empty (n = 0)");
  for (std::size_t i = 0; i < scores.size(); ++i)
    if (std::isnan(static_cast<double>(scores[i]))) detail::throw_invalid("calibration score " + detail::to_string(i) + " is NaN");
  ConformalQuantile<Scalar> q;
  q.epsilon = epsilon;
  q.rule = rule;
  q.n = scores.size();
  q.rank = conformal_rank(q.n, epsilon, rule);
  const double n1 = static_cast<double>(q.n) + 1.0;
  q.coverage_lower = 1.0 - epsilon;
  q.coverage_upper = rule == QuantileRule::Exact ? std::min(1.0, 1.0 - epsilon + 1.0 / n1)
                                                 : std::min(1.0, static_cast<double>(q.rank) / n1 + 1.0 / n1);
  if (q.rank > q.n) {
    q.quantile = std::numeric_limits<Scalar>::infinity();
    q.finite = false;
    q.coverage_upper = 1.0;
    return q;
  }
  auto kth = scores.begin() + static_cast<std::ptrdiff_t>(q.rank - 1);
  std::nth_element(scores.begin(), kth, scores.end());
  q.quantile = *kth;
  q.finite = std::isfinite(static_cast<double>(q.quantile));
  return q;
}

}  // namespace conformal_pose
