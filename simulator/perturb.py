"""LiDAR faults for robustness evaluation, one implementation for the env and ``uav-sim``.

:class:`LidarPerturbation` corrupts a true scan the way a degraded sensor would: Gaussian range
noise on returns (clipped to the sensor's range), lost returns (read as "no return"), and rays
the sensor flags invalid (NaN; on the wire, :data:`companion.core.wire.INVALID`). The env applies
it to every observation; ``uav-sim --lidar-noise/--lidar-dropout/--lidar-invalid`` to every
datagram it streams, so the companion's handling of a degraded sensor (the invalid-ray rule of
:func:`companion.core.lidar.condition_scan` included) is exercised through the real wire path.
Both draw from :meth:`LidarPerturbation.rng` seeded by (episode seed, instance): an episode's
faults are fixed by its seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.core.spec import LIDAR

_SEED_TAG = 0x5E75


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
        return np.random.default_rng([episode_seed, instance, _SEED_TAG])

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
