#!/usr/bin/env bash
# The one install path: the README's commands, CI (.ci/run) and the Docker images all run it.
#   tools/install.sh          .venv with the runtime (uav-sim, companion, training)
#   tools/install.sh test     ... plus the test tools (pytest, onnx, mavsdk, matplotlib, ray)
#   tools/install.sh onnx     ... any extras of pyproject.toml, comma-separated
# torch is pinned so pip takes the CPU build (an unpinned torch pulls a multi-GB CUDA one).
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
python3 -m venv .venv
.venv/bin/pip install --disable-pip-version-check torch==2.13.0 -e ".${extras:+[$extras]}"
