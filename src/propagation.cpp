// The compiled mode (core/common.hpp): the pose regions of every built-in chart.
#include "conformal_pose/propagation/pose_region.hpp"

namespace conformal_pose {
CONFORMAL_POSE_POSE_REGION_INSTANCES()
#define CONFORMAL_POSE_DEFINE_CHART(Param) CONFORMAL_POSE_POSE_REGION_CHART_INSTANCES(, Param)
CONFORMAL_POSE_FOR_EACH_BUILTIN_CHART(CONFORMAL_POSE_DEFINE_CHART)
}  // namespace conformal_pose
