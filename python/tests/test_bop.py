"""conformal_pose.bop: the BOP reader gives the CLI's instances, split and numbers on export-bop's dataset."""
import json
import pathlib
import subprocess

import numpy as np
import pytest

import conformal_pose as cp
from conformal_pose import bop


@pytest.fixture(scope="module")
def dataset(cli, tmp_path_factory):
    d = tmp_path_factory.mktemp("bop") / "lmo-bop"
    subprocess.run([str(cli), "export-bop", "--out", str(d), "--objects", "9,10", "--calibration-per-object", "60",
                    "--test-per-object", "40"], check=True, capture_output=True)
    return d


def evaluate(cli, d, out, *extra):
    args = [str(cli), "evaluate", "--bop", str(d), "--keypoints", str(d / "keypoints.json"), "--predictions",
            str(d / "predictions.jsonl"), "--out", str(out), "--bop-results", str(out / "poses.csv")] + list(extra)
    p = subprocess.run(args, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rows = [line.split(",") for line in (out / "poses.csv").read_text().splitlines()[1:]]
    return json.loads((out / "results.json").read_text()), p.stdout, rows


def test_instances_counts_and_arrays(dataset):
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    assert [o.obj_id for o in d.objects] == [9, 10]
    assert (d.scenes, d.images, d.gt_instances, d.predictions, d.gt_of_unpredicted_objects) == (2, 100, 200, 200, 0)
    assert d.image_size == (640, 480)
    duck, eggbox = d.objects
    assert (len(duck.calibration), len(duck.test)) == (60, 40)
    assert duck.symmetries_discrete.shape == (0, 4, 4) and eggbox.symmetries_discrete.shape == (1, 4, 4)
    np.testing.assert_array_equal(eggbox.symmetries_discrete[0], np.diag([-1.0, -1.0, 1.0, 1.0]))
    assert duck.predictions_without_gt == 0 and duck.gt_without_prediction == 0
    t = duck.test
    assert t.keypoints_px.shape == (40, 9, 2) and t.covariances_px2.shape == (40, 9, 2, 2)
    assert list(t.scene_id) == [2] * 40 and list(t.im_id) == list(range(40)) and list(t.gt_index) == [0] * 40
    # the keypoints the data file gives (mm / 1000) are the ones the export wrote
    kp = json.loads((pathlib.Path(__file__).resolve().parents[2] / "data" /
                     "semantic_keypoints_3d_mm.json").read_text())["lmo"]["9"]
    np.testing.assert_array_equal(duck.keypoints_3d_m, np.array(kp) / 1000.0)
    # the true keypoints are the projections at the annotated pose
    p = np.einsum("mij,nj->mni", t.R_gt, duck.keypoints_3d_m) + t.t_gt[:, None, :]
    uv = np.einsum("mij,mnj->mni", t.camera_K, p / p[..., 2:3])[..., :2]
    np.testing.assert_allclose(t.keypoints_gt_px, uv, rtol=0, atol=1e-9)


def test_the_seeded_split_is_the_clis(cli, dataset, tmp_path):
    _, _, rows = evaluate(cli, dataset, tmp_path, "--calibration-fraction", "0.3", "--seed", "5", "--methods", "paper-unit")
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_fraction=0.3,
                         seed=5)
    ours = {(int(s), int(i), o.obj_id) for o in d.objects for s, i in zip(o.test.scene_id, o.test.im_id)}
    theirs = {(int(r[0]), int(r[1]), int(r[2])) for r in rows}
    assert ours == theirs
    assert all(len(o.calibration) == 30 for o in d.objects)  # round(0.3 * 100)
    other = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl",
                             calibration_fraction=0.3, seed=6)
    assert list(other.objects[0].calibration.im_id) != list(d.objects[0].calibration.im_id)


def test_the_python_api_on_the_read_instances_gives_the_clis_numbers(cli, dataset, tmp_path):
    results, _, rows = evaluate(cli, dataset, tmp_path, "--calibration-scenes", "1", "--methods", "ours-pose-conformal")
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    duck = d.objects[0]
    c, t = duck.calibration, duck.test
    q = cp.calibrate_keypoints(c.keypoints_px, c.covariances_px2, c.keypoints_gt_px, 0.1, score="mahalanobis")
    regions = cp.keypoint_regions(t.keypoints_px, t.covariances_px2, q.quantile, score="mahalanobis")
    covered = cp.keypoints_in_regions(regions["center"], regions["shape"], t.keypoints_gt_px)["all"]
    est = cp.PoseEstimator(t.camera_K[0], duck.keypoints_3d_m, rotation="euler-zyx")
    scales = est.calibrate_pose(c.keypoints_px, c.covariances_px2, c.R_gt, c.t_gt, q, 0.1, score="mahalanobis")
    res = est.estimate(t.keypoints_px, t.covariances_px2, q, region="pose-conformal", pose_calibration=scales,
                       score="mahalanobis")
    inside = cp.pose_region_contains(res, t.R_gt, t.t_gt)
    error = cp.mean_reprojection_error_px(t.camera_K[0], duck.keypoints_3d_m, res["R"], res["t_m"], t.keypoints_gt_px)
    m = cp.method_metrics(cp.accurate(error), covered, regions["mean_radius_px"], inside["rotation"],
                          res["rotation_volume_deg3"], inside["translation"], res["translation_volume_m3"])
    theirs = results["methods"]["ours-pose-conformal"]["per_object"]["9"]
    for k in ("acc", "eta_kpt", "mean_radius_px", "eta_R", "eta_t", "V_R_1e3deg3", "V_t_1e-3m3", "out_R", "out_t",
              "instances"):
        assert m[k] == pytest.approx(theirs[k], rel=1e-9, abs=1e-12), k
    # the CLI's results CSV: the same poses (t in mm)
    csv = {int(r[1]): r for r in rows if r[2] == "9"}
    for i in range(len(t)):
        R = np.array(csv[i][4].split(), dtype=float).reshape(3, 3)
        tt = np.array(csv[i][5].split(), dtype=float) / 1000.0
        np.testing.assert_allclose(R, res["R"][i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(tt, res["t_m"][i], rtol=1e-9)


def test_npz_predictions_read_as_the_json_lines(dataset, tmp_path):
    lines = [json.loads(s) for s in (dataset / "predictions.jsonl").read_text().splitlines()]
    npz = tmp_path / "predictions.npz"
    np.savez(npz, scene_id=np.array([x["scene_id"] for x in lines]), im_id=np.array([x["im_id"] for x in lines]),
             obj_id=np.array([x["obj_id"] for x in lines]),
             gt_index=np.array([x.get("gt_index", -1) for x in lines]),
             keypoints_px=np.concatenate([np.array(x["keypoints_px"]) for x in lines]),
             covariances_px2=np.concatenate([np.array(x["covariances_px2"]) for x in lines]))
    a = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    b = bop.read_dataset(dataset, dataset / "keypoints.json", npz, calibration_scenes=[1])
    for x, y in zip(a.objects, b.objects):
        for part in ("calibration", "test"):
            np.testing.assert_array_equal(getattr(x, part).keypoints_px, getattr(y, part).keypoints_px)
            np.testing.assert_array_equal(getattr(x, part).covariances_px2, getattr(y, part).covariances_px2)


def test_bad_input_names_the_file_and_the_line_or_key(dataset, tmp_path):
    import shutil
    d = tmp_path / "ds"
    shutil.copytree(dataset, d)
    kp, pred = d / "keypoints.json", d / "predictions.jsonl"
    good = pred.read_text()
    pred.write_text(good[:-40])
    with pytest.raises(ValueError, match=r"predictions.jsonl:200: the last line is truncated"):
        bop.read_dataset(d, kp, pred, calibration_scenes=[1])
    pred.write_text(good.replace('"keypoints_px":[[', '"keypoints_px":[[1,2],[', 1))
    with pytest.raises(ValueError, match=r"predictions.jsonl:1.keypoints_px: 10 keypoints, but object 9 has 9"):
        bop.read_dataset(d, kp, pred, calibration_scenes=[1])
    pred.write_text(good + good.splitlines(keepends=True)[0])
    with pytest.raises(ValueError, match=r"predictions.jsonl:201: duplicate prediction: scene 1 image 0 obj 9"):
        bop.read_dataset(d, kp, pred, calibration_scenes=[1])
    pred.write_text(good)
    gt = d / "test" / "000002" / "scene_gt.json"
    j = json.loads(gt.read_text())
    j["0"][0]["cam_R_m2c"][0] = 3.5
    gt.write_text(json.dumps(j))
    with pytest.raises(ValueError, match=r'000002/scene_gt.json: "0"\[0\].cam_R_m2c: not a rotation'):
        bop.read_dataset(d, kp, pred, calibration_scenes=[1])
    with pytest.raises(ValueError, match=r"semantic_keypoints_3d_mm.json: key \"lmo\" holds an object"):
        bop.read_dataset(d, pathlib.Path(__file__).resolve().parents[2] / "data" /
                         "semantic_keypoints_3d_mm.json", pred)
    with pytest.raises(ValueError, match=r"calibration_fraction: must lie in \(0, 1\)"):
        bop.read_dataset(d, kp, pred, calibration_fraction=1.0)


def symmetric_metrics(obj, group, method):
    """`method` (ours-pose-conformal: euler-zyx; ours-joint: tangent) on obj's split through the Python
    API, every score, coverage and error taken over the equivalents of `group`, as the CLI does."""
    c, t = obj.calibration, obj.test
    kc = group.project_keypoints(c.camera_K, obj.keypoints_3d_m, c.R_gt, c.t_gt)
    kt = group.project_keypoints(t.camera_K, obj.keypoints_3d_m, t.R_gt, t.t_gt)
    q = cp.calibrate_keypoints(c.keypoints_px, c.covariances_px2, kc, 0.1)
    regions = cp.keypoint_regions(t.keypoints_px, t.covariances_px2, q.quantile)
    covered = cp.keypoints_in_regions(regions["center"], regions["shape"], kt)["all"]
    rotation, region = {"ours-pose-conformal": ("euler-zyx", "pose-conformal"), "ours-joint": ("tangent", "joint")}[method]
    est = cp.PoseEstimator(t.camera_K[0], obj.keypoints_3d_m, rotation=rotation)
    scales = est.calibrate_pose(c.keypoints_px, c.covariances_px2, c.R_gt, c.t_gt, q, 0.1, symmetries=group)
    res = est.estimate(t.keypoints_px, t.covariances_px2, q, region=region, pose_calibration=scales)
    inside = cp.pose_region_contains(res, t.R_gt, t.t_gt, symmetries=group)
    error = cp.mean_reprojection_error_px(t.camera_K[0], obj.keypoints_3d_m, res["R"], res["t_m"], kt)
    m = cp.method_metrics(cp.accurate(error), covered, regions["mean_radius_px"], inside["rotation"],
                          res["rotation_volume_deg3"], inside["translation"], res["translation_volume_m3"])
    return m, dict(kt=kt, regions=regions, result=res, inside=inside)


METRIC_KEYS = ("acc", "eta_kpt", "mean_radius_px", "eta_R", "eta_t", "V_R_1e3deg3", "V_t_1e-3m3", "out_R", "out_t",
               "instances")


@pytest.mark.parametrize("symmetry", ["on", "off"])
def test_a_symmetric_object_through_the_python_api_gives_the_clis_numbers(cli, dataset, tmp_path, symmetry):
    results, _, _ = evaluate(cli, dataset, tmp_path, "--calibration-scenes", "1", "--methods", "ours-pose-conformal",
                             "--symmetry", symmetry)
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    eggbox = d.objects[1]
    assert eggbox.obj_id == 10
    group = eggbox.symmetry_group() if symmetry == "on" else cp.SymmetryGroup()
    assert len(group) == (2 if symmetry == "on" else 1)
    m, _ = symmetric_metrics(eggbox, group, "ours-pose-conformal")
    theirs = results["methods"]["ours-pose-conformal"]["per_object"]["10"]
    for k in METRIC_KEYS:
        assert m[k] == pytest.approx(theirs[k], rel=1e-9, abs=1e-12), k
    if symmetry == "on":  # half the labels follow the turned pose: only the equivalents keep the rotation
        assert m["eta_R"] >= 0.8 and m["mean_radius_px"] < 60


def test_the_trivial_group_gives_the_plain_calls_bit_for_bit(dataset):
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    eggbox = d.objects[1]
    c, t = eggbox.calibration, eggbox.test
    trivial = cp.SymmetryGroup()
    assert trivial.trivial and len(trivial) == 1
    np.testing.assert_array_equal(trivial.transforms, np.eye(4)[None])
    k1 = trivial.project_keypoints(c.camera_K, eggbox.keypoints_3d_m, c.R_gt, c.t_gt)
    np.testing.assert_allclose(k1[:, 0], c.keypoints_gt_px, rtol=1e-13)  # the reader's projection (numpy's)
    a = cp.calibrate_keypoints(c.keypoints_px, c.covariances_px2, k1[:, 0], 0.1)
    b = cp.calibrate_keypoints(c.keypoints_px, c.covariances_px2, k1, 0.1)
    np.testing.assert_array_equal(a.scores, b.scores)
    est = cp.PoseEstimator(t.camera_K[0], eggbox.keypoints_3d_m)
    s1 = est.calibrate_pose(c.keypoints_px, c.covariances_px2, c.R_gt, c.t_gt, a, 0.1)
    s2 = est.calibrate_pose(c.keypoints_px, c.covariances_px2, c.R_gt, c.t_gt, a, 0.1, symmetries=trivial)
    assert s1.as_dict() == s2.as_dict()
    res = est.estimate(t.keypoints_px, t.covariances_px2, a, region="joint", pose_calibration=s1)
    p1, p2 = cp.pose_region_contains(res, t.R_gt, t.t_gt), cp.pose_region_contains(res, t.R_gt, t.t_gt, trivial)
    for k in ("rotation", "translation", "pose"):
        np.testing.assert_array_equal(p1[k], p2[k])
    e = cp.pose_errors(res["R"], res["t_m"], t.R_gt, t.t_gt)
    np.testing.assert_array_equal(e["rotation_deg"], cp.pose_errors(res["R"], res["t_m"], t.R_gt, t.t_gt, trivial)["rotation_deg"])


def test_symmetry_group_equivalents_and_errors(dataset):
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    eggbox = d.objects[1]
    t = eggbox.test
    g = eggbox.symmetry_group()
    R, tt = g.equivalent_poses(t.R_gt, t.t_gt)
    assert R.shape == (len(t), 2, 3, 3) and tt.shape == (len(t), 2, 3)
    np.testing.assert_array_equal(R[:, 0], t.R_gt)
    np.testing.assert_allclose(R[:, 1], t.R_gt @ np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    # the turned pose is 180 degrees from the truth, and 0 from its equivalent
    plain = cp.pose_errors(R[:, 1], tt[:, 1], t.R_gt, t.t_gt)
    np.testing.assert_allclose(plain["rotation_deg"], 180.0, atol=1e-6)
    np.testing.assert_allclose(cp.pose_errors(R[:, 1], tt[:, 1], t.R_gt, t.t_gt, g)["rotation_deg"], 0.0, atol=1e-6)
    # a continuous axis: K = ceil(pi / max_step) steps (the BOP toolkit's rule), times the discrete ones
    spin = cp.SymmetryGroup(discrete=np.diag([-1.0, -1.0, 1.0, 1.0])[None], continuous=[[[0, 0, 1], [0, 0, 0]]],
                            max_step=0.1)
    assert len(spin) == 32 * 2
    # a hidden equivalent is NaN, and skipped
    K = t.camera_K[0]
    behind = cp.SymmetryGroup(discrete=np.array([[[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, -5.0], [0, 0, 0, 1]]]))
    x = behind.project_keypoints(K, eggbox.keypoints_3d_m, np.eye(3)[None], np.array([[0, 0, 1.0]]))
    assert np.isfinite(x[0, 0]).all() and np.isnan(x[0, 1]).all()
    cov = np.broadcast_to(np.eye(2), x[:, 0].shape + (2,)).copy()
    regions = cp.keypoint_regions(x[:, 0], cov, 3.0)
    assert cp.keypoints_in_regions(regions["center"], regions["shape"], x)["all"].tolist() == [True]


def test_bad_symmetry_arguments_name_what_is_wrong(dataset):
    with pytest.raises(ValueError, match=r"discrete\[0\]: the last row must be 0 0 0 1"):
        cp.SymmetryGroup(discrete=np.ones((1, 4, 4)))
    with pytest.raises(ValueError, match=r"discrete\[0\].*not a rotation"):
        cp.SymmetryGroup(discrete=np.diag([2.0, 1.0, 1.0, 1.0])[None])
    with pytest.raises(ValueError, match=r"continuous symmetry 0: the axis is zero"):
        cp.SymmetryGroup(continuous=np.zeros((1, 2, 3)))
    with pytest.raises(ValueError, match=r"max_step must lie in \(0, 1\]"):
        cp.SymmetryGroup(max_step=0.0)
    with pytest.raises(ValueError, match=r"symmetries: expected a conformal_pose.SymmetryGroup or None, got list"):
        cp.pose_errors(np.eye(3)[None], np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 3)), [1])
    m, c = np.zeros((1, 4, 2)), np.broadcast_to(np.eye(2), (1, 4, 2, 2))
    bad = np.zeros((1, 2, 4, 2))
    bad[0, 0, 1, 0] = np.nan
    with pytest.raises(ValueError, match=r"keypoints_gt\[0, 0, 1\]: not finite \(the annotated pose's keypoints"):
        cp.calibrate_keypoints(m, c, bad, 0.1)
    bad[0, 0, 1, 0], bad[0, 1, 2, 1] = 0.0, np.inf
    with pytest.raises(ValueError, match=r"keypoints_gt\[0, 1, 2\]: infinite \(NaN marks a hidden equivalent\)"):
        cp.calibrate_keypoints(m, c, bad, 0.1)
    with pytest.raises(ValueError, match=r"keypoints_gt: expected shape \[B, G, N, 2\] = \(1, \*, 4, 2\)"):
        cp.calibrate_keypoints(m, c, np.zeros((1, 2, 5, 2)), 0.1)


def test_instance_svg_is_the_clis_draw(cli, dataset, tmp_path):
    """The same picture, byte for byte, from the CLI's draw and from the Python API on the same instance."""
    import re
    import shutil
    d_dir = tmp_path / "ds"
    shutil.copytree(dataset, d_dir)
    d = bop.read_dataset(d_dir, d_dir / "keypoints.json", d_dir / "predictions.jsonl", calibration_scenes=[1])
    eggbox = d.objects[1]
    t = eggbox.test
    i = 3
    scene, im = int(t.scene_id[i]), int(t.im_id[i])
    image = d_dir / "test" / f"{scene:06d}" / "rgb" / f"{im:06d}.png"
    image.parent.mkdir(parents=True)
    image.write_bytes(b"\x89PNG\r\n\x1a\n not a real picture, embedded as it is")
    assert d.image_href(scene, im).startswith("data:image/png;base64,iVBORw0KGgo")
    assert d.image_href(scene, im + 1) == ""
    out = tmp_path / "cli.svg"
    p = subprocess.run([str(cli), "draw", "--bop", str(d_dir), "--keypoints", str(d_dir / "keypoints.json"),
                        "--predictions", str(d_dir / "predictions.jsonl"), "--calibration-scenes", "1",
                        "--instance", f"{scene}:{im}:10", "--method", "ours-joint", "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    theirs = out.read_text()
    title = re.search(r'<text [^>]*>([^<]*)</text>', theirs).group(1)
    group = eggbox.symmetry_group()
    _, r = symmetric_metrics(eggbox, group, "ours-joint")
    plain_inside = cp.pose_region_contains(r["result"], t.R_gt, t.t_gt)["pose"]

    def verdict(k):
        return ("true pose inside" if plain_inside[k] else
                "a symmetric equivalent of the true pose inside" if r["inside"]["pose"][k] else "true pose outside")

    inside = verdict(i)
    ours = cp.instance_svg(t.camera_K[i], eggbox.keypoints_3d_m, d.image_size, result=r["result"], index=i,
                           means=t.keypoints_px, regions=r["regions"], keypoints_gt=t.keypoints_gt_px, R_gt=t.R_gt,
                           t_gt=t.t_gt, symmetries=group, background=d.image_href(scene, im), title=title,
                           caption=f"ours-joint, eps 0.1: {inside}")
    assert ours == theirs
    assert ours.count('<g id="pose-region-boundary">') == 1 and ours.count("<ellipse ") == len(eggbox.keypoints_3d_m)
    # the default caption, and a result without a region: no boundary
    plain = cp.instance_svg(t.camera_K[i], eggbox.keypoints_3d_m, d.image_size, result=r["result"], index=i,
                            R_gt=t.R_gt, t_gt=t.t_gt, symmetries=group)
    assert f"joint: {inside}" in plain
    words = [verdict(k) for k in range(len(t))]
    assert "a symmetric equivalent of the true pose inside" in words and "true pose inside" in words
    for k in range(len(t)):  # the default caption says which, instance by instance
        assert f"joint: {words[k]}</text>" in cp.instance_svg(
            t.camera_K[k], eggbox.keypoints_3d_m, d.image_size, result=r["result"], index=k, R_gt=t.R_gt,
            t_gt=t.t_gt, symmetries=group)
    bare = cp.pnp_batch(t.keypoints_px, eggbox.keypoints_3d_m, t.camera_K[0], cov=t.covariances_px2)
    assert "pose-region-boundary" not in cp.instance_svg(t.camera_K[i], eggbox.keypoints_3d_m, d.image_size,
                                                         result=bare, index=i)
    with pytest.raises(ValueError, match=r"index: 40 is out of range for a result of 40 items"):
        cp.instance_svg(t.camera_K[i], eggbox.keypoints_3d_m, d.image_size, result=r["result"], index=40)
    with pytest.raises(ValueError, match=r"the picture needs 'tangent'"):
        e = cp.PoseEstimator(t.camera_K[0], eggbox.keypoints_3d_m, rotation="euler-zyx")
        cp.instance_svg(t.camera_K[i], eggbox.keypoints_3d_m, d.image_size,
                        result=e.estimate(t.keypoints_px, t.covariances_px2, 3.0), index=i)


def test_the_clis_calibrate_and_calibrate_pose_take_the_same_symmetries(cli, dataset):
    from conftest import run_cli
    d = bop.read_dataset(dataset, dataset / "keypoints.json", dataset / "predictions.jsonl", calibration_scenes=[1])
    eggbox = d.objects[1]
    c = eggbox.calibration
    group = eggbox.symmetry_group()
    kc = group.project_keypoints(c.camera_K, eggbox.keypoints_3d_m, c.R_gt, c.t_gt)
    assert np.isfinite(kc).all()
    preds = [[{"mean": m.tolist(), "cov": s.tolist()} for m, s in zip(c.keypoints_px[i], c.covariances_px2[i])]
             for i in range(len(c))]
    instances = [{"predictions": preds[i], "keypoints_2d_gt": kc[i, 0].tolist(),
                  "keypoints_2d_gt_equivalents": [kc[i, 1].tolist()]} for i in range(len(c))]
    out = run_cli(cli, ["calibrate", "--epsilon", "0.1"], {"instances": instances})
    q = cp.calibrate_keypoints(c.keypoints_px, c.covariances_px2, kc, 0.1)
    plain = cp.calibrate_keypoints(c.keypoints_px, c.covariances_px2, c.keypoints_gt_px, 0.1)
    assert out["rank"] == q.rank and out["quantile"] == pytest.approx(q.quantile, rel=1e-12)
    assert q.quantile < 0.5 * plain.quantile  # the flipped labels no longer widen every region

    payload = {"camera_K": c.camera_K[0].tolist(), "keypoints_3d_m": eggbox.keypoints_3d_m.tolist(),
               "instances": [{"predictions": preds[i], "pose_gt": {"R": c.R_gt[i].tolist(), "t_m": c.t_gt[i].tolist()}}
                             for i in range(len(c))],
               "symmetries": {"discrete": eggbox.symmetries_discrete.tolist()}}
    out = run_cli(cli, ["calibrate-pose", "--epsilon", "0.1", "--quantile", repr(q.quantile), "--rotation", "tangent"],
                  payload)
    est = cp.PoseEstimator(c.camera_K[0], eggbox.keypoints_3d_m, rotation="tangent")
    cal = est.calibrate_pose(c.keypoints_px, c.covariances_px2, c.R_gt, c.t_gt, q.quantile, 0.1, symmetries=group)
    for k in ("rotation_scale", "translation_scale", "joint_scale"):
        assert out[k] == pytest.approx(getattr(cal, k), rel=1e-9), k
    without = est.calibrate_pose(c.keypoints_px, c.covariances_px2, c.R_gt, c.t_gt, q.quantile, 0.1)
    assert cal.rotation_scale < without.rotation_scale

    payload["symmetries"] = {"discrete": [np.ones((4, 4)).tolist()]}
    p = subprocess.run([str(cli), "calibrate-pose", "--epsilon", "0.1", "--quantile", "3"], input=json.dumps(payload),
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stdout == ""
    assert "symmetries.discrete[0]: transform: the last row must be 0 0 0 1" in p.stderr
    payload["symmetries"] = {"discrete": [], "spin": 1}
    p = subprocess.run([str(cli), "calibrate-pose", "--epsilon", "0.1", "--quantile", "3"], input=json.dumps(payload),
                       capture_output=True, text=True)
    assert p.returncode == 2 and "symmetries.spin: unknown key" in p.stderr
