#!/usr/bin/env python3
"""Compile cost of including the library (issue 29): wall time and peak memory of one compiler run
per user program, printed as a Markdown table for docs/benchmarks.md.

Each program is one translation unit a user's project would have: the umbrella header alone, one
region (header-only and in the compiled mode, with the compiled mode's own largest file), an
estimator on a custom term (examples/custom_objective.cpp) in both modes, the Python module's largest TU
(python/src/estimator.cpp) in both modes, and two references without the library (Eigen alone;
OpenCV's SQPnP with a hand-made covariance). Each is compiled to an object file with g++ -std=c++17 and the flags
of its row, one after the other (never two at once), `--runs` times; the table gives the median
time and the largest peak RSS of the compiler (cc1plus, read from wait4's rusage as /usr/bin/time
does). Read the times as ratios: the machines here are shared.

    bench/compile_cost/measure.py [--runs 1] [--cxx g++] > compile_cost.md
    bench/compile_cost/measure.py --syntax-only      the programs no other target builds still compile (ctest)
"""
import argparse
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
EIGEN = "/usr/include/eigen3"
OPENCV = "/usr/include/opencv4"

# (what the user's file does, source, flags beyond -std=c++17, extra include dirs, whether the
# project's build compiles that file already: --syntax-only checks only the others)
PROGRAMS = [
    ("`#include <Eigen/Dense>` only (the floor)", HERE / "eigen_only.cpp", ["-O2"], [], False),
    ("OpenCV `solvePnP` SQPnP + a 6x6 LDLT and a JacobiSVD (what a user would write instead)",
     HERE / "opencv_peer.cpp", ["-O2"], [OPENCV], False),
    ("`#include <conformal_pose/conformal_pose.hpp>` and nothing else", HERE / "include_only.cpp", ["-O2"], [],
     True),  # the umbrella: tests/odr includes it
    ("one `DeterministicPoseRegion::estimate` call", HERE / "one_region.cpp", ["-O2"], [], False),
    ("the same, debug build", HERE / "one_region.cpp", ["-O0", "-g"], [], True),
    # The compiled mode: the same file in a project that links conformal_pose::compiled (the target
    # defines CONFORMAL_POSE_COMPILED); the instances it then calls are compiled once, in the row below.
    ("one `DeterministicPoseRegion::estimate` call, compiled mode", HERE / "one_region.cpp",
     ["-O2", "-DCONFORMAL_POSE_COMPILED=1"], [], True),  # tests/: compiled_mode_user_file
    ("the same, compiled mode, debug build", HERE / "one_region.cpp", ["-O0", "-g", "-DCONFORMAL_POSE_COMPILED=1"], [],
     False),
    ("once per build: the compiled mode's estimator of one loss (src/pinhole_estimator.cpp)",
     REPO / "src" / "pinhole_estimator.cpp", ["-O3", "-fPIC", "-DCONFORMAL_POSE_COMPILED_LOSS=HuberLoss"], [], True),
    # The build compiles this file in the compiled mode (the second row); --syntax-only checks the first.
    ("`PoseEstimator` on a custom term (examples/custom_objective.cpp)", REPO / "examples" / "custom_objective.cpp",
     ["-O2"], [], False),
    ("the same, compiled mode (EPnP, the IFT from a linearization and the region are the library's)",
     REPO / "examples" / "custom_objective.cpp", ["-O2", "-DCONFORMAL_POSE_COMPILED=1"], [], True),
    ("the Python module's largest file (python/src/estimator.cpp), header-only", REPO / "python" / "src" / "estimator.cpp",
     ["-O3", "-fPIC", "-fvisibility=hidden"], ["pybind11", "python"], True),
    ("the same, compiled mode (as the module is built)", REPO / "python" / "src" / "estimator.cpp",
     ["-O3", "-fPIC", "-fvisibility=hidden", "-DCONFORMAL_POSE_COMPILED=1"], ["pybind11", "python"], True),
]


def include_flags(extra):
    flags = ["-I", str(REPO / "include"), "-isystem", EIGEN]
    for e in extra:
        if e == "pybind11":
            import pybind11  # Debian's python3-pybind11
            flags += ["-isystem", pybind11.get_include()]
        elif e == "python":
            flags += ["-isystem", sysconfig.get_paths()["include"]]
        else:
            flags += ["-isystem", e]
    return flags


def run(cmd):
    """Wall time (s) and peak RSS (MiB) of one compiler run; raises with its output on failure."""
    with tempfile.TemporaryFile() as log:  # a file, not a pipe: a long error log cannot block the compiler
        start = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        # wait4's rusage covers the driver and the children it waited for (cc1plus, as): max RSS of them.
        _, status, usage = os.wait4(p.pid, 0)
        elapsed = time.perf_counter() - start
        p.returncode = code = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
        if code != 0:
            log.seek(0)
            raise RuntimeError(f"{' '.join(cmd)} failed ({code}):\n{log.read().decode(errors='replace')}")
    return elapsed, usage.ru_maxrss / 1024.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1, help="compiler runs per program (median time, largest memory)")
    ap.add_argument("--cxx", default="g++")
    ap.add_argument("--syntax-only", action="store_true",
                    help="only check (-fsyntax-only) that the programs no other target builds compile")
    a = ap.parse_args()
    if shutil.which(a.cxx) is None:
        sys.exit(f"measure.py: {a.cxx} not found")
    if a.runs < 1:
        sys.exit("measure.py: --runs must be >= 1")
    version = subprocess.run([a.cxx, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for what, src, flags, extra, built_elsewhere in PROGRAMS:
            if not src.is_file():
                sys.exit(f"measure.py: {src} is missing")
            if a.syntax_only and built_elsewhere:
                continue
            out = ["-fsyntax-only"] if a.syntax_only else ["-c", "-o", str(pathlib.Path(tmp) / "out.o")]
            cmd = [a.cxx, "-std=c++17"] + flags + include_flags(extra) + [str(src)] + out
            results = [run(cmd) for _ in range(1 if a.syntax_only else a.runs)]
            rows.append((what, " ".join(flags), statistics.median(r[0] for r in results), max(r[1] for r in results)))
            print(f"measure.py: {src.name} {' '.join(flags)}: {rows[-1][2]:.1f} s, {rows[-1][3]:.0f} MiB", file=sys.stderr)
    if a.syntax_only:
        print(f"measure.py: the {len(rows)} programs no other target builds compile ({version})")
        return
    floor = rows[0][2]
    print(f"{version}; `-std=c++17`, one translation unit to an object file, {a.runs} run(s) each, one at a time; "
          "median wall time, largest peak memory of the compiler.\n")
    print("| what the user's .cpp does | flags | time | vs Eigen only | peak memory |")
    print("|---|---|---:|---:|---:|")
    for what, flags, t, m in rows:
        print(f"| {what} | `{flags}` | {t:.1f} s | {t / floor:.1f}x | {m:.0f} MiB |")


if __name__ == "__main__":
    main()
