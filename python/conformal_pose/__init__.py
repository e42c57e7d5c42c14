"""conformal_pose: deterministic 6D pose confidence regions with conformal coverage.

The C++ core (header-only, Eigen) through pybind11; names and keys as in docs/design.md section 8.
Arrays may be float32 or float64 (any layout: they are copied to C-contiguous float64); results are
float64. Batch calls release the GIL and run on ``threads`` threads (0 = all cores); results do not
depend on the thread count. Bad input raises ValueError naming the argument; a numerical failure of
one item is its ``status`` (``"success"`` or the failing stage), never an exception.
"""
from typing import TYPE_CHECKING, Any, Optional, Union

import numpy as _np
from numpy.typing import ArrayLike, NDArray

from ._core import (  # noqa: F401
    ACCURACY_THRESHOLD_PX,
    KERNEL_ISAS,
    LOSS_PARAMETER_DEFAULTS,
    LOSS_PARAMETERS,
    LOSSES,
    QUANTILE_RULES,
    REGION_RULES,
    ROTATIONS,
    SCORES,
    __version__,
    ConformalQuantile,
    InvalidArgument,
    PoseEstimator,
    PoseScaleCalibration,
    SymmetryGroup,
    binomial_interval,
    calibrate_keypoints,
    gaussians_from_heatmaps,
    instance_svg,
    kernel_isa,
    keypoint_regions,
    keypoints_in_regions,
    limit_kernel_isa,
    mean_reprojection_error_px,
    method_metrics,
    pnp_batch,
    pnp_batch_backward,
    pose_errors,
    pose_region_contains,
)
from ._types import (  # noqa: F401
    KeypointRegionsResult,
    KeypointsInRegionsResult,
    MethodMetricsResult,
    PoseCalibrationDict,
    PoseContainsResult,
    PoseErrorsResult,
    PnpGradients,
    PoseResult,
)

__all__ = [
    "ACCURACY_THRESHOLD_PX", "KERNEL_ISAS", "LOSS_PARAMETERS", "LOSS_PARAMETER_DEFAULTS", "LOSSES", "QUANTILE_RULES",
    "REGION_RULES", "ROTATIONS", "SCORES", "__version__", "ConformalQuantile", "InvalidArgument", "PoseEstimator",
    "PoseScaleCalibration", "SymmetryGroup", "accurate", "binomial_interval", "calibrate_keypoints",
    "gaussians_from_heatmaps", "instance_svg", "kernel_isa", "keypoint_regions", "keypoints_covered",
    "keypoints_in_regions", "limit_kernel_isa", "mean_reprojection_error_px", "method_metrics", "pnp_batch",
    "pnp_batch_backward", "pose_errors", "pose_region_contains", "KeypointRegionsResult", "KeypointsInRegionsResult",
    "MethodMetricsResult", "PoseCalibrationDict", "PoseContainsResult", "PoseErrorsResult", "PnpGradients", "PoseResult",
]

# The old names of two classes, kept for one release (CHANGELOG.md); each use warns. Type checkers
# see the two aliases, not a module __getattr__ (which would make every misspelt name Any).
_DEPRECATED = {"KeypointCalibration": "ConformalQuantile", "PoseCalibration": "PoseScaleCalibration"}
if TYPE_CHECKING:
    KeypointCalibration = ConformalQuantile
    PoseCalibration = PoseScaleCalibration
else:
    def __getattr__(name: str) -> Any:
        new = _DEPRECATED.get(name)
        if new is None:
            raise AttributeError(f"module 'conformal_pose' has no attribute '{name}'")
        import warnings
        warnings.warn(f"conformal_pose.{name} is deprecated: use conformal_pose.{new}", DeprecationWarning,
                      stacklevel=2)
        return globals()[new]


def accurate(mean_error_px: ArrayLike, threshold_px: float = ACCURACY_THRESHOLD_PX) -> NDArray[_np.bool_]:
    """Acc's per-instance test: mean_error_px[B] (px, inf allowed) strictly below the threshold (5 px); [B] bool."""
    e = _np.asarray(mean_error_px, dtype=_np.float64)
    if _np.isnan(e).any() or (e < 0).any():
        raise ValueError("mean_error_px: must be >= 0 (inf allowed), got NaN or a negative value")
    if not (threshold_px > 0 and _np.isfinite(threshold_px)):
        raise ValueError("threshold_px: must be positive and finite")
    return e < threshold_px


def keypoints_covered(means: ArrayLike, covs: ArrayLike, keypoints_gt: ArrayLike,
                      quantile: Union[float, ConformalQuantile], score: Optional[str] = None) -> NDArray[_np.bool_]:
    """eta_kpt's event per instance: all true keypoints inside their calibrated regions, [B] bool.

    means[B,N,2], covs[B,N,2,2] (px, px^2), keypoints_gt[B,N,2] (px), or [B,G,N,2] for a symmetric
    object (SymmetryGroup.project_keypoints: covered when some equivalent's keypoints all are);
    ``quantile`` is a float or the result of calibrate_keypoints (whose score is then used)."""
    if isinstance(quantile, ConformalQuantile):
        if score is not None and score != quantile.score:
            raise ValueError(f"score: '{score}' does not match the calibration's score '{quantile.score}'")
        score, quantile = quantile.score, quantile.quantile
    regions = keypoint_regions(means, covs, quantile, score or "mahalanobis")
    return keypoints_in_regions(regions["center"], regions["shape"], keypoints_gt)["all"]
