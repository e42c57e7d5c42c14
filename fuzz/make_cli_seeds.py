#!/usr/bin/env python3
"""Writes the hand-made seeds of fuzz_cli (valid inputs of every subcommand) into
tests/fuzz_corpus/fuzz_cli/. Scene: the real LM-O duck instance of the repository's
data/lmo_duck_purse_instance.json (LINEMOD camera, nine keypoints, the baseline's conformal balls),
the points rounded to 6 digits and the balls to 4. See fuzz/fuzz_cli.cpp for the input layout."""
import json, os, sys

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "tests", "fuzz_corpus", "fuzz_cli")
with open(os.path.join(HERE, "..", "data", "lmo_duck_purse_instance.json")) as f:
    DUCK = json.load(f)
K = DUCK["camera_K"]
P = [[round(x, 6) for x in p] for p in DUCK["keypoints_3d_m"]]
C = [[round(x, 4) for x in b["center_px"]] for b in DUCK["keypoint_balls"]]
Rad = [round(b["radius_px"], 4) for b in DUCK["keypoint_balls"]]

COMMANDS = ["calibrate", "region", "calibrate-pose", "sample"]
OPTIONS = {  # name -> number of table entries, in the order of fuzz_cli.cpp
    "calibrate": [("epsilon", 17), ("score", 5), ("rule", 4)],
    "region": [("quantile", 13), ("calibration", 5), ("score", 5), ("rotation", 4), ("region", 4), ("loss", 3),
               ("huber-delta", 8), ("pose-calibration", 5)],
    "calibrate-pose": [("epsilon", 17), ("quantile", 13), ("calibration", 5), ("score", 5), ("rotation", 4),
                       ("loss", 3), ("huber-delta", 8)],
    "sample": [("trials", 10), ("seed", 6)],
}


def byte_for(index, size):
    """A printable byte b != '.' with b % size == index."""
    for b in range(65, 127):
        if b % size == index:
            return b
    raise ValueError


def header(cmd, chosen, extra=0):
    h = [byte_for(COMMANDS.index(cmd), 4)]
    for name, size in OPTIONS[cmd]:
        h.append(byte_for(chosen[name], size) if name in chosen else ord("."))
    h += [ord(".")] * (9 - len(h))
    h.append(byte_for(extra, 8) if extra else ord("."))
    return bytes(h)


def preds(shift=0.0):
    return [{"mean": [round(c[0] + shift, 4), round(c[1] - shift, 4)], "cov": [[round(r * r / 9, 3), 0.1], [0.1, round(r * r / 12, 3)]]} for c, r in zip(C, Rad)]


def dumps(o):
    return json.dumps(o, separators=(",", ":"))


base = {"camera_K": K, "keypoints_3d_m": P}
balls = dict(base, keypoint_balls=[{"center_px": c, "radius_px": r} for c, r in zip(C, Rad)])
region_pred = dict(base, predictions=preds())
cal_set = {"instances": [{"keypoints_2d_gt": [[round(c[0] + 0.7 * ((i + n) % 3 - 1), 4), round(c[1] + 0.5 * ((i * n) % 3 - 1), 4)]
                                              for n, c in enumerate(C)], "predictions": preds(0.1 * i)}
                         for i in range(4)]}
pose_gt = {"R": [[-0.9393717845963702, 0.3057717418485816, -0.15519114727044342],  # baseline_average_pose
                 [0.34042154635212596, 0.7772823508270624, -0.5290985899357357],
                 [-0.041156057676359104, -0.5498506969893192, -0.8342483982225557]],
           "t_m": [0.115073, -0.237155, 1.048487]}
cal_pose = dict(base, instances=[{"predictions": preds(0.3 * i), "pose_gt": pose_gt} for i in range(3)])
cal_file = {"epsilon": 0.1, "score": "mahalanobis", "rule": "exact", "n": 20, "rank": 19, "quantile": 3.1,
            "finite": True}
pose_file = {"epsilon": 0.1, "n": 20, "rotation_scale": 2.5, "translation_scale": 4.0, "finite": True,
             "rotation": "tangent", "score": "mahalanobis", "failed_instances": 0}

seeds = {
    "calibrate_default": (header("calibrate", {}), dumps(cal_set)),
    "calibrate_paper_det_rule_paper": (header("calibrate", {"epsilon": 2, "score": 1, "rule": 1}), dumps(cal_set)),
    "region_balls_default": (header("region", {}), dumps(balls)),
    "region_balls_linearized_euler": (header("region", {"rotation": 1, "region": 1}), dumps(balls)),
    "region_pred_quantile_quadratic": (header("region", {"quantile": 0, "loss": 1}), dumps(region_pred)),
    "region_pred_calibration_file": (header("region", {"calibration": 0}),
                                     dumps(region_pred) + "\n#FILE\n" + dumps(cal_file)),
    "region_pred_pose_conformal": (header("region", {"quantile": 0, "region": 2, "pose-calibration": 0}),
                                   dumps(region_pred) + "\n#FILE\n\n#FILE\n" + dumps(pose_file)),
    "calibrate_pose_quantile_eps05": (header("calibrate-pose", {"quantile": 0, "epsilon": 2}), dumps(cal_pose)),
    "calibrate_pose_calibration_axis_angle": (header("calibrate-pose", {"calibration": 0, "rotation": 2}),
                                              dumps(cal_pose) + "\n#FILE\n" + dumps(cal_file)),
    "sample_50_trials": (header("sample", {"trials": 0, "seed": 2}), dumps(balls)),
}
os.makedirs(OUT, exist_ok=True)
for name, (h, body) in seeds.items():
    with open(os.path.join(OUT, "seed_" + name), "wb") as f:
        f.write(h + body.encode())
print(f"wrote {len(seeds)} seeds to {os.path.normpath(OUT)}", file=sys.stderr)
