#!/usr/bin/env python3
"""End-to-end training through conformal_pose.torch.pnp, then calibrated pose regions (issue 13).

A simulated keypoint detector on the LM-O duck (the baseline's semantic keypoints, LINEMOD camera) is
biased: every keypoint has a fixed offset of a few pixels, and its noise differs from keypoint to
keypoint (two are ten times noisier than the rest). The model learns, from poses alone, a correction
per keypoint (an offset in pixels) and a log-variance per keypoint, by minimising a pose loss through
the differentiable PnP layer (Huber objective, exact IFT gradients in x2d and in the covariances).
Then, on held-out images, it calibrates keypoint and pose regions (pose-conformal, eps = 0.1) and
prints their coverage.

    python3 examples/python/train_pose_layer.py [--data data] [--steps 150] [--seed 1]

Runs in a few seconds on one core. Needs the installed package (tools/install-python.sh) and torch.
"""
import argparse
import json
import pathlib
import time

import numpy as np
import torch

import conformal_pose as cp
import conformal_pose.torch as cpt

REPO = pathlib.Path(__file__).resolve().parents[2]
# LINEMOD / LM-O camera (public BOP figures).
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])


def rotation(rng, n):
    """n random rotations within about 35 degrees of facing the camera."""
    w = rng.normal(size=(n, 3)) * 0.35
    th = np.linalg.norm(w, axis=1, keepdims=True)
    k = w / th
    Kx = np.zeros((n, 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx = Kx - Kx.transpose(0, 2, 1)
    s, c = np.sin(th)[:, :, None], np.cos(th)[:, :, None]
    return np.eye(3) + s * Kx + (1 - c) * Kx @ Kx


class Detector:
    """The biased, heteroscedastic keypoint detector the model has to correct."""

    def __init__(self, n, rng):
        self.bias = rng.normal(size=(n, 2)) * 4.0           # px, fixed per keypoint
        self.sigma = np.full(n, 1.0)
        self.sigma[[1, 4]] = 10.0                            # two unreliable keypoints
        self.rng = rng

    def images(self, X, m):
        R = rotation(self.rng, m)
        t = np.stack([self.rng.uniform(-0.1, 0.1, m), self.rng.uniform(-0.08, 0.08, m), self.rng.uniform(0.6, 1.2, m)], 1)
        p = np.einsum("bij,nj->bni", R, X) + t[:, None, :]
        x = np.einsum("ij,bnj->bni", K, p)
        x = x[..., :2] / x[..., 2:]
        noise = self.rng.normal(size=x.shape) * self.sigma[None, :, None]
        return x + self.bias + noise, x, R, t


def pose_errors(R, t, R_gt, t_gt):
    """Rotation error (deg) and translation error (mm) per item."""
    c = (np.einsum("bij,bij->b", R, R_gt) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1, 1))), 1000 * np.linalg.norm(t - t_gt, axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO / "data"),
                    help="folder with semantic_keypoints_3d_mm.json (default: the repository's data/)")
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--epsilon", type=float, default=0.1)
    a = ap.parse_args()
    start = time.perf_counter()
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    kp_file = pathlib.Path(a.data) / "semantic_keypoints_3d_mm.json"
    if not kp_file.is_file():
        ap.error(f"--data: {kp_file} not found")
    kp = json.load(open(kp_file))
    X = np.asarray(kp["lmo"]["9"], dtype=np.float64) / 1000.0   # LM-O duck (object 9), metres
    N = len(X)
    det = Detector(N, rng)

    offset = torch.zeros(N, 2, dtype=torch.float64, requires_grad=True)    # px, subtracted
    log_var = torch.zeros(N, dtype=torch.float64, requires_grad=True)      # log px^2
    opt = torch.optim.Adam([{"params": [offset], "lr": 0.3}, {"params": [log_var], "lr": 0.1}])
    X_t, K_t = torch.from_numpy(X), torch.from_numpy(K)

    def model(x_det):
        B = x_det.shape[0]
        x2d = torch.from_numpy(x_det) - offset
        cov = (torch.exp(log_var)[:, None, None] * torch.eye(2, dtype=torch.float64)).expand(B, N, 2, 2)
        return x2d, cov

    held_out = det.images(X, 1000)
    x_test, _, R_test, t_test = held_out

    def evaluate():
        with torch.no_grad():
            x2d, cov = model(x_test)
            R, t, info = cpt.pnp(x2d, X_t, K_t, cov=cov)
        ok = info["ok"].numpy()
        er, et = pose_errors(R.numpy()[ok], t.numpy()[ok], R_test[ok], t_test[ok])
        return np.median(er), np.median(et), ok.mean()

    r0, t0, ok0 = evaluate()
    print(f"held-out (1000 images), before training: median rotation error {r0:.2f} deg, translation {t0:.1f} mm, "
          f"solved {100 * ok0:.1f} %")
    losses = []
    for step in range(a.steps):
        x_det, _, R_gt, t_gt = det.images(X, a.batch)
        x2d, cov = model(x_det)
        R, t, info = cpt.pnp(x2d, X_t, K_t, cov=cov)
        ok = info["ok"]
        # Pose loss: chordal rotation distance (rad^2 for small angles) and translation in units of 1 cm.
        lr = ((R - torch.from_numpy(R_gt)) ** 2).sum((1, 2)) / 2
        lt = (((t - torch.from_numpy(t_gt)) / 0.01) ** 2).sum(1)
        # Failed items (info["ok"] False) carry a placeholder pose: masked with where, not a product.
        loss = torch.where(ok, lr * 1e3 + lt, torch.zeros((), dtype=lr.dtype)).sum() / ok.sum().clamp(min=1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
        if step % 25 == 0 or step == a.steps - 1:
            print(f"step {step:4d}  pose loss {np.mean(losses[-25:]):9.3f}")
    r1, t1, ok1 = evaluate()
    print(f"held-out, after training:  median rotation error {r1:.2f} deg, translation {t1:.1f} mm, solved {100 * ok1:.1f} %")
    print("learned offsets vs the detector's bias (px), per keypoint: max |difference| "
          f"{np.abs(offset.detach().numpy() - det.bias).max():.2f}")
    sig = np.exp(0.5 * log_var.detach().numpy())
    print("learned noise scale, relative (the two noisy keypoints were 10x):",
          " ".join(f"{s / np.median(sig):.1f}" for s in sig))

    # Calibrate on the first half of the held-out images, test on the second half.
    with torch.no_grad():
        x2d, cov = model(x_test)
    x2d, cov = x2d.numpy(), cov.numpy().copy()
    _, kp_gt, _, _ = held_out
    cal, test = slice(0, 500), slice(500, 1000)
    kc = cp.calibrate_keypoints(x2d[cal], cov[cal], kp_gt[cal], a.epsilon)
    est = cp.PoseEstimator(K, X)
    pc = est.calibrate_pose(x2d[cal], cov[cal], R_test[cal], t_test[cal], kc, a.epsilon)
    for region in ("pose-conformal", "joint"):
        R, t, info = cpt.pnp(torch.from_numpy(x2d[test]), X_t, K_t, cov=torch.from_numpy(cov[test]), quantile=kc,
                             region=region, pose_calibration=pc)
        inside = cpt.region_contains(R, t, info, R_test[test], t_test[test])
        v = info["regions"]
        print(f"{region:15s} eps = {a.epsilon}: rotation covered {100 * inside['rotation'].float().mean():.1f} %, "
              f"translation {100 * inside['translation'].float().mean():.1f} %, whole pose {100 * inside['pose'].float().mean():.1f} % "
              f"(n = {test.stop - test.start}); median volumes {v['rotation_volume_deg3'].median():.3g} deg^3, "
              f"{v['translation_volume_m3'].median():.3g} m^3")
    print(f"total {time.perf_counter() - start:.1f} s")
    if not (r1 < r0 and t1 < t0 and np.mean(losses[-25:]) < np.mean(losses[:25])):
        raise SystemExit("training did not reduce the loss and the held-out pose error")


if __name__ == "__main__":
    main()
