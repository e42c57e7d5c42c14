/// @file
/// Keypoint calibration: instance scores on a calibration set -> conformal quantile -> regions that
/// hold all true keypoints of a new exchangeable instance with probability >= 1 - eps.
#pragma once

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"

namespace conformal_pose {

/// One calibration image: the predictor's Gaussians and the annotated keypoints.
template <class Scalar = double>
struct CalibrationInstance {
  KeypointPrediction<Scalar> predictions;
  std::vector<Eigen::Matrix<Scalar, 2, 1>> keypoints_gt;
};

struct RegionOptions {
  /// Cap every region's largest semi-axis (px). The paper caps at the image diagonal, which keeps a
  /// region centred in the image covering the whole image, so the guarantee is unaffected there.
  std::optional<double> radius_cap_px;
};

template <class Score, class Scalar_ = double>
class KeypointCalibrator {
  CONFORMAL_POSE_CHECK_SCORE(Score);

 public:
  using Scalar = Scalar_;

  explicit KeypointCalibrator(double epsilon, QuantileRule rule = QuantileRule::Exact) : epsilon_(epsilon), rule_(rule) {
    check_epsilon(epsilon);
  }

  /// Instance scores a_i = max_n phi_n, in input order.
  std::vector<Scalar> scores(const std::vector<CalibrationInstance<Scalar>>& instances) const {
    if (instances.empty()) detail::throw_invalid("calibration set is empty (n = 0)");
    std::vector<Scalar> s;
    s.reserve(instances.size());
    const std::size_t N = instances.front().predictions.size();
    for (std::size_t i = 0; i < instances.size(); ++i) {
      if (instances[i].predictions.size() != N)
        detail::throw_invalid("calibration instance " + detail::to_string(i) + " has " +
                              detail::to_string(instances[i].predictions.size()) + " keypoints, the first has", N);
      s.push_back(instance_score<Score>(instances[i].predictions, instances[i].keypoints_gt));
    }
    return s;
  }

  ConformalQuantile<Scalar> calibrate(const std::vector<CalibrationInstance<Scalar>>& instances) const {
    return conformal_quantile(scores(instances), epsilon_, rule_);
  }

  /// Regions {x : phi_n(x) <= q} for a new prediction (whole plane when q is infinite).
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
  static KeypointRegions<Scalar> regions(const KeypointPrediction<Scalar>& prediction, const ConformalQuantile<Scalar>& q,
                                         const RegionOptions& options = {}) {
    return regions(prediction, q.quantile, options);
  }

  double epsilon() const { return epsilon_; }
  QuantileRule rule() const { return rule_; }

 private:
  double epsilon_;
  QuantileRule rule_;
};

}  // namespace conformal_pose
