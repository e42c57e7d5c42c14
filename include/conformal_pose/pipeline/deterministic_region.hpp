/// @file
/// The deterministic method end to end on a pinhole camera (docs/design.md 1): calibrated keypoint
/// regions -> weighted EPnP -> robust LM -> IFT Jacobian -> pose covariance -> rotation /
/// translation ellipsoids in one chart. A thin composition of PoseEstimator<PinholeObjective<Loss>,
/// EpnpInitializer> (pipeline/pose_estimator.hpp) with the region as its last stage; for another
/// camera, objective or initializer, or several charts and rules from one solve, use PoseEstimator.
/// Every call resets every stage (a stage that did not run reports NotRun); repeated calls with
/// the same N do not allocate (default Unit rule).
///
/// Read next: `pipeline/pose_estimator.hpp` (the estimator inside, and PoseSolution) and
/// `propagation/pose_region.hpp` (PoseRegion, the rules and their options).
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

/// The deterministic pose region on a pinhole camera: weighted EPnP, robust LM, IFT, then the
/// region in chart Param, one call per image (see the file comment). Not thread-safe; one per
/// thread, or estimate_batch.
/// @tparam Param rotation chart of the region: Tangent (default), EulerZYX or AxisAngle.
/// @tparam Loss robust loss rho of the whitened residuals: HuberLoss (default), QuadraticLoss,
///   CauchyLoss or your own.
template <class Param = Tangent, class Loss = HuberLoss>
class DeterministicPoseRegion {
 public:
  /// The estimator this class composes (reachable through estimator()).
  using Estimator = PinholePoseEstimator<Loss>;
  /// Every stage's configuration, fixed at construction except `region` (set_region_options).
  struct Options {
    Loss loss{};                               ///< the loss and its parameter (default-constructed)
    RefineOptions refine{};                    ///< LM refinement
    IftOptions ift{};                          ///< IFT acceptance tests; jacobian = false skips J
    HessianKind hessian = HessianKind::Exact;  ///< H_yy of the IFT: Exact or GaussNewton
    PoseRegionOptions region{};                ///< rule (default Unit) and calibrated scales
  };
  /// Every stage of one call (PoseSolution) plus the region; region.status is NotRun unless the IFT succeeded.
  struct Result : PoseSolution {
    /// The pose region in chart Param. When the IFT succeeded but the region was not formed
    /// (Singular, Degenerate), the result's status is PipelineStatus::RegionFailed.
    PoseRegion<Param> region;
  };

  /// Builds the objective and the EPnP initializer for one object on one camera.
  /// @param camera the pinhole intrinsics (px).
  /// @param object_points the N 3D model points in the object frame (m), in keypoint order.
  /// @param options stage configuration; misused region options throw invalid_argument here.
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
  /// @param predictions N keypoint predictions (means px, covariances px^2) for the weights.
  /// @param regions N calibrated keypoint regions (px^2) propagated into the pose region.
  /// @param initial start pose for LM instead of EPnP (nullptr: EPnP); R must be a rotation and t
  ///   finite, else invalid_argument.
  /// @return this object's result, overwritten by the next call; a failed stage is its status.
  /// @throws invalid_argument when the counts are not N, or for an invalid initial pose.
  const Result& estimate(const KeypointPrediction<double>& predictions, const KeypointRegions<double>& regions,
                         const Pose<double>* initial = nullptr) {
    check_regions(regions.size());
    estimator_.observe(predictions);
    return run(regions, initial);
  }

  /// Ready-made regions, such as the baseline's balls: keypoints = centres, W_n = S_n^-1.
  /// @param regions N bounded keypoint regions (px^2): both the observations and Sigma_x.
  /// @param initial start pose instead of EPnP (nullptr: EPnP); checked as above.
  /// @return this object's result, overwritten by the next call.
  /// @throws invalid_argument when the count is not N, a region is unbounded, or the initial pose
  ///   is invalid.
  const Result& estimate(const KeypointRegions<double>& regions, const Pose<double>* initial = nullptr) {
    estimator_.observe(regions);
    return run(regions, initial);
  }

  /// The configuration of every stage.
  /// @return the options in use (region as last set).
  const Options& options() const { return options_; }
  /// Throws invalid_argument for misused options (check_pose_region_options), keeping the old ones.
  /// @param o rule and calibrated scales for the following calls (e.g. a PoseConformal rule with
  ///   region_options() of a calibration).
  void set_region_options(const PoseRegionOptions& o) {
    check_pose_region_options(o);
    options_.region = o;
  }
  /// The camera of the objective.
  /// @return the camera given at construction.
  const PinholeCamera<double>& camera() const { return estimator_.objective().camera(); }
  /// The object model.
  /// @return the N object points given at construction (m).
  const std::vector<Eigen::Vector3d>& object_points() const { return estimator_.initializer().object_points(); }
  /// The composed PoseEstimator (objective, initializer, stage options).
  /// @return the estimator inside. estimate() solves into this object's Result, not into the
  ///   estimator's solution(): for another chart or rule from the same solve use
  ///   make_pose_region<Param2>(result, regions, options).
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
