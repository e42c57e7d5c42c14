/// @file
/// Keypoint calibration: instance scores on a calibration set -> conformal quantile -> regions that
/// hold all true keypoints of a new exchangeable instance with probability >= 1 - eps.
///
/// Read next: `conformal_pose/scores/nonconformity_scores.hpp` (the scores and the regions they
/// calibrate) and `conformal_pose/pipeline/batch.hpp` (calibration and estimation over a data set).
#pragma once

#include <algorithm>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace conformal_pose {

/// One calibration image: the predictor's Gaussians and the annotated keypoints.
/// @tparam Scalar scalar type of the predictions and keypoints.
template <class Scalar = double>
struct CalibrationInstance {
  KeypointPrediction<Scalar> predictions;  ///< one Gaussian per keypoint (px, px^2); same count for every instance
  std::vector<Eigen::Matrix<Scalar, 2, 1>> keypoints_gt;  ///< annotated keypoints, px, same order and count
  /// For a symmetric object, the keypoints of the other equivalent poses T_gt * S (S != identity of
  /// rotation/symmetry.hpp), each in the order and count of keypoints_gt. The instance then scores
  /// the min over keypoints_gt and these, so that the regions hold the keypoints of SOME equivalent
  /// with probability >= 1 - eps. Empty (the default): the instance's score is exactly as without.
  std::vector<std::vector<Eigen::Matrix<Scalar, 2, 1>>> keypoints_gt_equivalents = {};
};

/// How calibrated keypoint regions are post-processed.
struct RegionOptions {
  /// Cap every region's largest semi-axis (px). The paper caps at the image diagonal, which keeps a
  /// region centred in the image covering the whole image, so the guarantee is unaffected there.
  std::optional<double> radius_cap_px;
};

/// Split-conformal calibration of keypoint regions for one nonconformity score.
/// The instance score is max over keypoints of Score::score, so the regions from one quantile hold
/// all keypoints of an instance together with probability >= 1 - eps.
/// @tparam Score a nonconformity score (scores/nonconformity_scores.hpp contract; checked at compile time).
/// @tparam Scalar_ scalar type of the predictions, scores and quantile.
template <class Score, class Scalar_ = double>
class KeypointCalibrator {
  CONFORMAL_POSE_CHECK_SCORE(Score);

 public:
  using Scalar = Scalar_;  ///< scalar type of the predictions, scores and quantile

  /// @param epsilon error rate in (0, 1): regions cover all keypoints with probability >= 1 - epsilon.
  /// @param rule rank rule of the quantile (default Exact).
  /// @throws conformal_pose::invalid_argument unless 0 < epsilon < 1.
  explicit KeypointCalibrator(double epsilon, QuantileRule rule = QuantileRule::Exact) : epsilon_(epsilon), rule_(rule) {
    check_epsilon(epsilon);
  }

  /// Instance scores a_i = max_n phi_n, in input order; for an instance with
  /// keypoints_gt_equivalents, the min of that over keypoints_gt and each equivalent.
  /// @param instances calibration set; every instance has as many ground-truth keypoints as
  ///   predictions, and all have the same keypoint count.
  /// @return one score per instance (Score's unit); +inf for an instance whose score is NaN.
  /// @throws conformal_pose::invalid_argument for an empty set, a keypoint count that differs from
  ///   the first instance's, a ground-truth/prediction count mismatch or a non-finite ground truth
  ///   (an equivalent's included).
  std::vector<Scalar> scores(const std::vector<CalibrationInstance<Scalar>>& instances) const {
    if (instances.empty()) detail::throw_invalid("calibration set is empty (n = 0)");
    std::vector<Scalar> s;
    s.reserve(instances.size());
    const std::size_t N = instances.front().predictions.size();
    for (std::size_t i = 0; i < instances.size(); ++i) {
      if (instances[i].predictions.size() != N)
        detail::throw_invalid("calibration instance " + detail::to_string(i) + " has " +
                              detail::to_string(instances[i].predictions.size()) + " keypoints, the first has", N);
      Scalar a = instance_score<Score>(instances[i].predictions, instances[i].keypoints_gt);
      for (const auto& equivalent : instances[i].keypoints_gt_equivalents)
        a = std::min(a, instance_score<Score>(instances[i].predictions, equivalent));
      s.push_back(a);
    }
    return s;
  }

  /// Conformal quantile of the instance scores, at this calibrator's epsilon and rule.
  /// @param instances calibration set (as for scores()).
  /// @return the quantile; finite == false when the set is too small for 1 - eps or the selected
  ///   score is +inf.
  /// @throws conformal_pose::invalid_argument as scores() does.
  ConformalQuantile<Scalar> calibrate(const std::vector<CalibrationInstance<Scalar>>& instances) const {
    return conformal_quantile(scores(instances), epsilon_, rule_);
  }

  /// Regions {x : phi_n(x) <= q} for a new prediction (whole plane when q is infinite).
  /// @param prediction one Gaussian per keypoint of the test instance.
  /// @param q quantile in the score's unit: > 0, or +inf for whole-plane regions.
  /// @param options radius_cap_px, if set, shrinks every region to that largest semi-axis (and
  ///   bounds whole-plane ones to a ball of that radius).
  /// @return one region per keypoint, in prediction order.
  /// @throws conformal_pose::invalid_argument for a q that is NaN or <= 0 (-inf included), a cap
  ///   that is not positive and finite, or a region outside the floating-point range.
  static KeypointRegions<Scalar> regions(const KeypointPrediction<Scalar>& prediction, Scalar q,
                                         const RegionOptions& options = {}) {
    if (std::isnan(static_cast<double>(q))) detail::throw_invalid("quantile is NaN");
    KeypointRegions<Scalar> out;
    out.reserve(prediction.size());
    for (const auto& p : prediction) {
      out.push_back(score_region<Score>(p, q));
      if (options.radius_cap_px) out.back().cap_radius(Scalar(*options.radius_cap_px));
    }
    return out;
  }
  /// Regions at a calibrated quantile: regions(prediction, q.quantile, options).
  /// @param prediction one Gaussian per keypoint of the test instance.
  /// @param q calibration result (calibrate()); an infinite one gives whole-plane regions.
  /// @param options region post-processing (radius cap).
  /// @return one region per keypoint, in prediction order.
  /// @throws conformal_pose::invalid_argument as the other overload does.
  static KeypointRegions<Scalar> regions(const KeypointPrediction<Scalar>& prediction, const ConformalQuantile<Scalar>& q,
                                         const RegionOptions& options = {}) {
    return regions(prediction, q.quantile, options);
  }

  /// @return the error rate eps given at construction.
  double epsilon() const { return epsilon_; }
  /// @return the quantile rank rule given at construction.
  QuantileRule rule() const { return rule_; }

 private:
  double epsilon_;
  QuantileRule rule_;
};

}  // namespace conformal_pose
