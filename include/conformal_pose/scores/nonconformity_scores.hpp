/// @file
/// Nonconformity scores (docs/design.md 2.2): how far a true keypoint lies from its predicted Gaussian,
/// one policy type per score, each stating the region its quantile calibrates.
///
/// Score contract (checked by CONFORMAL_POSE_CHECK_SCORE):
/// \code
///   struct MyScore {
///     static constexpr const char* name = "my-score";
///     static constexpr RegionShape shape = RegionShape::Ball;   // or Ellipse
///     // phi(x_gt, N(mean, cov)) >= 0
///     template <class Scalar>
///     static Scalar score(const KeypointGaussian<Scalar>& prediction, const Eigen::Matrix<Scalar,2,1>& x_gt);
///     // {x : score(prediction, x) <= q}; must be exactly that set for the conformal guarantee to carry over
///     template <class Scalar>
///     static KeypointRegion<Scalar> region(const KeypointGaussian<Scalar>& prediction, Scalar q);
///   };
/// \endcode
/// The instance score is the max over keypoints (paper eq. 3, Yang & Pavone 2023), so the
/// calibrated region set holds ALL keypoints of an instance with probability >= 1 - eps.
///
/// Read next: `conformal_pose/calibration/keypoint_calibrator.hpp` (calibrates a score's quantile
/// and builds the regions) and `conformal_pose/testing/numeric_diff.hpp` (check_score: tests that a
/// score's region is exactly {score <= q}).
#pragma once

#include <cmath>
#include <limits>
#include <tuple>
#include <type_traits>
#include <utility>

#include <Eigen/Core>

#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"

namespace conformal_pose {

/// The paper's phi (sec. 3.2): ||d|| / sqrt(det Sigma); ball radius sqrt(det Sigma) q.
/// Not scale-consistent: its unit is 1/px, so q depends on the image resolution.
struct PaperDetScore {
  static constexpr const char* name = "paper-det";         ///< front-end name
  static constexpr RegionShape shape = RegionShape::Ball;  ///< its regions are balls
  /// phi = ||x_gt - mean|| / sqrt(det Sigma), in 1/px.
  /// @param p predicted Gaussian of the keypoint (mean px, cov px^2).
  /// @param x_gt true keypoint, px.
  /// @return the score, >= 0.
  template <class Scalar>
  static Scalar score(const KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x_gt) {
    using std::sqrt;
    // Divide before the norm: |d| alone can overflow where |d| / sqrt(det) does not.
    const Scalar s = sqrt(p.det());
    const Eigen::Matrix<Scalar, 2, 1> d = x_gt - p.mean();
    return detail::hypot2(Scalar(d(0) / s), Scalar(d(1) / s));
  }
  /// Radius of {x : phi <= q}: sqrt(det Sigma) q.
  /// @param p predicted Gaussian of the keypoint.
  /// @param q quantile of this score, > 0 and finite (score_region() checks it).
  /// @return ball radius, px.
  template <class Scalar>
  static Scalar radius(const KeypointGaussian<Scalar>& p, Scalar q) {
    using std::sqrt;
    return sqrt(p.det()) * q;
  }
};

/// ||d|| / det(Sigma)^(1/4): unitless, so one quantile serves any resolution; radius det^(1/4) q.
struct ScaleNormalizedScore {
  static constexpr const char* name = "scale";             ///< front-end name
  static constexpr RegionShape shape = RegionShape::Ball;  ///< its regions are balls
  /// phi = ||x_gt - mean|| / det(Sigma)^(1/4), unitless.
  /// @param p predicted Gaussian of the keypoint (mean px, cov px^2).
  /// @param x_gt true keypoint, px.
  /// @return the score, >= 0.
  template <class Scalar>
  static Scalar score(const KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x_gt) {
    using std::sqrt;
    const Scalar s = sqrt(sqrt(p.det()));
    const Eigen::Matrix<Scalar, 2, 1> d = x_gt - p.mean();
    return detail::hypot2(Scalar(d(0) / s), Scalar(d(1) / s));
  }
  /// Radius of {x : phi <= q}: det(Sigma)^(1/4) q.
  /// @param p predicted Gaussian of the keypoint.
  /// @param q quantile of this score, > 0 and finite (score_region() checks it).
  /// @return ball radius, px.
  template <class Scalar>
  static Scalar radius(const KeypointGaussian<Scalar>& p, Scalar q) {
    using std::sqrt;
    return sqrt(sqrt(p.det())) * q;
  }
};

/// sqrt(d^T Sigma^-1 d); region: the ellipse with shape q^2 Sigma.
struct MahalanobisScore {
  static constexpr const char* name = "mahalanobis";          ///< front-end name
  static constexpr RegionShape shape = RegionShape::Ellipse;  ///< its regions are ellipses
  /// phi = sqrt((x_gt - mean)^T Sigma^-1 (x_gt - mean)), unitless (Cholesky-whitened, no overflow).
  /// @param p predicted Gaussian of the keypoint (mean px, cov px^2).
  /// @param x_gt true keypoint, px.
  /// @return the score, >= 0.
  template <class Scalar>
  static Scalar score(const KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x_gt) {
    // |L^-1 d| with Sigma = L L^T: the adjugate form overflowed to inf - inf = NaN for a distant
    // keypoint, and NaN then read as a score of 0 (covered).
    const Eigen::Matrix<Scalar, 2, 1> y = detail::whiten2(p.cov(), Eigen::Matrix<Scalar, 2, 1>(x_gt - p.mean()));
    return detail::hypot2(y(0), y(1));
  }
  /// The ellipse {x : phi <= q}, shape q^2 Sigma (px^2).
  /// @param p predicted Gaussian of the keypoint.
  /// @param q quantile, finite and positive (score_region checks it, and maps q = +inf to the whole plane).
  /// @return the ellipse centred at the mean.
  /// @throws conformal_pose::invalid_argument when q^2 Sigma leaves the floating-point range.
  template <class Scalar>
  static KeypointRegion<Scalar> region(const KeypointGaussian<Scalar>& p, Scalar q) {
    return KeypointRegion<Scalar>::ellipse(p.mean(), p.cov() * q * q);
  }
};

/// ||d|| in pixels, ignoring the predicted covariance; radius q (Yang & Pavone's plain ball).
struct EuclideanScore {
  static constexpr const char* name = "euclidean";         ///< front-end name
  static constexpr RegionShape shape = RegionShape::Ball;  ///< its regions are balls
  /// phi = ||x_gt - mean||, px; the covariance is ignored.
  /// @param p predicted Gaussian of the keypoint (mean px, cov px^2).
  /// @param x_gt true keypoint, px.
  /// @return the score, >= 0.
  template <class Scalar>
  static Scalar score(const KeypointGaussian<Scalar>& p, const Eigen::Matrix<Scalar, 2, 1>& x_gt) {
    const Eigen::Matrix<Scalar, 2, 1> d = x_gt - p.mean();
    return detail::hypot2(d(0), d(1));
  }
  /// Radius of {x : phi <= q}: q itself, px. The unnamed prediction is unused.
  /// @param q quantile, px; > 0 and finite (score_region() checks it).
  /// @return q.
  template <class Scalar>
  static Scalar radius(const KeypointGaussian<Scalar>&, Scalar q) {
    return q;
  }
};

/// The built-in scores: the list the front ends offer (pipeline/front_end.hpp: with_score).
using BuiltinScores = std::tuple<PaperDetScore, ScaleNormalizedScore, MahalanobisScore, EuclideanScore>;

namespace detail {
template <class S, class = void>
struct has_radius : std::false_type {};
template <class S>
struct has_radius<S, std::void_t<decltype(S::radius(std::declval<const KeypointGaussian<double>&>(), 1.0))>>
    : std::true_type {};
template <class S, class = void>
struct has_region : std::false_type {};
template <class S>
struct has_region<S, std::void_t<decltype(S::region(std::declval<const KeypointGaussian<double>&>(), 1.0))>>
    : std::true_type {};
template <class S, class = void>
struct has_score : std::false_type {};
template <class S>
struct has_score<S, std::void_t<decltype(S::score(std::declval<const KeypointGaussian<double>&>(),
                                                  std::declval<const Eigen::Vector2d&>()))>> : std::true_type {};
template <class S, class = void>
struct has_name_and_shape : std::false_type {};
template <class S>
struct has_name_and_shape<S, std::void_t<decltype(S::name), decltype(S::shape)>> : std::true_type {};
}  // namespace detail

/// True when S meets the score contract (file comment): score, name, shape, and region or radius.
/// @tparam S candidate score type.
template <class S>
struct is_nonconformity_score
    : std::integral_constant<bool, detail::has_score<S>::value && detail::has_name_and_shape<S>::value &&
                                       (detail::has_region<S>::value || detail::has_radius<S>::value)> {};

/// Static assertions that S meets the score contract, one per missing part with a message naming
/// the signature to add. Use inside a class or function template that takes a score type.
#define CONFORMAL_POSE_CHECK_SCORE(S)                                                                          \
  static_assert(::conformal_pose::detail::has_score<S>::value,                                                 \
                "score type is missing `template <class Scalar> static Scalar score(const KeypointGaussian<Scalar>&, " \
                "const Eigen::Matrix<Scalar,2,1>& x_gt)` (see scores/nonconformity_scores.hpp)");              \
  static_assert(::conformal_pose::detail::has_name_and_shape<S>::value,                                        \
                "score type is missing `static constexpr const char* name` or `static constexpr RegionShape shape`"); \
  static_assert(::conformal_pose::detail::has_region<S>::value || ::conformal_pose::detail::has_radius<S>::value, \
                "score type is missing `static KeypointRegion<Scalar> region(const KeypointGaussian<Scalar>&, Scalar q)` " \
                "(or, for a ball, `static Scalar radius(const KeypointGaussian<Scalar>&, Scalar q)`)")

/// The region {x : Score::score(p, x) <= q}: a score either builds it (region) or, for a ball,
/// gives its radius. q = +inf gives the whole plane.
/// @tparam Score a type meeting the score contract (checked at compile time).
/// @param p predicted Gaussian of the keypoint.
/// @param q quantile of Score: > 0, or +inf.
/// @return the region; unbounded (whole plane, kind Score::shape) for q = +inf.
/// @throws conformal_pose::invalid_argument for q <= 0, NaN or -inf, or a region outside the
///   floating-point range.
template <class Score, class Scalar>
KeypointRegion<Scalar> score_region(const KeypointGaussian<Scalar>& p, Scalar q) {
  CONFORMAL_POSE_CHECK_SCORE(Score);
  // One quantile check for every score: +inf is the whole plane, anything else must be positive
  // (NaN and -inf included: neither may read as "covers everything").
  if (!(q > Scalar(0))) detail::throw_invalid("quantile must be positive for a region", q);
  if (!std::isfinite(static_cast<double>(q))) return KeypointRegion<Scalar>::unbounded(p.mean(), Score::shape);
  if constexpr (detail::has_region<Score>::value) {
    return Score::region(p, q);
  } else {
    return KeypointRegion<Scalar>::ball(p.mean(), Score::radius(p, q));
  }
}

/// max_n phi(x_gt_n, prediction_n) (paper eq. 3). Throws on empty input, count mismatch, NaN keypoints.
/// @tparam Score a type meeting the score contract (checked at compile time).
/// @tparam Points indexable container of 2-vectors with size().
/// @param prediction one Gaussian per keypoint; not empty.
/// @param keypoints_gt true keypoints, px; same count and order.
/// @return the instance score (Score's unit); +inf if any keypoint's score is NaN (conservative).
/// @throws conformal_pose::invalid_argument for an empty prediction, a count mismatch or a
///   non-finite ground-truth keypoint.
template <class Score, class Scalar, class Points>
Scalar instance_score(const KeypointPrediction<Scalar>& prediction, const Points& keypoints_gt) {
  CONFORMAL_POSE_CHECK_SCORE(Score);
  if (prediction.empty()) detail::throw_invalid("instance has no keypoint predictions");
  if (static_cast<std::size_t>(keypoints_gt.size()) != prediction.size())
    detail::throw_invalid("ground-truth keypoint count " + detail::to_string(keypoints_gt.size()) +
                          " does not match prediction count", prediction.size());
  Scalar m = Scalar(0);
  for (std::size_t n = 0; n < prediction.size(); ++n) {
    const Eigen::Matrix<Scalar, 2, 1> x = keypoints_gt[n];
    if (!detail::all_finite(x)) detail::throw_invalid("ground-truth keypoint " + detail::to_string(n) + " is not finite");
    const Scalar s = Score::score(prediction[n], x);
    // A NaN score (a user score, or an overflow inside one) must not read as "covered": max()
    // with NaN would silently skip it. Score it +inf, the conservative value.
    if (std::isnan(static_cast<double>(s))) return std::numeric_limits<Scalar>::infinity();
    if (s > m) m = s;
  }
  return m;
}

}  // namespace conformal_pose
