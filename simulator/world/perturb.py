"""Perturbations for robustness evaluation: the LiDAR's faults and the autopilot's response.

:class:`LidarPerturbation` corrupts a true scan the way a degraded sensor would: Gaussian range
noise on returns (clipped to the sensor's range), lost returns (read as "no return"), and rays
the sensor flags invalid (NaN; on the wire, :data:`companion.core.wire.INVALID`). The env applies
it to every observation; ``uav-sim --lidar-noise/--lidar-dropout/--lidar-invalid`` to every
datagram it streams, so the companion's handling of a degraded sensor (the invalid-ray rule of
:func:`companion.core.lidar.condition_scan` included) is exercised through the real wire path.
Both draw from :meth:`LidarPerturbation.rng` seeded by (episode seed, instance): an episode's
faults are fixed by its seeds.

:class:`ResponsePerturbation` changes how the vehicle answers a velocity command, once per
episode: the velocity loop's gains (horizontal and vertical P and I, PX4's MPC_XY_VEL_P_ACC,
MPC_XY_VEL_I_ACC, MPC_Z_VEL_P_ACC, MPC_Z_VEL_I_ACC) and a command delay. The env draws them at
reset from :func:`episode_rng` with the response's own tag, beside the LiDAR's stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.core.spec import LIDAR
from simulator.world.quad import PIDGains

_SEED_TAG = 0x5E75
_RESPONSE_TAG = 0x5E76


def episode_rng(episode_seed: int, instance: int, tag: int) -> np.random.Generator:
    """The random stream of one episode for one perturbation (``tag`` keeps the streams apart)."""
    return np.random.default_rng([episode_seed, instance, tag])


@dataclass(frozen=True)
class LidarPerturbation:
    noise_m: float = 0.0  #: sigma of the range noise on returns, m
    dropout: float = 0.0  #: fraction of rays whose return is lost
    invalid: float = 0.0  #: fraction of rays the sensor flags invalid

    def __post_init__(self) -> None:
        for name, value, top in (("noise_m", self.noise_m, 1.0), ("dropout", self.dropout, 1.0),
                                 ("invalid", self.invalid, 1.0)):
            if not (0.0 <= value <= top):  # also refuses NaN
                raise ValueError(f"lidar perturbation {name} must be in [0, {top:g}], got {value!r}")

    @property
    def active(self) -> bool:
        return self.noise_m > 0.0 or self.dropout > 0.0 or self.invalid > 0.0

    @staticmethod
    def rng(episode_seed: int, instance: int) -> np.random.Generator:
        """The fault stream of one episode."""
        return episode_rng(episode_seed, instance, _SEED_TAG)

    def apply(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A corrupted copy of ``ranges`` (m, max range = no return)."""
        lo, hi = LIDAR.min_range_m, LIDAR.max_range_m
        r = ranges.copy()
        hit = r < hi
        if self.noise_m > 0.0:
            r[hit] = np.clip(r[hit] + rng.normal(0.0, self.noise_m, int(hit.sum())), lo, hi)
        if self.dropout > 0.0:
            r[rng.random(r.shape) < self.dropout] = hi
        if self.invalid > 0.0:
            r[rng.random(r.shape) < self.invalid] = np.nan
        return r

    def as_dict(self) -> dict[str, float]:
        return {"noise_m": self.noise_m, "dropout": self.dropout, "invalid": self.invalid}


@dataclass(frozen=True)
class ResponseDraw:
    """One episode's velocity-loop gains (m/s² per m/s; per m of the integral) and command delay."""

    vel_p_xy: float
    vel_i_xy: float
    vel_p_z: float
    vel_i_z: float
    delay_ms: float

    def as_dict(self) -> dict[str, float]:
        return {"vel_p_xy": self.vel_p_xy, "vel_i_xy": self.vel_i_xy, "vel_p_z": self.vel_p_z,
                "vel_i_z": self.vel_i_z, "delay_ms": self.delay_ms}


def _nominal() -> ResponseDraw:
    g = PIDGains()
    return ResponseDraw(g.vel_p, g.vel_i, g.vel_p if g.vel_p_z is None else g.vel_p_z,
                        g.vel_i if g.vel_i_z is None else g.vel_i_z, 0.0)


#: the cascaded controller's own velocity loop, no delay: what spread 0 flies
NOMINAL_RESPONSE = _nominal()
#: the full range of each parameter (spread 1); docs/vehicle.md says where each end comes from
RESPONSE_RANGES: dict[str, tuple[float, float]] = {
    "vel_p_xy": (1.2, 5.0),  # PX4 MPC_XY_VEL_P_ACC's min and max
    "vel_i_xy": (0.1, 8.0),  # PX4 MPC_XY_VEL_I_ACC's default 0.4 inside; 8: overshoot past dsl-pid's
    "vel_p_z": (2.0, 20.0),  # PX4 MPC_Z_VEL_P_ACC from its min 2; 20 (past its max 15): dsl-pid's climb
    "vel_i_z": (0.2, 3.0),  # PX4 MPC_Z_VEL_I_ACC's min and max
    "delay_ms": (0.0, 50.0),  # command transport and estimator delay (not a PX4 parameter)
}
_LOG_SCALED = ("vel_p_xy", "vel_i_xy", "vel_p_z", "vel_i_z")


def check_response_range(name: str, lo: float, hi: float) -> None:
    """A ValueError unless [lo, hi] is a usable range for ``name`` (a RESPONSE_RANGES key): finite,
    holding the nominal value, positive for a gain, at most 1000 ms for the delay."""
    nominal = NOMINAL_RESPONSE.as_dict()[name]
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= nominal <= hi):
        raise ValueError(f"must be finite and hold the nominal {nominal:g}, got [{lo!r}, {hi!r}]")
    if name in _LOG_SCALED and lo <= 0.0:
        raise ValueError(f"a gain's range must be positive, got [{lo!r}, {hi!r}]")
    if name == "delay_ms" and hi > 1000.0:
        raise ValueError(f"at most 1000 ms, got {hi!r}")


@dataclass(frozen=True)
class ResponsePerturbation:
    """The autopilot's response drawn per episode within ``spread`` × each range.

    Each gain is drawn log-uniformly between ``n·(lo/n)^spread`` and ``n·(hi/n)^spread`` (n its
    nominal value), the delay uniformly between ``spread·lo`` and ``spread·hi``: spread 0 is the
    nominal vehicle, 1 the full ranges, and every range must hold its nominal value.
    """

    spread: float = 0.0
    ranges: tuple[tuple[str, float, float], ...] = tuple((k, lo, hi) for k, (lo, hi) in RESPONSE_RANGES.items())

    def __post_init__(self) -> None:
        if not (0.0 <= self.spread <= 1.0):  # also refuses NaN
            raise ValueError(f"response spread must be in [0, 1], got {self.spread!r}")
        names = [k for k, _, _ in self.ranges]
        if sorted(names) != sorted(RESPONSE_RANGES):
            raise ValueError(f"response ranges must name {', '.join(RESPONSE_RANGES)} once each, got {names}")
        for k, lo, hi in self.ranges:
            check_response_range(k, lo, hi)

    @property
    def active(self) -> bool:
        return self.spread > 0.0

    @staticmethod
    def rng(episode_seed: int, instance: int) -> np.random.Generator:
        """The response stream of one episode."""
        return episode_rng(episode_seed, instance, _RESPONSE_TAG)

    def bounds(self) -> dict[str, tuple[float, float]]:
        """Each parameter's interval at this spread."""
        s = self.spread
        nominal = NOMINAL_RESPONSE.as_dict()
        out = {}
        for k, lo, hi in self.ranges:
            n = nominal[k]
            out[k] = (n * (lo / n) ** s, n * (hi / n) ** s) if k in _LOG_SCALED else (n + s * (lo - n), n + s * (hi - n))
        return out

    def draw(self, rng: np.random.Generator) -> ResponseDraw:
        """One episode's parameters (the nominal vehicle, drawing nothing, at spread 0)."""
        if not self.active:
            return NOMINAL_RESPONSE
        vals = {}
        for k, (lo, hi) in self.bounds().items():  # in RESPONSE_RANGES order: one draw each
            u = float(rng.random())
            vals[k] = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo))) if k in _LOG_SCALED \
                else lo + u * (hi - lo)
        return ResponseDraw(**vals)

    def corners(self) -> tuple[ResponseDraw, ResponseDraw]:
        """(the slowest, the most aggressive) vehicle of the ranges at this spread: lowest gains
        with the longest delay, highest gains with the shortest."""
        b = self.bounds()
        slow = ResponseDraw(b["vel_p_xy"][0], b["vel_i_xy"][0], b["vel_p_z"][0], b["vel_i_z"][0], b["delay_ms"][1])
        fast = ResponseDraw(b["vel_p_xy"][1], b["vel_i_xy"][1], b["vel_p_z"][1], b["vel_i_z"][1], b["delay_ms"][0])
        return slow, fast
