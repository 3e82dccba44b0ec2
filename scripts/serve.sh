#!/usr/bin/env bash
# Quick start 1: set up and serve the committed default bundle on port 8000.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export GARMENT_HOST="${GARMENT_HOST:-0.0.0.0}" GARMENT_PORT="${GARMENT_PORT:-8000}"
exec .venv/bin/python -m service
