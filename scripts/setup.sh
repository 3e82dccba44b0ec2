#!/usr/bin/env bash
# Set up a fresh Debian machine (run as root): system libraries open3d needs, a venv, the package.
#   scripts/setup.sh          service only
#   scripts/setup.sh dev      service + training (torch CPU) + test tools
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"

missing=()
for pair in libusb-1.0.so.0:libusb-1.0-0 libGL.so.1:libgl1 libEGL.so.1:libegl1 \
            libX11.so.6:libx11-6 libudev.so.1:libudev1 libgomp.so.1:libgomp1; do
  lib="${pair%%:*}"; pkg="${pair##*:}"
  ldconfig -p | grep -q "$lib" || missing+=("$pkg")
done
if ! python3 -c "import ensurepip" 2>/dev/null; then missing+=(python3-venv); fi
if [ "${#missing[@]}" -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq && apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
stamp=".venv/.installed-${extras:-base}-$(sha256sum pyproject.toml | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  if [ "$extras" = "dev" ]; then
    # torch is pinned to the CPU wheel; a looser spec would pull a multi-GB CUDA build.
    .venv/bin/python -m pip install -q -e ".[train,dev]"
  else
    .venv/bin/python -m pip install -q -e .
  fi
  touch "$stamp"
fi
