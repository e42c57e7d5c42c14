#!/usr/bin/env python3
"""The Python module against the C++ benchmark, the CLI and cv2.solvePnP, in one run (issue 12).

Measures, on the scene of bench/bench_batch.cpp (LINEMOD camera, 20 cm object 1 m away, N = 9,
3 px anisotropic noise, Mahalanobis regions at q = 3, tangent chart, unit rule):
  - fixed overhead per call: estimate() on B = 1 minus the C++ single-call cost per instance
    (BM_SingleCall of bench_batch, run here when its binary is given), and estimate() on B = 0;
  - per-instance cost of estimate() at B = 1, 64, 1024 (threads = 1 and 2);
  - the same regions through `conformal-pose region` from Python (subprocess + JSON), per instance;
  - cv2.solvePnP (SQPNP and ITERATIVE, pose only) in a Python loop, per instance;
  - pnp_batch on dense correspondences (B = 32 items of N = 512 and 4096, each item its own object
    points, Huber, one thread), per keypoint, against bench_batch's BM_CorrespondenceBatch on the
    same recipe: J:0 for the default call (pose and H_yy), J:1 for pose_jacobian=True.
Goals: fixed overhead <= 20 us per call; per instance at B = 1024 within 1.5x of C++ (BM_Batch);
pnp_batch per keypoint within 1.2x of C++ (issue 33).

  python3 bench/bench_python.py [--bench-batch build/bench/bench_batch] [--cli build/examples/conformal-pose]
Prints a Markdown table; --json FILE writes the numbers.
"""
import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

import numpy as np

import conformal_pose as cp

REPO = pathlib.Path(__file__).resolve().parents[1]
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
N = 9


def scene_pose():
    """bench_batch's pose: R = exp([0.4, -0.3, 0.2]) (Rodrigues), t = (0.05, -0.03, 1.0) m."""
    w = np.array([0.4, -0.3, 0.2])
    th = np.linalg.norm(w)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx, np.array([0.05, -0.03, 1.0])


def scene(B, seed=9):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.1, 0.1, size=(N, 3))
    R, t = scene_pose()
    x = (K @ (R @ P.T + t[:, None])).T
    x = x[:, :2] / x[:, 2:]
    means = x[None] + rng.normal(size=(B, N, 2)) * [3.0, 2.0]
    covs = np.broadcast_to(np.array([[9.0, 1.0], [1.0, 4.0]]), (B, N, 2, 2)).copy()
    return P, means, covs


def dense_scene(n, B=32, seed=33):
    """bench_batch's BM_CorrespondenceBatch recipe (its own draws): every item its own n points in
    a 20 cm cube, the pose of scene_pose(), 3 px / 2 px noise, one covariance."""
    rng = np.random.default_rng(seed + n)
    R, t = scene_pose()
    x3d = rng.uniform(-0.1, 0.1, size=(B, n, 3))
    x = (x3d @ R.T + t) @ K.T
    x2d = x[..., :2] / x[..., 2:] + rng.normal(size=(B, n, 2)) * [3.0, 2.0]
    cov = np.broadcast_to(np.array([[9.0, 1.0], [1.0, 4.0]]), (B, n, 2, 2)).copy()
    return x2d, x3d, cov


def best_time(fn, repeat, number=1):
    """Least mean time per call over `repeat` rounds of `number` calls (seconds)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def cpp_figures(binary):
    """Two dicts keyed by benchmark name: us_per_instance, and ns_per_keypoint where it is counted."""
    if not binary or not pathlib.Path(binary).exists():
        return {}, {}
    out = subprocess.run([str(binary), "--benchmark_format=json", "--benchmark_min_time=0.5"],
                         capture_output=True, text=True, check=True).stdout
    per_instance, per_keypoint = {}, {}
    for b in json.loads(out)["benchmarks"]:
        per_instance[b["name"]] = b["us_per_instance"]
        if "ns_per_keypoint" in b:  # Google Benchmark writes this inverted rate in seconds
            per_keypoint[b["name"]] = b["ns_per_keypoint"] * 1e9
    return per_instance, per_keypoint


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bench-batch", default=None, help="bench_batch binary (C++ reference)")
    ap.add_argument("--cli", default=None, help="conformal-pose binary")
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    a = ap.parse_args()
    if a.bench_batch is None:
        cands = sorted(REPO.glob("build*/bench/bench_batch"), key=lambda p: p.stat().st_mtime, reverse=True)
        a.bench_batch = cands[0] if cands else None
    if a.cli is None:
        cands = sorted(REPO.glob("build*/examples/conformal-pose"), key=lambda p: p.stat().st_mtime, reverse=True)
        a.cli = cands[0] if cands else None
    rep = 3 if a.quick else 7

    P, means, covs = scene(1024)
    est = cp.PoseEstimator(K, P)
    rows, fig = [], {}

    def per_instance(B, threads):
        m, c = means[:B].copy(), covs[:B].copy()
        number = max(1, 2048 // B)
        return best_time(lambda: est.estimate(m, c, quantile=3.0, threads=threads), rep, number) / B * 1e6

    fig["py_B0_us_per_call"] = best_time(lambda: est.estimate(means[:0], covs[:0], quantile=3.0), rep, 2000) * 1e6
    for B in (1, 64, 1024):
        for threads in (1, 2):
            if B == 1 and threads == 2:
                continue
            fig[f"py_B{B}_t{threads}_us_per_instance"] = per_instance(B, threads)

    dense_N = (512, 4096)
    for n in dense_N:
        x2d, x3d, cov = dense_scene(n)
        for jac in (False, True):
            fig[f"py_pnp_batch_N{n}_J{int(jac)}_ns_per_keypoint"] = best_time(
                lambda: cp.pnp_batch(x2d, x3d, K, cov=cov, threads=1, pose_jacobian=jac), rep, 1) / x2d.shape[0] / n * 1e9

    cpp, cpp_per_keypoint = cpp_figures(a.bench_batch)
    fig.update({f"cpp_{k}_us_per_instance": v for k, v in cpp.items()})
    fig.update({f"cpp_{k}_ns_per_keypoint": v for k, v in cpp_per_keypoint.items()})
    single = cpp.get("BM_SingleCall/real_time")
    if single:
        fig["py_fixed_overhead_us_per_call"] = fig["py_B1_t1_us_per_instance"] - single

    # The CLI through subprocess, one region per call.
    if a.cli and pathlib.Path(a.cli).exists():
        payload = json.dumps({"camera_K": K.tolist(), "keypoints_3d_m": P.tolist(),
                              "predictions": [{"mean": m.tolist(), "cov": c.tolist()} for m, c in zip(means[0], covs[0])]})
        fig["cli_us_per_instance"] = best_time(
            lambda: subprocess.run([str(a.cli), "region", "--quantile", "3"], input=payload, capture_output=True,
                                   text=True, check=True), rep, 10) * 1e6
    try:
        import cv2
        obj = P.astype(np.float64)
        for name, flag in (("SQPNP", cv2.SOLVEPNP_SQPNP), ("ITERATIVE", cv2.SOLVEPNP_ITERATIVE)):
            def loop(flag=flag):
                for b in range(256):
                    cv2.solvePnP(obj, means[b], K, None, flags=flag)
            fig[f"cv2_solvePnP_{name}_us_per_instance"] = best_time(loop, rep, 1) / 256 * 1e6
    except ImportError:
        pass

    c1 = cpp.get("BM_Batch/1/real_time")
    c2 = cpp.get("BM_Batch/2/real_time")
    rows.append(("C++ single call (BM_SingleCall)", single))
    rows.append(("C++ BM_Batch, 1 thread", c1))
    rows.append(("C++ BM_Batch, 2 threads", c2))
    rows.append(("Python estimate(), B = 0 (per call)", fig["py_B0_us_per_call"]))
    for B in (1, 64, 1024):
        for threads in (1, 2):
            k = f"py_B{B}_t{threads}_us_per_instance"
            if k in fig:
                rows.append((f"Python estimate(), B = {B}, threads = {threads}", fig[k]))
    rows.append(("CLI `region` via subprocess", fig.get("cli_us_per_instance")))
    rows.append(("cv2.solvePnP SQPNP loop (pose only)", fig.get("cv2_solvePnP_SQPNP_us_per_instance")))
    rows.append(("cv2.solvePnP ITERATIVE loop (pose only)", fig.get("cv2_solvePnP_ITERATIVE_us_per_instance")))
    print(f"load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print("| what | us per instance |\n|---|---:|")
    for name, v in rows:
        print(f"| {name} | {'n/a' if v is None else f'{v:.2f}'} |")
    if single:
        print(f"\nfixed overhead per call (B = 1 minus C++ single call): {fig['py_fixed_overhead_us_per_call']:.2f} us (goal <= 20)")
    if c1:
        print(f"B = 1024, 1 thread: Python / C++ BM_Batch/1 = {fig['py_B1024_t1_us_per_instance'] / c1:.3f} (goal <= 1.5)")
    if c2:
        print(f"B = 1024, 2 threads: Python / C++ BM_Batch/2 = {fig['py_B1024_t2_us_per_instance'] / c2:.3f} (goal <= 1.5)")
    if c1 and single:
        print(f"C++: BM_Batch/1 / BM_SingleCall = {c1 / single:.3f} (goal <= 1.05); BM_Batch/1 / BM_Batch/2 = {c1 / c2:.2f} (goal >= 1.7)")
    print("\nDense correspondences, B = 32, Huber, one thread (ns per keypoint):\n")
    print("| N | J | Python pnp_batch | C++ BM_CorrespondenceBatch | Python / C++ (goal <= 1.2) |\n|---:|---:|---:|---:|---:|")
    for n in dense_N:
        for jac in (0, 1):
            py = fig[f"py_pnp_batch_N{n}_J{jac}_ns_per_keypoint"]
            c = cpp_per_keypoint.get(f"BM_CorrespondenceBatch/N:{n}/J:{jac}")
            ratio = f"{py / c:.2f}" if c else "n/a"
            cs = f"{c:.1f}" if c else "n/a"
            print(f"| {n} | {jac} | {py:.1f} | {cs} | {ratio} |")
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps(fig, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
