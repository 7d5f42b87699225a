"""uav-sim's HEARTBEAT: 1 Hz of the wall clock in real time; in lockstep 1 Hz of simulation time
(PX4 SITL's clock is the simulation's), sent with the tick's telemetry before its LiDAR frame,
and one more only when HEARTBEAT_FLOOR_S of wall time pass without."""

from __future__ import annotations

import pytest

from simulator.px4.sim_config import SimConfig
from simulator.px4.sim_loop import HEARTBEAT_FLOOR_S, HEARTBEAT_ID, SimRunner


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(params=[True, False], ids=["lockstep", "real-time"])
def runner(request):
    cfg = SimConfig.load(None, {"timing": {"lockstep": request.param}, "episode": {"scenario": "empty"},
                                "links": {"mavlink": "udpout:127.0.0.1:9", "lidar_out": "127.0.0.1:9"}})
    r = SimRunner(cfg, clock=Clock())
    sent: list[int] = []
    r.links.send = lambda item: sent.append(item.msg.get_msgId())  # type: ignore[method-assign]
    r.sent = sent
    yield r
    r.links.close()
    r.lidar.close()
    r.world.close()


def _heartbeat_ticks(r: SimRunner, ticks: range) -> list[int]:
    out = []
    for tick in ticks:
        r.tick = tick
        r.sent.clear()
        r._send_telemetry()
        out += [tick] * r.sent.count(HEARTBEAT_ID)
    return out


def test_heartbeats_follow_simulation_time_in_lockstep_only(runner: SimRunner) -> None:
    ticks = _heartbeat_ticks(runner, range(0, 3 * 240 + 1))  # 3 s of simulation, no wall time at all
    if runner.cfg.timing.lockstep:
        assert ticks == [0, 240, 480, 720]  # each on a decision boundary (every 8th tick)
    else:
        assert ticks == []  # real time: the wall clock's, below


def test_the_wall_clock_sends_one_only_after_its_period(runner: SimRunner) -> None:
    clock = runner.clock
    runner.tick = 0
    runner._send_telemetry()  # lockstep: the simulation's heartbeat at t = 0
    period = HEARTBEAT_FLOOR_S if runner.cfg.timing.lockstep else 1.0
    counts = []
    for dt in (0.0, period - 0.01, 0.02, 0.5):
        clock.t += dt
        runner.sent.clear()
        runner._heartbeat()
        counts.append(runner.sent.count(HEARTBEAT_ID))
    # real time: one at once (the first), then one a period later; lockstep: only after the floor
    assert counts == ([0, 0, 1, 0] if runner.cfg.timing.lockstep else [1, 0, 1, 0])
