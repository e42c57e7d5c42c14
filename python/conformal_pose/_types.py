"""The result dicts of conformal_pose as TypedDicts (for type checkers and IDEs; at run time they are
plain dicts). Shapes: B items, N keypoints; rotations in the chart named by ``rotation`` (degrees),
translations in metres."""
from typing import List, Optional, Tuple, TypedDict

import numpy as np
from numpy.typing import NDArray

__all__ = ["PoseResult", "KeypointRegionsResult", "KeypointsInRegionsResult", "PoseContainsResult",
           "MethodMetricsResult", "PoseCalibrationDict", "PoseErrorsResult", "PnpGradients", "Float64Array"]

Float64Array = NDArray[np.float64]


class _PoseResultAlways(TypedDict):
    R: Float64Array                 # [B,3,3]
    t_m: Float64Array               # [B,3], metres
    gradient_norm: Float64Array     # [B], |dO/dy| at the returned pose
    status: NDArray[np.str_]        # [B], "success" or the failing stage
    ok: NDArray[np.bool_]           # [B]
    message: List[str]              # [B], empty on success
    rotation: str                   # the rotation chart
    region: Optional[str]           # the region rule (None: pnp_batch without quantile)


class PoseResult(_PoseResultAlways, total=False):
    """PoseEstimator.estimate / estimate_balls and pnp_batch: the regions' keys when regions were made,
    J_pose_keypoints and H_yy with pose_jacobian=True (pnp_batch: H_yy always), the joint_* keys for
    region="joint"."""
    euler_zyx_deg: Float64Array          # [B,3] (yaw, pitch, roll)
    jacobian: Float64Array               # [B,6,2N] dy/dx, rotation chart (deg) then t (m)
    pose_covariance: Float64Array        # [B,6,6] Sigma_y in (chart deg, m)
    rotation_center: Float64Array        # [B,3]
    rotation_shape: Float64Array         # [B,3,3]
    rotation_scale: Float64Array         # [B], +inf: unbounded
    rotation_volume_deg3: Float64Array   # [B]
    translation_center: Float64Array     # [B,3]
    translation_shape: Float64Array      # [B,3,3]
    translation_scale: Float64Array      # [B]
    translation_volume_m3: Float64Array  # [B]
    joint_center: Float64Array           # [B,6]
    joint_shape: Float64Array            # [B,6,6]
    joint_scale: Float64Array            # [B]
    joint_volume_deg3_m3: Float64Array   # [B]
    J_pose_keypoints: Float64Array       # [B,6,2N] the IFT Jacobian: tangent delta (rad) then t (m)
    J_tangent: Float64Array              # deprecated key of J_pose_keypoints (one release)
    H_yy: Float64Array                   # [B,6,6] the objective's Hessian (tangent chart)
    region_status: NDArray[np.str_]      # [B]
    near_singularity: NDArray[np.bool_]  # [B]


class KeypointRegionsResult(TypedDict):
    """keypoint_regions: the calibrated keypoint ellipses {x : (x - center)^T shape^-1 (x - center) <= 1}."""
    center: Float64Array          # [B,N,2] px
    shape: Float64Array           # [B,N,2,2] px^2 (inf when unbounded)
    mean_radius_px: Float64Array  # [B]


class KeypointsInRegionsResult(TypedDict):
    """keypoints_in_regions: each true keypoint inside its region, and all of an instance's (eta_kpt's event);
    with keypoints_gt[B,G,N,2], per equivalent, and all[B] when some equivalent's are all inside."""
    each: NDArray[np.bool_]  # [B,N], or [B,G,N]
    all: NDArray[np.bool_]   # [B]


class PoseContainsResult(TypedDict):
    """pose_region_contains: the true pose (with symmetries: some equivalent) inside the rotation,
    translation and whole-pose regions."""
    rotation: NDArray[np.bool_]     # [B]
    translation: NDArray[np.bool_]  # [B]
    pose: NDArray[np.bool_]         # [B]


class PoseErrorsResult(TypedDict):
    """pose_errors: per instance, the errors against the truth (with symmetries: the nearest equivalent's)."""
    rotation_deg: Float64Array   # [B] geodesic angle, degrees
    translation_m: Float64Array  # [B] |t - t_gt|, m


MethodMetricsResult = TypedDict("MethodMetricsResult", {
    "acc": float, "eta_kpt": float, "mean_radius_px": float, "eta_R": float, "eta_t": float,
    "eta_R_tangent": float, "V_R_1e3deg3": Optional[float], "V_t_1e-3m3": Optional[float],
    "out_R": float, "out_t": float, "instances": int, "us_per_instance": float})
MethodMetricsResult.__doc__ = "method_metrics: the paper's metrics (sec. 4.2), the keys of results.json."


class PoseCalibrationDict(TypedDict):
    """PoseScaleCalibration.as_dict(): the keys of `conformal-pose calibrate-pose`'s file (inf for null)."""
    epsilon: float
    n: int
    rotation_scale: float
    translation_scale: float
    finite: bool
    joint_scale: float
    joint_block_weights: Tuple[float, float]
    joint_finite: bool
    joint_product_scales: Tuple[float, float]
    joint_product_finite: bool
    failed_instances: int
    rotation: str
    score: str


class PnpGradients(TypedDict, total=False):
    """pnp_batch_backward: the gradients named by its wrt, each of its input's shape."""
    x2d: Float64Array       # [B,N,2] dL/dx2d, per px
    cov: Float64Array       # [B,N,2,2] dL/dcov on symmetric changes (symmetric), per px^2
    weights: Float64Array   # [B,N] dL/dweights
    x3d: Float64Array       # [N,3] or [B,N,3] dL/dx3d, per m (shared: summed over the items)
    K: Float64Array         # [3,3] or [B,3,3] dL/dK, per px: fx, skew, cx, fy, cy (constant entries 0)
