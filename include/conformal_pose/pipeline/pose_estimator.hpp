/// @file
/// The estimator: initializer -> LM refinement -> IFT, over any PoseObjective and any initializer
/// policy (docs/design.md 7), then pose regions for any chart and rule from the same solution.
///
/// One linearization feeds both the solver and the derivative: the refiner's last linearization
/// at the returned pose (exact Hessian and H_yx) is what the IFT solves with, so the region costs
/// no second pass over the keypoints. Every call fills the whole Solution anew: a stage that did
/// not run says "not run" (PnpStatus::NotRun, IftStatus::NotRun, PoseRegionStatus::NotRun), never
/// the previous call's result.
///
/// Usage:
/// \code
///   PoseEstimator<PinholeObjective<HuberLoss>, EpnpInitializer> estimator(
///       PinholeObjective<HuberLoss>(camera, points, HuberLoss(1.345)), EpnpInitializer(camera, points));
///   const auto& solution = estimator.estimate(predictions);      // W_n = Sigma_n^-1
///   if (solution.ok()) {
///     PoseRegion<Tangent> tangent = estimator.region<Tangent>(regions, {});       // as many as wanted
///     PoseRegion<EulerZYX> euler = estimator.region<EulerZYX>(regions, options);
///   }
/// \endcode
/// Pitfalls: the solution is a reference into the estimator, overwritten by the next call (copy it
/// to keep it); an estimator is not thread-safe (use one per thread, or estimate_batch).
///
/// Read next: `pipeline/deterministic_region.hpp` (the pinhole composition with the region as last
/// stage) and `propagation/pose_region.hpp` (what region() returns).
#pragma once

#include <cmath>
#include <cstddef>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/losses.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/propagation/pose_region.hpp"
#include "conformal_pose/rotation/so3.hpp"

namespace conformal_pose {

/// Outcome of one estimate: the first stage that failed, in pipeline order. Each stage's own
/// status and message are in PoseSolution (init_status, refine.status, ift.status) or the region.
enum class PipelineStatus {
  Success,               ///< every stage ran and succeeded (an Unbounded region included)
  InitializationFailed,  ///< the initializer failed (see init_status); no initial pose was given
  RefinementFailed,      ///< LM did not reach a stationary point (see refine.status)
  IftFailed,             ///< the IFT refused (see ift.status): not stationary or ill-conditioned
  RegionFailed,          ///< the region is singular or degenerate (see region.status); Unbounded is Success
  /// Batches only (estimate() throws instead): an exception was caught while the item was solved,
  /// and its message is the item's message.
  Error,
};
/// Human-readable name of a pipeline status, for logs and error messages.
/// @param s the status.
/// @return a static string such as "refinement failed"; "unknown" for a value outside the enum.
inline const char* to_string(PipelineStatus s) {
  switch (s) {
    case PipelineStatus::Success: return "success";
    case PipelineStatus::InitializationFailed: return "initialization failed";
    case PipelineStatus::RefinementFailed: return "refinement failed";
    case PipelineStatus::IftFailed: return "IFT failed";
    case PipelineStatus::RegionFailed: return "region failed";
    case PipelineStatus::Error: return "error";
  }
  return "unknown";
}

/// Configuration of PoseEstimator's stages after initialization (the initializer carries its own).
struct EstimatorOptions {
  RefineOptions refine{};  ///< LM refinement: iterations, tolerances, single-precision passes
  IftOptions ift{};        ///< IFT acceptance tests, and whether J is formed (IftOptions::jacobian)
  /// H_yy of the IFT: Exact (default) or GaussNewton (objectives that have it).
  HessianKind hessian = HessianKind::Exact;
};

/// One call's outcome, every stage. Reset at the start of every call.
struct PoseSolution {
  PipelineStatus status = PipelineStatus::InitializationFailed;  ///< first failed stage, or Success
  std::string message = "not run";  ///< empty on Success, else "<stage>: <reason>"; "not run" before any call
  PnpStatus init_status = PnpStatus::NotRun;  ///< the initializer's status; Success for a given pose
  const char* init_message = "not run";  ///< static text from the initializer
  Pose<double> initial_pose;             ///< where the refiner started (identity if it did not)
  RefineResult<double> refine;           ///< status NotRun when initialization failed
  IftResult ift;                         ///< J_pose_keypoints, H_yy; status NotRun when refinement failed

  /// Whether the pose, J and H_yy of this solution may be used.
  /// @return true when every stage succeeded (status == PipelineStatus::Success).
  bool ok() const { return status == PipelineStatus::Success; }
  /// The refined pose of THIS call: converged only when refine.ok(); identity when it did not run.
  /// @return refine.pose (a reference into this solution).
  const Pose<double>& pose() const { return refine.pose; }
  /// dy*/dx (6 x 2N, rows tangent delta [rad] then t [m]); NaN unless ift.ok(). With
  /// IftOptions::jacobian = false it has 0 columns (a copy's ift.form_jacobian() makes it).
  /// @return ift.J_pose_keypoints; columns u_1, v_1, u_2, v_2, ... (per px).
  const Matrix6Xd& J_pose_keypoints() const { return ift.J_pose_keypoints; }
  /// d2O/dy2 at the returned pose in the tangent chart (delta [rad], t [m]); zero when the IFT did
  /// not run (reset).
  /// @return ift.H_yy (symmetric 6 x 6).
  const Matrix6d& H_yy() const { return ift.H_yy; }

  /// Back to "nothing ran" (keeps the storage of J and H_yx, filled with NaN).
  void reset() {
    reset_keeping_arrays();
    ift.invalidate_arrays();
  }
  /// reset() without the NaN fill of the two 6 x 2N arrays (see IftResult::reset_keeping_arrays).
  void reset_keeping_arrays() {
    status = PipelineStatus::InitializationFailed;
    message = "not run";
    init_status = PnpStatus::NotRun;
    init_message = "not run";
    initial_pose = Pose<double>{};
    refine.reset();
    ift.reset_keeping_arrays();
  }
};

/// Initializer -> LM refinement -> IFT over a PoseObjective, holding the observations, the LM
/// workspace and the last solution (see the file comment). Not thread-safe; copyable when Objective
/// and Initializer are (estimate_batch copies one per thread).
/// @tparam Objective a PoseObjective (CONFORMAL_POSE_CHECK_POSE_OBJECTIVE), e.g.
///   PinholeObjective<HuberLoss>; observe() needs one with observe(n, x, W).
/// @tparam Initializer an initializer policy (CONFORMAL_POSE_CHECK_INITIALIZER), e.g.
///   EpnpInitializer or GivenPoseInitializer.
template <class Objective, class Initializer>
class PoseEstimator {
  CONFORMAL_POSE_CHECK_POSE_OBJECTIVE(Objective);
  CONFORMAL_POSE_CHECK_INITIALIZER(Initializer);

 public:
  using Options = EstimatorOptions;  ///< the stages' configuration
  using Solution = PoseSolution;     ///< what every call fills

  /// Takes the objective (which fixes N, the number of correspondences) and the initializer, and
  /// sizes the solution for N; after the first call (which sizes the LM's workspace), calls with N
  /// keypoints do not allocate.
  /// @param objective the objective, moved in; its size() is N.
  /// @param initializer the initializer, moved in (for the same N correspondences).
  /// @param options refinement, IFT and Hessian settings; changeable later through options().
  PoseEstimator(Objective objective, Initializer initializer, Options options = {})
      : objective_(std::move(objective)), initializer_(std::move(initializer)), options_(options) {
    const std::size_t n = objective_.size();
    keypoints_.assign(n, Eigen::Vector2d::Zero());
    row_scales_.assign(n, 1.0);
    workspace_.with_H_yx = true;
    solution_.ift.J_pose_keypoints.resize(6, options_.ift.jacobian ? static_cast<Eigen::Index>(2 * n) : 0);
    solution_.ift.H_yx.resize(6, static_cast<Eigen::Index>(2 * n));
    solution_.reset();
  }

  /// Number of correspondences, fixed by the objective.
  /// @return N, the number of correspondences every observation must have.
  std::size_t size() const { return objective_.size(); }

  /// Keypoints = prediction means, W_n = Sigma_n^-1.
  /// @param predictions N Gaussian keypoint predictions (means px, covariances px^2), in the
  ///   objective's order; a different count throws invalid_argument.
  /// @param initial start pose for the refiner instead of the initializer (nullptr: initialize);
  ///   R must be a rotation and t finite, else invalid_argument.
  /// @return this estimator's solution, overwritten by the next call; failures are its status.
  const Solution& estimate(const KeypointPrediction<double>& predictions, const Pose<double>* initial = nullptr) {
    observe(predictions);
    return solve(initial);
  }
  /// Ready-made regions, such as the baseline's balls: keypoints = centres, W_n = S_n^-1.
  /// @param regions N bounded keypoint regions (centres px, shapes px^2); a different count or an
  ///   unbounded region throws invalid_argument.
  /// @param initial start pose instead of the initializer (nullptr: initialize); checked as above.
  /// @return this estimator's solution, overwritten by the next call.
  const Solution& estimate(const KeypointRegions<double>& regions, const Pose<double>* initial = nullptr) {
    observe(regions);
    return solve(initial);
  }

  /// Sets all N observations from predictions (keypoint = mean, W_n = Sigma_n^-1) without solving.
  /// @param predictions N predictions; a different count throws invalid_argument.
  void observe(const KeypointPrediction<double>& predictions) {
    check_count(predictions.size(), "predictions");
    for (std::size_t n = 0; n < predictions.size(); ++n) observe(n, predictions[n].mean(), predictions[n].cov());
  }
  /// Sets all N observations from regions (keypoint = centre, W_n = S_n^-1) without solving.
  /// @param regions N keypoint regions; a different count or an unbounded region (no finite shape,
  ///   so no weight) throws invalid_argument.
  void observe(const KeypointRegions<double>& regions) {
    check_count(regions.size(), "keypoint regions");
    for (std::size_t n = 0; n < regions.size(); ++n) {
      if (!regions[n].bounded())
        detail::throw_invalid("keypoint region " + detail::to_string(n) + " is unbounded: no weight");
      observe(n, regions[n].center(), regions[n].shape());
    }
  }
  /// Keypoint n with covariance (or region shape) S, symmetric positive definite.
  /// Only for an Objective with observe(n, x, W) (a static_assert otherwise).
  /// @param n correspondence index in [0, N); out of range throws std::out_of_range.
  /// @param x keypoint position [px]; must be finite.
  /// @param S 2 x 2 covariance or shape [px^2]; must be symmetric (to 1e-9 relative) and positive
  ///   definite, else invalid_argument (the observation is then left unchanged).
  void observe(std::size_t n, const Eigen::Vector2d& x, const Eigen::Matrix2d& S) {
    static_assert(is_observable_objective<Objective>::value,
                  "the objective has no observe(n, x, W): set its keypoints yourself and call solve()");
    // Predictions and regions arrive validated; a raw call may not. A few flops, never a NaN weight.
    const double det = S(0, 0) * S(1, 1) - S(0, 1) * S(1, 0);
    if (!all_finite(x) || !all_finite(S) || !(S(0, 0) > 0.0) || !(det > 0.0) ||
        !(std::abs(S(0, 1) - S(1, 0)) <= 1e-9 * (std::abs(S(0, 0)) + std::abs(S(1, 1)))))
      detail::throw_invalid("keypoint " + detail::to_string(n) +
                            ": position not finite, or covariance not symmetric positive definite; det",
                            det);
    Eigen::Matrix2d W;
    weight_from_covariance(S, W, row_scales_.at(n));
    keypoints_[n] = x;
    objective_.observe(n, x, W);
  }

  /// The pipeline on the current observations into the estimator's own solution.
  /// @param initial start pose instead of the initializer (nullptr: initialize); R must be a
  ///   rotation and t finite, else invalid_argument.
  /// @return this estimator's solution (also solution()), overwritten by the next call.
  const Solution& solve(const Pose<double>* initial = nullptr) {
    solve_into(solution_, initial);
    return solution_;
  }

  /// The pipeline into caller-owned storage (reset first; allocation-free once its J and H_yx have
  /// 2N columns). J and H_yx are written by a successful IFT and filled with NaN on every other
  /// outcome (not filled first and then overwritten: two O(N) passes saved).
  /// @param s the solution to fill; every field is overwritten. A numerical failure is its status;
  ///   an exception (bad initial pose) propagates with s reset and its arrays NaN.
  /// @param initial start pose instead of the initializer (nullptr: initialize).
  void solve_into(Solution& s, const Pose<double>* initial = nullptr) {
    s.reset_keeping_arrays();
    try {
      run_stages(s, initial);
    } catch (...) {  // bad input: no stale J either
      s.ift.invalidate_arrays();
      throw;
    }
    if (!s.ift.ok()) s.ift.invalidate_arrays();
  }

  /// The pose region of the last solution in chart Param under `options` (rule, scales). A failed
  /// solution gives a region with status NotRun.
  /// @tparam Param rotation chart of the region: Tangent, EulerZYX or AxisAngle.
  /// @param regions the N calibrated keypoint regions Sigma_x is propagated from (px^2).
  /// @param options region rule and its calibrated scales; misused options throw invalid_argument
  ///   (check_pose_region_options) whether or not the solve succeeded.
  /// @return the region, by value (independent of later calls).
  template <class Param>
  PoseRegion<Param> region(const KeypointRegions<double>& regions, const PoseRegionOptions& options = {}) const {
    return make_pose_region<Param>(solution_, regions, options);
  }

  /// The estimator's own solution, as estimate() and solve() return it.
  /// @return the last call's solution (message "not run" before the first call).
  const Solution& solution() const { return solution_; }
  /// Writable access to the objective.
  /// @return the objective, e.g. to set keypoints of an objective without observe() before solve().
  Objective& objective() { return objective_; }
  /// Read access to the objective.
  /// @return the objective (e.g. a PinholeObjective's camera and object points).
  const Objective& objective() const { return objective_; }
  /// Writable access to the initializer.
  /// @return the initializer, e.g. GivenPoseInitializer::set_pose() between calls.
  Initializer& initializer() { return initializer_; }
  /// Read access to the stage options.
  /// @return the stage options in use.
  const Options& options() const { return options_; }
  /// Writable stage options; changes apply from the next call.
  /// @return the stage options, writable.
  Options& options() { return options_; }

 private:
  // Out of the class body, so that conformal_pose::compiled can hold it (core/common.hpp): the
  // initializer, the LM and the IFT are all below this call.
  void run_stages(Solution& s, const Pose<double>* initial);

  void check_count(std::size_t got, const char* what) const {
    if (got != objective_.size())
      detail::throw_invalid(std::string(what) + ": count does not match the objective's " +
                                detail::to_string(objective_.size()) + " correspondences",
                            got);
  }

  Objective objective_;
  Initializer initializer_;
  Options options_;
  std::vector<Eigen::Vector2d> keypoints_;
  std::vector<double> row_scales_;
  RefineWorkspace workspace_;
  Solution solution_;
};

template <class Objective, class Initializer>
void PoseEstimator<Objective, Initializer>::run_stages(Solution& s, const Pose<double>* initial) {
  if (initial) {
    if (!is_rotation(initial->R) || !all_finite(initial->t))
      detail::throw_invalid("initial pose: R is not a rotation or t is not finite; max |R^T R - I|",
                            orthonormality_error(initial->R));
    s.initial_pose = *initial;
    s.init_status = PnpStatus::Success;
    s.init_message = "given";
  } else {
    s.init_status = initializer_.initialize(keypoints_.data(), row_scales_.data(), keypoints_.size(), s.initial_pose,
                                            s.init_message);
    if (s.init_status != PnpStatus::Success) {
      s.initial_pose = Pose<double>{};
      s.status = PipelineStatus::InitializationFailed;
      s.message = std::string("initialization: ") + to_string(s.init_status) +
                  (s.init_message && *s.init_message ? std::string(": ") + s.init_message : std::string());
      return;
    }
  }
  s.refine = refine_pose(objective_, s.initial_pose, options_.refine, workspace_);
  if (!s.refine.ok()) {
    s.status = PipelineStatus::RefinementFailed;
    s.message = "refinement: " + std::string(to_string(s.refine.status)) +
                (s.refine.message.empty() ? "" : ": " + s.refine.message);
    return;
  }
  // The refiner's last linearization is at the returned pose: when its H_yy has the kind the
  // IFT asks for, it is all the IFT needs.
  if (workspace_.last.ok() && workspace_.last.kind == options_.hessian)
    ift_from_linearization(workspace_.last, s.ift, options_.ift);
  else
    ift_jacobian(objective_, s.refine.pose, s.ift, options_.ift, options_.hessian);
  if (!s.ift.ok()) {
    s.status = PipelineStatus::IftFailed;
    s.message = "IFT: " + std::string(to_string(s.ift.status)) + ": " + s.ift.message;
    return;
  }
  s.status = PipelineStatus::Success;
  s.message.clear();
}

/// The pose region of a solution: make_pose_region on its pose and J when its IFT succeeded (so
/// every stage before it did, in this call), otherwise a region with status NotRun whose message
/// names the failed stage. Throws invalid_argument for misused options either way
/// (check_pose_region_options).
/// @tparam Param rotation chart of the region: Tangent, EulerZYX or AxisAngle.
/// @param solution a solution of PoseEstimator (or a copy of one).
/// @param regions the N calibrated keypoint regions (px^2), in the objective's order.
/// @param options region rule and scales.
/// @return the region; status NotRun with infinite scales when the solution's IFT failed.
template <class Param>
PoseRegion<Param> make_pose_region(const PoseSolution& solution, const KeypointRegions<double>& regions,
                                   const PoseRegionOptions& options = {}) {
  check_pose_region_options(options);  // misuse whether or not this solve succeeded
  if (!solution.ift.ok()) {
    PoseRegion<Param> r;
    r.rule = options.rule;
    r.message = "not run: " + solution.message;
    r.rotation.scale = r.translation.scale = std::numeric_limits<double>::infinity();
    return r;
  }
  return make_pose_region<Param>(solution.pose(), solution.ift, regions, options);
}

/// The estimator of a pinhole camera: the one DeterministicPoseRegion composes, the batches solve,
/// and the CLI and Python run.
/// @tparam Loss robust loss of the whitened residuals, e.g. HuberLoss.
template <class Loss>
using PinholePoseEstimator = PoseEstimator<PinholeObjective<Loss>, EpnpInitializer>;

/// The compiled mode's pinhole estimator of one loss (core/common.hpp), defined by
/// src/pinhole_estimator.cpp, built once per built-in loss: `prefix` is `extern` for the
/// declarations a file linking conformal_pose::compiled sees, and empty for the definition.
/// Declared here, with the class, so that every file that can name the type sees them.
#define CONFORMAL_POSE_PINHOLE_ESTIMATOR_INSTANCE(prefix, Loss) \
  prefix template class PoseEstimator<PinholeObjective<Loss>, EpnpInitializer>;
#if CONFORMAL_POSE_EXTERN_INSTANCES
CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH(CONFORMAL_POSE_PINHOLE_ESTIMATOR_INSTANCE, extern)
#endif

}  // namespace conformal_pose
