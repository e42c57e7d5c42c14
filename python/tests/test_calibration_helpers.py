"""calibrate_keypoints against a sort-based reference; heatmaps, membership and metrics on arrays."""
import math

import numpy as np
import pytest

import conformal_pose as cp


def calibration_set(M, N, seed):
    rng = np.random.default_rng(seed)
    means = rng.uniform(0, 640, size=(M, N, 2))
    A = rng.normal(size=(M, N, 2, 2)) * 2.0
    covs = A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(2)
    gt = means + rng.normal(size=(M, N, 2)) * 3.0
    return means, covs, gt


def reference_scores(means, covs, gt, score):
    d = gt - means
    det = covs[..., 0, 0] * covs[..., 1, 1] - covs[..., 0, 1] * covs[..., 1, 0]
    norm = np.linalg.norm(d, axis=-1)
    if score == "mahalanobis":
        phi = np.sqrt(np.einsum("mni,mnij,mnj->mn", d, np.linalg.inv(covs), d))
    elif score == "euclidean":
        phi = norm
    elif score == "paper-det":
        phi = norm / np.sqrt(det)
    else:  # scale
        phi = norm / det ** 0.25
    return phi.max(axis=1)


def reference_quantile(scores, eps, rule):
    n = len(scores)
    s = np.sort(scores)
    if rule == "exact":
        v = (n + 1) - (n + 1) * eps
        k = math.ceil(round(v, 9)) if abs(v - round(v)) < 1e-9 else math.ceil(v)
    else:
        m = math.floor(round(n * eps, 9))
        if m < 1:
            return n + 1, math.inf
        k = n - m + 1
    k = max(k, 1)
    return (k, s[k - 1]) if k <= n else (n + 1, math.inf)


@pytest.mark.parametrize("score", ["mahalanobis", "euclidean", "paper-det", "scale"])
@pytest.mark.parametrize("M,eps", [(200, 0.1), (57, 0.13), (9, 0.1), (19, 0.05), (1000, 0.3)])
@pytest.mark.parametrize("rule", ["exact", "paper"])
def test_calibrate_keypoints_matches_sort_reference(score, M, eps, rule):
    means, covs, gt = calibration_set(M, 7, seed=M)
    c = cp.calibrate_keypoints(means, covs, gt, eps, score=score, rule=rule)
    ref = reference_scores(means, covs, gt, score)
    np.testing.assert_allclose(c.scores, ref, rtol=1e-12)
    k, q = reference_quantile(ref, eps, rule)
    assert c.n == M and c.rank == k, (c.rank, k)
    assert c.finite == math.isfinite(q)
    if c.finite:
        assert c.quantile == pytest.approx(q, rel=1e-12)
        assert c.quantile in c.scores
    else:
        assert math.isinf(c.quantile)
    assert c.coverage_lower == pytest.approx(1 - eps)
    assert c.coverage_lower <= c.coverage_upper <= 1.0


def test_rank_boundary_200_at_0_1_is_181():
    means, covs, gt = calibration_set(200, 4, seed=1)
    assert cp.calibrate_keypoints(means, covs, gt, 0.1).rank == 181


def test_keypoint_regions_and_coverage():
    means, covs, gt = calibration_set(300, 5, seed=4)
    c = cp.calibrate_keypoints(means, covs, gt, 0.2)
    covered = cp.keypoints_covered(means, covs, gt, c)
    # On its own calibration set the quantile covers at least rank instances (ties aside).
    assert covered.sum() >= c.rank
    r = cp.keypoint_regions(means, covs, c.quantile, "mahalanobis")
    np.testing.assert_allclose(r["shape"], c.quantile ** 2 * covs, rtol=1e-12)
    inside = cp.keypoints_in_regions(r["center"], r["shape"], gt)
    assert (inside["all"] == covered).all()
    assert inside["each"].shape == (300, 5)


def test_gaussians_from_heatmaps():
    H, W = 64, 80
    v, u = np.mgrid[0:H, 0:W]
    mu = np.array([[30.3, 20.7], [50.0, 40.25]])
    S = np.array([[[9.0, 2.0], [2.0, 4.0]], [[2.0, 0.0], [0.0, 2.0]]])
    maps = np.zeros((1, 2, H, W))
    for n in range(2):
        d = np.stack([u - mu[n, 0], v - mu[n, 1]], axis=-1)
        maps[0, n] = np.exp(-0.5 * np.einsum("hwi,ij,hwj->hw", d, np.linalg.inv(S[n]), d))
    means, covs = cp.gaussians_from_heatmaps(maps.astype(np.float32))
    np.testing.assert_allclose(means[0], mu, atol=1e-3)
    np.testing.assert_allclose(covs[0], S + np.eye(2) / 12.0, atol=1e-2)
    m1, c1 = cp.gaussians_from_heatmaps(maps)
    m4, c4 = cp.gaussians_from_heatmaps(maps, stride=4.0, offset=1.5)
    np.testing.assert_allclose(m4, 4.0 * m1 + 1.5, rtol=1e-12)
    np.testing.assert_allclose(c4, 16.0 * c1, rtol=1e-12)
    with pytest.raises(ValueError, match=r"heatmaps\[0, 1\]: no positive mass"):
        cp.gaussians_from_heatmaps(np.concatenate([maps[:, :1], -maps[:, 1:]], axis=1))
    with pytest.raises(ValueError, match="heatmaps"):
        cp.gaussians_from_heatmaps(maps[0])


def test_metrics_on_arrays():
    m = cp.method_metrics(accurate=[1, 1, 0, 1], kpt_covered=[1, 0, 1, 1], mean_radius_px=[2.0, 4.0, 6.0, 8.0],
                          rot_inside=[1, 1, 1, 0], rot_volume=[1e3, 2e3, 1e9, 3e3],
                          trans_inside=[1, 1, 0, 1], trans_volume=[1e-3, 3e-3, 1e-3, math.inf])
    assert m["acc"] == 0.75 and m["eta_kpt"] == 0.75 and m["mean_radius_px"] == 5.0
    assert m["eta_R"] == 0.5            # instance 2 is Out (over tau_R), instance 3 is not inside
    assert m["out_R"] == 1 and m["out_t"] == 1
    assert m["V_R_1e3deg3"] == pytest.approx(2.0)
    assert m["V_t_1e-3m3"] == pytest.approx(5.0 / 3.0)
    assert m["eta_t"] == 0.5
    assert m["instances"] == 4
    with pytest.raises(ValueError, match="rot_volume"):
        cp.method_metrics([1], [1], [1.0], [1], [float("nan")], [1], [1.0])
    assert (cp.accurate([4.9, 5.0, math.inf]) == [True, False, False]).all()
    # the events may be bool arrays, as accurate() and the membership tests return them; volumes may not
    flags = np.array([True, True, False, True])
    same = cp.method_metrics(accurate=flags, kpt_covered=[1, 0, 1, 1], mean_radius_px=[2.0, 4.0, 6.0, 8.0],
                             rot_inside=np.array([1, 1, 1, 0], dtype=bool), rot_volume=[1e3, 2e3, 1e9, 3e3],
                             trans_inside=[1, 1, 0, 1], trans_volume=[1e-3, 3e-3, 1e-3, math.inf])
    assert same == m
    with pytest.raises(ValueError, match="rot_volume: expected a real floating-point or integer array, got dtype bool"):
        cp.method_metrics([1], [1], [1.0], [1], np.array([True]), [1], [1.0])
    lo, hi = cp.binomial_interval(90, 100)
    assert lo < 0.9 < hi


def test_reprojection_error_and_pose_membership():
    K = np.array([[572.4114, 0, 325.2611], [0, 573.57043, 242.04899], [0, 0, 1.0]])
    rng = np.random.default_rng(5)
    P = rng.uniform(-0.1, 0.1, size=(9, 3))
    B = 50
    R = np.repeat(np.eye(3)[None], B, 0)
    t = np.tile([0.02, -0.01, 1.0], (B, 1))
    x = (K @ (P.T + t[0][:, None])).T
    x = x[:, :2] / x[:, 2:]
    cov = np.repeat(np.repeat((4.0 * np.eye(2))[None, None], 9, 1), B, 0)
    means = x[None] + rng.normal(size=(B, 9, 2)) * 2.0
    err = cp.mean_reprojection_error_px(K, P, R, t, means)
    assert err.shape == (B,) and (err > 0).all()
    est = cp.PoseEstimator(K, P, rotation="euler-zyx")
    res = est.estimate(means, cov, quantile=3.0, region="linearized")
    inside = cp.pose_region_contains(res, R, t)
    # Linearized regions at a generous keypoint quantile hold the truth for most instances.
    assert inside["pose"].mean() > 0.8
    assert ((inside["rotation"] & inside["translation"]) == inside["pose"]).all()
    # The estimate itself is always inside its own region.
    self_in = cp.pose_region_contains(res, res["R"], res["t_m"])
    assert self_in["pose"][res["ok"]].all()
