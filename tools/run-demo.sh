#!/usr/bin/env bash
# The main demo: install what is missing, build the conformal-pose tool, and run the LM-O replica
# evaluation at eps = 0.1 (every method on the same test images; the keypoint detector is simulated).
# stdout holds only the Markdown tables; progress and one-line summaries of the install and the build
# go to stderr (their full logs: build/install-deps.log, build/demo-build.log); results.json and the
# SVG figures go to build/demo-lmo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh
mkdir -p build
log=build/demo-build.log
start=$SECONDS
if ! { cmake -S . -B build -DCMAKE_BUILD_TYPE=Release && cmake --build build -j2 --target conformal-pose; } \
     > "$log" 2>&1 < /dev/null; then
  echo "run-demo: building conformal-pose failed; last lines of $log:" >&2
  tail -n 40 "$log" >&2
  exit 1
fi
echo "run-demo: conformal-pose built in $((SECONDS - start)) s (log: $log)" >&2
./build/examples/conformal-pose evaluate --dataset lmo --epsilon 0.1 --out build/demo-lmo
