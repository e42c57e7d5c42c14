#!/usr/bin/env bash
# libFuzzer targets (fuzz/*.cpp) under AddressSanitizer + UndefinedBehaviorSanitizer, built with
# Debian's clang-14: each target first replays its regression corpus tests/fuzz_corpus/<target>/
# (every file must pass), then fuzzes from a writable copy of that corpus. Any crash, contract
# violation (abort), timeout (-timeout=10: a hang), leak, OOM or sanitizer report makes the script
# exit non-zero; the failing input is written to build-fuzz/artifacts/.
# Usage: bash tools/run-fuzz.sh [budget]
#   fixed (the default; what the test command runs): each target runs a fixed number of inputs
#     (runs_for below, about 45 s each here) from seed 1 and a fresh copy of the regression corpus
#     in build-fuzz/corpus-fixed/, without address randomization (setarch -R) and without corpus
#     reloads (-reload=0, a timer). The core targets then explore the same inputs on every machine
#     and commit, so their pass here is their pass in CI (under a time budget a faster machine
#     runs inputs that a slower one never reaches). fuzz_cli stays close but not
#     exact: the tool's output holds a run time and a temporary path, which the comparison
#     tracing feeds back. A cap of 240 s per target stops a much slower machine early; the line
#     printed says so.
#   N (seconds > 0): fuzz N seconds per target from build-fuzz/corpus/<target>/, which keeps what
#     earlier runs found. FUZZ_SEED=0 draws a random seed: use it with a long run (e.g. 600 s) to
#     look for new failures, and add what it finds to tests/fuzz_corpus/<target>/.
#   0: replay the regression corpus only.
# FUZZ_SEED (default 1) seeds libFuzzer's mutations.
set -euo pipefail
cd "$(dirname "$0")/.."
budget="${1:-fixed}"
case "$budget" in
  fixed) ;;
  ''|*[!0-9]*) echo "run-fuzz.sh: the budget is 'fixed' or a number of seconds, got '$budget'" >&2; exit 2 ;;
esac
# Inputs per target in the fixed budget: about 45 s each on a 2-core CI-like machine, two
# targets at a time (measured executions per second: fuzz_cli ~2000, fuzz_core_pose ~415,
# fuzz_core_calibration ~6450).
runs_for() {
  case "$1" in
    fuzz_cli) echo 90000 ;;
    fuzz_core_pose) echo 19000 ;;
    fuzz_core_calibration) echo 290000 ;;
  esac
}
fixed_cap_s=240
CXX="${CXX_FUZZ:-clang++-14}"
out=build-fuzz
targets=(fuzz_cli fuzz_core_pose fuzz_core_calibration)  # longest compile first
mkdir -p "$out/artifacts" "$out/logs"

flags=(-std=c++17 -O1 -gline-tables-only -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
       -Iinclude -Iexamples/cli -Ifuzz -isystem /usr/include/eigen3 -DCONFORMAL_POSE_HAVE_BASELINES=1)

# A target is rebuilt when a header, CLI source or fuzz source is newer than its binary.
newest_source() { find include examples/cli fuzz -type f -newer "$1" -print -quit 2>/dev/null; }

build() {
  local t="$1" bin="$out/$1"
  if [ -x "$bin" ] && [ -z "$(newest_source "$bin")" ]; then echo "[$t] up to date"; return 0; fi
  local libs=()
  [ "$t" = fuzz_cli ] && libs=(-lqhull_r)
  local t0=$SECONDS
  "$CXX" "${flags[@]}" "fuzz/$t.cpp" "${libs[@]}" -o "$bin.tmp" >"$out/logs/$t.build.log" 2>&1 \
    || { cat "$out/logs/$t.build.log"; echo "[$t] BUILD FAILED"; return 1; }
  mv "$bin.tmp" "$bin"
  echo "[$t] built in $((SECONDS - t0)) s"
}

run() {
  local t="$1" bin="$out/$1" corpus="tests/fuzz_corpus/$1" work="$out/corpus/$1"
  local common=(-timeout=10 -rss_limit_mb=4096 -artifact_prefix="$out/artifacts/$t-" -print_final_stats=1
                -seed="${FUZZ_SEED:-1}")
  [ -f "fuzz/$t.dict" ] && common+=(-dict="fuzz/$t.dict")
  local files=()
  if [ -d "$corpus" ]; then mapfile -t files < <(find "$corpus" -type f | sort); fi
  if [ ${#files[@]} -gt 0 ]; then
    "$bin" "${common[@]}" "${files[@]}" >"$out/logs/$t.regression.log" 2>&1 \
      || { tail -50 "$out/logs/$t.regression.log"; echo "[$t] REGRESSION CORPUS FAILED"; return 1; }
    echo "[$t] regression corpus: ${#files[@]} inputs pass"
  fi
  [ "$budget" != 0 ] || return 0  # 0: replay the regression corpus only
  local limit=() launch=() what
  if [ "$budget" = fixed ]; then
    work="$out/corpus-fixed/$t"  # fresh each time: the same start on every machine
    rm -rf "$work"
    limit=(-runs="$(runs_for "$t")" -max_total_time="$fixed_cap_s" -reload=0)
    # Heap and code addresses reach the comparison tracing too; a machine that forbids turning
    # randomization off still fuzzes, with inputs that may differ.
    if setarch -R true 2>/dev/null; then launch=(setarch -R); else echo "[$t] note: setarch -R unavailable"; fi
    what="$(runs_for "$t") inputs from seed ${FUZZ_SEED:-1}"
  else
    limit=(-max_total_time="$budget")
    what="${budget} s"
  fi
  mkdir -p "$work"
  [ -d "$corpus" ] && cp -n "$corpus"/* "$work"/ 2>/dev/null || true
  local t0=$SECONDS
  "${launch[@]}" "$bin" "${common[@]}" "${limit[@]}" "$work" >"$out/logs/$t.fuzz.log" 2>&1 \
    || { tail -60 "$out/logs/$t.fuzz.log"; echo "[$t] FUZZING FOUND A FAILURE (see $out/artifacts/)"; return 1; }
  local runs
  runs=$(grep -o 'stat::number_of_executed_units: [0-9]*' "$out/logs/$t.fuzz.log" | grep -o '[0-9]*$')
  if [ "$budget" = fixed ] && [ "$runs" -lt "$(runs_for "$t")" ]; then
    what="$what, stopped at the ${fixed_cap_s} s cap (a slower machine)"
  fi
  echo "[$t] fuzzed $what: $runs runs in $((SECONDS - t0)) s, no failure"
}

# Two cores: build and run two targets at a time (each target builds, then replays, then fuzzes).
pids=() names=() status=0
for t in "${targets[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do wait -n || true; done
  ( build "$t" && run "$t" ) &
  pids+=($!) names+=("$t")
done
for i in "${!pids[@]}"; do
  wait "${pids[$i]}" || { echo "FAILED: ${names[$i]}"; status=1; }
done
[ $status -eq 0 ] && echo "all fuzz targets passed (budget: $budget)"
exit $status
