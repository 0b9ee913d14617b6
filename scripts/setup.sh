#!/usr/bin/env bash
# Creates .venv/ (Python 3.12) and installs this plugin with LeRobot into it. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    "${PYTHON:-python3.12}" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e ".[test]"
# torchcodec, LeRobot's faster video decoder, loads only beside FFmpeg's shared libraries; a note where it cannot.
.venv/bin/python -c "import torchcodec" 2>/dev/null || echo "note: torchcodec cannot load without FFmpeg's shared libraries (Debian/Ubuntu: apt-get install ffmpeg): video is decoded with pyav."
