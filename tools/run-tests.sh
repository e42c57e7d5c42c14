#!/usr/bin/env bash
# The whole test suite: install what is missing, build (warnings are errors), run ctest, then build
# and run the suite again under AddressSanitizer + UndefinedBehaviorSanitizer, then the fuzzers.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh
jobs=2

cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$jobs"
(cd build && ctest --output-on-failure -j"$jobs")

# Sanitized: -O1 without NDEBUG so internal assertions are on too.
cmake -S . -B build-asan -DCONFORMAL_POSE_SANITIZE=ON -DCONFORMAL_POSE_BUILD_BENCHMARKS=OFF \
      -DCMAKE_BUILD_TYPE= -DCMAKE_CXX_FLAGS="-O1 -g"
cmake --build build-asan -j"$jobs"
(cd build-asan && ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
   ctest --output-on-failure -j"$jobs" -E 'consumer_')

# libFuzzer targets (clang-14, ASan + UBSan): the regression corpus, then 45 s of fuzzing each.
bash tools/run-fuzz.sh 45
