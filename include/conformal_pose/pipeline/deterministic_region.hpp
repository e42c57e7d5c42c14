/// @file
/// The deterministic method end to end (design.md 1): calibrated keypoint regions -> weighted EPnP
/// -> Huber LM refinement -> IFT Jacobian -> pose covariance -> rotation / translation ellipsoids.
/// An estimator object owns its workspace, so repeated calls with the same N do not allocate.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/ift_fast.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/objective.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/parameterization.hpp"

namespace conformal_pose {

enum class PipelineStatus {
  Success,
  InitializationFailed,  ///< EPnP failed (see init_status); no initial pose was given
  RefinementFailed,      ///< LM did not reach a stationary point (see refine.status)
  IftFailed,             ///< the IFT refused (see ift.status): not stationary or ill-conditioned
  RegionFailed,          ///< the region is singular or degenerate (see region.status); Unbounded is Success
};
inline const char* to_string(PipelineStatus s) {
  switch (s) {
    case PipelineStatus::Success: return "success";
    case PipelineStatus::InitializationFailed: return "initialization failed";
    case PipelineStatus::RefinementFailed: return "refinement failed";
    case PipelineStatus::IftFailed: return "IFT failed";
    case PipelineStatus::RegionFailed: return "region failed";
  }
  return "unknown";
}

template <class Param = Tangent, class Loss = HuberLoss>
class DeterministicPoseRegion {
 public:
  struct Options {
    Loss loss{};
    RefineOptions refine{};
    IftOptions ift{};
    HessianMode hessian = HessianMode::Exact;
    PoseRegionOptions region{};
  };
  struct Result {
    PipelineStatus status = PipelineStatus::InitializationFailed;
    std::string message;
    PnpStatus init_status = PnpStatus::Success;
    RefineResult<double> refine;
    IftResult ift;
    PoseRegion<Param> region;
    bool ok() const { return status == PipelineStatus::Success; }
    const Pose<double>& pose() const { return region.pose; }
  };

  DeterministicPoseRegion(const PinholeCamera<double>& camera, std::vector<Eigen::Vector3d> object_points,
                          Options options = {})
      : camera_(camera), points_(std::move(object_points)), options_(std::move(options)) {
    for (std::size_t n = 0; n < points_.size(); ++n)
      if (!detail::all_finite(points_[n])) detail::throw_invalid("object point " + detail::to_string(n) + " is not finite");
    terms_.resize(points_.size());
    for (std::size_t n = 0; n < points_.size(); ++n) {
      terms_[n].z = points_[n];
      terms_[n].camera = camera_;
      terms_[n].loss = options_.loss;
    }
    keypoints_.resize(points_.size());
    epnp_weights_.resize(points_.size());
    const Eigen::Index cols = 2 * static_cast<Eigen::Index>(points_.size());
    result_.ift.J_pose_keypoints.resize(6, cols);
    hyx_spare_.resize(6, cols);
  }

  /// Keypoints = prediction means, W_n = Sigma_n^-1 (whitened Huber), Sigma_x = region shapes.
  const Result& estimate(const KeypointPrediction<double>& predictions, const KeypointRegions<double>& regions,
                         const Pose<double>* initial = nullptr) {
    check_sizes(predictions.size(), regions.size());
    for (std::size_t n = 0; n < predictions.size(); ++n) {
      keypoints_[n] = predictions[n].mean();
      set_weight(n, predictions[n].cov());
    }
    return run(regions, initial);
  }

  /// Ready-made regions (e.g. the baseline's balls): keypoints = centres, W_n = S_n^-1.
  const Result& estimate(const KeypointRegions<double>& regions, const Pose<double>* initial = nullptr) {
    check_sizes(regions.size(), regions.size());
    for (std::size_t n = 0; n < regions.size(); ++n) {
      if (!regions[n].bounded()) detail::throw_invalid("keypoint region " + detail::to_string(n) + " is unbounded: no weight");
      keypoints_[n] = regions[n].center();
      set_weight(n, regions[n].shape());
    }
    return run(regions, initial);
  }

  const Options& options() const { return options_; }
  void set_region_options(const PoseRegionOptions& o) { options_.region = o; }
  const PinholeCamera<double>& camera() const { return camera_; }
  const std::vector<Eigen::Vector3d>& object_points() const { return points_; }

 private:
  void check_sizes(std::size_t n_pred, std::size_t n_regions) const {
    if (n_pred != points_.size())
      detail::throw_invalid("keypoint count does not match the object's " + detail::to_string(points_.size()) +
                            " 3D points", n_pred);
    if (n_regions != points_.size())
      detail::throw_invalid("region count does not match the object's " + detail::to_string(points_.size()) +
                            " 3D points", n_regions);
  }
  void set_weight(std::size_t n, const Eigen::Matrix2d& S) {
    const double det = S(0, 0) * S(1, 1) - S(0, 1) * S(1, 0);
    Eigen::Matrix2d W;
    W << S(1, 1), -S(0, 1), -S(1, 0), S(0, 0);
    terms_[n].W = W / det;
    epnp_weights_[n] = 1.0 / std::sqrt(std::sqrt(det));  // 1 / (equivalent std)
  }

  const Result& run(const KeypointRegions<double>& regions, const Pose<double>* initial) {
    Result& r = result_;
    r.message.clear();
    Pose<double> start;
    if (initial) {
      start = *initial;
      r.init_status = PnpStatus::Success;
    } else {
      const EpnpResult<double> e = epnp(camera_, points_, keypoints_, &epnp_weights_);
      r.init_status = e.status;
      if (e.status != PnpStatus::Success) {
        r.status = PipelineStatus::InitializationFailed;
        r.message = std::string("EPnP: ") + to_string(e.status);
        return r;
      }
      start = e.pose;
    }
    // The refiner's last linearization is at the returned pose; when it used the exact Hessian
    // it holds all the fast IFT needs (same closed form, bit for bit), so only the solve remains.
    detail::LmEvaluation last;
    r.refine = detail::refine_pose_linearized(terms_.data(), keypoints_.data(), terms_.size(), start, options_.refine,
                                              &last, r.ift.J_pose_keypoints.data(), hyx_spare_.data());
    if (!r.refine.ok()) {
      r.status = PipelineStatus::RefinementFailed;
      r.message = "refinement: " + std::string(to_string(r.refine.status)) + (r.refine.message.empty() ? "" : ": " + r.refine.message);
      return r;
    }
    if (options_.hessian == HessianMode::Exact && last.exact) {
      if (last.hyx != r.ift.J_pose_keypoints.data()) r.ift.J_pose_keypoints.swap(hyx_spare_);
      r.ift.H_yy = last.H;
      detail::ift_finish(r.ift, last.g, last.gradient_scale, options_.ift);
    } else {
      ift_jacobian_fast(terms_.data(), keypoints_.data(), terms_.size(), r.refine.pose, r.ift, options_.ift,
                        options_.hessian);
    }
    if (!r.ift.ok()) {
      r.status = PipelineStatus::IftFailed;
      r.message = "IFT: " + r.ift.message;
      return r;
    }
    r.region = make_pose_region<Param>(r.refine.pose, r.ift.J_pose_keypoints, regions, options_.region);
    if (!r.region.ok()) {
      r.status = PipelineStatus::RegionFailed;
      r.message = "region: " + r.region.message;
      return r;
    }
    r.status = PipelineStatus::Success;
    return r;
  }

  PinholeCamera<double> camera_;
  std::vector<Eigen::Vector3d> points_;
  Options options_;
  std::vector<PinholeReprojectionTerm<Loss>> terms_;
  std::vector<Eigen::Vector2d> keypoints_;
  std::vector<double> epnp_weights_;
  Eigen::Matrix<double, 6, Eigen::Dynamic> hyx_spare_;  ///< second H_yx buffer for the refiner (workspace)
  Result result_;
};

}  // namespace conformal_pose
