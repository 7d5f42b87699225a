"""The decide step through its interface: the same decision as observe → act → command by
hand, an unusable scan not flown on (and still the next scan's held rays), a long gap dropping
the previous frame, reset clearing the policy, stage stamps for the benchmark."""

from __future__ import annotations

import math

import numpy as np

from companion.core.decide import DecideStep
from companion.core.lidar import MAX_INVALID_FRACTION, fill_invalid
from companion.core.pipeline import DecisionCore
from companion.core.types import VehicleState

EAST = math.pi / 2.0
GOAL = np.array([4.0, 1.0, -2.0])


class RecordingPolicy:
    """A fixed action; keeps every observation it is given."""

    name, frames = "recording", 2

    def __init__(self, action=(0.6, -0.2, 0.1)) -> None:
        self.action = np.asarray(action)
        self.seen: list[dict] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.seen.append(obs)
        return self.action


def _state(yaw: float = EAST) -> VehicleState:
    return VehicleState(np.array([0.0, 0.0, -2.0]), np.array([0.1, 0.2, 0.0]), yaw)


def _scan(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.3, 5.0, size=(5, 216))


def test_a_decision_is_observe_act_command_as_done_by_hand() -> None:
    policy = RecordingPolicy()
    step = DecideStep(DecisionCore(), policy)
    core, prev = DecisionCore(), None
    for i in range(4):
        scan = _scan(i)
        scan[2, 10] = np.nan if i else scan[2, 10]
        scan[1, 5] = np.inf
        d = step.decide(scan, _state(), GOAL)
        ranges, _bad = fill_invalid(scan, prev)
        prev = ranges
        obs = core.observe(ranges, _state(), GOAL)
        a, cmd = core.command(policy.action)
        assert d.usable and not d.stack_reset and d.invalid_rays == (1 if i else 0)
        for k, v in obs.as_dict().items():
            np.testing.assert_array_equal(policy.seen[-1][k], v)
        np.testing.assert_array_equal(d.action, a)
        np.testing.assert_array_equal(d.command.velocity_heading_m_s, cmd.velocity_heading_m_s)
        np.testing.assert_array_equal(d.velocity_ned_m_s, cmd.velocity_ned_m_s(EAST))


def test_an_unusable_scan_is_not_flown_on_but_holds_its_rays_for_the_next() -> None:
    policy = RecordingPolicy()
    step = DecideStep(DecisionCore(), policy)
    step.decide(np.full((5, 216), 4.0), _state(), GOAL)
    bad = np.full((5, 216), 3.0)
    n_bad = int(MAX_INVALID_FRACTION * bad.size) + 1
    bad.reshape(-1)[:n_bad] = np.nan
    d = step.decide(bad, _state(), GOAL)
    assert not d.usable and d.invalid_rays == n_bad
    assert d.action is None and d.command is None and d.velocity_ned_m_s is None
    assert len(policy.seen) == 1  # the policy never saw it
    nxt = np.full((5, 216), 2.0)
    nxt[0, 0] = np.nan  # held from the unusable scan (filled with 4.0 there)
    d = step.decide(nxt, _state(), GOAL)
    assert d.usable and d.invalid_rays == 1


def test_a_long_gap_drops_the_previous_frame_from_the_stack() -> None:
    def lidar_after_gap(gap: int) -> np.ndarray:
        policy = RecordingPolicy()
        step = DecideStep(DecisionCore(), policy, max_gap_frames=3)
        step.decide(np.full((5, 216), 1.0), _state(), GOAL)
        d = step.decide(np.full((5, 216), 5.0), _state(), GOAL, gap=gap)
        assert d.stack_reset == (gap > 3)
        return policy.seen[-1]["lidar"]

    short, long = lidar_after_gap(3), lidar_after_gap(4)
    assert not np.array_equal(short[0], short[1])  # the earlier frame still stacked
    np.testing.assert_array_equal(long[0], long[1])  # this frame stacked with itself
    step = DecideStep(DecisionCore(), RecordingPolicy())  # max_gap_frames None: never
    step.decide(np.full((5, 216), 1.0), _state(), GOAL)
    assert not step.decide(np.full((5, 216), 5.0), _state(), GOAL, gap=1000).stack_reset


def test_reset_clears_the_policy_the_stack_and_the_held_scan() -> None:
    policy = RecordingPolicy()
    step = DecideStep(DecisionCore(), policy)
    step.decide(np.full((5, 216), 1.0), _state(), GOAL)
    step.reset()
    assert policy.resets == 1
    scan = np.full((5, 216), 5.0)
    scan[0, 0] = np.nan  # nothing held after reset: maximum range
    fresh = RecordingPolicy()
    DecideStep(DecisionCore(), fresh).decide(scan, _state(), GOAL)
    step.decide(scan, _state(), GOAL)
    for k, v in fresh.seen[-1].items():
        np.testing.assert_array_equal(policy.seen[-1][k], v)


def test_marks_stamp_the_four_stages_in_order() -> None:
    step = DecideStep(DecisionCore(), RecordingPolicy())
    marks: list[float] = []
    step.decide(_scan(0), _state(), GOAL, marks=marks)
    assert len(marks) == 4 and marks == sorted(marks)
