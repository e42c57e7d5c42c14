#!/usr/bin/env bash
# Installs the Debian 12 packages this project needs, only those that are missing (run as root).
# apt-get's output goes to a log file (default build/install-deps.log, or $CONFORMAL_POSE_INSTALL_LOG);
# only a one-line summary goes to stderr, and nothing to stdout, so that a caller's stdout holds its
# own output only. If apt-get fails, the log's tail goes to stderr and the exit code is non-zero.
set -euo pipefail
packages=(g++ make cmake libeigen3-dev catch2 libbenchmark-dev libqhull-dev libopencv-dev nlohmann-json3-dev python3
          clang-14 libclang-rt-14-dev  # clang: the libFuzzer targets of tools/run-fuzz.sh
          pybind11-dev python3-pybind11 python3-numpy python3-pytest python3-dev  # the Python module (python/)
          python3-torch  # conformal_pose.torch and its tests
          python3-pip python3-venv python3-setuptools python3-wheel python3-build  # pip install . and the wheel (pyproject.toml)
          python3-mypy  # the typed API: mypy --strict and stubtest
          doxygen)  # the C++ API reference (docs/Doxyfile)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

log=${CONFORMAL_POSE_INSTALL_LOG:-"$(cd "$(dirname "$0")/.." && pwd)/build/install-deps.log"}
mkdir -p "$(dirname "$log")"
start=$SECONDS
# One line on stderr: its start now (the install takes minutes), its end when apt-get is done.
printf 'install-deps: installing %d missing package(s): %s (log: %s) ... ' "${#missing[@]}" "${missing[*]}" "$log" >&2
echo "install-deps: $(date -u '+%Y-%m-%dT%H:%M:%SZ') installing: ${missing[*]}" > "$log"
status=0
{ apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"; } \
  >> "$log" 2>&1 < /dev/null || status=$?
if [ "$status" -ne 0 ]; then
  echo "FAILED (apt-get exit $status); the last lines of $log:" >&2
  tail -n 40 "$log" >&2
  exit "$status"
fi
echo "done in $((SECONDS - start)) s" >&2
