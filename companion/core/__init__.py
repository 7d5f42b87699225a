"""The contract shared by training and flight: numpy only, no I/O.

Frames and units (:mod:`.frames`), small frozen types (:mod:`.types`), the fixed
geometry and coefficients (:mod:`.spec`), LiDAR pooling (:mod:`.lidar`), the
observation builder (:mod:`.observation`), action mapping and goal guidance
(:mod:`.action`), the velocity-projection shield (:mod:`.shield`) and the reward
terms (:mod:`.reward`). The gymnasium env and the companion service both call these
functions, so a recorded scan and state sequence gives identical observations and
actions in either.
"""

from __future__ import annotations

from companion.core.spec import (
    ACTION,
    LIDAR,
    OBSERVATION,
    REWARD,
    SHIELD,
    ActionParams,
    LidarGeometry,
    ObservationSpec,
    RewardParams,
    ShieldParams,
)

__all__ = [
    "ACTION",
    "LIDAR",
    "OBSERVATION",
    "REWARD",
    "SHIELD",
    "ActionParams",
    "LidarGeometry",
    "ObservationSpec",
    "RewardParams",
    "ShieldParams",
]
