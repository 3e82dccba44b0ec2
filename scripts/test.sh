#!/usr/bin/env bash
# Quick start 2: set up and run lint, types and the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh dev
.venv/bin/ruff check service model_export tests benchmarks
.venv/bin/ruff format --check service model_export tests benchmarks
.venv/bin/mypy service model_export benchmarks
.venv/bin/python -m pytest "$@"
