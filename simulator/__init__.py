"""The simulator: the world and the gymnasium env ``UAVNav-v0`` (:mod:`simulator.world`,
registered on import), the PX4 stand-in ``uav-sim`` runs (:mod:`simulator.px4`), one two-process
HIL flight (:mod:`simulator.flight`) and the commands (:mod:`simulator.commands`)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "UAVNav-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="simulator.world.env:UAVNavEnv", disable_env_checker=True)

__all__ = ["ENV_ID"]
