/// @file
/// The deterministic method end to end on a pinhole camera (design.md 1): calibrated keypoint
/// regions -> weighted EPnP -> robust LM -> IFT Jacobian -> pose covariance -> rotation /
/// translation ellipsoids in one chart. A thin composition of PoseEstimator<PinholeObjective<Loss>,
/// EpnpInitializer> (pipeline/pose_estimator.hpp) with the region as its last stage; for another
/// camera, objective or initializer, or several charts and rules from one solve, use PoseEstimator.
/// Every call resets every stage (a stage that did not run reports NotRun); repeated calls with
/// the same N do not allocate (default Unit rule).
#pragma once

#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/parameterization.hpp"

namespace conformal_pose {

template <class Param = Tangent, class Loss = HuberLoss>
class DeterministicPoseRegion {
 public:
  using Estimator = PoseEstimator<PinholeObjective<Loss>, EpnpInitializer>;
  struct Options {
    Loss loss{};
    RefineOptions refine{};
    IftOptions ift{};
    HessianKind hessian = HessianKind::Exact;
    PoseRegionOptions region{};
  };
  /// Every stage of one call (PoseSolution) plus the region; region.status is NotRun unless the IFT succeeded.
  struct Result : PoseSolution {
    PoseRegion<Param> region;
  };

  DeterministicPoseRegion(const PinholeCamera<double>& camera, const std::vector<Eigen::Vector3d>& object_points,
                          Options options = {})
      : options_(std::move(options)),
        estimator_(PinholeObjective<Loss>(camera, object_points, options_.loss), EpnpInitializer(camera, object_points),
                   EstimatorOptions{options_.refine, options_.ift, options_.hessian}) {
    result_.ift.J_pose_keypoints.resize(6, options_.ift.jacobian ? static_cast<Eigen::Index>(2 * object_points.size()) : 0);
    check_pose_region_options(options_.region);  // at construction, not at the first successful solve
    result_.ift.H_yx.resize(6, static_cast<Eigen::Index>(2 * object_points.size()));
    reset_region();
  }

  /// Keypoints = prediction means, W_n = Sigma_n^-1 (whitened Huber), Sigma_x = region shapes.
  const Result& estimate(const KeypointPrediction<double>& predictions, const KeypointRegions<double>& regions,
                         const Pose<double>* initial = nullptr) {
    check_regions(regions.size());
    estimator_.observe(predictions);
    return run(regions, initial);
  }

  /// Ready-made regions (e.g. the baseline's balls): keypoints = centres, W_n = S_n^-1.
  const Result& estimate(const KeypointRegions<double>& regions, const Pose<double>* initial = nullptr) {
    estimator_.observe(regions);
    return run(regions, initial);
  }

  const Options& options() const { return options_; }
  /// Throws invalid_argument for misused options (check_pose_region_options), keeping the old ones.
  void set_region_options(const PoseRegionOptions& o) {
    check_pose_region_options(o);
    options_.region = o;
  }
  const PinholeCamera<double>& camera() const { return estimator_.objective().camera(); }
  const std::vector<Eigen::Vector3d>& object_points() const { return estimator_.initializer().object_points(); }
  Estimator& estimator() { return estimator_; }

 private:
  void check_regions(std::size_t n) const {
    if (n != estimator_.size())
      detail::throw_invalid("region count does not match the object's " + detail::to_string(estimator_.size()) +
                                " 3D points",
                            n);
  }
  void reset_region() {
    result_.region.status = PoseRegionStatus::NotRun;
    result_.region.message = "not run";
    result_.region.rule = options_.region.rule;
    result_.region.pose = Pose<double>{};
    result_.region.rotation = Ellipsoid3{};
    result_.region.translation = Ellipsoid3{};
    result_.region.joint = Ellipsoid6{};
    result_.region.rotation.scale = result_.region.translation.scale = std::numeric_limits<double>::infinity();
    result_.region.covariance.setZero();
    result_.region.singularity_margin_deg = std::numeric_limits<double>::infinity();
    result_.region.near_singularity = false;
  }

  const Result& run(const KeypointRegions<double>& regions, const Pose<double>* initial) {
    Result& r = result_;
    reset_region();
    estimator_.solve_into(r, initial);
    if (!r.ok()) return r;
    r.region = make_pose_region<Param>(r.refine.pose, r.ift, regions, options_.region);
    if (!r.region.formed()) {
      r.status = PipelineStatus::RegionFailed;
      r.message = "region: " + r.region.message;
    }
    return r;
  }

  Options options_;
  Estimator estimator_;
  Result result_;
};

}  // namespace conformal_pose
