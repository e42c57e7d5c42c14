/// @file
/// Umbrella header: the whole deterministic pipeline, in layer order (docs/design.md 7). Baselines (qhull) and the
/// evaluation replicas are not included; include them from baselines/ and evaluation/, and the SVG picture of
/// an instance from visualization/instance_svg.hpp.
/// Including only the headers a program uses compiles faster.
///
/// Read next: `pipeline/deterministic_region.hpp` (the method end to end in one class) and
/// `pipeline/pose_estimator.hpp` (the estimator it composes, for any objective and initializer).
#pragma once

#include "conformal_pose/core/common.hpp"
#include "conformal_pose/core/kernel_isa.hpp"
#include "conformal_pose/core/names.hpp"
#include "conformal_pose/core/pose.hpp"
#include "conformal_pose/core/scalar.hpp"
#include "conformal_pose/core/types.hpp"
#include "conformal_pose/core/version.hpp"

// 1. geometry
#include "conformal_pose/camera/camera_contract.hpp"
#include "conformal_pose/camera/pinhole.hpp"
#include "conformal_pose/camera/radial_tangential.hpp"
#include "conformal_pose/rotation/so3.hpp"
#include "conformal_pose/rotation/euler_zyx.hpp"
#include "conformal_pose/rotation/axis_angle.hpp"
#include "conformal_pose/rotation/parameterization.hpp"
#include "conformal_pose/rotation/tangent_chart.hpp"
#include "conformal_pose/rotation/symmetry.hpp"

// 2. predictions, their calibrated regions, and the pose-scale calibration
#include "conformal_pose/keypoints/heatmap.hpp"
#include "conformal_pose/keypoints/keypoint_gaussian.hpp"
#include "conformal_pose/keypoints/keypoint_region.hpp"
#include "conformal_pose/scores/nonconformity_scores.hpp"
#include "conformal_pose/calibration/conformal_quantile.hpp"
#include "conformal_pose/calibration/keypoint_calibrator.hpp"
#include "conformal_pose/calibration/pose_scale_calibration.hpp"

// 3. the objective and its linearization (what pnp/ and ift/ consume)
#include "conformal_pose/objective/losses.hpp"
#include "conformal_pose/objective/reprojection_term.hpp"
#include "conformal_pose/objective/linearization.hpp"
#include "conformal_pose/objective/pose_objective.hpp"
#include "conformal_pose/objective/pinhole_objective.hpp"
#include "conformal_pose/objective/term_objective.hpp"

// 4. PnP (initializers, refinement) and implicit differentiation
#include "conformal_pose/pnp/pnp_status.hpp"
#include "conformal_pose/pnp/p3p.hpp"
#include "conformal_pose/pnp/epnp.hpp"
#include "conformal_pose/pnp/initializers.hpp"
#include "conformal_pose/pnp/refine.hpp"
#include "conformal_pose/ift/ift.hpp"
#include "conformal_pose/ift/ift_dynamic.hpp"
#include "conformal_pose/ift/ift_adjoint.hpp"

// 5. pose regions
#include "conformal_pose/propagation/ellipsoid.hpp"
#include "conformal_pose/propagation/pose_covariance.hpp"
#include "conformal_pose/propagation/joint_region.hpp"
#include "conformal_pose/propagation/pose_region.hpp"

// 6. the estimator, and the classic pipeline
#include "conformal_pose/pipeline/pose_estimator.hpp"
#include "conformal_pose/pipeline/pose_calibration.hpp"
#include "conformal_pose/pipeline/deterministic_region.hpp"
#include "conformal_pose/pipeline/thread_pool.hpp"
#include "conformal_pose/pipeline/batch.hpp"
#include "conformal_pose/pipeline/correspondence_batch.hpp"
#include "conformal_pose/pipeline/front_end.hpp"

// 7. evaluation metrics
#include "conformal_pose/metrics/metrics.hpp"
