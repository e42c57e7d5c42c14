#!/usr/bin/env bash
# Regenerates docs/benchmarks.md (and docs/figures/bench_sampling_time.svg): builds the benchmark
# programs (Release, default flags), runs each once with 3 interleaved repetitions into
# build/bench-results/ as Google Benchmark JSON, runs the Python and PyTorch benchmarks (they need Debian's python3-opencv and
# the package: pip-installed in build/venv, as the test command leaves it), records the machine, and
# has bench/report.py write the document from bench/benchmarks.md.in. All figures come from this one
# run on this one machine: read them as ratios (the machines here are shared).
#   bash tools/make-benchmarks-doc.sh            (about 25 minutes on 2 cores, after a build)
set -euo pipefail
cd "$(dirname "$0")/.."
out=build/bench-results
python=${CONFORMAL_POSE_BENCH_PYTHON:-build/venv/bin/python}
programs=(bench_region bench_region_fast_math bench_sampling bench_ift bench_kernel bench_pnp_init bench_calibrate bench_batch bench_projection)
[ -x "$python" ] || { echo "make-benchmarks-doc: $python missing: run tools/run-tests.sh first, or set CONFORMAL_POSE_BENCH_PYTHON" >&2; exit 1; }
"$python" -c "import cv2, conformal_pose.torch" || { echo "make-benchmarks-doc: $python needs cv2 (python3-opencv) and conformal_pose" >&2; exit 1; }
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2 --target "${programs[@]}" conformal-pose > /dev/null
rm -rf "$out.tmp" && mkdir -p "$out.tmp"
load_before=$(cut -d' ' -f1-3 /proc/loadavg)
for p in "${programs[@]}"; do
  echo "make-benchmarks-doc: $p" >&2
  only=()  # the fast-math build runs the rows its table shows
  [ "$p" = bench_region_fast_math ] && only=("--benchmark_filter=^(BM_DeterministicRegion<EulerZYX>|BM_DeterministicRegion_Exact|BM_OpenCV_SolvePnP_SQPNP)/")
  # Interleaved repetitions in random order: a burst of load on the shared machine then spreads over
  # all benchmarks instead of biasing the ones that happened to run during it.
  "build/bench/$p" "${only[@]}" --benchmark_repetitions=3 --benchmark_report_aggregates_only=true --benchmark_enable_random_interleaving=true \
    --benchmark_out="$out.tmp/$p.json" --benchmark_out_format=json > /dev/null
done
echo "make-benchmarks-doc: bench/compile_cost/measure.py" >&2
/usr/bin/python3 bench/compile_cost/measure.py --runs 3 > "$out.tmp/compile_cost.md"
echo "make-benchmarks-doc: bench_python.py, bench_torch.py" >&2
"$python" bench/bench_python.py --bench-batch build/bench/bench_batch --cli build/examples/conformal-pose > "$out.tmp/python.md"
"$python" bench/bench_torch.py > "$out.tmp/torch.md"
/usr/bin/python3 - "$out.tmp/machine.json" "$load_before" <<'PY'
import json, platform, re, subprocess, sys, time
cpuinfo = open("/proc/cpuinfo").read()
flags = set(re.search(r"^flags\s*:\s*(.*)$", cpuinfo, re.M).group(1).split())
cache = open("build/CMakeCache.txt").read()
def cached(key):
    m = re.search(r"^%s:\w+=(.*)$" % key, cache, re.M)
    return m.group(1) if m else ""
mem_kb = int(re.search(r"^MemTotal:\s*(\d+)", open("/proc/meminfo").read(), re.M).group(1))
os_name = re.search(r'^PRETTY_NAME="(.*)"', open("/etc/os-release").read(), re.M).group(1)
bench = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "libbenchmark-dev"], capture_output=True, text=True).stdout
json.dump({
    "cpu": re.search(r"^model name\s*:\s*(.*)$", cpuinfo, re.M).group(1).strip(),
    "cpu_flags": ", ".join(f for f in ("avx2", "fma", "avx512f") if f in flags) or "no AVX2",
    "memory": "%.0f GiB" % (mem_kb / 2**20), "os": os_name,
    "compiler": subprocess.run([cached("CMAKE_CXX_COMPILER") or "c++", "--version"], capture_output=True,
                               text=True).stdout.splitlines()[0],
    "build_type": cached("CMAKE_BUILD_TYPE"), "cxx_flags": cached("CMAKE_CXX_FLAGS"),
    "benchmark_version": bench or "?", "repetitions": "3 interleaved", "date": time.strftime("%Y-%m-%d", time.gmtime()),
    "load_before": sys.argv[2], "python": platform.python_version(),
}, open(sys.argv[1], "w"), indent=2)
PY
rm -rf "$out" && mv "$out.tmp" "$out"
/usr/bin/python3 bench/report.py --doc docs/benchmarks.md --template bench/benchmarks.md.in --dir "$out"
