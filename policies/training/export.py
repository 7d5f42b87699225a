"""Ship a trained actor: safetensors weights + JSON metadata, and an ONNX actor step.

``<name>.safetensors`` holds the plain state dict of :class:`~policies.net.network.ActorNet`
(the actor path only, 2,156,838 values for ``proposed``); ``<name>.json`` beside it says
what they are::

    {"format": "uav-actor-v1", "obs_version": "obs-v1", "variant": "proposed",
     "network": {...NetworkSpec...}, "training_steps": 1200000, "evaluation": {...},
     "git_revision": "…", "sha256": "…", "created_utc": "…"}

Both files are written to a temporary name and renamed, so a process killed mid-write
never leaves a truncated file under the real name. No pickle anywhere.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from companion.core.spec import OBSERVATION
from policies.net.netspec import FORMAT, metadata_path, sha256_file  # sha256_file: re-exported
from policies.net.network import ActorNet

logger = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[2]


def git_revision(cwd: Path = REPO_ROOT) -> str | None:
    """``git rev-parse HEAD`` of the checkout, or None outside git."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    rev = out.stdout.strip()
    return rev if out.returncode == 0 and rev else None


def export_actor(actor: ActorNet, path: Path | str, *, training_steps: int = 0,
                 evaluation: dict[str, Any] | None = None,
                 extra: dict[str, Any] | None = None) -> Path:
    """Write ``actor``'s weights to ``path`` (.safetensors) and metadata to ``path``.json."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    spec = actor.spec
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in actor.state_dict().items()}
    header = {"format": FORMAT, "obs_version": OBSERVATION.version, "variant": spec.variant}
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=header)
    os.chmod(tmp, 0o644)  # safetensors creates 0600; shipped weights are world-readable
    digest = sha256_file(tmp)
    meta: dict[str, Any] = {
        **header,
        "network": spec.as_dict(),
        "training_steps": int(training_steps),
        "evaluation": evaluation or {},
        "git_revision": git_revision(),
        "sha256": digest,
        "parameters": int(sum(t.numel() for t in tensors.values())),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **(extra or {}),
    }
    meta_path = metadata_path(path)
    meta_tmp = meta_path.with_name(meta_path.name + ".tmp")
    meta_tmp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
    os.replace(meta_tmp, meta_path)
    logger.info("exported actor path=%s variant=%s steps=%d", path, spec.variant, training_steps)
    return path


class _OnnxStep(torch.nn.Module):
    """ActorNet without the oneDNN routing, so the traced graph is one plain LSTM op."""

    def __init__(self, actor: ActorNet) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, lidar: torch.Tensor, state: torch.Tensor, h: torch.Tensor,
                c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        a = self.actor
        f = a.encoder({"lidar": lidar, "state": state})
        if a.lstm is not None:
            out, (h, c) = a.lstm(f.unsqueeze(0), (h, c))
            f = out.squeeze(0)
        else:
            h, c = h + 0.0, c + 0.0  # keep the outputs distinct graph values
        mean = a.action_net(a.pi(f))
        return torch.clamp(mean, -1.0, 1.0), h, c


def export_onnx(actor: ActorNet, path: Path | str, opset: int = 17) -> Path:
    """ONNX actor step: inputs ``lidar (N, frames, 5, 72)``, ``state (N, 15)``, ``h``, ``c``
    (1, N, H); outputs ``action (N, 3)``, ``h``, ``c``. N is dynamic."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    spec = actor.spec
    step = _OnnxStep(actor.eval()).eval()
    h, c = actor.initial_state(1)
    args = (torch.zeros(1, spec.frames, spec.n_layers, spec.n_sectors),
            torch.zeros(1, spec.state_dim), h, c)
    batch = {0: "batch"}
    state_axes = {1: "batch"}
    with torch.no_grad():
        torch.onnx.export(
            step, args, str(path), dynamo=False, opset_version=opset,
            input_names=["lidar", "state", "h", "c"], output_names=["action", "h_out", "c_out"],
            dynamic_axes={"lidar": batch, "state": batch, "h": state_axes, "c": state_axes,
                          "action": batch, "h_out": state_axes, "c_out": state_axes},
        )
    logger.info("exported onnx path=%s variant=%s", path, spec.variant)
    return path
