"""The flight-time policy runner: shipped weights -> deterministic actions, LSTM state kept.

Pure torch and safetensors (no SB3, no pickle). :meth:`PolicyRunner.load` checks, in
order: both files exist; the JSON parses and names our format; ``obs_version`` equals
:data:`companion.core.spec.OBSERVATION.version`; the variant is the expected one; the
weights' SHA-256 matches the metadata (a truncated or altered file fails here); the
tensors fit the network the metadata describes. Any failure raises
:class:`companion.errors.PolicyLoadError` saying which check failed.

Meant for batch 1 at 30 Hz on one thread: ~1 ms per :meth:`act` on these machines.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from companion.core.spec import OBSERVATION
from companion.errors import PolicyLoadError
from policies.export import FORMAT, metadata_path, sha256_file
from policies.network import VARIANTS, ActorNet, NetworkSpec

logger = logging.getLogger(__name__)

DEFAULT_WEIGHTS = Path(__file__).resolve().parent / "weights" / "proposed.safetensors"


def read_metadata(path: Path) -> dict[str, Any]:
    """The JSON metadata beside ``path``; PolicyLoadError if missing or malformed."""
    meta_path = metadata_path(path)
    if not meta_path.is_file():
        raise PolicyLoadError(f"policy metadata missing: {meta_path}")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyLoadError(f"policy metadata unreadable: {meta_path}: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyLoadError(f"policy metadata {meta_path}: format is not {FORMAT!r}")
    return meta


class PolicyRunner:
    """Stateful actor: ``reset()`` at episode (flight) start, then ``act(obs)`` per decision."""

    def __init__(self, actor: ActorNet, metadata: dict[str, Any] | None = None) -> None:
        self.actor = actor.eval()
        for p in self.actor.parameters():
            p.requires_grad_(False)
        self.metadata = metadata or {}
        self.spec = actor.spec
        self.reset()

    @classmethod
    def load(cls, path: Path | str = DEFAULT_WEIGHTS, *,
             expected_variant: str | None = None) -> PolicyRunner:
        """Rebuild the actor from ``path`` (.safetensors) and ``path``.json; see module doc."""
        path = Path(path)
        if not path.is_file():
            raise PolicyLoadError(f"policy weights missing: {path}")
        meta = read_metadata(path)
        if meta.get("obs_version") != OBSERVATION.version:
            raise PolicyLoadError(
                f"policy {path}: obs_version {meta.get('obs_version')!r} does not match this "
                f"build's {OBSERVATION.version!r}")
        variant = meta.get("variant")
        if variant not in VARIANTS:
            raise PolicyLoadError(f"policy {path}: unknown variant {variant!r}")
        if expected_variant is not None and variant != expected_variant:
            raise PolicyLoadError(f"policy {path}: variant {variant!r}, expected {expected_variant!r}")
        digest = meta.get("sha256")
        if digest is not None and sha256_file(path) != digest:
            raise PolicyLoadError(f"policy {path}: SHA-256 mismatch (truncated or altered file)")
        try:
            spec = NetworkSpec.from_dict(meta.get("network") or {})
        except (TypeError, ValueError) as exc:
            raise PolicyLoadError(f"policy {path}: bad network description: {exc}") from exc
        if spec.variant != variant:
            raise PolicyLoadError(f"policy {path}: network variant {spec.variant!r} != {variant!r}")
        try:
            tensors = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise PolicyLoadError(f"policy {path}: unreadable safetensors: {exc}") from exc
        actor = ActorNet(spec)
        try:
            actor.load_state_dict(tensors, strict=True)
        except RuntimeError as exc:
            raise PolicyLoadError(f"policy {path}: weights do not fit variant {variant!r}: {exc}") from exc
        logger.info("policy loaded path=%s variant=%s steps=%s", path, variant,
                    meta.get("training_steps"))
        return cls(actor, meta)

    @property
    def frames(self) -> int:
        return self.spec.frames

    def reset(self) -> None:
        """Zero the LSTM state (start of an episode or a flight)."""
        self._h, self._c = self.actor.initial_state(1)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the recurrent state (h, c), each (1, 1, H)."""
        return self._h.numpy().copy(), self._c.numpy().copy()

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """One decision: ``obs = {"lidar": (frames, 5, 72), "state": (15,)}`` -> action (3,)
        in [-1, 1] (the Gaussian mean, clipped); advances the LSTM state."""
        lidar = np.asarray(obs["lidar"], dtype=np.float32)
        state = np.asarray(obs["state"], dtype=np.float32)
        want = (self.spec.frames, self.spec.n_layers, self.spec.n_sectors)
        if lidar.shape != want or state.shape != (self.spec.state_dim,):
            raise ValueError(f"observation shapes lidar={lidar.shape} state={state.shape}; "
                             f"expected {want} and ({self.spec.state_dim},)")
        with torch.inference_mode():
            action, self._h, self._c = self.actor(
                torch.from_numpy(lidar).unsqueeze(0), torch.from_numpy(state).unsqueeze(0),
                self._h, self._c)
        return action.squeeze(0).numpy().astype(np.float32)

    def onnx_runner(self, path: Path | str | None = None, threads: int = 1) -> OnnxPolicyRunner:
        """The same actor under onnxruntime (exported to ``path``, or a temporary file)."""
        return OnnxPolicyRunner.from_actor(self.actor, path, threads=threads, metadata=self.metadata)


class OnnxPolicyRunner:
    """:class:`PolicyRunner`'s interface on an ONNX actor step (see :func:`export_onnx`)."""

    def __init__(self, onnx_path: Path | str, spec: NetworkSpec, threads: int = 1,
                 metadata: dict[str, Any] | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise PolicyLoadError("onnxruntime is not installed (pip install .[onnx])") from exc
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own untyped errors
            raise PolicyLoadError(f"onnx model {onnx_path} unreadable: {exc}") from exc
        self.spec = spec
        self.metadata = metadata or {}
        self._width = spec.lstm_hidden if spec.lstm_hidden > 0 else 1
        self.reset()

    @classmethod
    def from_actor(cls, actor: ActorNet, path: Path | str | None = None, threads: int = 1,
                   metadata: dict[str, Any] | None = None) -> OnnxPolicyRunner:
        from policies.export import export_onnx

        if path is None:
            import tempfile

            path = Path(tempfile.mkdtemp(prefix="uav-onnx-")) / "actor.onnx"
        return cls(export_onnx(actor, path), actor.spec, threads=threads, metadata=metadata)

    @property
    def frames(self) -> int:
        return self.spec.frames

    def reset(self) -> None:
        self._h = np.zeros((1, 1, self._width), np.float32)
        self._c = np.zeros((1, 1, self._width), np.float32)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """As :meth:`PolicyRunner.act`: (3,) float32 in [-1, 1], LSTM state advanced."""
        lidar = np.asarray(obs["lidar"], dtype=np.float32)[None]
        state = np.asarray(obs["state"], dtype=np.float32)[None]
        action, self._h, self._c = self.session.run(
            None, {"lidar": lidar, "state": state, "h": self._h, "c": self._c})
        return action[0].astype(np.float32)
