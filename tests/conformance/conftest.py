"""The PX4 conformance suite's target: a uav-sim it starts itself (the default), or a real PX4.

``UAV_CONFORMANCE_URL`` unset: each module starts ``uav-sim`` on free loopback ports (scenario
*empty*, link 0 to this suite's client, link 1 to a second "ground station" client) and the
tests talk MAVLink to it. Set to a URL (``udpin://0.0.0.0:14540``, MAVSDK form, or the
pymavlink form ``udpin:0.0.0.0:14540``): the tests run against whatever autopilot sends
there, e.g. PX4 SITL's offboard link; ``UAV_CONFORMANCE_GCS_URL`` names a second link for the
forwarding tests (SITL's GCS link: ``udpin://0.0.0.0:14550``), which are skipped without it.
Tests that need uav-sim itself (a signing key of ours) are skipped against an external URL.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field

import pytest

from simulator.flight import free_udp_port

from ..integration.uav_sim.conftest import START_TIMEOUT_S, Client, SimProcess

URL_ENV = "UAV_CONFORMANCE_URL"
GCS_ENV = "UAV_CONFORMANCE_GCS_URL"


def pymavlink_url(url: str) -> str:
    """``udpin://HOST:PORT`` (MAVSDK) → ``udpin:HOST:PORT`` (pymavlink); pymavlink URLs pass."""
    scheme, sep, rest = url.partition("://")
    return f"{scheme}:{rest}" if sep else url


def mavsdk_url(url: str) -> str:
    scheme, _sep, rest = url.partition(":")
    return url if rest.startswith("//") else f"{scheme}://{rest}"


@dataclass
class Target:
    """Who the tests talk to: ``client`` on link 0, ``gcs`` on link 1 (None: not available)."""

    client: Client
    gcs: Client | None
    sim: SimProcess | None
    mavsdk_url: str
    stop_heartbeats: threading.Event = field(default_factory=threading.Event)

    @property
    def external(self) -> bool:
        return self.sim is None


def _start(tmp_dir, *extra: str) -> Target:
    url = os.environ.get(URL_ENV)
    if url:
        client = Client(url=pymavlink_url(url))
        gcs_url = os.environ.get(GCS_ENV)
        gcs = Client(sysid=254, url=pymavlink_url(gcs_url)) if gcs_url else None
        target = Target(client, gcs, None, mavsdk_url(url))
    else:
        client, gcs = Client(), Client(sysid=254)
        sim = SimProcess(["--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{client.port}",
                          "--gcs", f"udpout:127.0.0.1:{gcs.port}", "--lidar-out", f"127.0.0.1:{free_udp_port()}",
                          *extra], tmp_dir / "uav-sim.log")
        target = Target(client, gcs, sim, "")
    if target.client.wait_heartbeat(START_TIMEOUT_S) is None:
        _stop(target)
        pytest.fail("no HEARTBEAT from the autopilot")
    threading.Thread(target=_gcs_heartbeats, args=(target,), daemon=True).start()
    return target


def _gcs_heartbeats(target: Target) -> None:
    """1 Hz MAV_TYPE_GCS heartbeats from both clients: the autopilot sees a ground station, as with QGroundControl."""
    while not target.stop_heartbeats.wait(1.0):
        for c in (target.client, target.gcs):
            if c is not None:
                try:
                    c.send(c.conn.mav.heartbeat_send, 6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, ACTIVE
                except OSError:
                    return


def _stop(target: Target) -> None:
    target.stop_heartbeats.set()
    target.client.close()
    if target.gcs is not None:
        target.gcs.close()
    if target.sim is not None:
        target.sim.stop()
        print("--- uav-sim log (tail) ---\n" + "\n".join(target.sim.log().splitlines()[-30:]))


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    """One autopilot for a module's ground tests (they leave it landed and disarmed)."""
    target = _start(tmp_path_factory.mktemp("conformance"))
    yield target
    _stop(target)


@pytest.fixture
def start_target(tmp_path):
    """``start_target(*uav_sim_args)`` → a fresh Target (uav-sim args are ignored for an external URL)."""
    made: list[Target] = []

    def start(*extra: str) -> Target:
        made.append(_start(tmp_path, *extra))
        return made[-1]

    yield start
    for t in made:
        _stop(t)


@pytest.fixture
def own_sim():
    """Skip tests that need uav-sim itself when the suite points at an external autopilot."""
    if os.environ.get(URL_ENV):
        pytest.skip(f"needs uav-sim itself ({URL_ENV} is set)")


@pytest.fixture
def mavsdk_target(tmp_path):
    """A MAVSDK connection URL: the external autopilot's, or a uav-sim started for MAVSDK alone
    (MAVSDK listens itself, so it cannot share this suite's pymavlink client port)."""
    url = os.environ.get(URL_ENV)
    if url:
        yield mavsdk_url(url)
        return
    port = free_udp_port()
    sim = SimProcess(["--scenario", "empty", "--mavlink", f"udpout:127.0.0.1:{port}", "--lidar-out",
                      f"127.0.0.1:{free_udp_port()}"], tmp_path / "uav-sim-mavsdk.log")
    yield f"udpin://127.0.0.1:{port}"
    sim.stop()
    print("--- uav-sim log (tail) ---\n" + "\n".join(sim.log().splitlines()[-30:]))
