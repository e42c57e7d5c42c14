"""The module gives the numbers of `conformal-pose region` / `calibrate-pose` on the same input (1e-9 relative)."""
import json

import numpy as np
import pytest

import conformal_pose as cp
from conftest import assert_rel, duck_arrays, run_cli


def compare_region(res, i, out, what):
    assert res["status"][i] == "success", res["message"][i]
    assert_rel(res["R"][i], out["pose"]["R"], what=what + " R")
    assert_rel(res["t_m"][i], out["pose"]["t_m"], what=what + " t")
    assert_rel(res["euler_zyx_deg"][i], out["pose"]["euler_zyx_deg"], what=what + " euler")
    assert_rel(res["jacobian"][i], out["jacobian"], what=what + " jacobian")
    assert_rel(res["pose_covariance"][i], out["pose_covariance"], what=what + " covariance")
    for block, vol in (("rotation", "volume_deg3"), ("translation", "volume_m3")):
        r = out[block + "_region"]
        assert_rel(res[block + "_center"][i], r["center"], what=f"{what} {block} center")
        assert_rel(res[block + "_shape"][i], r["shape"], what=f"{what} {block} shape")
        if r["scale"] is None:
            assert np.isinf(res[block + "_scale"][i]) and np.isinf(res[block + "_" + vol][i])
        else:
            assert_rel(res[block + "_scale"][i], r["scale"], what=f"{what} {block} scale")
            assert_rel(res[block + "_" + vol][i], r[vol], what=f"{what} {block} volume")


@pytest.mark.parametrize("rotation", cp.ROTATIONS)
@pytest.mark.parametrize("region", ["unit", "linearized"])
@pytest.mark.parametrize("loss", cp.LOSSES)
def test_duck_balls_match_cli(cli, duck, rotation, region, loss):
    K, P, centers, radii = duck_arrays(duck)
    args = ["region", "--rotation", rotation, "--region", region, "--loss", loss]
    out = run_cli(cli, args, {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                              "keypoint_balls": duck["keypoint_balls"]})
    est = cp.PoseEstimator(K, P, loss=loss, rotation=rotation)
    res = est.estimate_balls(centers[None], radii[None], region=region, threads=1)
    compare_region(res, 0, out, f"{rotation}/{region}/{loss}")
    assert res["jacobian"].shape == (1, 6, 18)


def duck_predictions(duck, rng, B):
    """B prediction sets around the duck's balls: anisotropic covariances, jittered means."""
    _, _, centers, radii = duck_arrays(duck)
    means = centers[None] + rng.normal(0.0, 1.0, size=(B,) + centers.shape)
    covs = np.empty((B, len(radii), 2, 2))
    for b in range(B):
        for n, r in enumerate(radii):
            s = r / 3.0 * rng.uniform(0.7, 1.3, size=2)
            c = rng.uniform(-0.5, 0.5) * s[0] * s[1]
            covs[b, n] = [[s[0] ** 2, c], [c, s[1] ** 2]]
    return means, covs


def predictions_json(means, covs):
    return [{"mean": m.tolist(), "cov": c.tolist()} for m, c in zip(means, covs)]


@pytest.mark.parametrize("score", ["mahalanobis", "paper-det", "scale", "euclidean"])
def test_duck_predictions_match_cli(cli, duck, score):
    K, P, _, _ = duck_arrays(duck)
    rng = np.random.default_rng(12)
    means, covs = duck_predictions(duck, rng, 3)
    q = {"mahalanobis": 3.0, "paper-det": 0.4, "scale": 1.7, "euclidean": 9.0}[score]
    est = cp.PoseEstimator(K, P)
    res = est.estimate(means, covs, quantile=q, score=score, region="linearized", threads=2)
    for i in range(3):
        out = run_cli(cli, ["region", "--quantile", repr(q), "--score", score, "--region", "linearized"],
                      {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                       "predictions": predictions_json(means[i], covs[i])})
        compare_region(res, i, out, f"{score} item {i}")


def test_pose_conformal_and_calibrate_pose_match_cli(cli, duck, tmp_path):
    K, P, _, _ = duck_arrays(duck)
    truth = duck["baseline_average_pose"]
    R_gt = np.array(truth["R"])
    t_gt = np.array(truth["t_m"])
    rng = np.random.default_rng(7)
    M = 40
    # Calibration instances: the true keypoints under the baseline's pose plus noise of the stated covariance.
    proj = (K @ (R_gt @ P.T + t_gt[:, None])).T
    proj = proj[:, :2] / proj[:, 2:]
    _, covs = duck_predictions(duck, rng, M)
    means = np.empty((M, len(P), 2))
    for m in range(M):
        for n in range(len(P)):
            means[m, n] = proj[n] + np.linalg.cholesky(covs[m, n]) @ rng.normal(size=2)
    Rs = np.repeat(R_gt[None], M, axis=0)
    ts = np.repeat(t_gt[None], M, axis=0)
    est = cp.PoseEstimator(K, P, rotation="tangent")
    cal = est.calibrate_pose(means, covs, Rs, ts, quantile=3.0, epsilon=0.2, threads=2)
    inst = [{"predictions": predictions_json(means[m], covs[m]), "pose_gt": {"R": R_gt.tolist(), "t_m": t_gt.tolist()}}
            for m in range(M)]
    out = run_cli(cli, ["calibrate-pose", "--epsilon", "0.2", "--quantile", "3", "--rotation", "tangent"],
                  {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"], "instances": inst})
    assert cal.n == out["n"] == M
    assert cal.finite == out["finite"]
    assert_rel(cal.rotation_scale, out["rotation_scale"], what="rotation_scale")
    assert_rel(cal.translation_scale, out["translation_scale"], what="translation_scale")
    # The joint rules' calibration (docs/design.md 9) from the same records.
    assert cal.joint_finite and cal.joint_product_finite
    assert_rel(cal.joint_scale, out["joint_scale"], what="joint_scale")
    assert_rel(np.array(cal.joint_block_weights), np.array(out["joint_block_weights"]), what="joint_block_weights")
    assert_rel(np.array(cal.joint_product_scales), np.array(out["joint_product_scales"]), what="joint_product_scales")
    # One description of a pose calibration (pipeline/front_end.hpp): the same keys in the CLI's file,
    # Python's attributes and as_dict(), and as_dict() reads back as the object does.
    d = cal.as_dict()
    assert list(d) == list(out)
    for key, value in d.items():
        assert getattr(cal, key) == value, key
    same = est.estimate(means[:2], covs[:2], quantile=3.0, region="joint", pose_calibration=d)
    ref = est.estimate(means[:2], covs[:2], quantile=3.0, region="joint", pose_calibration=cal)
    assert np.array_equal(same["joint_shape"], ref["joint_shape"]) and np.array_equal(same["joint_scale"], ref["joint_scale"])

    calfile = tmp_path / "pose_cal.json"
    calfile.write_text(json.dumps(out))
    res = est.estimate(means[:2], covs[:2], quantile=3.0, region="pose-conformal", pose_calibration=cal)
    res_dict = est.estimate(means[:2], covs[:2], quantile=3.0, region="pose-conformal", pose_calibration=out)
    for i in range(2):
        o = run_cli(cli, ["region", "--quantile", "3", "--region", "pose-conformal", "--pose-calibration", str(calfile)],
                    {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                     "predictions": predictions_json(means[i], covs[i])})
        compare_region(res, i, o, f"pose-conformal item {i}")
        compare_region(res_dict, i, o, f"pose-conformal (dict) item {i}")
    for rule in ("joint", "joint-product"):
        res = est.estimate(means[:2], covs[:2], quantile=3.0, region=rule, pose_calibration=cal)
        res_dict = est.estimate(means[:2], covs[:2], quantile=3.0, region=rule, pose_calibration=out)
        contains = cp.pose_region_contains(res, Rs[:2], ts[:2])
        for i in range(2):
            o = run_cli(cli, ["region", "--quantile", "3", "--region", rule, "--pose-calibration", str(calfile)],
                        {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                         "predictions": predictions_json(means[i], covs[i])})
            compare_region(res, i, o, f"{rule} item {i}")
            compare_region(res_dict, i, o, f"{rule} (dict) item {i}")
            if rule == "joint":
                j = o["joint_region"]
                assert_rel(res["joint_center"][i], j["center"], what="joint center")
                assert_rel(res["joint_shape"][i], j["shape"], what="joint shape")
                assert_rel(res["joint_scale"][i], j["scale"], what="joint scale")
                assert_rel(res["joint_volume_deg3_m3"][i], j["volume_deg3_m3"], what="joint volume")
                # The whole pose is tested in the 6-D ellipsoid, by hand here.
                # Tangent chart error Log(R_gt R_hat^T) in degrees (small angles: asin of the skew part).
                E = Rs[i] @ res["R"][i].T
                w = np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]) / 2
                d = np.zeros(6)
                d[:3] = np.degrees(np.arcsin(np.linalg.norm(w))) * w / np.linalg.norm(w)
                d[3:] = ts[i] - res["t_m"][i]
                m = d @ np.linalg.solve(res["joint_shape"][i], d)
                assert contains["pose"][i] == (m <= res["joint_scale"][i])
            else:
                assert "joint_shape" not in res
                assert contains["pose"][i] == (contains["rotation"][i] and contains["translation"][i])
    with pytest.raises(ValueError, match="joint_product_scales"):
        est.estimate(means[:1], covs[:1], quantile=3.0, region="joint-product", pose_calibration={"joint_scale": 3.0})
    with pytest.raises(ValueError, match="joint_scale"):
        est.estimate(means[:1], covs[:1], quantile=3.0, region="joint",
                     pose_calibration={"joint_scale": -1.0, "joint_block_weights": [1.0, 1.0]})
    with pytest.raises(ValueError, match="pose_calibration"):
        cp.PoseEstimator(K, P, rotation="euler-zyx").estimate(means[:1], covs[:1], quantile=3.0,
                                                              region="pose-conformal", pose_calibration=cal)


def test_cauchy_scale_matches_cli(cli, duck):
    K, P, centers, radii = duck_arrays(duck)
    out = run_cli(cli, ["region", "--loss", "cauchy", "--cauchy-scale", "3"],
                  {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                   "keypoint_balls": duck["keypoint_balls"]})
    res = cp.PoseEstimator(K, P, loss="cauchy", cauchy_scale=3.0).estimate_balls(centers[None], radii[None], threads=1)
    compare_region(res, 0, out, "cauchy 3")
    default = cp.PoseEstimator(K, P, loss="cauchy").estimate_balls(centers[None], radii[None], threads=1)
    assert not np.array_equal(default["t_m"], res["t_m"])  # the scale reaches the objective


def cli_error(cli, args, payload):
    import subprocess
    p = subprocess.run([str(cli)] + list(args), input=json.dumps(payload), capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == "", (p.returncode, p.stdout, p.stderr)
    return p.stderr.strip()


@pytest.mark.parametrize("drop, rule", [("joint_block_weights", "joint"), ("joint_scale", "joint"),
                                        ("joint_product_scales", "joint-product"), ("rotation_scale", "pose-conformal")])
def test_both_front_ends_refuse_an_incomplete_calibration_with_one_message(cli, duck, tmp_path, drop, rule):
    """A calibration file missing a key its rule reads: the same library message from the CLI and Python."""
    K, P, centers, radii = duck_arrays(duck)
    cal = {"rotation_scale": 2.0, "translation_scale": 2.0, "joint_scale": 9.0, "joint_block_weights": [1.0, 1.0],
           "joint_product_scales": [2.0, 2.0], "rotation": "tangent"}
    del cal[drop]
    f = tmp_path / "cal.json"
    f.write_text(json.dumps(cal))
    means = centers[None]
    covs = np.repeat((np.eye(2) * 4.0)[None, None], len(radii), axis=1)
    err = cli_error(cli, ["region", "--quantile", "3", "--region", rule, "--pose-calibration", str(f)],
                    {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                     "predictions": predictions_json(means[0], covs[0])})
    message = f"{drop}: missing (calibrate-pose writes it) for region rule {rule}"
    assert err == f"conformal-pose: error: --pose-calibration {f}: {message}"
    with pytest.raises(ValueError) as e:
        cp.PoseEstimator(K, P).estimate(means, covs, quantile=3.0, region=rule, pose_calibration=cal)
    assert str(e.value) == f"pose_calibration: {message}"


def test_both_front_ends_refuse_a_calibration_for_an_uncalibrated_rule(cli, duck, tmp_path):
    """A pose calibration given with region unit: both front ends list the library's calibrated rules."""
    K, P, centers, radii = duck_arrays(duck)
    f = tmp_path / "cal.json"
    f.write_text(json.dumps({"rotation_scale": 2.0, "translation_scale": 2.0, "rotation": "tangent"}))
    means = centers[None]
    covs = np.repeat((np.eye(2) * 4.0)[None, None], len(radii), axis=1)
    err = cli_error(cli, ["region", "--quantile", "3", "--region", "unit", "--pose-calibration", str(f)],
                    {"camera_K": duck["camera_K"], "keypoints_3d_m": duck["keypoints_3d_m"],
                     "predictions": predictions_json(means[0], covs[0])})
    assert err == "conformal-pose: error: --pose-calibration: only with --region pose-conformal|joint|joint-product"
    with pytest.raises(ValueError) as e:
        cp.PoseEstimator(K, P).estimate(means, covs, quantile=3.0, region="unit", pose_calibration={})
    assert str(e.value) == "pose_calibration: only with region=pose-conformal|joint|joint-product"


def test_both_front_ends_list_the_same_names(cli):
    import subprocess
    help_text = subprocess.run([str(cli), "--help"], capture_output=True, text=True, check=True).stdout
    for names in (cp.REGION_RULES, cp.SCORES, cp.ROTATIONS, cp.LOSSES, cp.QUANTILE_RULES):
        assert "|".join(names) in help_text, (names, help_text)
    version = subprocess.run([str(cli), "--version"], capture_output=True, text=True, check=True).stdout
    assert version == f"conformal-pose {cp.__version__}\n"
