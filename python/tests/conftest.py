"""Fixtures for every test file: the repository, its data/ folder and the conformal-pose CLI binary.

The tests import the INSTALLED module (tools/install-python.sh): nothing here puts a build tree or
python/ on sys.path. Set CONFORMAL_POSE_CLI to the CLI binary (tools/run-tests.sh does); otherwise
the newest build*/examples/conformal-pose of the repository is used.
"""
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
DATA = REPO / "data"  # real figures, sources in data/README.md


def find_cli():
    env = os.environ.get("CONFORMAL_POSE_CLI")
    if env:
        return pathlib.Path(env)
    found = sorted(REPO.glob("build*/examples/conformal-pose"), key=lambda p: p.stat().st_mtime, reverse=True)
    return found[0] if found else None


@pytest.fixture(scope="session")
def cli():
    path = find_cli()
    if path is None or not path.exists():
        pytest.fail("conformal-pose CLI not found: build it (cmake --build build --target conformal-pose) "
                    "or set CONFORMAL_POSE_CLI")
    return path


def run_cli(cli_path, args, payload):
    p = subprocess.run([str(cli_path)] + list(args), input=json.dumps(payload), capture_output=True, text=True)
    if p.returncode != 0:
        raise AssertionError(f"conformal-pose {' '.join(args)} failed ({p.returncode}): {p.stderr}")
    return json.loads(p.stdout)


@pytest.fixture(scope="session")
def duck():
    return json.loads(data_file("lmo_duck_purse_instance.json").read_text())


def data_file(name):
    """data/NAME; the calling test fails, naming the path, when it is not there (real data never skips)."""
    path = DATA / name
    if not path.is_file():
        pytest.fail(f"data file not found: {path} (see data/README.md)")
    return path


def duck_arrays(d):
    K = np.array(d["camera_K"], dtype=np.float64)
    P = np.array(d["keypoints_3d_m"], dtype=np.float64)
    centers = np.array([b["center_px"] for b in d["keypoint_balls"]], dtype=np.float64)
    radii = np.array([b["radius_px"] for b in d["keypoint_balls"]], dtype=np.float64)
    return K, P, centers, radii


def assert_rel(a, b, rtol=1e-9, what=""):
    """max |a - b| <= rtol * max |b| (norm-wise: entries near zero do not blow the ratio up)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    scale = max(np.abs(b).max(), np.finfo(float).tiny)
    err = np.abs(a - b).max()
    assert err <= rtol * scale, f"{what}: max abs diff {err:.3e} > {rtol:g} * {scale:.3e}"
