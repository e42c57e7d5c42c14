// The compiled mode (core/common.hpp): EPnP and P3P in float (src/pnp.cpp: in double). A file of its
// own so that two cores compile the two scalars side by side.
#include "conformal_pose/pnp/epnp.hpp"

namespace conformal_pose {
CONFORMAL_POSE_EPNP_INSTANCE(, float)
CONFORMAL_POSE_P3P_INSTANCE(, float)
}  // namespace conformal_pose
