#!/usr/bin/env python3
"""Writes the inputs of the README's CLI examples into data/examples/ (sources: data/README.md).

A simulated detector on real geometry: the LM-O duck's keypoints (data/semantic_keypoints_3d_mm.json,
object 9) seen by the LINEMOD camera (data/lmo_duck_purse_instance.json) in random poses 0.6-1.4 m
away. Each keypoint gets a predicted covariance (std lognormal around 3 px, a little anisotropic) and
a true error drawn from 1.2 times it, so the raw Gaussians under-cover and the calibration has work to
do. Python's own Mersenne Twister with fixed seeds, numbers rounded to 4-6 digits: rerunning this
script rewrites the same bytes.

    python3 tools/make_cli_examples.py          # writes data/examples/*.json
    python3 tools/make_cli_examples.py --check  # exit 1 unless data/examples/ holds exactly these bytes (ctest)

Files: lmo_duck_calibration.json (keypoint calibration set: `conformal-pose calibrate`),
lmo_duck_pose_calibration.json (a disjoint set with ground-truth poses: `calibrate-pose`),
lmo_duck_image.json (one more image: `region`).
"""
import argparse
import json
import math
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "data")
WIDTH, HEIGHT = 640, 480


def load(name):
    with open(os.path.join(DATA, name)) as f:
        return json.load(f)


def quat_to_R(w, x, y, z):
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def project(K, R, t, X):
    p = [sum(R[r][c] * X[c] for c in range(3)) + t[r] for r in range(3)]
    return [K[0][0] * p[0] / p[2] + K[0][1] * p[1] / p[2] + K[0][2], K[1][1] * p[1] / p[2] + K[1][2]], p[2]


def image(rng, K, X):
    """One image: (pose, true keypoints, predictions); redrawn until every keypoint is in view."""
    while True:
        q = [rng.gauss(0, 1) for _ in range(4)]
        n = math.sqrt(sum(v * v for v in q))
        R = quat_to_R(*(v / n for v in q))
        z = rng.uniform(0.6, 1.4)
        u, v = rng.uniform(100, WIDTH - 100), rng.uniform(100, HEIGHT - 100)
        t = [(u - K[0][2]) * z / K[0][0], (v - K[1][2]) * z / K[1][1], z]
        gt = [project(K, R, t, x) for x in X]
        if all(d > 0.1 and 0 <= p[0] < WIDTH and 0 <= p[1] < HEIGHT for p, d in gt):
            break
    preds = []
    for p, _ in gt:
        s = 3.0 * math.exp(0.3 * rng.gauss(0, 1))           # predicted std, px
        a, b = s * rng.uniform(0.8, 1.25), s * rng.uniform(0.8, 1.25)
        th = rng.uniform(0, math.pi)
        c, sn = math.cos(th), math.sin(th)
        cov = [[c * c * a * a + sn * sn * b * b, c * sn * (a * a - b * b)],
               [c * sn * (a * a - b * b), sn * sn * a * a + c * c * b * b]]
        e1, e2 = rng.gauss(0, 1.2), rng.gauss(0, 1.2)       # error in the covariance's own axes
        mean = [p[0] + c * a * e1 - sn * b * e2, p[1] + sn * a * e1 + c * b * e2]
        preds.append({"mean": [round(m, 4) for m in mean],
                      "cov": [[round(cov[0][0], 4), round(cov[0][1], 4)], [round(cov[1][0], 4), round(cov[1][1], 4)]]})
    pose = {"R": [[round(r, 9) for r in row] for row in R], "t_m": [round(x, 6) for x in t]}
    return pose, [[round(p[0], 4), round(p[1], 4)] for p, _ in gt], preds


def instances(seed, count, K, X):
    rng = random.Random(seed)
    out = []
    for _ in range(count):
        pose, gt, preds = image(rng, K, X)
        out.append({"keypoints_2d_gt": gt, "predictions": preds, "pose_gt": pose})
    return out


def documents():
    """{file name: text} of every example file."""
    K = load("lmo_duck_purse_instance.json")["camera_K"]
    X = [[round(v / 1000.0, 9) for v in p] for p in load("semantic_keypoints_3d_mm.json")["lmo"]["9"]]
    about = ("Simulated detections of the LM-O duck (object 9) with the LINEMOD camera, written by "
             "tools/make_cli_examples.py (seeded); inputs of the README's conformal-pose examples. Units: px, m.")
    docs = {}
    for name, seed in (("lmo_duck_calibration.json", 1), ("lmo_duck_pose_calibration.json", 2)):
        docs[name] = {"description": about, "camera_K": K, "keypoints_3d_m": X, "instances": instances(seed, 60, K, X)}
    one = instances(3, 1, K, X)[0]
    docs["lmo_duck_image.json"] = {"description": about, "camera_K": K, "keypoints_3d_m": X,
                                   "predictions": one["predictions"], "pose_gt": one["pose_gt"]}
    return {name: json.dumps(doc, separators=(",", ":")) + "\n" for name, doc in docs.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with data/examples/ instead of writing")
    a = ap.parse_args()
    out = os.path.normpath(os.path.join(DATA, "examples"))
    docs = documents()
    if a.check:
        stale = [n for n, text in docs.items()
                 if not os.path.isfile(os.path.join(out, n)) or open(os.path.join(out, n)).read() != text]
        for n in stale:
            print(f"{os.path.join(out, n)}: differs from what tools/make_cli_examples.py writes", file=sys.stderr)
        print(f"{len(docs) - len(stale)} passed, {len(stale)} failed")
        return 1 if stale else 0
    os.makedirs(out, exist_ok=True)
    for name, text in docs.items():
        with open(os.path.join(out, name), "w") as f:
            f.write(text)
    print("wrote", ", ".join(sorted(docs)), "to", out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
