#!/usr/bin/env bash
# The main demo: install what is missing, build the conformal-pose tool, and run the LM-O replica
# evaluation at eps = 0.1 (every method on the same test images; the keypoint detector is simulated).
# Tables go to stdout, progress to stderr, results.json and the SVG figures to build/demo-lmo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j2 --target conformal-pose
./build/examples/conformal-pose evaluate --dataset lmo --epsilon 0.1 --out build/demo-lmo
