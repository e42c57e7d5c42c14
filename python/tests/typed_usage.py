"""A typed user script that calls the whole public API: test_typing.py runs mypy --strict on it
(so the stubs must say what each call takes and returns) and then runs it."""
import math
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
from numpy.typing import NDArray

import conformal_pose as cp
import conformal_pose.torch as cpt

Array = NDArray[np.float64]


def rotation_z(angle: float) -> Array:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def project(K: Array, P: Array, R: Array, t: Array) -> Array:
    X = P @ R.T + t
    uv = X @ K.T
    out: Array = uv[:, :2] / uv[:, 2:3]
    return out


def scene(M: int, seed: int) -> Tuple[Array, ...]:
    """M images of an 8-point object 1 m away: means[M,N,2], covs[M,N,2,2], truth, R_gt, t_gt, K, P."""
    rng = np.random.default_rng(seed)
    K = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])
    P = 0.1 * np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    R_gt = np.stack([rotation_z(0.1 * i) for i in range(M)])
    t_gt = np.tile(np.array([0.0, 0.0, 1.0]), (M, 1))
    truth = np.stack([project(K, P, R_gt[i], t_gt[i]) for i in range(M)])
    means = truth + rng.normal(0.0, 1.0, truth.shape)
    covs = np.broadcast_to(np.eye(2), (M, len(P), 2, 2)).copy()
    return means, covs, truth, R_gt, t_gt, K, P


def main() -> None:
    means, covs, truth, R_gt, t_gt, K, P = scene(60, 1)
    names: List[Tuple[str, ...]] = [cp.REGION_RULES, cp.QUANTILE_RULES, cp.SCORES, cp.ROTATIONS, cp.LOSSES,
                                    cp.KERNEL_ISAS]
    isa: str = cp.kernel_isa()
    assert isa in cp.KERNEL_ISAS and cp.limit_kernel_isa(cp.limit_kernel_isa("baseline")) == "baseline"
    defaults: Dict[str, float] = cp.LOSS_PARAMETER_DEFAULTS
    assert all(names) and cp.LOSS_PARAMETERS["huber"] in defaults and cp.__version__

    kcal: cp.ConformalQuantile = cp.calibrate_keypoints(means, covs, truth, epsilon=0.2, score="mahalanobis")
    q: float = kcal.quantile
    assert kcal.n == 60 and kcal.rank <= kcal.n + 1 and kcal.coverage_lower < kcal.coverage_upper
    est = cp.PoseEstimator(K, P, loss="huber", huber_delta=1.345, rotation="tangent")
    assert len(est) == 8 and est.loss == "huber" and est.huber_delta == est.loss_parameter
    assert est.camera_K.shape == (3, 3) and est.keypoints_3d_m.shape == (8, 3) and est.rotation == "tangent"
    pcal: cp.PoseScaleCalibration = est.calibrate_pose(means, covs, R_gt, t_gt, quantile=kcal, epsilon=0.2)
    scales: Tuple[float, float] = pcal.joint_block_weights
    saved: cp.PoseCalibrationDict = pcal.as_dict()
    assert scales[0] > 0 and saved["n"] == pcal.n and pcal.rotation == saved["rotation"]

    res: cp.PoseResult = est.estimate(means[:4], covs[:4], quantile=kcal, region="joint", pose_calibration=pcal,
                                      pose_jacobian=True)
    J: Array = res["J_pose_keypoints"]
    assert J.shape == (4, 6, 16) and bool(res["ok"].all())
    inside: cp.PoseContainsResult = cp.pose_region_contains(res, R_gt[:4], t_gt[:4])
    balls = est.estimate_balls(means[:4], np.full((4, 8), 3.0), region="pose-conformal", pose_calibration=saved)
    raw = cp.pnp_batch(means[:4], P, K, cov=covs[:4], loss="cauchy", cauchy_scale=2.0, quantile=q)

    regions: cp.KeypointRegionsResult = cp.keypoint_regions(means, covs, q)
    hits: cp.KeypointsInRegionsResult = cp.keypoints_in_regions(regions["center"], regions["shape"], truth)
    covered = cp.keypoints_covered(means, covs, truth, kcal)
    assert bool((covered == hits["all"]).all())
    error: Array = cp.mean_reprojection_error_px(K, P, res["R"], res["t_m"], truth[:4])
    metrics: cp.MethodMetricsResult = cp.method_metrics(
        cp.accurate(error), covered[:4], regions["mean_radius_px"][:4], inside["rotation"],
        res["rotation_volume_deg3"], inside["translation"], res["translation_volume_m3"])
    lower, upper = cp.binomial_interval(int(covered.sum()), len(covered))
    heatmaps = np.zeros((1, 8, 5, 5))
    heatmaps[..., 2, 3] = 1.0
    hm_means, hm_covs = cp.gaussians_from_heatmaps(heatmaps, stride=4.0)
    assert metrics["instances"] == 4 and 0.0 <= lower <= upper <= 1.0 and hm_means.shape == (1, 8, 2)
    assert hm_covs.shape == (1, 8, 2, 2) and balls["status"].shape == (4,) and raw["region"] == "unit"

    group = cp.SymmetryGroup(discrete=np.diag([-1.0, -1.0, 1.0, 1.0])[None])
    equivalents: Array = group.project_keypoints(K, P, R_gt[:4], t_gt[:4])
    q_sym: cp.ConformalQuantile = cp.calibrate_keypoints(means[:4], covs[:4], equivalents, 0.25)
    errors: cp.PoseErrorsResult = cp.pose_errors(res["R"], res["t_m"], R_gt[:4], t_gt[:4], symmetries=group)
    some: cp.PoseContainsResult = cp.pose_region_contains(res, R_gt[:4], t_gt[:4], symmetries=group)
    svg: str = cp.instance_svg(K, P, (640, 480), result=res, index=0, means=means[:4], R_gt=R_gt[:4], t_gt=t_gt[:4])
    assert len(group) == 2 and q_sym.n == 4 and errors["rotation_deg"].shape == (4,) and svg.startswith("<?xml")
    assert some["pose"].shape == (4,)

    R, t, info = cpt.pnp(torch.tensor(means[:4]), torch.tensor(P), torch.tensor(K), quantile=q, pose_jacobian=True)
    pose_in: Dict[str, torch.Tensor] = cpt.region_contains(R, t, info, R_gt[:4], t_gt[:4])
    info_J: Optional[torch.Tensor] = info["J_pose_keypoints"]
    assert info_J is not None and info_J.shape == (4, 6, 16)
    assert pose_in["pose"].shape == (4,) and info["status"][0] == "success"
    grads: cp.PnpGradients = cp.pnp_batch_backward(means[:4], P, K, raw["R"], raw["t_m"], raw["H_yy"],
                                                   np.ones((4, 6)), cov=covs[:4], loss="cauchy", cauchy_scale=2.0)
    gx: Array = grads["x2d"]
    assert gx.shape == (4, 8, 2) and grads["cov"].shape == (4, 8, 2, 2)


if __name__ == "__main__":
    main()
