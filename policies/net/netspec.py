"""What a shipped actor is, without torch: the network description, its parameter shapes, and
the weights as numpy arrays.

The flight-time path (the companion, ``uav-eval``, ``uav-bench``) loads a policy from these
alone — :mod:`policies.runtime.runner` reads the safetensors file with numpy and builds the sparse or
ONNX engine from :class:`ActorWeights` — so it never imports torch (~1.1–1.7 s of start-up on
this project's VM, and a 700 MB dependency a companion computer does not need to fly).
:mod:`policies.net.network` builds the torch modules from the same :class:`NetworkSpec`.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from companion.core.spec import LIDAR, OBSERVATION

#: the weights file format named in every shipped actor's metadata
FORMAT = "uav-actor-v1"

Variant = Literal["proposed", "no-stack", "no-lstm", "no-shield", "ppo"]
#: the paper's network, its three ablations, and the feedforward single-frame PPO baseline
VARIANTS: tuple[Variant, ...] = ("proposed", "no-stack", "no-lstm", "no-shield", "ppo")
#: variants that see one LiDAR frame / have no LSTM
SINGLE_FRAME: tuple[Variant, ...] = ("no-stack", "ppo")
FEEDFORWARD: tuple[Variant, ...] = ("no-lstm", "ppo")

Exploration = Literal["gaussian", "sde", "held"]
#: how training draws actions around the actor's mean: ``gaussian``, SB3's independent Gaussian
#: per decision (log-std a vector, one per action); ``sde``, SB3's generalised state-dependent
#: exploration (log-std a (pi_hidden, action_dim) matrix of noise weights on the pi head's
#: output, redrawn every few decisions); ``held``, a Gaussian per action whose draw is held for
#: a few decisions (gSDE's machinery on a constant feature: log-std (1, action_dim), the spread
#: independent of the state). The mean, the only thing the flight path runs, is the same network
#: in all three.
EXPLORATIONS: tuple[Exploration, ...] = ("gaussian", "sde", "held")

#: the two convolutions' output channels and kernels (LidarStateEncoder)
CONV1_CHANNELS, CONV1_KERNEL = 32, (3, 5)
CONV2_CHANNELS, CONV2_KERNEL = 64, (3, 3)


@dataclass(frozen=True)
class NetworkSpec:
    """What it takes to rebuild the actor: written into the weights' JSON metadata."""

    variant: Variant = "proposed"
    frames: int = 2
    n_layers: int = LIDAR.n_layers
    n_sectors: int = LIDAR.sectors_per_layer
    state_dim: int = OBSERVATION.state_dim
    features_dim: int = 256
    lstm_hidden: int = 256  # 0: no LSTM (the no-lstm ablation)
    pi_hidden: int = 256
    action_dim: int = 3
    head_activation: str = "tanh"  # SB3's default activation_fn for net_arch
    exploration: Exploration = "gaussian"

    def __post_init__(self) -> None:
        if self.exploration not in EXPLORATIONS:
            raise ValueError(f"unknown exploration {self.exploration!r}; expected one of {EXPLORATIONS}")

    @classmethod
    def for_variant(cls, variant: Variant, exploration: Exploration = "gaussian") -> NetworkSpec:
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; expected one of {VARIANTS}")
        return cls(
            variant=variant,
            frames=1 if variant in SINGLE_FRAME else 2,
            lstm_hidden=0 if variant in FEEDFORWARD else 256,
            exploration=exploration,
        )

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NetworkSpec:
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        return cls(**known)

    @property
    def uses_sde(self) -> bool:
        """SB3's ``use_sde``: gSDE, and held noise (gSDE's machinery on a constant feature)."""
        return self.exploration in ("sde", "held")

    @property
    def log_std_shape(self) -> tuple[int, ...]:
        """The exploration's log-std: one per action (gaussian), gSDE's weights per pi-head unit and
        action (sde), or one per action on gSDE's constant feature (held)."""
        if self.exploration == "sde":
            return (self.pi_hidden, self.action_dim)
        return (1, self.action_dim) if self.exploration == "held" else (self.action_dim,)

    @property
    def conv_widths(self) -> tuple[int, int]:
        """Azimuth width after conv1 (padded by 2, kernel 5, stride 2) and conv2 (1, 3, 2)."""
        w1 = (self.n_sectors + 4 - CONV1_KERNEL[1]) // 2 + 1
        return w1, (w1 + 2 - CONV2_KERNEL[1]) // 2 + 1

    @property
    def cnn_dim(self) -> int:
        """Flattened CNN features: 64·5·18 = 5,760 for the 5×72 grid."""
        return CONV2_CHANNELS * self.n_layers * self.conv_widths[1]


def parameter_shapes(spec: NetworkSpec) -> dict[str, tuple[int, ...]]:
    """Every tensor of :class:`~policies.net.network.ActorNet`'s state dict and its shape."""
    f, h = spec.features_dim, spec.lstm_hidden
    shapes: dict[str, tuple[int, ...]] = {
        "encoder.conv1.weight": (CONV1_CHANNELS, spec.frames, *CONV1_KERNEL),
        "encoder.conv1.bias": (CONV1_CHANNELS,),
        "encoder.conv2.weight": (CONV2_CHANNELS, CONV1_CHANNELS, *CONV2_KERNEL),
        "encoder.conv2.bias": (CONV2_CHANNELS,),
        "encoder.mlp.0.weight": (f, spec.cnn_dim + spec.state_dim),
        "encoder.mlp.0.bias": (f,),
        "encoder.mlp.2.weight": (f, f),
        "encoder.mlp.2.bias": (f,),
    }
    if h > 0:
        shapes.update({"lstm.weight_ih_l0": (4 * h, f), "lstm.weight_hh_l0": (4 * h, h),
                       "lstm.bias_ih_l0": (4 * h,), "lstm.bias_hh_l0": (4 * h,)})
    shapes.update({
        "pi.0.weight": (spec.pi_hidden, h if h > 0 else f),
        "pi.0.bias": (spec.pi_hidden,),
        "action_net.weight": (spec.action_dim, spec.pi_hidden),
        "action_net.bias": (spec.action_dim,),
        "log_std": spec.log_std_shape,
    })
    return shapes


#: the tensor dtypes an actor file may hold (widened to float32 on load)
FLOAT_DTYPES = (np.dtype(np.float16), np.dtype(np.float32), np.dtype(np.float64))


@dataclass(frozen=True)
class ActorWeights:
    """An actor's parameters as float32 numpy arrays keyed by ActorNet's state-dict names,
    checked against its :class:`NetworkSpec` (:meth:`checked`)."""

    spec: NetworkSpec
    tensors: dict[str, np.ndarray]

    @classmethod
    def checked(cls, spec: NetworkSpec, tensors: dict[str, Any]) -> ActorWeights:
        """Float32 copies of ``tensors``; ValueError naming the first tensor that is missing,
        unexpected, of the wrong shape, not float16/32/64, or not finite."""
        want = parameter_shapes(spec)
        missing = sorted(set(want) - set(tensors))
        extra = sorted(set(tensors) - set(want))
        if missing or extra:
            raise ValueError(f"tensors do not fit variant {spec.variant!r}: missing {missing}, unexpected {extra}")
        out = {}
        for name, shape in want.items():
            a = np.asarray(tensors[name])
            if a.shape != shape:
                raise ValueError(f"tensor {name} has shape {a.shape}, variant {spec.variant!r} needs {shape}")
            if a.dtype not in FLOAT_DTYPES:  # also bfloat16 / float8 where ml_dtypes taught numpy them
                raise ValueError(f"tensor {name} has dtype {a.dtype}; the actor's tensors must be "
                                 f"float16, float32 or float64")
            a = np.array(a, dtype=np.float32)  # a copy: later changes to the source do not leak in
            if not np.isfinite(a).all():
                raise ValueError(f"tensor {name} holds NaN or infinite values")
            out[name] = a
        return cls(spec, out)

    @classmethod
    def of(cls, actor: Any) -> ActorWeights:
        """``actor`` itself if it is ActorWeights, else an ActorNet's (duck-typed: ``spec``
        and ``state_dict()``) current parameters, copied."""
        if isinstance(actor, ActorWeights):
            return actor
        tensors = {k: v.detach().cpu().float().numpy() for k, v in actor.state_dict().items()}
        return cls.checked(actor.spec, tensors)

    @property
    def state_size(self) -> int:
        """Width H of the recurrent state (1 for the no-LSTM variant's dummy state)."""
        return self.spec.lstm_hidden if self.spec.lstm_hidden > 0 else 1


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def metadata_path(weights_path: Path) -> Path:
    return Path(weights_path).with_suffix(".json")
