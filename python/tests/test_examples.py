"""The Python examples run, and do what their docstrings say (the training one asserts its own claims)."""
import re
import subprocess
import sys

from conftest import REPO, data_file


def test_train_pose_layer_learns_and_calibrates():
    data = data_file("semantic_keypoints_3d_mm.json").parent
    p = subprocess.run([sys.executable, str(REPO / "examples" / "python" / "train_pose_layer.py"), "--data", str(data)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    err = [float(m.group(1)) for m in re.finditer(r"median rotation error ([0-9.]+) deg", p.stdout)]
    assert len(err) == 2 and err[1] < 0.6 * err[0], p.stdout
    cov = {m.group(1): float(m.group(2)) for m in re.finditer(r"^(\S+)\s+eps = 0.1:.*whole pose ([0-9.]+) %", p.stdout, re.M)}
    # 500 test images: the joint rule's whole-pose coverage within a 99.9 % binomial band of 90 %.
    assert set(cov) == {"pose-conformal", "joint"} and 85.0 <= cov["joint"] <= 95.5, p.stdout


def test_train_pose_layer_names_a_missing_data_folder(tmp_path):
    p = subprocess.run([sys.executable, str(REPO / "examples" / "python" / "train_pose_layer.py"), "--data", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == "", p.stdout + p.stderr
    assert f"--data: {tmp_path / 'semantic_keypoints_3d_mm.json'} not found" in p.stderr, p.stderr
