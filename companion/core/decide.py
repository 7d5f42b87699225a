"""The decide step: one LiDAR scan and the vehicle's state → one shielded velocity, as the
flight service flies it and ``uav-bench latency`` times it.

1. The scan is conditioned (:func:`~companion.core.lidar.condition_scan`: no return → maximum
   range, an invalid ray held from the previous scan); a scan with more than
   :data:`~companion.core.lidar.MAX_INVALID_FRACTION` of its rays invalid is not flown on.
2. More than ``max_gap_frames`` frames lost before this one: the previous frame leaves the
   observation's stack (the next observation stacks this frame with itself).
3. :meth:`DecisionCore.observe` → ``policy.act`` → :meth:`DecisionCore.command`, and the
   command turned into local NED at the scan's heading.

No I/O, no clock (``marks`` takes ``time.perf_counter`` stamps for the benchmark's stages);
what the caller does with an unusable scan or a gap — zero velocity, counters, logs — is its own.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from companion.core.lidar import condition_scan
from companion.core.pipeline import DecisionCore
from companion.core.policy import Policy
from companion.core.types import VehicleState, VelocityCommand


@dataclass(slots=True)
class Decision:
    """One scan's outcome. ``usable`` False: not flown on (``action``, ``command`` and
    ``velocity_ned_m_s`` None); ``stack_reset``: a long gap dropped the previous frame."""

    usable: bool
    invalid_rays: int
    stack_reset: bool = False
    #: the policy's action, clipped to [-1, 1]^3
    action: np.ndarray | None = None
    #: the shielded command in the heading frame
    command: VelocityCommand | None = None
    #: ``command`` in local NED at the state's heading
    velocity_ned_m_s: np.ndarray | None = None


class DecideStep:
    """``core`` and ``policy`` for one flight; :meth:`reset` when a flight (offboard) starts.
    ``max_gap_frames``: frames lost in a row after which the stack forgets its previous frame
    (None: never)."""

    def __init__(self, core: DecisionCore, policy: Policy, max_gap_frames: int | None = None) -> None:
        self.core = core
        self.policy = policy
        self.max_gap_frames = max_gap_frames
        self._previous_m: np.ndarray | None = None

    def reset(self) -> None:
        """Clear the frame stack, the policy's recurrent state and the held scan."""
        self.core.reset()
        self.policy.reset()
        self._previous_m = None

    def decide(self, ranges_m: np.ndarray, state: VehicleState, goal_ned_m: np.ndarray, gap: int = 1,
               marks: list[float] | None = None) -> Decision:
        """Decide on one scan (layers × rays, metres, heading frame; NaN invalid, +inf no return)
        taken ``gap`` frames after the previous one (1: none lost). ``marks``: when given,
        ``time.perf_counter()`` is appended after conditioning, observe, act and command."""
        ranges, n_bad, usable = condition_scan(ranges_m, self._previous_m)
        self._previous_m = ranges
        if not usable:
            return Decision(False, n_bad)
        reset = self.max_gap_frames is not None and gap > self.max_gap_frames
        if reset:
            self.core.builder.forget_frame()
        if marks is not None:
            marks.append(time.perf_counter())
        obs = self.core.observe(ranges, state, goal_ned_m)
        if marks is not None:
            marks.append(time.perf_counter())
        action = self.policy.act(obs.as_dict())
        if marks is not None:
            marks.append(time.perf_counter())
        a, cmd = self.core.command(action)
        v_ned = cmd.velocity_ned_m_s(state.yaw_ned_rad)
        if marks is not None:
            marks.append(time.perf_counter())
        return Decision(True, n_bad, reset, a, cmd, v_ned)
