"""DecisionCore (docs/design.md §1, §6, §7): observe → command, and the env/service parity contract."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.action import action_to_velocity, fuse_guidance
from companion.core.lidar import pool_sectors, quantize_mm, sanitize_ranges
from companion.core.pipeline import DecisionCore
from companion.core.shield import Shield
from companion.core.types import VehicleState

EAST = math.pi / 2.0  # NED yaw of a vehicle facing east
MID = 2


def open_scan() -> np.ndarray:
    return np.full((5, 216), 5.0)


def hover_state(yaw: float = EAST, vel: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(np.array([0.0, 0.0, -2.0]), np.array(vel), yaw)


def test_command_before_observe_raises() -> None:
    core = DecisionCore()
    with pytest.raises(RuntimeError, match="observe"):
        core.command(np.zeros(3))


def test_command_after_reset_raises() -> None:
    core = DecisionCore()
    core.observe(open_scan(), hover_state(), np.array([1.0, 0.0, -2.0]))
    core.command(np.zeros(3))
    core.reset()
    with pytest.raises(RuntimeError):
        core.command(np.zeros(3))


def test_observe_rotates_goal_and_velocity_into_the_heading_frame() -> None:
    # facing east at 2 m altitude; goal 1 m north at the same altitude -> on the left (0, 1, 0)
    # velocity 0.3 m/s east -> forward (0.3, 0, 0)
    core = DecisionCore()
    obs = core.observe(open_scan(), hover_state(vel=(0.0, 0.3, 0.0)), np.array([1.0, 0.0, -2.0]))
    np.testing.assert_allclose(obs.state[0:3], [0.0, 0.2, 0.0], atol=1e-7)  # (0, 1, 0) / 5
    np.testing.assert_allclose(obs.state[3:6], [0.5, 0.0, 0.0], atol=1e-7)  # 0.3 / 0.6
    np.testing.assert_array_equal(obs.state[6:9], np.zeros(3, dtype=np.float32))
    assert core.last is not None and core.last.goal_distance_m == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(obs.lidar, np.ones((2, 5, 72), dtype=np.float32))


def test_observe_pools_the_scan() -> None:
    scan = open_scan()
    scan[MID, 3:6] = [2.0, 1.0, 3.0]  # sector 1 -> 1.0 -> 0.2 after / 5
    obs = DecisionCore().observe(scan, hover_state(), np.array([1.0, 0.0, -2.0]))
    np.testing.assert_array_equal(obs.lidar[0], (pool_sectors(scan) / 5.0).astype(np.float32))
    assert obs.lidar[0, MID, 1] == np.float32(0.2)


def test_shield_off_command_equals_mapped_action() -> None:
    core = DecisionCore(shield=False)
    scan = open_scan()
    scan[MID, 0:3] = 0.06  # would trip the shield; it is off
    core.observe(scan, hover_state(), np.array([1.0, 0.0, -2.0]))
    a, cmd = core.command(np.array([0.5, -0.25, 1.0]))
    # 0.6 * (0.5, -0.25, 0.3) = (0.3, -0.15, 0.18)
    np.testing.assert_array_equal(a, [0.5, -0.25, 1.0])
    np.testing.assert_array_equal(cmd.velocity_heading_m_s, action_to_velocity(a))
    np.testing.assert_allclose(cmd.velocity_heading_m_s, [0.3, -0.15, 0.18], atol=1e-15)
    np.testing.assert_array_equal(cmd.candidate_heading_m_s, cmd.velocity_heading_m_s)
    assert cmd.shield_correction_m_s == 0.0 and cmd.shield_sectors == 0


def test_command_clips_and_the_clipped_action_is_remembered() -> None:
    core = DecisionCore()
    goal = np.array([1.0, 0.0, -2.0])
    core.observe(open_scan(), hover_state(), goal)
    a, cmd = core.command(np.array([3.0, np.nan, -2.0]))
    np.testing.assert_array_equal(a, [1.0, 0.0, -1.0])
    # (1, 0, -1) -> (0.6, 0, -0.18), norm 0.626 > 0.6 -> scaled; open space: shield silent
    np.testing.assert_array_equal(cmd.velocity_heading_m_s, action_to_velocity(a))
    obs = core.observe(open_scan(), hover_state(), goal)
    np.testing.assert_array_equal(obs.state[6:9], np.array([1.0, 0.0, -1.0], dtype=np.float32))


def test_shield_on_corrects_toward_a_close_obstacle() -> None:
    core = DecisionCore()
    scan = open_scan()
    scan[MID, 0:3] = 0.4  # middle-layer sector 0 at 0.4 m
    core.observe(scan, hover_state(), np.array([1.0, 0.0, -2.0]))
    _, cmd = core.command(np.array([5.0 / 6.0, 0.0, 0.0]))
    # candidate (0.5, 0, 0): as the shield test by hand, -> (0.3242859, -0.0051128, 0), M 0.1757885
    np.testing.assert_allclose(cmd.candidate_heading_m_s, [0.5, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(cmd.velocity_heading_m_s, [0.3242859, -0.0051128, 0.0], atol=1e-7)
    assert cmd.shield_correction_m_s == pytest.approx(0.1757885, abs=1e-7)
    assert cmd.shield_sectors == 1
    # heading -> NED for an east-facing vehicle: forward is east, left is north
    np.testing.assert_allclose(cmd.velocity_ned_m_s(EAST), [-0.0051128, 0.3242859, 0.0], atol=1e-7)


def test_guidance_beta_is_applied_before_the_shield() -> None:
    core = DecisionCore()
    core.observe(open_scan(), hover_state(), np.array([1.0, 0.0, -2.0]))  # goal (0, 1, 0) heading
    _, cmd = core.command(np.array([1.0, 0.0, 0.0]), guidance_beta=0.3)
    # 0.3 * (0.6, 0, 0) + 0.7 * 0.27 * (0, 1, 0) = (0.18, 0.189, 0)
    np.testing.assert_allclose(cmd.candidate_heading_m_s, [0.18, 0.189, 0.0], rtol=1e-5, atol=1e-15)
    np.testing.assert_array_equal(
        cmd.candidate_heading_m_s, fuse_guidance(np.array([0.6, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.3)
    )


def test_second_observation_stacks_the_previous_frame() -> None:
    core = DecisionCore()
    goal = np.array([1.0, 0.0, -2.0])
    s1 = open_scan()
    s1[MID, 0:3] = 1.0
    s2 = open_scan()
    s2[MID, 0:3] = 0.5
    core.observe(s1, hover_state(), goal)
    core.command(np.array([0.2, 0.1, 0.0]))
    obs = core.observe(s2, hover_state(), goal)
    assert obs.lidar[0, MID, 0] == np.float32(0.1)
    assert obs.lidar[1, MID, 0] == np.float32(0.2)
    np.testing.assert_array_equal(obs.state[6:9], np.array([0.2, 0.1, 0.0], dtype=np.float32))


def test_sanitised_dropout_ray_does_not_hide_an_obstacle() -> None:
    # DecisionCore expects a sanitised scan: NaN -> 5 m ("no return"), so the sector keeps
    # the 0.1 m of its other two rays and the shield still stops the approach
    raw = open_scan()
    raw[MID, 0:3] = [0.1, np.nan, 0.1]
    scan, report = sanitize_ranges(raw)
    assert report.non_finite == 1
    core = DecisionCore()
    obs = core.observe(scan, hover_state(), np.array([0.0, 3.0, -2.0]))  # goal 3 m ahead
    assert obs.lidar[0, MID, 0] == np.float32(0.02)  # 0.1 / 5
    _, cmd = core.command(np.array([1.0, 0.0, 0.0]))
    # 0.1 m < D: the whole approach component along sector 0 is removed
    n = Shield().directions[MID * 72]
    assert float(cmd.velocity_heading_m_s @ n) == pytest.approx(0.0, abs=1e-12)
    assert cmd.shield_sectors >= 1


def test_frame_stack_off() -> None:
    obs = DecisionCore(frame_stack=False).observe(open_scan(), hover_state(), np.array([1.0, 0.0, -2.0]))
    assert obs.lidar.shape == (1, 5, 72)


# ---------------------------------------------------------------- parity


def recorded_episode(seed: int, steps: int) -> list[tuple[np.ndarray, VehicleState, np.ndarray, float]]:
    """A recorded (scan, state, action, beta) sequence with close obstacles now and then."""
    rng = np.random.default_rng(seed)
    out = []
    pos = np.array([-3.5, 0.0, -2.0])
    for t in range(steps):
        raw = rng.uniform(0.05, 5.0, size=(5, 216))
        raw[rng.random((5, 216)) < 0.02] = np.nan  # dropouts, as a real driver gives
        raw[:, rng.integers(0, 216)] = rng.uniform(0.1, 0.4)  # a close ray column
        scan, _ = sanitize_ranges(quantize_mm(raw))
        vel = rng.uniform(-0.4, 0.4, size=3)
        pos = pos + vel / 30.0
        state = VehicleState(pos.copy(), vel, float(rng.uniform(-math.pi, math.pi)), t / 30.0)
        action = rng.normal(0.0, 0.8, size=3)
        out.append((scan, state, action, 1.0 if t % 3 else 0.3))
    return out


def run(core: DecisionCore, episode: list, goal: np.ndarray) -> list[tuple[np.ndarray, ...]]:
    rows = []
    for i, (scan, state, action, beta) in enumerate(episode):
        if i == 12:
            core.reset()  # a new episode / offboard restart mid-recording
        obs = core.observe(scan, state, goal)
        a, cmd = core.command(action, guidance_beta=beta)
        rows.append(
            (
                obs.lidar,
                obs.state,
                a,
                cmd.velocity_heading_m_s,
                cmd.candidate_heading_m_s,
                np.array([cmd.shield_correction_m_s, cmd.shield_sectors]),
            )
        )
    return rows


def test_two_cores_give_bit_identical_observations_and_commands() -> None:
    goal = np.array([3.5, 1.0, -2.0])
    episode = recorded_episode(seed=11, steps=30)
    # the "service" copy: the same values arriving in fresh buffers (as after the UDP trip)
    copy = [
        (
            np.frombuffer(s.tobytes(), dtype=np.float64).reshape(5, 216),
            VehicleState(st.position_ned_m.copy(), st.velocity_ned_m_s.copy(), st.yaw_ned_rad, st.time_s),
            a.copy(),
            b,
        )
        for s, st, a, b in episode
    ]
    env_rows = run(DecisionCore(), episode, goal)
    svc_rows = run(DecisionCore(), copy, goal.copy())
    assert any(r[5][1] > 0 for r in env_rows), "the recording should make the shield act"
    for env_row, svc_row in zip(env_rows, svc_rows, strict=True):
        for x, y in zip(env_row, svc_row, strict=True):
            assert x.dtype == y.dtype
            assert np.array_equal(x, y)


def test_interleaved_cores_do_not_share_state() -> None:
    goal = np.array([3.5, 1.0, -2.0])
    episode = recorded_episode(seed=5, steps=20)
    alone = run(DecisionCore(), episode, goal)
    a_core, b_core = DecisionCore(), DecisionCore()
    a_rows, b_rows = [], []
    for i, step in enumerate(episode):  # step both in lockstep, as env and service would
        a_rows += run_one(a_core, step, goal, i)
        b_rows += run_one(b_core, step, goal, i)
    for ref, x, y in zip(alone, a_rows, b_rows, strict=True):
        for r, u, w in zip(ref, x, y, strict=True):
            assert np.array_equal(r, u) and np.array_equal(r, w)


def run_one(core: DecisionCore, step: tuple, goal: np.ndarray, i: int) -> list[tuple[np.ndarray, ...]]:
    if i == 12:
        core.reset()
    scan, state, action, beta = step
    obs = core.observe(scan, state, goal)
    a, cmd = core.command(action, guidance_beta=beta)
    return [
        (
            obs.lidar,
            obs.state,
            a,
            cmd.velocity_heading_m_s,
            cmd.candidate_heading_m_s,
            np.array([cmd.shield_correction_m_s, cmd.shield_sectors]),
        )
    ]


def test_pipeline_shield_is_the_core_shield() -> None:
    # same function in training and flight: the pipeline result equals Shield.apply directly
    episode = recorded_episode(seed=2, steps=5)
    core = DecisionCore()
    shield = Shield()
    goal = np.array([3.5, 1.0, -2.0])
    for scan, state, action, _ in episode:
        core.observe(scan, state, goal)
        a, cmd = core.command(action)
        res = shield.apply(action_to_velocity(a), pool_sectors(scan))
        assert np.array_equal(cmd.velocity_heading_m_s, res.velocity_m_s)
        assert cmd.shield_correction_m_s == res.correction_m_s


def test_fused_command_equals_the_composed_functions_bit_for_bit() -> None:
    """At beta = 1 the command is one numba call; it must be the functions it fuses."""
    from companion.core.action import clip_action, clipped_to_velocity

    rng = np.random.default_rng(21)
    core = DecisionCore()
    shield = Shield()
    corrected = 0
    for _ in range(400):
        scan = rng.uniform(0.12, 5.0, size=(5, 216))
        scan[rng.random((5, 216)) < 0.5] = 5.0
        core.observe(scan, hover_state(yaw=rng.uniform(-math.pi, math.pi)), np.array([3.0, 1.0, -2.0]))
        action = rng.uniform(-1.5, 1.5, 3).astype(rng.choice([np.float32, np.float64]))
        if rng.random() < 0.1:
            action[rng.integers(3)] = np.nan
        a, cmd = core.command(action)
        want_a = clip_action(action)
        v0 = clipped_to_velocity(want_a)
        res = shield.apply(v0, pool_sectors(scan))
        assert np.array_equal(a, want_a) and np.array_equal(cmd.candidate_heading_m_s, v0)
        assert np.array_equal(cmd.velocity_heading_m_s, res.velocity_m_s)
        assert (cmd.shield_correction_m_s, cmd.shield_sectors) == (res.correction_m_s, res.sectors)
        assert isinstance(cmd.shield_sectors, int)
        corrected += res.sectors > 0
    assert corrected > 100  # the shield acted on many of them


def test_the_closing_horizon_measures_its_rate_between_decisions_and_forgets_it_at_reset() -> None:
    # A cylinder ahead closes 0.02 m in one decision (0.6 m/s). The flight path (β = 1, one kernel)
    # and the guided one (β < 1, Shield.apply) both meet it 0.5 s on, i.e. 0.30 m nearer; the
    # observation keeps the ranges as measured.
    from companion.core.spec import ShieldParams

    params = ShieldParams(closing_horizon_s=0.5)
    goal = np.array([0.0, 5.0, -2.0])  # 5 m ahead of an east-facing vehicle
    scans = []
    for r in (0.64, 0.62):
        scan = open_scan()
        scan[MID, 0:3] = r  # the rays of the middle layer's first sector (straight ahead)
        scans.append(scan)
    action = np.array([0.8, 0.0, 0.0])
    for beta in (1.0, 0.999999):
        core = DecisionCore(shield_params=params)
        core.observe(scans[0], hover_state(), goal)
        _, first = core.command(action, beta)
        plain = DecisionCore()
        plain.observe(scans[0], hover_state(), goal)
        np.testing.assert_allclose(first.velocity_heading_m_s, plain.command(action, beta)[1].velocity_heading_m_s,
                                   atol=1e-12)  # no previous frame: no rate
        obs = core.observe(scans[1], hover_state(), goal)
        _, second = core.command(action, beta)
        v0 = fuse_guidance(action_to_velocity(action), core.last.goal_rel_m, beta)
        want = Shield().apply(v0, core.last.pooled_m - 0.30 * (core.last.pooled_m < 1.0))
        np.testing.assert_allclose(second.velocity_heading_m_s, want.velocity_m_s, atol=1e-9)
        assert second.velocity_heading_m_s[0] < 0.8 * 0.6 - 1e-3  # slowed
        assert obs.lidar[0, MID, 0] == np.float32(0.62 / 5.0)
        core.reset()
        core.observe(scans[1], hover_state(), goal)
        _, after_reset = core.command(action, beta)
        plain = DecisionCore()
        plain.observe(scans[1], hover_state(), goal)
        np.testing.assert_allclose(after_reset.velocity_heading_m_s,
                                   plain.command(action, beta)[1].velocity_heading_m_s, atol=1e-12)
