/// @file
/// The estimator of a pinhole camera, PoseEstimator<PinholeObjective<Loss>, EpnpInitializer>: the
/// one DeterministicPoseRegion composes, the batches solve, and the CLI and Python run. Including
/// this header (rather than its three parts) is what lets a file that links conformal_pose::compiled
/// use the compiled estimators of the built-in losses (CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS) instead of
/// compiling EPnP, the LM, the IFT and the kernel itself (core/common.hpp says how).
///
/// Read next: `pipeline/pose_estimator.hpp` (the estimator) and `pipeline/deterministic_region.hpp`
/// (the estimator with the region as its last stage).
#pragma once

#include "conformal_pose/objective/losses.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pnp/initializers.hpp"

namespace conformal_pose {

/// The pinhole estimator of loss Loss.
/// @tparam Loss robust loss of the whitened residuals, e.g. HuberLoss.
template <class Loss>
using PinholePoseEstimator = PoseEstimator<PinholeObjective<Loss>, EpnpInitializer>;

/// The compiled mode's instance for one loss, defined by src/pinhole_estimator.cpp (built once per
/// built-in loss): `prefix` is `extern` for the declarations a file linking conformal_pose::compiled
/// sees, and empty for the definition.
#define CONFORMAL_POSE_PINHOLE_ESTIMATOR_INSTANCE(prefix, Loss) \
  prefix template class PoseEstimator<PinholeObjective<Loss>, EpnpInitializer>;
#if CONFORMAL_POSE_EXTERN_INSTANCES
#define CONFORMAL_POSE_EXTERN_LOSS(Loss) CONFORMAL_POSE_PINHOLE_ESTIMATOR_INSTANCE(extern, Loss)
CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS(CONFORMAL_POSE_EXTERN_LOSS)
#undef CONFORMAL_POSE_EXTERN_LOSS
#endif

}  // namespace conformal_pose
