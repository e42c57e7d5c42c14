"""Batch behaviour: statuses per item, thread-count independence, dtypes and layouts, bad input."""
import math
import os

import numpy as np
import pytest

import conformal_pose as cp
from conftest import duck_arrays

REPO_PYTHON = os.path.realpath(os.path.join(os.path.dirname(__file__), ".."))


def test_the_installed_copy_is_tested():
    where = os.path.realpath(cp.__file__)
    if os.environ.get("CONFORMAL_POSE_EXPECT_INSTALLED") == "1":
        assert "dist-packages" in where or "site-packages" in where, where
        assert not where.startswith(REPO_PYTHON), where
    prefix = os.environ.get("CONFORMAL_POSE_EXPECT_PREFIX")
    if prefix:  # the test command's venv: not a copy installed elsewhere
        assert where.startswith(os.path.realpath(prefix) + os.sep), (where, prefix)


def scene(duck, B, seed=3, sigma=1.0):
    K, P, centers, radii = duck_arrays(duck)
    rng = np.random.default_rng(seed)
    means = centers[None] + rng.normal(0.0, sigma, size=(B,) + centers.shape)
    covs = np.zeros((B, len(P), 2, 2))
    covs[..., 0, 0] = (radii / 3.0) ** 2
    covs[..., 1, 1] = (radii / 2.5) ** 2
    covs[..., 0, 1] = covs[..., 1, 0] = 0.3 * (radii / 3.0) * (radii / 2.5)
    return K, P, means, covs


def same(a, b):
    return np.array_equal(a, b, equal_nan=True) if np.asarray(a).dtype.kind == "f" else np.array_equal(a, b)


def degenerate_batch(duck, B=24):
    K, P, means, covs = scene(duck, B)
    means[5] = means[5, :1]                      # all keypoints coincident: EPnP cannot start
    means[11, :, 1] = means[11, 0, 1]            # all keypoints on one image row: a hard, possibly failing item
    return K, P, means, covs


def test_results_do_not_depend_on_the_thread_count(duck):
    K, P, means, covs = degenerate_batch(duck, 64)
    est = cp.PoseEstimator(K, P, rotation="euler-zyx")
    ref = est.estimate(means, covs, quantile=3.0, region="linearized", threads=1, pose_jacobian=True)
    for threads in (2, 3, 7, 0):
        res = est.estimate(means, covs, quantile=3.0, region="linearized", threads=threads, pose_jacobian=True)
        for k, v in ref.items():
            if isinstance(v, np.ndarray):
                assert same(res[k], v), f"{k} differs at threads={threads}"
            else:
                assert res[k] == v, k


def test_one_failed_item_is_a_status_not_an_exception(duck):
    K, P, means, covs = degenerate_batch(duck)
    est = cp.PoseEstimator(K, P)
    res = est.estimate(means, covs, quantile=3.0, threads=2)
    assert res["status"][5] == "initialization failed", res["message"][5]
    assert not res["ok"][5]
    assert np.isnan(res["R"][5]).all() and np.isnan(res["jacobian"][5]).all()
    good = [i for i in range(len(means)) if i not in (5, 11)]
    assert res["ok"][good].all()
    assert set(res["status"]) <= {"success", "initialization failed", "refinement failed", "IFT failed", "region failed"}
    # The good items are what they are alone.
    for i in (0, 6, 12):
        one = est.estimate(means[i:i + 1], covs[i:i + 1], quantile=3.0, threads=1)
        for k in ("R", "t_m", "jacobian", "rotation_volume_deg3", "translation_shape"):
            assert same(one[k][0], res[k][i]), k


def test_shapes_and_keys(duck):
    K, P, means, covs = scene(duck, 5)
    res = cp.PoseEstimator(K, P).estimate(means, covs, quantile=3.0)
    N = len(P)
    expect = {"R": (5, 3, 3), "t_m": (5, 3), "jacobian": (5, 6, 2 * N), "pose_covariance": (5, 6, 6),
              "rotation_center": (5, 3), "rotation_shape": (5, 3, 3), "rotation_scale": (5,),
              "rotation_volume_deg3": (5,), "translation_center": (5, 3), "translation_shape": (5, 3, 3),
              "translation_scale": (5,), "translation_volume_m3": (5,), "status": (5,), "ok": (5,)}
    for k, shape in expect.items():
        assert res[k].shape == shape, k
        if k not in ("status", "ok"):
            assert res[k].dtype == np.float64, k
    assert res["ok"].dtype == bool
    empty = cp.PoseEstimator(K, P).estimate(means[:0], covs[:0], quantile=3.0)
    assert empty["R"].shape == (0, 3, 3)


def test_float32_and_noncontiguous_inputs(duck):
    K, P, means, covs = scene(duck, 6)
    est = cp.PoseEstimator(K, P)
    m32, c32 = means.astype(np.float32), covs.astype(np.float32)
    a = est.estimate(m32, c32, quantile=3.0)
    b = est.estimate(m32.astype(np.float64), c32.astype(np.float64), quantile=3.0)
    assert a["R"].dtype == np.float64
    assert same(a["jacobian"], b["jacobian"]) and same(a["R"], b["R"])
    # A strided view (every other instance of a larger array) and a Fortran-ordered copy: read correctly.
    big_m = np.repeat(means, 2, axis=0)
    big_c = np.repeat(covs, 2, axis=0)
    view = est.estimate(big_m[::2], big_c[::2], quantile=3.0)
    fort = est.estimate(np.asfortranarray(means), np.asfortranarray(covs), quantile=3.0)
    ref = est.estimate(means, covs, quantile=3.0)
    for k in ("R", "jacobian", "rotation_shape"):
        assert same(view[k], ref[k]) and same(fort[k], ref[k]), k
    with pytest.raises(ValueError, match="means"):
        est.estimate(means.astype(np.complex128), covs, quantile=3.0)


def test_bad_input_raises_value_error_naming_the_argument(duck):
    K, P, means, covs = scene(duck, 4)
    est = cp.PoseEstimator(K, P)
    with pytest.raises(ValueError, match=r"means: expected shape"):
        est.estimate(means[:, :5], covs, quantile=3.0)
    with pytest.raises(ValueError, match=r"covs: expected shape"):
        est.estimate(means, covs[:, :, :1], quantile=3.0)
    with pytest.raises(ValueError, match=r"means: expected 3 dimensions"):
        est.estimate(means[0], covs, quantile=3.0)
    bad = means.copy()
    bad[2, 4, 1] = np.nan
    with pytest.raises(ValueError, match=r"means: NaN at index \[2, 4, 1\]"):
        est.estimate(bad, covs, quantile=3.0)
    nspd = covs.copy()
    nspd[3, 7] = [[1.0, 2.0], [2.0, 1.0]]
    with pytest.raises(ValueError, match=r"covs\[3\]\[7\].*positive definite"):
        est.estimate(means, nspd, quantile=3.0)
    with pytest.raises(ValueError, match="quantile"):
        est.estimate(means, covs, quantile=-1.0)
    with pytest.raises(ValueError, match="region"):
        est.estimate(means, covs, quantile=3.0, region="bogus")
    with pytest.raises(ValueError, match="pose_calibration"):
        est.estimate(means, covs, quantile=3.0, region="pose-conformal")
    with pytest.raises(ValueError, match="score"):
        est.estimate(means, covs, quantile=3.0, score="bogus")
    with pytest.raises(ValueError, match=r"keypoints_3d_m: 3 points, at least 4"):
        cp.PoseEstimator(K, P[:3])
    with pytest.raises(ValueError, match="camera_K"):
        cp.PoseEstimator(K[:2], P)
    lower = K.copy()
    lower[1, 0] = 1.0
    with pytest.raises(ValueError, match=r"camera_K: camera_K must be upper triangular with K\(2,2\) = 1"):
        cp.PoseEstimator(lower, P)
    flat = K.copy()
    flat[2, 2] = 2.0
    with pytest.raises(ValueError, match="upper triangular"):
        cp.PoseEstimator(flat, P)
    negative = K.copy()
    negative[1, 1] = -K[1, 1]
    with pytest.raises(ValueError, match=r"camera_K: camera focal lengths must be positive and finite \(got -"):
        cp.PoseEstimator(negative, P)
    with pytest.raises(ValueError, match=r"loss: 'l1' is not one of huber\|quadratic\|cauchy"):
        cp.PoseEstimator(K, P, loss="l1")
    with pytest.raises(ValueError, match=r"huber_delta: only with loss huber \(the loss is quadratic\)"):
        cp.PoseEstimator(K, P, loss="quadratic", huber_delta=2.0)
    with pytest.raises(ValueError, match="cauchy_scale: cauchy scale must be positive and finite"):
        cp.PoseEstimator(K, P, loss="cauchy", cauchy_scale=0.0)
    assert cp.PoseEstimator(K, P, loss="cauchy", cauchy_scale=3.0).loss_parameter == 3.0
    assert cp.PoseEstimator(K, P).huber_delta == 1.345 and cp.PoseEstimator(K, P, loss="quadratic").huber_delta is None
    with pytest.raises(ValueError, match="rotation"):
        cp.PoseEstimator(K, P, rotation="quaternion")
    with pytest.raises(ValueError, match="huber_delta"):
        cp.PoseEstimator(K, P, huber_delta=0.0)
    _, _, centers, radii = duck_arrays(duck)
    r = np.repeat(radii[None], 2, axis=0)
    r[1, 3] = 0.0
    with pytest.raises(ValueError, match=r"radii\[1\]\[3\]"):
        est.estimate_balls(np.repeat(centers[None], 2, axis=0), r)
    for eps in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="epsilon"):
            cp.calibrate_keypoints(means, covs, means, eps)
        with pytest.raises(ValueError, match="epsilon"):
            est.calibrate_pose(means, covs, np.repeat(np.eye(3)[None], 4, 0), np.ones((4, 3)), quantile=3.0, epsilon=eps)
    with pytest.raises(ValueError, match=r"R_gt\[1\]"):
        Rg = np.repeat(np.eye(3)[None], 4, 0)
        Rg[1] *= 2.0
        est.calibrate_pose(means, covs, Rg, np.ones((4, 3)) * [0, 0, 1], quantile=3.0, epsilon=0.2)
    # calibrate_pose reads quantile= and score= as estimate() does.
    Rs, ts = np.repeat(np.eye(3)[None], 4, 0), np.ones((4, 3)) * [0, 0, 1]
    kcal = cp.calibrate_keypoints(means, covs, means + 1.0, 0.5, score="euclidean")
    with pytest.raises(ValueError, match="does not match the calibration's score 'euclidean'"):
        est.calibrate_pose(means, covs, Rs, ts, quantile=kcal, epsilon=0.2, score="mahalanobis")
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="quantile: must be"):
            est.calibrate_pose(means, covs, Rs, ts, quantile=bad, epsilon=0.2)
    assert issubclass(cp.InvalidArgument, ValueError)


def test_the_kernel_cap_names_the_kernel_and_keeps_the_bits(duck):
    # The duck's nine keypoints: every pass is double, where the AVX2 copy gives the baseline's bits.
    K, P, means, covs = scene(duck, 8)
    assert cp.KERNEL_ISAS == ("baseline", "avx2", "avx2+fma")
    chosen = cp.kernel_isa()
    assert chosen in cp.KERNEL_ISAS
    free = cp.pnp_batch(means, P, K, cov=covs)
    old = cp.limit_kernel_isa("baseline")
    try:
        assert old == "avx2+fma"  # the default cap: whatever the build and CPU run
        assert cp.kernel_isa() == "baseline"
        with pytest.raises(ValueError, match=r"cap: 'sse9' is not one of baseline\|avx2\|avx2\+fma"):
            cp.limit_kernel_isa("sse9")
        assert cp.kernel_isa() == "baseline"
        held = cp.pnp_batch(means, P, K, cov=covs)
    finally:
        assert cp.limit_kernel_isa(old) == "baseline"
    assert cp.kernel_isa() == chosen
    if chosen != "avx2+fma":
        for key in ("R", "t_m", "H_yy"):
            assert same(free[key], held[key]), key


def test_joint_rules_need_their_calibration(duck):
    K, P, means, covs = scene(duck, 2)
    est = cp.PoseEstimator(K, P)
    assert {"joint", "joint-product"} <= set(cp.REGION_RULES)
    for rule in ("joint", "joint-product"):
        with pytest.raises(ValueError, match="pose_calibration: required"):
            est.estimate(means, covs, quantile=3.0, region=rule)
    with pytest.raises(ValueError, match="pose_calibration: only"):
        est.estimate(means, covs, quantile=3.0, region="unit", pose_calibration={"joint_scale": 1.0})
    with pytest.raises(ValueError, match="joint_block_weights"):
        est.estimate(means, covs, quantile=3.0, region="joint", pose_calibration={"joint_scale": 2.0})
    res = est.estimate(means, covs, quantile=3.0, region="joint",
                       pose_calibration={"joint_scale": None, "joint_block_weights": [1.0, 1.0]})
    assert res["ok"].all() and np.isinf(res["joint_scale"]).all() and (res["region_status"] == "unbounded").all()


def test_infinite_quantile_is_an_unbounded_success(duck):
    K, P, means, covs = scene(duck, 2)
    res = cp.PoseEstimator(K, P).estimate(means, covs, quantile=math.inf)
    assert res["ok"].all()
    assert np.isinf(res["rotation_volume_deg3"]).all() and np.isinf(res["translation_scale"]).all()
    assert (res["region_status"] == "unbounded").all()


def test_gil_is_released(duck):
    import threading
    import time
    K, P, means, covs = scene(duck, 4096)
    est = cp.PoseEstimator(K, P)
    ticks = []
    done = threading.Event()

    def work():
        est.estimate(means, covs, quantile=3.0, threads=1)
        done.set()

    th = threading.Thread(target=work)
    th.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    th.join()
    assert len(ticks) >= 5, "the main thread did not run while the batch was solving"


def test_old_names_are_deprecated_aliases_for_one_release(duck):
    """CHANGELOG.md's renames: each old name still gives the new object, with a DeprecationWarning."""
    with pytest.warns(DeprecationWarning, match="use conformal_pose.ConformalQuantile"):
        assert cp.KeypointCalibration is cp.ConformalQuantile
    with pytest.warns(DeprecationWarning, match="use conformal_pose.PoseScaleCalibration"):
        assert cp.PoseCalibration is cp.PoseScaleCalibration
    with pytest.raises(AttributeError, match="no attribute 'Calibration'"):
        cp.Calibration  # noqa: B018
    K, P, means, covs = scene(duck, 3)
    est = cp.PoseEstimator(K, P)
    new = est.estimate(means, covs, quantile=3.0, pose_jacobian=True)
    assert new["J_tangent"] is new["J_pose_keypoints"]
    assert new["J_pose_keypoints"].shape == (3, 6, 2 * len(P))
    with pytest.warns(DeprecationWarning, match="tangent_jacobian is deprecated: use pose_jacobian"):
        old = est.estimate(means, covs, quantile=3.0, tangent_jacobian=True)
    assert same(old["J_pose_keypoints"], new["J_pose_keypoints"])
    with pytest.raises(ValueError, match="disagree"), pytest.warns(DeprecationWarning):
        est.estimate(means, covs, quantile=3.0, pose_jacobian=True, tangent_jacobian=False)
    assert "J_pose_keypoints" not in est.estimate(means, covs, quantile=3.0)
    centers, radii = means, np.full(means.shape[:2], 3.0)
    with pytest.warns(DeprecationWarning):
        balls = est.estimate_balls(centers, radii, tangent_jacobian=True)
    assert "J_pose_keypoints" in balls
