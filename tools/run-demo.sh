#!/usr/bin/env bash
# The main demo: install what is missing, build, and run it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j2 --target calibrate_keypoints
./build/examples/calibrate_keypoints
