// The compiled mode (core/common.hpp): the IFT from a linearization.
#include "conformal_pose/ift/ift.hpp"

namespace conformal_pose {
CONFORMAL_POSE_IFT_INSTANCES()
}  // namespace conformal_pose
