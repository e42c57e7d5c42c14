/// @file
/// Umbrella header: the whole deterministic pipeline, in pipeline order. Baselines (qhull) and the
/// evaluation replicas are not included; include them from baselines/ and evaluation/.
#pragma once

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/scalar.hpp"

// 1. predictions and their calibrated regions
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"

// 2. geometry
#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/axis_angle.hpp"
#include "conformal_pose/rotation/parameterization.hpp"

// 3. PnP
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/pnp/objective.hpp"
#include "conformal_pose/pnp/p3p.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/refine.hpp"

// 4. implicit differentiation
#include "conformal_pose/ift/local_chart.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/ift_fast.hpp"

// 5. pose regions
#include "conformal_pose/propagation/ellipsoid.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/propagation/pose_region.hpp"

// 6. everything chained
#include "conformal_pose/pipeline/deterministic_region.hpp"

// 7. evaluation metrics
#include "conformal_pose/metrics/metrics.hpp"
