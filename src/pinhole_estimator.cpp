// The compiled mode (core/common.hpp), for one built-in loss: PoseEstimator<PinholeObjective<Loss>,
// EpnpInitializer>, and refine_pose and ift_jacobian on PinholeObjective<Loss>. CMakeLists.txt
// compiles this file once per loss of CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS_WITH, with
// CONFORMAL_POSE_COMPILED_LOSS set, so that two cores build them side by side. Like every file of
// src/, it is compiled without CONFORMAL_POSE_COMPILED: it instantiates what it calls as a
// header-only user's file would, so both modes run the same code. The one exception is EPnP in
// double (the P3P it calls comes with it), compiled once in src/pnp.cpp for the estimators of all
// losses: it is called out of line here either way, so run_stages' code is the same with and
// without the declaration below.
#include "conformal_pose/pnp/epnp.hpp"

namespace conformal_pose {
CONFORMAL_POSE_EPNP_INSTANCE(extern, double)
}  // namespace conformal_pose

#include "conformal_pose/pipeline/pose_estimator.hpp"

#ifndef CONFORMAL_POSE_COMPILED_LOSS
#error "CMakeLists.txt compiles src/pinhole_estimator.cpp once per built-in loss, with CONFORMAL_POSE_COMPILED_LOSS set"
#endif

namespace conformal_pose {
CONFORMAL_POSE_PINHOLE_ESTIMATOR_INSTANCE(, CONFORMAL_POSE_COMPILED_LOSS)
// The estimator's stages emit these two anyway (run_stages calls them out of line; its code is the
// same with and without these lines): defining them here lets a file that calls them directly,
// as the Monte Carlo baseline does, declare them extern.
CONFORMAL_POSE_REFINE_PINHOLE_INSTANCE(, CONFORMAL_POSE_COMPILED_LOSS)
CONFORMAL_POSE_IFT_PINHOLE_INSTANCE(, CONFORMAL_POSE_COMPILED_LOSS)
}  // namespace conformal_pose
