// The compiled mode (core/common.hpp): PoseEstimator<PinholeObjective<Loss>, EpnpInitializer> for
// one built-in loss. CMakeLists.txt compiles this file once per loss of
// CONFORMAL_POSE_FOR_EACH_BUILTIN_LOSS, with CONFORMAL_POSE_COMPILED_LOSS set, so that two cores
// build them side by side. Like every file of src/, it is compiled without CONFORMAL_POSE_COMPILED:
// it instantiates what it calls as a header-only user's file would, so both modes run the same code.
#include "conformal_pose/pipeline/pinhole_estimator.hpp"

#ifndef CONFORMAL_POSE_COMPILED_LOSS
#error "CMakeLists.txt compiles src/pinhole_estimator.cpp once per built-in loss, with CONFORMAL_POSE_COMPILED_LOSS set"
#endif

namespace conformal_pose {
CONFORMAL_POSE_PINHOLE_ESTIMATOR_INSTANCE(, CONFORMAL_POSE_COMPILED_LOSS)
}  // namespace conformal_pose
