#!/usr/bin/env python3
"""conformal_pose.torch.pnp against the BPnP recipe, forward and forward+backward, in one run (issue 13).

The peer is the differentiable-PnP recipe as users write it today (BPnP, Chen et al. CVPR 2020, and the
code built on it), implemented here:
  - forward: cv2.solvePnP (SOLVEPNP_ITERATIVE) per item in a Python loop;
  - backward: the implicit function theorem with torch autograd, per item: H_yy by
    torch.autograd.functional.hessian and H_yx by the Jacobian of the autograd gradient, both of the
    squared reprojection error in (Rodrigues vector, t), then J = -H_yy^-1 H_yx and J^T g.
Ours: conformal_pose.torch.pnp, quadratic loss (the recipe's objective) and the default Huber, at
threads = 1 (one core, as the recipe) and threads = 0 (all cores).

Scene: LINEMOD camera, 20 cm object about 1 m away, N = 9, 2 px noise; B = 1, 32, 256. Each figure is
the least mean time per call over several rounds, all in this one run. Sanity check: the recipe's and
our gradients of sum(t) with respect to x2d agree (the translation needs no rotation convention).
Goal: forward+backward at B = 256 at least 100x faster than the recipe.

Dense rows (issue 33): B = 32 items of N = 512 and 4096 correspondences, each item its own object
points and a covariance (bench_python's dense scene), Huber, one thread: pnp_batch alone, the torch
forward, and the torch forward + backward with x2d and cov requiring grad, then with x3d and K too.
Goals: forward + backward (x2d and cov) <= 1.5x the forward at N = 4096; the torch forward <= 1.15x
pnp_batch.

  python3 bench/bench_torch.py [--json FILE]     (needs python3-opencv and python3-torch from Debian)
"""
import argparse
import json
import time

import numpy as np
import torch

import conformal_pose.torch as cpt
import conformal_pose as cp
from bench_python import K, best_time, dense_scene  # the module benchmark's camera, timer and scene

N = 9


def scene(B, seed=3):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.1, 0.1, size=(N, 3))
    xs = []
    for _ in range(B):
        w = rng.normal(size=3) * 0.3
        th = np.linalg.norm(w)
        k = w / th
        Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx
        t = np.array([0.05, -0.03, 1.0]) + rng.normal(size=3) * 0.02
        x = (K @ (R @ P.T + t[:, None])).T
        xs.append(x[:, :2] / x[:, 2:] + rng.normal(size=(N, 2)) * 2.0)
    return P, np.array(xs)


# ----------------------------------------------------------------------------------------------
# The recipe.

def rodrigues(r):
    th = torch.sqrt((r * r).sum() + 1e-30)
    k = r / th
    Kx = torch.stack([torch.stack([torch.zeros((), dtype=r.dtype), -k[2], k[1]]),
                      torch.stack([k[2], torch.zeros((), dtype=r.dtype), -k[0]]),
                      torch.stack([-k[1], k[0], torch.zeros((), dtype=r.dtype)])])
    return torch.eye(3, dtype=r.dtype) + torch.sin(th) * Kx + (1 - torch.cos(th)) * Kx @ Kx


def reprojection(y, x, P, Kt):
    p = P @ rodrigues(y[:3]).T + y[3:]
    q = p @ Kt.T
    return (((q[:, :2] / q[:, 2:]) - x) ** 2).sum()


def recipe_forward(cv2, P, x):
    ys = []
    for b in range(x.shape[0]):
        ok, rvec, tvec = cv2.solvePnP(P, x[b], K, None, flags=cv2.SOLVEPNP_ITERATIVE)
        ys.append(np.concatenate([rvec.ravel(), tvec.ravel()]))
    return np.array(ys)


def recipe_backward(ys, P, x, g_y):
    """Per item: J = -H_yy^-1 H_yx by torch autograd; returns J^T g [B, N, 2]."""
    Pt, Kt = torch.from_numpy(P), torch.from_numpy(K)
    out = []
    for b in range(x.shape[0]):
        y = torch.from_numpy(ys[b]).requires_grad_(True)
        xb = torch.from_numpy(x[b]).requires_grad_(True)
        H = torch.autograd.functional.hessian(lambda yy: reprojection(yy, xb.detach(), Pt, Kt), y.detach())

        def grad_y(xx):
            yy = y.detach().requires_grad_(True)
            (g,) = torch.autograd.grad(reprojection(yy, xx, Pt, Kt), yy, create_graph=True)
            return g

        Hyx = torch.autograd.functional.jacobian(grad_y, xb.detach()).reshape(6, 2 * N)
        J = -torch.linalg.solve(H, Hyx)
        out.append((J.T @ torch.from_numpy(g_y[b])).reshape(N, 2))
    return torch.stack(out)


# ----------------------------------------------------------------------------------------------

def ours(P, x, loss, threads, backward):
    xt = torch.from_numpy(x).requires_grad_(backward)
    R, t, info = cpt.pnp(xt, torch.from_numpy(P), torch.from_numpy(K), loss=loss, threads=threads)
    if backward:
        (R.sum() + t.sum()).backward()
    return xt


def dense_rows(rep):
    """pnp_batch, the torch forward and forward + backward on the dense scenes (ms per batch)."""
    rows = []
    for n in (512, 4096):
        x2d, x3d, cov = dense_scene(n)
        Kt = torch.from_numpy(K)

        def fwd_bwd(geometry=False):
            xt = torch.from_numpy(x2d).requires_grad_(True)
            ct = torch.from_numpy(cov).requires_grad_(True)
            Pt = torch.from_numpy(x3d).requires_grad_(geometry)
            Kg = torch.from_numpy(K.copy()).requires_grad_(geometry)
            R, t, _ = cpt.pnp(xt, Pt, Kg, cov=ct, threads=1)
            (R.sum() + t.sum()).backward()

        rows.append({
            "N": n,
            "pnp_batch_ms": best_time(lambda: cp.pnp_batch(x2d, x3d, K, cov=cov, threads=1), rep) * 1e3,
            "forward_ms": best_time(lambda: cpt.pnp(torch.from_numpy(x2d), torch.from_numpy(x3d), Kt,
                                                    cov=torch.from_numpy(cov), threads=1), rep) * 1e3,
            "fwd_bwd_ms": best_time(fwd_bwd, rep) * 1e3,
            "fwd_bwd_geometry_ms": best_time(lambda: fwd_bwd(True), rep) * 1e3,
        })
    return rows


def main():
    import cv2
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    a = ap.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    fig = {}
    # Sanity: the same gradient (of sum(t), quadratic objective at unit covariance) by both.
    P, x = scene(8)
    ys = recipe_forward(cv2, P, x)
    g_y = np.zeros((8, 6))
    g_y[:, 3:] = 1.0
    g_recipe = recipe_backward(ys, P, x, g_y).numpy()
    xt = torch.from_numpy(x).requires_grad_(True)
    R, t, info = cpt.pnp(xt, torch.from_numpy(P), torch.from_numpy(K), loss="quadratic", threads=1)
    t.sum().backward()
    # cv2's ITERATIVE can return the mirror pose, behind the camera (t_z < 0): compared only where it did not.
    good = ys[:, 5] > 0
    fig["recipe_behind_camera"] = int((~good).sum())
    fig["ours_behind_camera"] = int((t.detach().numpy()[:, 2] <= 0).sum())
    fig["sanity_items"] = int(good.sum())
    fig["gradient_agreement_max_rel"] = float(np.abs(xt.grad.numpy()[good] - g_recipe[good]).max() /
                                              np.abs(g_recipe[good]).max())
    fig["pose_agreement_t_max_m"] = float(np.abs(t.detach().numpy()[good] - ys[good, 3:]).max())

    rows = []
    for B in (1, 32, 256):
        P, x = scene(B)
        rep_recipe = 3 if B == 256 else 5
        rep = 30 if B == 256 else 200
        f_recipe = best_time(lambda: recipe_forward(cv2, P, x), rep_recipe * 3)
        ysB = recipe_forward(cv2, P, x)
        gB = np.ones((B, 6))
        fb_recipe = best_time(lambda: recipe_backward(recipe_forward(cv2, P, x), P, x, gB), rep_recipe)
        row = {"B": B, "recipe_forward_ms": f_recipe * 1e3, "recipe_fwd_bwd_ms": fb_recipe * 1e3}
        for loss in ("quadratic", "huber"):
            for threads in (1, 0):
                key = f"{loss}_t{threads}"
                row[f"ours_{key}_forward_ms"] = best_time(lambda: ours(P, x, loss, threads, False), rep) * 1e3
                row[f"ours_{key}_fwd_bwd_ms"] = best_time(lambda: ours(P, x, loss, threads, True), rep) * 1e3
        del ysB
        rows.append(row)
    fig["rows"] = rows
    fig["dense_rows"] = dense_rows(7)

    print(f"Sanity on {fig['sanity_items']} items: recipe vs ours, d sum(t)/d x2d max relative difference "
          f"{fig['gradient_agreement_max_rel']:.2e}; |t_cv2 - t_ours| max {fig['pose_agreement_t_max_m']:.2e} m "
          f"(cv2 ITERATIVE put {fig['recipe_behind_camera']} of 8 poses behind the camera; "
          f"ours: {fig['ours_behind_camera']})\n")
    print("| B | recipe fwd | recipe fwd+bwd | ours fwd (1 thread) | ours fwd+bwd (1 thread) | ours fwd+bwd (all cores) "
          "| fwd+bwd speed-up (1 thread) |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['B']} | {r['recipe_forward_ms']:.2f} ms | {r['recipe_fwd_bwd_ms']:.1f} ms "
              f"| {r['ours_huber_t1_forward_ms']:.3f} ms | {r['ours_huber_t1_fwd_bwd_ms']:.3f} ms "
              f"| {r['ours_huber_t0_fwd_bwd_ms']:.3f} ms | {r['recipe_fwd_bwd_ms'] / r['ours_huber_t1_fwd_bwd_ms']:.0f}x |")
    print("\nQuadratic loss (the recipe's own objective), 1 thread, fwd+bwd: " +
          ", ".join(f"B={r['B']}: {r['ours_quadratic_t1_fwd_bwd_ms']:.3f} ms "
                    f"({r['recipe_fwd_bwd_ms'] / r['ours_quadratic_t1_fwd_bwd_ms']:.0f}x)" for r in rows))
    print("\nDense correspondences, B = 32, Huber, one thread; fwd+bwd with x2d and cov requiring grad, then with "
          "x3d and K too:\n")
    print("| N | pnp_batch | torch fwd | torch fwd+bwd | fwd+bwd, x3d and K too | fwd / pnp_batch (goal <= 1.15) "
          "| fwd+bwd / fwd (goal <= 1.5) | with x3d and K / fwd |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in fig["dense_rows"]:
        print(f"| {r['N']} | {r['pnp_batch_ms']:.2f} ms | {r['forward_ms']:.2f} ms | {r['fwd_bwd_ms']:.2f} ms "
              f"| {r['fwd_bwd_geometry_ms']:.2f} ms | {r['forward_ms'] / r['pnp_batch_ms']:.3f} "
              f"| {r['fwd_bwd_ms'] / r['forward_ms']:.3f} | {r['fwd_bwd_geometry_ms'] / r['forward_ms']:.3f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(fig, f, indent=2)


if __name__ == "__main__":
    main()
