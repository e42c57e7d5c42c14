#!/usr/bin/env bash
# Installs the Debian 12 packages this project needs, only those that are missing (run as root).
set -euo pipefail
packages=(g++ make cmake libeigen3-dev catch2 libbenchmark-dev libqhull-dev libopencv-dev nlohmann-json3-dev python3
          clang-14 libclang-rt-14-dev)  # clang: the libFuzzer targets of tools/run-fuzz.sh
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing: ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
