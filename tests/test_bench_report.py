#!/usr/bin/env python3
"""ctest bench_report_doc: bench/report.py --doc on a small hand-made result folder. The pivot's
ratios and marginal cost, the natural row order, the ns_per_ counters, @include and @machine come out
as computed here by hand; a template that names a missing file or benchmark fails and leaves the old
document in place."""
import json
import pathlib
import subprocess
import sys
import tempfile

REPORT = pathlib.Path(__file__).resolve().parents[1] / "bench" / "report.py"


def bench(name, cpu_ns, **counters):
    return dict({"name": name + "_median", "run_name": name, "run_type": "aggregate", "aggregate_name": "median",
                 "real_time": cpu_ns, "cpu_time": cpu_ns, "time_unit": "ns", "iterations": 3}, **counters)


def main():
    with tempfile.TemporaryDirectory() as tmp:
        d = pathlib.Path(tmp)
        # (102000 - 30000) / 768 = 93.75 ns per keypoint; (28000 - 22000) / 768 = 7.8.
        rows = [bench("BM_Region/1024", 102000.0, ns_per_keypoint=99.6e-9), bench("BM_SQPnP/16", 20000.0),
                bench("BM_Region/16", 7000.0, ns_per_keypoint=437e-9), bench("BM_SQPnP/1024", 28000.0),
                bench("BM_Region/256", 30000.0), bench("BM_SQPnP/256", 22000.0)]
        (d / "r.json").write_text(json.dumps({"context": {"num_cpus": 2, "mhz_per_cpu": 2096}, "benchmarks": rows}))
        (d / "machine.json").write_text(json.dumps({"cpu": "Test CPU", "repetitions": 3}))
        (d / "py.md").write_text("| what | us |\n|---|---:|\n| x | 1.5 |\n")
        template = d / "t.md.in"
        template.write_text("# T\n@machine\n@pivot r.json ref=BM_SQPnP BM_Region\n@table r.json ref=BM_SQPnP/16\n"
                            "@include py.md\nend\n")
        out = d / "doc.md"
        subprocess.run([sys.executable, str(REPORT), "--doc", str(out), "--template", str(template), "--dir", str(d)],
                       check=True, capture_output=True)
        text = out.read_text()
        expect = ["- CPU: Test CPU, 2 logical CPUs at 2096 MHz", "| 16 | 7.00 us | 20.00 us | 0.35 |",
                  "| 256 | 30.00 us | 22.00 us | 1.36 |", "| 1024 | 102.0 us | 28.00 us | 3.64 |",
                  "(T(1024) - T(256)) / 768: `BM_Region` 94 ns, `BM_SQPnP` 8 ns.",
                  "| `BM_Region/16` | 7.00 us | 0.35 | ns_per_keypoint = 437 ns |", "| x | 1.5 |", "end"]
        missing = [e for e in expect if e not in text]
        order = [text.index("`BM_Region/%d`" % n) for n in (16, 256, 1024)]
        if missing or order != sorted(order):
            print(text)
            print("missing:", missing, "order:", order)
            return 1
        # A template naming a missing benchmark: exit 1, a message naming the line, the old document kept.
        template.write_text("@pivot r.json ref=BM_SQPnP BM_Nothing\n")
        cmd = [sys.executable, str(REPORT), "--doc", str(out), "--template", str(template), "--dir", str(d)]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 1 or "t.md.in:1" not in p.stderr or "BM_Nothing" not in p.stderr or out.read_text() != text:
            print("bad failure:", p.returncode, p.stderr)
            return 1
    print("bench_report_doc: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
