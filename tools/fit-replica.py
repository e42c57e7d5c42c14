#!/usr/bin/env python3
"""Fits the replicas' simulated detectors to the seed paper's own results.

The paper's method (`paper-unit`: paper-det balls, the Unit rule, no symmetry handling) at eps = 0.1,
seed 1, on the LM-O replica must give, per object, the eta_t and eta_R of the paper's Table 3; on the
SPEED replica its one row. The figures come from the tool itself (results.json's "paper" entry, from
include/conformal_pose/evaluation/paper_results.hpp), so this script holds no copy of them.

Knobs (DetectorModel, replica.hpp):
  - LM-O, per object, by bisection with every other knob fixed, in rounds: image_errors offset_px
    (moves eta_t) and rotation_deg (moves eta_R); for the eggbox, whose rotation coverage collapses,
    symmetric_label_share moves eta_R and rotation_deg is the mean of the other objects'. Around that,
    sigma_median_px and sigma_log_spread from a grid: the pair whose mean Acc, V_t and V_R come closest
    to the paper's (the largest of the three log ratios). Fixed: scale_log_spread 0.03, glue's
    symmetric_label_share 0.
  - SPEED, by a coarse-to-fine grid on both at once (their effects are entangled there):
    scale_log_spread (moves eta_t: at 3-30 m depth is what a region misses) and rotation_deg (eta_R).
    Fixed: offset_px 0, sigma_log_spread 0.25.

  tools/fit-replica.py [--cli PATH] [--write | --check]

Prints the fitted block; --write puts it between the BEGIN/END lines of replica.hpp, --check exits 1
unless the committed block is what the fit gives now. About 3 minutes on 2 cores.
"""
import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
SOURCE = ROOT / "include/conformal_pose/evaluation/replica.hpp"
BEGIN = "// BEGIN fitted by tools/fit-replica.py"
END = "// END fitted by tools/fit-replica.py"
SCALE_LOG_SPREAD = 0.03
LMO_SIGMA_MEDIANS_PX = [0.75, 1.0, 1.5]
LMO_SIGMA_LOG_SPREADS = [0.0, 0.05, 0.1]
SPEED_SIGMA_LOG_SPREAD = 0.25
EGGBOX, TANGO = 10, 0
ROUNDS = 4
STEPS = 10
OFFSET_RANGE = (0.0, 16.0)
ROTATION_RANGE = (0.0, 20.0)
SHARE_RANGE = (0.0, 0.6)
SPEED_SCALE_RANGE = (0.0, 0.2)
SPEED_LEVELS = 4


def rounded(x):
    return round(x, 2)


class Tool:
    def __init__(self, cli, work):
        self.cli, self.work, self.runs = cli, pathlib.Path(work), 0

    def evaluate(self, dataset, model):
        """paper-unit on a replica under `model` (DetectorModel fields): results.json as a dict."""
        detector = self.work / "detector.json"
        detector.write_text(json.dumps(model))
        out = self.work / "out"
        subprocess.run([self.cli, "evaluate", "--dataset", dataset, "--methods", "paper-unit", "--epsilon", "0.1",
                        "--seed", "1", "--symmetry", "except-paper", "--detector", str(detector), "--out", str(out),
                        "--figures", "off"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.runs += 1
        return json.loads((out / "results.json").read_text())


def lmo_model(sigma, g, errors):
    return {"sigma_median_px": sigma, "sigma_log_spread": g,
            "image_errors_per_object": {str(i): dict(e, scale_log_spread=SCALE_LOG_SPREAD) for i, e in errors.items()}}


def bisect(evaluate, params, knobs):
    """One bisection per (object, knob, metric, range) at once: the metric falls as the knob grows."""
    lo = {k: r[0] for k, (_, _, r) in knobs.items()}
    hi = {k: r[1] for k, (_, _, r) in knobs.items()}
    for _ in range(STEPS):
        for (obj, knob), _ in knobs.items():
            params[obj][knob] = 0.5 * (lo[(obj, knob)] + hi[(obj, knob)])
        got, paper = evaluate(params)
        for (obj, knob), (name, metric, _) in knobs.items():
            if got[name][metric] > paper[name][metric]:
                lo[(obj, knob)] = params[obj][knob]
            else:
                hi[(obj, knob)] = params[obj][knob]
    for (obj, knob) in knobs:
        params[obj][knob] = rounded(0.5 * (lo[(obj, knob)] + hi[(obj, knob)]))


def fit_lmo(tool):
    first = tool.evaluate("lmo", lmo_model(3.0, 0.1, {}))
    ids = {name: p["object_id"] for name, p in first["paper"]["per_object"].items()}
    best = None
    for sigma, g in ((s, g) for s in LMO_SIGMA_MEDIANS_PX for g in LMO_SIGMA_LOG_SPREADS):
        errors = {i: {"offset_px": 2.0, "rotation_deg": 3.0, "symmetric_label_share": 0.0} for i in ids.values()}
        errors[EGGBOX]["symmetric_label_share"] = 0.2

        def evaluate(params):
            r = tool.evaluate("lmo", lmo_model(sigma, g, params))
            return r["methods"]["paper-unit"]["per_object"], r["paper"]["per_object"]

        for _ in range(ROUNDS):
            bisect(evaluate, errors, {(i, "offset_px"): (n, "eta_t", OFFSET_RANGE) for n, i in ids.items()})
            knobs = {(i, "rotation_deg"): (n, "eta_R", ROTATION_RANGE) for n, i in ids.items() if i != EGGBOX}
            knobs[(EGGBOX, "symmetric_label_share")] = (
                next(n for n, i in ids.items() if i == EGGBOX), "eta_R", SHARE_RANGE)
            bisect(evaluate, errors, knobs)
            others = [errors[i]["rotation_deg"] for i in ids.values() if i != EGGBOX]
            errors[EGGBOX]["rotation_deg"] = rounded(sum(others) / len(others))
        r = tool.evaluate("lmo", lmo_model(sigma, g, errors))
        mean, paper = r["methods"]["paper-unit"]["mean"], r["paper"]["mean"]
        misfit = max(abs(math.log(mean[k] / paper[k])) for k in ("acc", "V_R_1e3deg3", "V_t_1e-3m3"))
        print(f"  lmo sigma_median_px {sigma}, sigma_log_spread {g}: Acc {100 * mean['acc']:.2f} % "
              f"(paper {100 * paper['acc']:.2f}), V_R {mean['V_R_1e3deg3']:.4g} (paper {paper['V_R_1e3deg3']}), "
              f"V_t {mean['V_t_1e-3m3']:.4g} (paper {paper['V_t_1e-3m3']}): largest log ratio {misfit:.3f}",
              file=sys.stderr)
        if best is None or misfit < best[0]:
            best = (misfit, (sigma, g), {i: dict(e) for i, e in errors.items()}, r)
    return best[1], best[2], best[3], ids


def fit_speed(tool):
    def model(scale, rotation):
        return {"sigma_log_spread": SPEED_SIGMA_LOG_SPREAD,
                "image_errors": {"offset_px": 0.0, "scale_log_spread": scale, "rotation_deg": rotation,
                                 "symmetric_label_share": 0.0}}

    def misfit(scale, rotation):
        r = tool.evaluate("speed", model(scale, rotation))
        got, paper = r["methods"]["paper-unit"]["mean"], r["paper"]["mean"]
        return max(abs(got["eta_t"] - paper["eta_t"]), abs(got["eta_R"] - paper["eta_R"]))

    (scale, rotation), (ds, dr) = (0.5 * SPEED_SCALE_RANGE[1], 0.5 * ROTATION_RANGE[1]), (
        0.5 * SPEED_SCALE_RANGE[1], 0.5 * ROTATION_RANGE[1])
    for _ in range(SPEED_LEVELS):  # a 9 x 9 grid about the best point, a quarter as wide each level
        grid = [(max(0.0, scale + ds * i / 4), max(0.0, rotation + dr * j / 4)) for i in range(-4, 5) for j in range(-4, 5)]
        scale, rotation = min(dict.fromkeys(grid), key=lambda p: (misfit(*p), p))
        ds, dr = ds / 4, dr / 4
    scale, rotation = round(scale, 4), rounded(rotation)
    errors = {"offset_px": 0.0, "scale_log_spread": scale, "rotation_deg": rotation, "symmetric_label_share": 0.0}
    return errors, tool.evaluate("speed", model(scale, rotation))


def block(g, lmo, lmo_result, ids, speed, speed_result):
    def entry(i, e):
        return (f"{{{i}, {{{e['offset_px']!r}, {e.get('scale_log_spread', SCALE_LOG_SPREAD)!r}, "
                f"{e['rotation_deg']!r}, {e['symmetric_label_share']!r}}}}}")

    def fitted(name, got, paper):
        return (f"//   {name}: eta_t {100 * got['eta_t']:.2f} % (paper {100 * paper['eta_t']:.2f}), "
                f"eta_R {100 * got['eta_R']:.2f} % (paper {100 * paper['eta_R']:.2f})")

    lines = [BEGIN, "// paper-unit on the fitted replica (seed 1, eps = 0.1) against paper_results.hpp:"]
    per, paper = lmo_result["methods"]["paper-unit"]["per_object"], lmo_result["paper"]["per_object"]
    lines += [fitted(n, per[n], paper[n]) for n in ids]
    m, pm = lmo_result["methods"]["paper-unit"]["mean"], lmo_result["paper"]["mean"]
    lines.append(f"//   LM-O mean Acc {100 * m['acc']:.2f} % (paper {100 * pm['acc']:.2f}), V_t {m['V_t_1e-3m3']:.3g} "
                 f"1e-3 m^3 (paper {pm['V_t_1e-3m3']}), V_R {m['V_R_1e3deg3']:.3g} 1e3 deg^3 (paper {pm['V_R_1e3deg3']})")
    lines.append(fitted("SPEED", speed_result["methods"]["paper-unit"]["mean"], speed_result["paper"]["mean"]))
    lines.append(f"inline constexpr double kLmoSigmaMedianPx = {g[0]!r};")
    lines.append(f"inline constexpr double kLmoSigmaLogSpread = {g[1]!r};")
    lines.append("inline constexpr FittedImageErrors kLmoImageErrors[8] = {")
    entries = [entry(i, lmo[i]) for i in ids.values()]
    lines += ["    " + e + ("," if k + 1 < len(entries) else "};") for k, e in enumerate(entries)]
    lines.append(f"inline constexpr double kSpeedSigmaLogSpread = {SPEED_SIGMA_LOG_SPREAD!r};")
    lines.append(f"inline constexpr FittedImageErrors kSpeedImageErrors = {entry(TANGO, speed)};")
    lines.append(END)
    return "\n".join(lines) + "\n"


def committed_block(text):
    a, b = text.index(BEGIN), text.index(END) + len(END) + 1
    return a, b, text[a:b]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", default=os.environ.get("CONFORMAL_POSE_CLI", str(ROOT / "build/examples/conformal-pose")))
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="write the fitted block into replica.hpp")
    mode.add_argument("--check", action="store_true", help="exit 1 unless replica.hpp holds the fitted block")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as work:
        tool = Tool(args.cli, work)
        g, lmo, lmo_result, ids = fit_lmo(tool)
        speed, speed_result = fit_speed(tool)
        text = block(g, lmo, lmo_result, ids, speed, speed_result)
        print(f"fit-replica: {tool.runs} evaluations", file=sys.stderr)
    print(text, end="")
    source = SOURCE.read_text()
    a, b, old = committed_block(source)
    if args.write:
        SOURCE.write_text(source[:a] + text + source[b:])
    elif args.check and old != text:
        print(f"fit-replica: {SOURCE} does not hold the values the fit gives now; rerun with --write", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
