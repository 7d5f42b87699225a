#!/usr/bin/env bash
# The one install path: the README's commands, CI (.ci/run) and the Docker images all run it.
#   tools/install.sh          .venv with the runtime and training (uav-sim, companion, uav-eval, uav-train)
#   tools/install.sh test     ... plus the test tools (pytest, onnx, mavsdk, matplotlib, ray)
#   tools/install.sh plot,ray ... any extras of pyproject.toml, comma-separated
#   tools/install.sh flight   the flight path only, no torch (~0.8 GB instead of ~2.2): uav-sim, companion,
#                             uav-eval, uav-bench; what a companion computer and the Docker images need
# torch is pinned so pip takes the CPU build (an unpinned torch pulls a multi-GB CUDA one).
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
python3 -m venv .venv
if [ "$extras" = "flight" ]; then
    .venv/bin/pip install --disable-pip-version-check -e .
else
    .venv/bin/pip install --disable-pip-version-check torch==2.13.0 -e ".[train${extras:+,$extras}]"
fi
