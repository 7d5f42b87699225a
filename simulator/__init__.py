"""The simulated world: PyBullet quad + PID, analytic LiDAR, scenarios, the gymnasium
env ``UAVNav-v0`` (registered on import) and the PX4-compatible autopilot process."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "UAVNav-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="simulator.env:UAVNavEnv", disable_env_checker=True)

__all__ = ["ENV_ID"]
