// The compiled mode (core/common.hpp): EPnP and P3P in double (src/pnp_float.cpp: in float, compiled
// beside it). The estimator of every built-in loss (src/pinhole_estimator.cpp) and a file that calls
// epnp() itself share them.
#include "conformal_pose/pnp/epnp.hpp"

namespace conformal_pose {
CONFORMAL_POSE_EPNP_INSTANCE(, double)
CONFORMAL_POSE_P3P_INSTANCE(, double)
}  // namespace conformal_pose
