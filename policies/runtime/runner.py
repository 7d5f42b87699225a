"""The flight-time policy runner: shipped weights -> deterministic actions, LSTM state kept.

numpy and safetensors (no SB3, no pickle; torch only when the torch backend runs).
:meth:`PolicyRunner.load` checks, in order: both files exist; the JSON parses and names our
format; ``obs_version`` equals :data:`companion.core.spec.OBSERVATION.version`; the variant
is the expected one; the weights' SHA-256 matches the metadata (a truncated or altered file
fails here); every tensor the network the metadata describes needs is there, with its shape,
floating point and finite, and nothing else is. Any failure raises
:class:`companion.core.errors.PolicyLoadError` saying which check failed.

Meant for batch 1 at 30 Hz on one thread. ``backend`` picks what runs the step; each is checked
at load against the float64 :mod:`policies.runtime.reference` (max |Δa| over 128 steps), so a
sparse or ONNX load never imports torch:

    torch         the network in torch (needs the train extra)
    onnx          the same network in onnxruntime, fp32
    onnx-int8     the big layer in int8: refused where its error passes ACTION_TOLERANCE
    sparse        onnxruntime convolutions + a numba kernel that skips the rows of zero
                  activations (~98 % of the big layer's inputs on a real flight;
                  :mod:`policies.runtime.sparse_actor`), exact fp32
    sparse-int16  the same kernel with int16 weights (per-output-channel scales) for mlp.2, the
                  LSTM and pi.0: half the bytes a step streams. The default
                  (policies.runtime.backends.DEFAULT_BACKEND)
    sparse-int8   int8 codes for the same layers: a quarter of the bytes, but over
                  ACTION_TOLERANCE, so it has a budget of its own (BACKEND_TOLERANCE) and
                  ``auto`` never picks it
    auto          sparse-int16, else sparse, else onnx-int8, else onnx, else torch: the first
                  that builds and whose self-check (128 random steps) stays within
                  AUTO_CHECK_TOLERANCE

The step streams its weights from L3 every call (most of the fp32 time), hence int8 or int16
on the layers holding most of them, or (sparse) reading only the rows that a non-zero input
multiplies. Each engine's latency and action error, with its command, date and commit, is in
``docs/benchmarks.md`` ("The engines compared").

The ONNX backends build their graph in memory from the loaded weights
(:mod:`policies.runtime.onnx_graph`, serialized by :mod:`policies.runtime.onnx_proto` without the ``onnx``
package): no extra file, nothing written.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from safetensors import SafetensorError
from safetensors.numpy import load_file

from companion.core.errors import PolicyLoadError
from companion.core.spec import OBSERVATION
from policies.net.netspec import FORMAT, VARIANTS, ActorWeights, NetworkSpec, metadata_path, sha256_file
from policies.runtime.backends import AUTO_ORDER, BACKENDS
from policies.runtime.reference import ReferenceActor

if TYPE_CHECKING:
    from policies.net.network import ActorNet

logger = logging.getLogger(__name__)

#: the shipped policies (``policies/weights/<variant>.safetensors`` + ``.json``)
WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "proposed.safetensors"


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


#: The action budget: max |Δaction| against the float64 reference a backend may show on the self-check.
ACTION_TOLERANCE = 1e-3
#: ``auto`` keeps half the budget as headroom: over a real 1,000-step flight the int8 error
#: reached up to ~1.4x what the 128-step random self-check showed.
AUTO_CHECK_TOLERANCE = 5e-4
#: Backends with a budget of their own. int8 on the four dense layers after the first is off
#: by ~5e-3 on the shipped weights' random self-check, past ACTION_TOLERANCE; it is admitted on
#: its closed-loop record instead (docs/benchmarks.md), and ``auto`` never picks it.
BACKEND_TOLERANCE: dict[str, float] = {"sparse-int8": 1e-2}
#: the sparse engine's weight precision per backend name
_SPARSE_PRECISION = {"sparse": "fp32", "sparse-int16": "int16", "sparse-int8": "int8"}


#: TrainConfig's (and UAVNav-v0's) names of the shield's extensions (docs/design.md §7)
SHIELD_EXTENSIONS = ("shield_closing_horizon_s", "shield_repulsion")


def trained_shield(metadata: dict[str, Any] | None) -> dict[str, float]:
    """The shield extensions an actor was trained with, from its run's config in its metadata (a
    run's ``config``, a shipped file's ``training.ppo_config``). Those at 0, and every one of a file
    written before they existed, are left out: ``{}`` is the paper's shield."""
    meta = metadata or {}
    cfg = meta.get("config") or (meta.get("training") or {}).get("ppo_config") or {}
    return {k: float(cfg[k]) for k in SHIELD_EXTENSIONS
            if isinstance(cfg.get(k), (int, float)) and not isinstance(cfg.get(k), bool) and cfg[k]}


def shield_mismatch(metadata: dict[str, Any] | None, flown: dict[str, float]) -> str | None:
    """A sentence naming how the shield flown (its extensions, 0 left out) differs from the one the
    actor was trained with, or None when they agree."""
    trained = trained_shield(metadata)
    flown = {k: float(v) for k, v in flown.items() if v}
    if trained == flown:
        return None
    return f"the actor was trained with {_shield_words(trained)} and flies with {_shield_words(flown)}"


def _shield_words(extensions: dict[str, float]) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in sorted(extensions.items())) or "the paper's shield"


class PolicyRunner:
    """Stateful actor: ``reset()`` at episode (flight) start, then ``act(obs)`` per decision.

    ``actor`` is an :class:`~policies.net.netspec.ActorWeights` (what :meth:`load` reads; torch is
    then imported only if the torch backend runs) or a live torch
    :class:`~policies.net.network.ActorNet` (which the torch backend then runs as it is).
    ``backend`` (see module doc) chooses what runs :meth:`act`; ``self.backend`` is the
    backend actually in use (``auto`` resolved), ``self.weights`` the parameters as numpy,
    and ``self.actor`` the torch module (built from the weights on first use).
    ``threads`` sets onnxruntime's intra-op threads; the torch backend runs on the process's
    ``torch.set_num_threads`` pool (keep it at 1 beside other load: a 2-thread pool whose
    second core is busy measured ~60 ms a step).
    """

    def __init__(self, actor: ActorNet | ActorWeights, metadata: dict[str, Any] | None = None, *,
                 backend: str = "torch", threads: int = 1) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown policy backend {backend!r}; expected one of {BACKENDS}")
        self.weights = ActorWeights.of(actor)
        self._actor: Any = None
        if not isinstance(actor, ActorWeights):
            self._adopt(actor)
        self.metadata = metadata or {}
        self.spec = self.weights.spec
        self._engine: Any = None  # OnnxPolicyRunner or SparseActor
        #: max |Δaction| of the backend against the float64 reference on the self-check (None for torch)
        self.agreement_max_abs: float | None = None
        self.backend = "torch"
        self._threads = threads
        if backend != "torch":
            self._select(backend, threads)
        self.reset()

    @property
    def threads(self) -> int:
        """The threads a step runs on: onnxruntime's intra-op threads, or torch's pool."""
        if self._engine is not None:
            return self._threads
        import torch

        return torch.get_num_threads()

    def _adopt(self, actor: ActorNet) -> None:
        self._actor = actor.eval()
        for p in self._actor.parameters():
            p.requires_grad_(False)

    @property
    def actor(self) -> ActorNet:
        """The torch actor: the module this runner was made from, or one built from its
        weights (imports torch)."""
        if self._actor is None:
            try:
                import torch

                from policies.net.network import ActorNet
            except ImportError as exc:
                raise PolicyLoadError(f"the torch backend needs torch ({exc}); a flight-only install runs the "
                                      f"sparse and onnx backends (tools/install.sh installs torch)") from exc

            actor = ActorNet(self.spec)
            actor.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in self.weights.tensors.items()},
                                  strict=True)
            self._adopt(actor)
        return self._actor

    def _select(self, backend: str, threads: int) -> None:
        """Build the requested backend (or auto's choice) and check it against the reference."""
        for name in AUTO_ORDER if backend == "auto" else (backend,):
            try:
                engine = self.sparse_runner(threads, precision=_SPARSE_PRECISION[name]) \
                    if name in _SPARSE_PRECISION else self.onnx_runner(threads=threads, int8=name == "onnx-int8")
            except PolicyLoadError as exc:
                if backend != "auto":
                    raise
                logger.info("policy backend=%s unavailable: %s", name, exc)
                continue
            err = max_action_error(engine, self.weights)
            limit = AUTO_CHECK_TOLERANCE if backend == "auto" else BACKEND_TOLERANCE.get(name, ACTION_TOLERANCE)
            if err > limit:
                if backend != "auto":
                    raise PolicyLoadError(
                        f"policy backend {name!r} disagrees with the float64 reference by {err:.2e} > {limit:.0e} "
                        f"(max |action| difference); use backend='onnx' or 'torch'")
                logger.warning("policy backend=%s rejected agreement_max_abs=%.2e limit=%.0e", name, err, limit)
                continue
            self._engine, self.backend, self.agreement_max_abs = engine, name, err
            break
        logger.info("policy backend=%s requested=%s agreement_max_abs=%s", self.backend, backend,
                    "n/a" if self.agreement_max_abs is None else f"{self.agreement_max_abs:.2e}")

    @classmethod
    def load(cls, path: Path | str = DEFAULT_WEIGHTS, *, expected_variant: str | None = None,
             backend: str = "torch", threads: int = 1) -> PolicyRunner:
        """Rebuild the actor from ``path`` (.safetensors) and ``path``.json; see module doc.

        ``backend``: one of :data:`BACKENDS` (ValueError otherwise); an ONNX backend that
        cannot be built (onnxruntime missing) or that disagrees with the float64 reference by
        more than :data:`ACTION_TOLERANCE` raises PolicyLoadError, ``auto`` falls back instead.
        Only the torch backend (or ``auto`` falling back to it) imports torch.
        """
        if backend not in BACKENDS:
            raise ValueError(f"unknown policy backend {backend!r}; expected one of {BACKENDS}")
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
        except TypeError as exc:  # a dtype numpy has no type for (bfloat16, float8)
            raise PolicyLoadError(f"policy {path}: unreadable safetensors: {exc} (the actor's tensors "
                                  f"must be float16, float32 or float64)") from exc
        except (SafetensorError, OSError, ValueError, KeyError) as exc:
            raise PolicyLoadError(f"policy {path}: unreadable safetensors: {exc}") from exc
        try:
            weights = ActorWeights.checked(spec, tensors)
        except ValueError as exc:
            raise PolicyLoadError(f"policy {path}: weights do not fit variant {variant!r}: {exc}") from exc
        logger.info("policy loaded path=%s variant=%s steps=%s", path, variant,
                    meta.get("training_steps"))
        return cls(weights, meta, backend=backend, threads=threads)

    @property
    def frames(self) -> int:
        return self.spec.frames

    @property
    def name(self) -> str:
        """The method name in evaluation tables: the network variant ("proposed", "no-stack", …)."""
        return str(self.spec.variant)

    def reset(self) -> None:
        """Zero the LSTM state (start of an episode or a flight)."""
        if self._engine is not None:
            self._engine.reset()
        else:
            self._h, self._c = self.actor.initial_state(1)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the recurrent state (h, c), each (1, 1, H)."""
        if self._engine is not None:
            return self._engine.state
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
        if self._engine is not None:
            return self._engine.step(lidar, state)
        import torch  # the torch backend: already imported by self.actor

        with torch.inference_mode():
            action, self._h, self._c = self.actor(
                torch.from_numpy(lidar).unsqueeze(0), torch.from_numpy(state).unsqueeze(0),
                self._h, self._c)
        return action.squeeze(0).numpy().astype(np.float32)

    def sparse_runner(self, threads: int = 1, *, precision: str = "fp32") -> Any:
        """The same actor as :class:`policies.runtime.sparse_actor.SparseActor` (onnxruntime convolutions,
        numba for the rest, zero activations skipped; exact fp32, or int16 / int8 weights after
        the first fused layer)."""
        try:
            from policies.runtime.sparse_actor import SparseActor
        except ImportError as exc:
            raise PolicyLoadError(f"the sparse backend needs numba and onnxruntime: {exc}") from exc
        return SparseActor(self.weights, self.metadata, threads=threads, precision=precision)

    def onnx_runner(self, path: Path | str | None = None, threads: int = 1, *,
                    int8: bool = False) -> OnnxPolicyRunner:
        """The same actor under onnxruntime (also written to ``path`` when given)."""
        return OnnxPolicyRunner.from_actor(self.weights, path, threads=threads, metadata=self.metadata,
                                           int8=int8)


def limit_torch_threads(threads: int) -> None:
    """``torch.set_num_threads(threads)`` if this process has imported torch (the torch
    backend, or training); a process that never did is left without it."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)


def max_action_error(candidate: Any, actor: ActorNet | ActorWeights, steps: int = 128,
                     seed: int = 0) -> float:
    """max |a_candidate − a_reference| over ``steps`` random observations (lidar U[0, 1), state
    N(0, 1)) against :class:`~policies.runtime.reference.ReferenceActor` (float64) on the same
    weights, both from a reset state that is then carried; ``candidate`` is reset after."""
    weights = ActorWeights.of(actor)
    spec = weights.spec
    rng = np.random.default_rng(seed)
    lidar = np.empty((steps, spec.frames, spec.n_layers, spec.n_sectors), np.float32)
    state = np.empty((steps, spec.state_dim), np.float32)
    for k in range(steps):  # interleaved draws: the sequence the check has always used
        lidar[k] = rng.random(lidar.shape[1:], dtype=np.float32)
        state[k] = rng.standard_normal(spec.state_dim).astype(np.float32)
    expected = ReferenceActor(weights).sequence(lidar, state)
    candidate.reset()
    try:
        got = np.stack([candidate.act({"lidar": lidar[k], "state": state[k]}) for k in range(steps)])
    finally:
        candidate.reset()
    return float(np.abs(got - expected).max())


def ort_session(onnx_model: Path | str | bytes, threads: int = 1) -> Any:
    """An onnxruntime CPU session for batch-1 steps: ``threads`` intra-op threads,
    sequential, no spin-waiting (a spinning pool only burns the core the control loop
    shares; measured no faster at batch 1). Failures raise PolicyLoadError."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise PolicyLoadError("onnxruntime is not installed (pip install onnxruntime)") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    what = "in-memory model" if isinstance(onnx_model, bytes) else str(onnx_model)
    source = onnx_model if isinstance(onnx_model, bytes) else str(onnx_model)
    try:
        return ort.InferenceSession(source, opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own untyped errors
        raise PolicyLoadError(f"onnx model {what} unusable: {exc}") from exc


class OnnxPolicyRunner:
    """:class:`PolicyRunner`'s interface on an ONNX actor step (:mod:`policies.runtime.onnx_graph`,
    or a file from :func:`~policies.training.export.export_onnx`).

    One session from :func:`ort_session`.
    """

    def __init__(self, onnx_model: Path | str | bytes, spec: NetworkSpec, threads: int = 1,
                 metadata: dict[str, Any] | None = None) -> None:
        self.session = ort_session(onnx_model, threads)
        self.spec = spec
        self.metadata = metadata or {}
        self._width = spec.lstm_hidden if spec.lstm_hidden > 0 else 1
        self.reset()

    @classmethod
    def from_actor(cls, actor: ActorNet | ActorWeights, path: Path | str | None = None, threads: int = 1,
                   metadata: dict[str, Any] | None = None, *, int8: bool = False) -> OnnxPolicyRunner:
        """Build the step graph from ``actor`` in memory (``int8``: see
        :func:`~policies.runtime.onnx_graph.build_actor_model`); ``path``: also save it there."""
        from policies.runtime.onnx_graph import build_actor_model

        weights = ActorWeights.of(actor)
        model = build_actor_model(weights, int8=int8)
        if path is not None:
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(model)
        return cls(model, weights.spec, threads=threads, metadata=metadata)

    @property
    def frames(self) -> int:
        return self.spec.frames

    def reset(self) -> None:
        self._h = np.zeros((1, 1, self._width), np.float32)
        self._c = np.zeros((1, 1, self._width), np.float32)

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the recurrent state (h, c), each (1, 1, H)."""
        return self._h.copy(), self._c.copy()

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """As :meth:`PolicyRunner.act`: (3,) float32 in [-1, 1], LSTM state advanced."""
        return self.step(np.asarray(obs["lidar"], dtype=np.float32), np.asarray(obs["state"], dtype=np.float32))

    def step(self, lidar: np.ndarray, state: np.ndarray) -> np.ndarray:
        """:meth:`act` on float32 ``lidar`` (frames, 5, 72) and ``state`` (15,), unchecked."""
        action, self._h, self._c = self.session.run(
            None, {"lidar": lidar[None], "state": state[None], "h": self._h, "c": self._c})
        return action[0]
