"""The contract shared by training and flight: the decision core and the wire protocol.

Frames and units (:mod:`.frames`), small frozen types (:mod:`.types`), the fixed
geometry and coefficients (:mod:`.spec`), LiDAR pooling (:mod:`.lidar`), the
observation builder (:mod:`.observation`), action mapping and goal guidance
(:mod:`.action`), the velocity-projection shield (:mod:`.shield`), the reward
terms (:mod:`.reward`) and :class:`~.pipeline.DecisionCore`, which runs them in order. The
gymnasium env and the companion service both call these functions, so a recorded scan and
state sequence gives identical observations and actions in either.

Beside it, what both processes speak and share: the LiDAR datagram (:mod:`.wire`), MAVLink 2
signing (:mod:`.signing`, which reads key files), pymavlink with MAVLink 2 forced on
(:mod:`.mavlink`), the packed setpoint (:mod:`.setpoint_wire`), PX4's mode encoding
(:mod:`.px4`), the error hierarchy (:mod:`.errors`), and every command's command line and
config file (:mod:`.cli_args`, :mod:`.config_file`, which reads TOML). The per-frame kernels
are numba-compiled. Nothing here opens a socket, starts a thread or imports another package of
this project.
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
