// The compiled mode (core/common.hpp): the pose regions of every built-in chart.
#include "conformal_pose/propagation/pose_region.hpp"

namespace conformal_pose {
CONFORMAL_POSE_POSE_REGION_INSTANCES()
CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART_WITH(CONFORMAL_POSE_POSE_REGION_CHART_INSTANCES, )
}  // namespace conformal_pose
