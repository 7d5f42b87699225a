"""uav-sim's telemetry carries the state of the tick it is sent on: LOCAL_POSITION_NED (and so the
state a companion pairs with the LiDAR frame of that tick) is the world's state after the tick's
physics step, not the state before it."""

from __future__ import annotations

import itertools

import numpy as np

from companion.core import frames
from simulator.px4.sim_config import SimConfig
from simulator.px4.sim_loop import SimRunner

LOCAL_POSITION_NED = 32


def test_local_position_ned_is_the_state_after_the_ticks_step() -> None:
    cfg = SimConfig.load(None, {"episode": {"scenario": "empty"},
                                "links": {"mavlink": "udpout:127.0.0.1:9", "lidar_out": "127.0.0.1:9"}})
    r = SimRunner(cfg)
    r.world.reset_vehicle(np.array([0.0, 0.0, 1.5]), 0.0)  # falling, unpowered: the state moves every tick
    r.sample = r._sample()
    r.ap.observe(r.sample)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    send = r.links.send

    def record(item) -> None:
        if item.msg.get_msgId() == LOCAL_POSITION_NED:
            m = item.msg
            world = frames.enu_to_ned(r.world.snapshot().position_enu_m)
            seen.append((np.array([m.x, m.y, m.z]), np.asarray(world)))
            if len(seen) >= 12:
                r.stop_reason = "test"
        send(item)

    r.links.send = record  # type: ignore[method-assign]
    r.run()  # closes the links, the LiDAR and the world when it stops
    moved = [abs(b[2] - a[2]) for (_, a), (_, b) in itertools.pairwise(seen)]
    assert min(moved) > 1e-4  # the vehicle fell between reports: a tick's lag would show
    for reported, world in seen:
        np.testing.assert_allclose(reported, world.astype(np.float32), atol=1e-6)
