#!/usr/bin/env bash
# Makes `import conformal_pose` work for Debian's system python3 (/usr/bin/python3): installs the
# Debian packages that are missing (tools/install-deps.sh: pybind11-dev, python3-numpy, python3-dev,
# ...), configures a build of the Python module alone (no tests, benchmarks or examples) in
# build-python/, builds it and installs the package with `cmake --install --component python` into
# the interpreter's platlib (/usr/local/lib/python3.X/dist-packages on Debian 12). No pip, no network
# beyond Debian's archive. Run as root from anywhere; repeat to update.
#   PYTHON=/path/to/python3     another interpreter (default /usr/bin/python3)
#   CONFORMAL_POSE_PYTHON_BUILD_DIR=dir, CONFORMAL_POSE_JOBS=n    build directory and parallelism
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/tools/install-deps.sh"
python=${PYTHON:-/usr/bin/python3}
build=${CONFORMAL_POSE_PYTHON_BUILD_DIR:-"$root/build-python"}
jobs=${CONFORMAL_POSE_JOBS:-2}
mkdir -p "$build"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DPython3_EXECUTABLE="$python" \
      -DCONFORMAL_POSE_BUILD_PYTHON=ON -DCONFORMAL_POSE_BUILD_TESTS=OFF -DCONFORMAL_POSE_BUILD_BENCHMARKS=OFF \
      -DCONFORMAL_POSE_BUILD_EXAMPLES=OFF > "$build/configure.log" 2>&1 || { cat "$build/configure.log" >&2; exit 1; }
cmake --build "$build" --target conformal_pose_python -j"$jobs"
cmake --install "$build" --component python
# Check from a neutral directory that the interpreter imports the installed copy.
(cd / && "$python" -c "import conformal_pose, sys; sys.stderr.write('install-python: conformal_pose at ' + conformal_pose.__file__ + '\n')")
