"""The typed API (PEP 561): the stubs match the installed module (mypy's stubtest), a typed user script
of the whole public API passes mypy --strict and runs, a wrong call is refused, and help() shows
what each argument takes."""
import pathlib
import pydoc
import subprocess
import sys

import pytest

import conformal_pose as cp

HERE = pathlib.Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def mypy_cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("mypy_cache"))


def run(args, cwd):
    return subprocess.run([sys.executable] + args, capture_output=True, text=True, cwd=cwd)


def test_stubs_match_the_module(tmp_path):
    p = run(["-m", "mypy.stubtest", "conformal_pose", "--allowlist", str(HERE / "stubtest_allowlist.txt")], tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr


def test_a_typed_user_script_passes_mypy_strict_and_runs(tmp_path, mypy_cache):
    p = run(["-m", "mypy", "--strict", "--cache-dir", mypy_cache, str(HERE / "typed_usage.py")], tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    p = run([str(HERE / "typed_usage.py")], tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr


def test_mypy_refuses_a_wrong_call(tmp_path, mypy_cache):
    script = tmp_path / "wrong.py"
    script.write_text(
        "import numpy as np\n"
        "import conformal_pose as cp\n"
        "est = cp.PoseEstimator(np.eye(3), np.zeros((4, 3)))\n"
        "res = est.estimate(np.zeros((1, 4, 2)), np.zeros((1, 4, 2, 2)), quantile='3')\n"
        "volume: str = res['rotation_volume_deg3']\n"
        "cp.Calibration\n")
    p = run(["-m", "mypy", "--strict", "--cache-dir", mypy_cache, str(script)], tmp_path)
    assert p.returncode == 1, p.stdout + p.stderr
    out = p.stdout
    assert 'Argument "quantile" to "estimate" of "PoseEstimator" has incompatible type "str"' in out, out
    assert "Incompatible types in assignment" in out and 'Module has no attribute "Calibration"' in out, out


def test_help_shows_types_and_shapes():
    text = pydoc.render_doc(cp.PoseEstimator.estimate, renderer=pydoc.plaintext)
    assert "means: numpy.typing.ArrayLike" in text and "means[B,N,2]" in text, text
    assert "-> conformal_pose.PoseResult" in text, text
    text = pydoc.render_doc(cp.pnp_batch, renderer=pydoc.plaintext)
    assert "cov: Optional[numpy.typing.ArrayLike] = None" in text and "x2d[B,N,2]" in text, text


def test_the_api_reference_builds_and_every_public_name_has_a_docstring(tmp_path):
    # tools/python_api_doc.py is the reference's builder and the one docstring rule (a pybind11
    # signature line alone does not count); it fails on any undocumented public name.
    tool = HERE.parents[1] / "tools" / "python_api_doc.py"
    p = run([str(tool), "--out", str(tmp_path)], tmp_path)
    assert p.returncode == 0, p.stdout + p.stderr
    page = (tmp_path / "conformal_pose.html").read_text()
    assert "PoseEstimator" in page and "means[B,N,2]" in page


def test_the_docstring_rule_refuses_a_bare_signature(tmp_path):
    sys.path.insert(0, str(HERE.parents[1] / "tools"))
    try:
        import python_api_doc
    finally:
        sys.path.pop(0)
    assert python_api_doc.own_text("f(x: int) -> int\n") == ""
    assert python_api_doc.own_text("f(x: int) -> int\n\nThe count, px.") == "The count, px."
    assert python_api_doc.own_text("P(covered) >= this") == "P(covered) >= this"