#!/usr/bin/env bash
# libFuzzer targets (fuzz/*.cpp) under AddressSanitizer + UndefinedBehaviorSanitizer, built with
# Debian's clang-14: each target first replays its regression corpus tests/fuzz_corpus/<target>/
# (every file must pass), then fuzzes for a bounded time from a writable copy of that corpus in
# build-fuzz/corpus/<target>/. Any crash, contract violation (abort), timeout (-timeout=10: a hang),
# leak, OOM or sanitizer report makes the script exit non-zero; the failing input is written to
# build-fuzz/artifacts/. Usage: bash tools/run-fuzz.sh [seconds-per-target, default 45; 0 = corpus only]
# FUZZ_SEED (default 1) seeds libFuzzer's mutations: with the fixed default, the test command
# explores the same inputs on every machine (a slower one just gets fewer of them), so CI passes or
# fails with the code, not with luck. FUZZ_SEED=0 draws a random seed: use it, with a long run
# (e.g. 600 s), to look for new failures, and add what it finds to tests/fuzz_corpus/<target>/.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-45}"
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
  [ "$seconds" -gt 0 ] || return 0  # 0: replay the regression corpus only
  mkdir -p "$work"
  [ -d "$corpus" ] && cp -n "$corpus"/* "$work"/ 2>/dev/null || true
  "$bin" "${common[@]}" -max_total_time="$seconds" "$work" >"$out/logs/$t.fuzz.log" 2>&1 \
    || { tail -60 "$out/logs/$t.fuzz.log"; echo "[$t] FUZZING FOUND A FAILURE (see $out/artifacts/)"; return 1; }
  echo "[$t] fuzzed ${seconds} s: $(grep -o 'stat::number_of_executed_units: [0-9]*' "$out/logs/$t.fuzz.log" | grep -o '[0-9]*$') runs, no failure"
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
[ $status -eq 0 ] && echo "all fuzz targets passed (${seconds} s each)"
exit $status
