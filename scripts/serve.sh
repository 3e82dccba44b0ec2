#!/usr/bin/env bash
# Quick start 1: set up and serve the committed default bundle on port 8000.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export GARMENT_HOST="${GARMENT_HOST:-0.0.0.0}" GARMENT_PORT="${GARMENT_PORT:-8000}"
# Two malloc arenas: the worker threads otherwise keep ~0.5 GB of freed pages (reports/soak.json).
export MALLOC_ARENA_MAX="${MALLOC_ARENA_MAX:-2}"
exec .venv/bin/python -m service
