#!/usr/bin/env python3
"""Google Benchmark JSON -> Markdown table (time per iteration, ratio to the deterministic region)
and an SVG plot of time against trials/draws (sampling baselines vs the deterministic method).

Usage:
  bench_sampling --benchmark_format=json > sampling.json
  python3 bench/report.py sampling.json [more.json ...] [--md out.md] [--svg out.svg]
                          [--reference BM_DeterministicRegion] [--time real|cpu]
  python3 bench/report.py --doc docs/benchmarks.md --template bench/benchmarks.md.in --dir RESULTS

--doc writes a whole document from a template (tools/make-benchmarks-doc.sh runs every benchmark and
then this). Template lines that start with "@" are directives, the rest is copied:
  @machine                      the machine and the run (RESULTS/machine.json, the JSON contexts)
  @table FILE [ref=NAME]        every benchmark of RESULTS/FILE: CPU time, ratio to NAME, counters
  @pivot FILE ref=NAME FAMILY.. one row per argument N: each family's CPU time and its ratio to NAME at
                                that N, then the marginal cost per keypoint between the two largest N
  @include FILE                 RESULTS/FILE as it is (the Markdown the Python benchmarks print)
  @svg FILE OUT                 the time-against-trials plot of RESULTS/FILE, written to OUT
A directive whose file or benchmark is missing fails the run: the document never silently loses a table.

Ratios: a benchmark named BM_<Tag>_<Rest> is compared with BM_<Tag>_DeterministicRegion when the
same file has it (e.g. BM_Synthetic9_Ransag/5000 with BM_Synthetic9_DeterministicRegion), otherwise
with --reference from the same file, otherwise with --reference from any file. With repetitions the
median aggregate is used. Python 3 standard library only (no matplotlib).
"""
import argparse
import json
import math
import os
import re
import sys

UNIT_TO_US = {"ns": 1e-3, "us": 1.0, "ms": 1e3, "s": 1e6}
COUNTER_SKIP = {
    "name", "run_name", "run_type", "repetitions", "repetition_index", "threads", "iterations",
    "real_time", "cpu_time", "time_unit", "family_index", "per_family_instance_index",
    "aggregate_name", "aggregate_unit", "error_occurred", "error_message", "label",
}


def load(path):
    with open(path) as f:
        data = json.load(f)
    rows, order = {}, []
    medians = {}
    for b in data.get("benchmarks", []):
        if b.get("error_occurred"):
            continue
        name = b.get("run_name", b["name"])
        if name not in rows:
            rows[name] = []
            order.append(name)
        if b.get("run_type") == "aggregate":
            if b.get("aggregate_name") == "median":
                medians[name] = b
            continue
        rows[name].append(b)
    out = []
    for name in order:
        runs = [medians[name]] if name in medians else rows[name]
        if not runs:
            continue  # aggregates without a median (e.g. mean/stddev only): nothing to report
        scale = UNIT_TO_US[runs[0].get("time_unit", "ns")]
        real = sum(r["real_time"] for r in runs) / len(runs) * scale
        cpu = sum(r["cpu_time"] for r in runs) / len(runs) * scale
        counters = {k: v for k, v in runs[0].items() if k not in COUNTER_SKIP and isinstance(v, (int, float))}
        out.append({"name": name, "real_us": real, "cpu_us": cpu, "counters": counters, "file": path,
                    "label": runs[0].get("label", "")})
    return data.get("context", {}), out


def reference_for(name, by_name, default_ref):
    base = name.split("/")[0]
    if base.startswith("BM_"):
        parts = base[3:].split("_", 1)
        if len(parts) == 2:
            tagged = "BM_" + parts[0] + "_DeterministicRegion"
            if tagged in by_name:
                return tagged
    return default_ref if default_ref in by_name else None


def fmt_time(us):
    if us >= 1e4:
        return "%.0f" % us
    if us >= 100:
        return "%.1f" % us
    if us >= 1:
        return "%.2f" % us
    return "%.3f" % us


def fmt_counter(v, name=""):
    # A counter named ns_per_<x> is a kInvert rate, which Google Benchmark writes in seconds.
    if name.startswith("ns_per_"):
        return "%.3g ns" % (v * 1e9)
    if float(v).is_integer():
        return "%d" % v
    return "%.3g" % v


def markdown(files, metric, default_ref):
    lines = []
    global_ref = None
    for _, rows in files:
        for r in rows:
            if r["name"] == default_ref:
                global_ref = r
                break
        if global_ref:
            break
    multi = len(files) > 1
    header = "| benchmark | time/iter (us) | CPU/iter (us) | ratio to reference | reference | counters |"
    if multi:
        header = "| file " + header
    lines.append(header)
    lines.append("|" + "---|" * (header.count("|") - 1))
    for (ctx, rows) in files:
        by_name = {r["name"]: r for r in rows}
        for r in rows:
            ref_name = reference_for(r["name"], by_name, default_ref)
            ref = by_name[ref_name] if ref_name else global_ref
            if ref is not None:
                ratio = r[metric] / ref[metric] if ref[metric] > 0 else float("nan")
                ratio_s = "%.3g" % ratio
                ref_s = ref["name"]
            else:
                ratio_s, ref_s = "", ""
            counters = ", ".join("%s=%s" % (k, fmt_counter(v)) for k, v in sorted(r["counters"].items()))
            cells = [r["name"], fmt_time(r["real_us"]), fmt_time(r["cpu_us"]), ratio_s, ref_s, counters]
            if multi:
                cells = [os.path.basename(r["file"])] + cells
            lines.append("| " + " | ".join(cells) + " |")
    ctx = files[0][0] if files else {}
    note = "Time: %s time per iteration. " % ("wall" if metric == "real_us" else "CPU")
    if ctx:
        note += "Host: %s CPU(s) at %s MHz, load average %s, benchmark library built as %s, %s." % (
            ctx.get("num_cpus", "?"), ctx.get("mhz_per_cpu", "?"),
            "/".join("%.2f" % v for v in ctx.get("load_avg", [])) or "?", ctx.get("library_build_type", "?"),
            ctx.get("date", "?"))
    return "\n".join(lines) + "\n\n" + note + "\n"


def series(files, metric):
    """(label, [(x, y_us)]) for RANSAG with/without hull and Monte-Carlo; the deterministic time."""
    want = [("BM_Ransag", "RANSAG + hulls (trials)", "#d62728"),
            ("BM_RansagNoHull", "RANSAG, no hull (trials)", "#ff7f0e"),
            ("BM_MonteCarlo", "Monte-Carlo (draws)", "#1f77b4")]
    out = []
    det = None
    for _, rows in files:
        for r in rows:
            if r["name"] == "BM_DeterministicRegion" and det is None:
                det = r[metric]
    for base, label, color in want:
        pts = []
        for _, rows in files:
            for r in rows:
                parts = r["name"].split("/")
                if parts[0] == base and len(parts) == 2:
                    try:
                        pts.append((float(parts[1]), r[metric]))
                    except ValueError:
                        pass
        pts.sort()
        if pts:
            out.append((label, color, pts))
    return out, det


def svg(files, metric):
    data, det = series(files, metric)
    W, H = 720, 460
    L, R, T, B = 80, 230, 40, 60
    xs = [x for _, _, pts in data for x, _ in pts]
    ys = [y for _, _, pts in data for _, y in pts] + ([det] if det else [])
    if not xs or not ys:
        return None
    x0, x1 = math.floor(math.log10(min(xs))), math.ceil(math.log10(max(xs)))
    y0, y1 = math.floor(math.log10(min(ys))), math.ceil(math.log10(max(ys)))
    if x1 == x0:
        x1 += 1
    if y1 == y0:
        y1 += 1

    def px(x):
        return L + (math.log10(x) - x0) / (x1 - x0) * (W - L - R)

    def py(y):
        return H - B - (math.log10(y) - y0) / (y1 - y0) * (H - T - B)

    e = []
    e.append('<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" viewBox="0 0 %d %d" '
             'font-family="sans-serif" font-size="12">' % (W, H, W, H))
    e.append('<rect width="100%" height="100%" fill="white"/>')
    e.append('<text x="%d" y="22" font-size="14">Time per call against trials / draws (log-log, %s time)</text>'
             % (L, "wall" if metric == "real_us" else "CPU"))
    # Grid and ticks at decades.
    for k in range(x0, x1 + 1):
        x = px(10 ** k)
        e.append('<line x1="%.1f" y1="%d" x2="%.1f" y2="%d" stroke="#ddd"/>' % (x, T, x, H - B))
        e.append('<text x="%.1f" y="%d" text-anchor="middle">1e%d</text>' % (x, H - B + 18, k))
    for k in range(y0, y1 + 1):
        y = py(10 ** k)
        e.append('<line x1="%d" y1="%.1f" x2="%d" y2="%.1f" stroke="#ddd"/>' % (L, y, W - R, y))
        label = ("%g us" % (10 ** k)) if k < 3 else ("%g ms" % (10 ** (k - 3)))
        e.append('<text x="%d" y="%.1f" text-anchor="end" dominant-baseline="middle">%s</text>' % (L - 6, y, label))
    e.append('<rect x="%d" y="%d" width="%d" height="%d" fill="none" stroke="black"/>' % (L, T, W - L - R, H - T - B))
    e.append('<text x="%d" y="%d" text-anchor="middle">trials (RANSAG) / draws (Monte-Carlo)</text>'
             % ((L + W - R) // 2, H - 15))
    e.append('<text x="18" y="%d" transform="rotate(-90 18 %d)" text-anchor="middle">time per call</text>'
             % ((T + H - B) // 2, (T + H - B) // 2))
    legend_y = T + 10
    for label, color, pts in data:
        path = " ".join("%s%.1f,%.1f" % ("M" if i == 0 else "L", px(x), py(y)) for i, (x, y) in enumerate(pts))
        e.append('<path d="%s" fill="none" stroke="%s" stroke-width="2"/>' % (path, color))
        for x, y in pts:
            e.append('<circle cx="%.1f" cy="%.1f" r="4" fill="%s"><title>%s: %g -> %s us</title></circle>'
                     % (px(x), py(y), color, label, x, fmt_time(y)))
        e.append('<line x1="%d" y1="%d" x2="%d" y2="%d" stroke="%s" stroke-width="2"/>'
                 % (W - R + 12, legend_y, W - R + 36, legend_y, color))
        e.append('<text x="%d" y="%d" dominant-baseline="middle">%s</text>' % (W - R + 42, legend_y, label))
        legend_y += 20
    if det:
        y = py(det)
        e.append('<line x1="%d" y1="%.1f" x2="%d" y2="%.1f" stroke="#2ca02c" stroke-width="2" stroke-dasharray="6,4"/>'
                 % (L, y, W - R, y))
        e.append('<line x1="%d" y1="%d" x2="%d" y2="%d" stroke="#2ca02c" stroke-width="2" stroke-dasharray="6,4"/>'
                 % (W - R + 12, legend_y, W - R + 36, legend_y))
        e.append('<text x="%d" y="%d" dominant-baseline="middle">deterministic (%s us)</text>'
                 % (W - R + 42, legend_y, fmt_time(det)))
    e.append("</svg>")
    return "\n".join(e) + "\n"


class DocError(Exception):
    pass


def _rows_of(directory, name):
    path = os.path.join(directory, name)
    if not os.path.exists(path):
        raise DocError("%s: no such result file" % path)
    ctx, rows = load(path)
    if not rows:
        raise DocError("%s: no benchmark results" % path)
    return ctx, rows


def _args(words):
    named = dict(w.split("=", 1) for w in words if "=" in w)
    return [w for w in words if "=" not in w], named


def doc_table(directory, words):
    positional, named = _args(words)
    if len(positional) != 1:
        raise DocError("@table takes one result file")
    name = positional[0]
    _, rows = _rows_of(directory, name)
    by_name = {r["name"]: r for r in rows}
    ref = named.get("ref")
    if ref and ref not in by_name:
        raise DocError("%s: reference %s is not among its benchmarks" % (name, ref))
    head = ["benchmark", "CPU time"] + (["ratio"] if ref else []) + ["counters"]
    out = ["| " + " | ".join(head) + " |", "|---|---:|" + ("---:|" if ref else "") + "---|"]
    tagged = set()
    # Natural order (BM_X/9 before BM_X/16): with interleaved repetitions the file's order is random.
    natural = lambda r: [int(c) if c.isdigit() else c for c in re.split(r"(\d+)", r["name"])]
    for r in sorted(rows, key=natural):
        cells = ["`%s`" % r["name"], "%s us" % fmt_time(r["cpu_us"])]
        if ref:
            # BM_<Tag>_<Rest> against BM_<Tag>_DeterministicRegion where the file has it (reference_for).
            row_ref = reference_for(r["name"], by_name, ref)
            if row_ref != ref:
                tagged.add(row_ref)
            cells.append("%.3g" % (r["cpu_us"] / by_name[row_ref]["cpu_us"]))
        info = ["%s = %s" % (k, fmt_counter(v, k)) for k, v in sorted(r["counters"].items())]
        cells.append(", ".join(info + (["label: %s" % r["label"]] if r["label"] else [])))
        out.append("| " + " | ".join(cells) + " |")
    if ref:
        out += ["", "Ratio: CPU time over `%s`'s%s." % (ref, "".join(
            ", and over `%s`'s for the rows of its tag" % t for t in sorted(tagged)))]
    return out


def doc_pivot(directory, words):
    positional, named = _args(words)
    name, families = positional[0], positional[1:]
    ref = named.get("ref")
    if not ref or not families:
        raise DocError("@pivot %s: needs ref=FAMILY and at least one family" % name)
    _, rows = _rows_of(directory, name)
    table = {}
    for r in rows:
        family, _, arg = r["name"].rpartition("/")
        if family and arg.isdigit():
            table.setdefault(family, {})[int(arg)] = r["cpu_us"]
    for f in families + [ref]:
        if f not in table:
            raise DocError("%s: no benchmark family %s" % (name, f))
    ns = sorted(set(table[ref]).intersection(*[set(table[f]) for f in families]))
    if not ns:
        raise DocError("%s: %s and %s share no argument" % (name, ", ".join(families), ref))
    head = ["N"] + ["`%s`" % f for f in families] + ["`%s`" % ref] + ["%s / ref" % ("`%s`" % f) for f in families]
    out = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for n in ns:
        cells = [str(n)] + ["%s us" % fmt_time(table[f][n]) for f in families + [ref]]
        cells += ["%.2f" % (table[f][n] / table[ref][n]) for f in families]
        out.append("| " + " | ".join(cells) + " |")
    if len(ns) >= 2:
        a, b = ns[-2], ns[-1]
        marginal = ["`%s` %.0f ns" % (f, (table[f][b] - table[f][a]) / (b - a) * 1e3) for f in families + [ref]]
        out += ["", "Marginal CPU time per keypoint, (T(%d) - T(%d)) / %d: %s." % (b, a, b - a, ", ".join(marginal))]
    return out


def doc_machine(directory):
    path = os.path.join(directory, "machine.json")
    if not os.path.exists(path):
        raise DocError("%s: no such file (tools/make-benchmarks-doc.sh writes it)" % path)
    with open(path) as f:
        m = json.load(f)
    ctx = {}
    for name in sorted(os.listdir(directory)):
        if name.endswith(".json") and name != "machine.json":
            with open(os.path.join(directory, name)) as f:
                ctx = json.load(f).get("context", {})
            if ctx:
                break
    return ["- CPU: %s, %s logical CPUs at %s MHz (%s)" % (m.get("cpu", "?"), ctx.get("num_cpus", "?"),
                                                             ctx.get("mhz_per_cpu", "?"), m.get("cpu_flags", "?")),
            "- memory: %s; OS: %s" % (m.get("memory", "?"), m.get("os", "?")),
            "- compiler: %s, CMake build type %s, flags `%s`" % (m.get("compiler", "?"), m.get("build_type", "?"),
                                                                  m.get("cxx_flags", "") or "(defaults)"),
            "- Google Benchmark %s (built as %s); %s repetitions per benchmark, medians of CPU time" % (
                m.get("benchmark_version", "?"), ctx.get("library_build_type", "?"), m.get("repetitions", "?")),
            "- run: %s; load average before the run %s" % (m.get("date", "?"), m.get("load_before", "?"))]


def write_doc(template, directory, out_path):
    lines = []
    with open(template) as f:
        body = f.read().splitlines()
    for number, line in enumerate(body, 1):
        if not line.startswith("@"):
            lines.append(line)
            continue
        words = line[1:].split()
        try:
            if words[0] == "machine":
                lines += doc_machine(directory)
            elif words[0] == "table" and len(words) >= 2:
                lines += doc_table(directory, words[1:])
            elif words[0] == "pivot" and len(words) >= 3:
                lines += doc_pivot(directory, words[1:])
            elif words[0] == "include" and len(words) == 2:
                path = os.path.join(directory, words[1])
                if not os.path.exists(path):
                    raise DocError("%s: no such file" % path)
                with open(path) as f:
                    lines += f.read().rstrip("\n").splitlines()
            elif words[0] == "svg" and len(words) == 3:
                files = [_rows_of(directory, words[1])]
                plot = svg(files, "cpu_us")
                if plot is None:
                    raise DocError("%s: no RANSAG / Monte-Carlo series to plot" % words[1])
                target = os.path.join(os.path.dirname(out_path), words[2])
                with open(target, "w") as f:
                    f.write(plot)
                lines.append("![time per call against trials and draws](%s)" % words[2])
            else:
                raise DocError("unknown directive or wrong arguments")
        except DocError as e:
            raise DocError("%s:%d: %s: %s" % (template, number, line, e))
    text = "\n".join(lines).rstrip("\n") + "\n"
    tmp = out_path + ".tmp"
    with open(tmp, "w") as f:  # all or nothing: the old document stays if anything above failed
        f.write(text)
    os.replace(tmp, out_path)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", help="Google Benchmark JSON output files")
    ap.add_argument("--doc", help="write a whole document here from --template and the results in --dir")
    ap.add_argument("--template", help="the document's template (see above)")
    ap.add_argument("--dir", help="the folder of result files the template names")
    ap.add_argument("--md", help="write the Markdown table here (default: stdout)")
    ap.add_argument("--svg", default="sampling_times.svg", help="SVG plot path (default: %(default)s)")
    ap.add_argument("--reference", default="BM_DeterministicRegion", help="benchmark the ratios refer to")
    ap.add_argument("--time", choices=["real", "cpu"], default="real", help="time column the ratios and plot use")
    a = ap.parse_args(argv)
    if a.doc:
        if not a.template or not a.dir:
            ap.error("--doc needs --template and --dir")
        try:
            write_doc(a.template, a.dir, a.doc)
        except DocError as e:
            sys.stderr.write("report.py: %s\n" % e)
            return 1
        sys.stderr.write("wrote %s\n" % a.doc)
        return 0
    if not a.files:
        ap.error("give result files, or --doc")
    metric = "real_us" if a.time == "real" else "cpu_us"
    files = [load(p) for p in a.files]
    md = markdown(files, metric, a.reference)
    if a.md:
        with open(a.md, "w") as f:
            f.write(md)
    else:
        sys.stdout.write(md)
        sys.stdout.flush()
    plot = svg(files, metric)
    if plot:
        with open(a.svg, "w") as f:
            f.write(plot)
        sys.stderr.write("wrote %s\n" % a.svg)
    else:
        sys.stderr.write("no RANSAG / Monte-Carlo series found: no plot\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
