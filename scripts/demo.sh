#!/usr/bin/env bash
# The main job: set up .venv/, then record, train, evaluate and report (see scripts/demo.py --help).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export HF_HUB_OFFLINE=1
exec .venv/bin/python scripts/demo.py "$@"
