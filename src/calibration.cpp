// The compiled mode (core/common.hpp): the pose-scale calibrations and the symmetric pose error.
#include "conformal_pose/calibration/pose_scale_calibration.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

namespace conformal_pose {
CONFORMAL_POSE_POSE_SCALE_CALIBRATION_INSTANCES()
CONFORMAL_POSE_SYMMETRY_INSTANCES()
}  // namespace conformal_pose
