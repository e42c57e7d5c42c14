/// @file
/// Umbrella header: the whole deterministic pipeline, in pipeline order. Baselines (qhull) and the
/// evaluation replicas are not included; include them from baselines/ and evaluation/.
#pragma once

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"

// 1. predictions and their calibrated regions
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"

// 2. geometry
#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/rotation/so3.hpp"

// 3. PnP
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/pnp/objective.hpp"
