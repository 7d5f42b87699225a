"""The autopilot-response randomisation of UAVNav-v0 (``response_spread``): off it changes nothing,
bit for bit; on, each episode draws its velocity-loop gains and command delay from its own seeds,
within the configured ranges; the full ranges' extremes bracket both controllers' responses."""

from __future__ import annotations

import hashlib
import io
import math

import numpy as np
import pytest

from companion.core.errors import ConfigError
from simulator.world.env import UAVNavEnv
from simulator.world.perturb import NOMINAL_RESPONSE, RESPONSE_RANGES, ResponseDraw, ResponsePerturbation
from simulator.world.response import measure, measure_response

#: the trajectory hash of :func:`_trajectory_hash` at commit fa61b67, before the randomisation
#: and the cascaded controller's vertical gains existed
HASH_BEFORE = {
    0.0: "371339dd4ec0a14b656988d23b78ce722d15ed082af4daef4bdd1a5bf68e0e5a",
    25.0: "ed7d40450a8556fec2b2314715a3c052280d92a81200c27665e79d1424a7e1ef",
}


def _trajectory_hash(**kw: float) -> str:
    """Positions, state observations and rewards of two 90-decision episodes under random actions."""
    env = UAVNavEnv(scenario="c", split="test", **kw)
    h = hashlib.sha256()
    rng = np.random.default_rng(7)
    try:
        for seed in (3, 11):
            obs, _ = env.reset(seed=0, options={"instance": 1, "episode_seed": seed})
            for _ in range(90):
                obs, r, term, trunc, _info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
                h.update(env.position_enu_m.tobytes())
                h.update(obs["state"].tobytes())
                h.update(np.float64(r).tobytes())
                if term or trunc:
                    break
    finally:
        env.close()
    return h.hexdigest()


@pytest.mark.parametrize("delay_ms", [0.0, 25.0])
def test_off_flies_bit_for_bit_as_before(delay_ms: float) -> None:
    assert _trajectory_hash(control_delay_ms=delay_ms) == HASH_BEFORE[delay_ms]
    assert _trajectory_hash(control_delay_ms=delay_ms, response_spread=0.0) == HASH_BEFORE[delay_ms]


def _drawn(env: UAVNavEnv, episode_seed: int, instance: int = 0) -> dict[str, float]:
    _obs, info = env.reset(seed=0, options={"instance": instance, "episode_seed": episode_seed})
    return info["response"]


@pytest.mark.parametrize("spread", [0.5, 1.0])
def test_parameters_are_drawn_per_episode_from_its_seeds_within_the_ranges(spread: float) -> None:
    env = UAVNavEnv(scenario="a", split="test", response_spread=spread, control_delay_ms=10.0)
    try:
        bounds = env._response.bounds()
        draws = [_drawn(env, s) for s in range(12)]
        assert _drawn(env, 3) == draws[3]  # the same seeds, the same vehicle
        assert _drawn(env, 3, instance=1) != draws[3]
        for k in RESPONSE_RANGES:
            values = [d[k] for d in draws]
            assert len(set(values)) == len(values)  # every episode its own
            lo, hi = bounds[k]
            assert all(lo <= v <= hi for v in values), k
        d = _drawn(env, 5)
        gains = env.world.pid._gains
        assert (gains[0], gains[1], gains[8], gains[9]) == (d["vel_p_xy"], d["vel_i_xy"], d["vel_p_z"], d["vel_i_z"])
        assert env._delay_ticks == round(10.0 * 0.24) + round(d["delay_ms"] * 0.24)
    finally:
        env.close()
    # S x the range: the half-spread interval lies inside the full one and holds the nominal value
    half, full = ResponsePerturbation(0.5).bounds(), ResponsePerturbation(1.0).bounds()
    nominal = NOMINAL_RESPONSE.as_dict()
    for k, (lo, hi) in RESPONSE_RANGES.items():
        assert full[k] == pytest.approx((lo, hi))
        assert lo <= half[k][0] <= nominal[k] <= half[k][1] <= hi


def test_configured_ranges_are_used_and_bad_ones_name_the_field() -> None:
    env = UAVNavEnv(scenario="a", split="test", response_spread=1.0, response_vel_p_xy=(4.0, 5.0),
                    response_delay_ms=(0.0, 0.0))
    try:
        d = _drawn(env, 1)
        assert 4.0 <= d["vel_p_xy"] <= 5.0 and d["delay_ms"] == 0.0
    finally:
        env.close()
    for kw, field in (({"response_vel_p_xy": (6.0, 7.0)}, "response_vel_p_xy"),
                      ({"response_vel_i_z": (0.0, 3.0)}, "response_vel_i_z"),
                      ({"response_delay_ms": (0.0, math.inf)}, "response_delay_ms"),
                      ({"response_spread": math.nan}, "response_spread"),
                      ({"response_spread": 1.5}, "response_spread"),
                      ({"response_spread": 0.5, "controller": "dsl-pid"}, "response_spread")):
        with pytest.raises(ConfigError, match=field):
            UAVNavEnv(**kw)


def test_the_full_ranges_extremes_bracket_both_controllers() -> None:
    slow, fast = ResponsePerturbation(1.0).corners()
    s, f = measure_response(slow), measure_response(fast)
    both = [measure("cascaded", "decision"), measure("dsl-pid", "decision")]
    for key in ("step_t50_s", "step_t90_s", "vertical_t90_s"):
        assert f[key] < min(b[key] for b in both) and s[key] > max(b[key] for b in both), key
    over = [b["step_overshoot_pct"] for b in both]
    assert s["step_overshoot_pct"] < min(over) and f["step_overshoot_pct"] > max(over)
    # and PX4's default velocity loop (MPC_XY_VEL_P_ACC 1.8, _I_ 0.4, MPC_Z_VEL_P_ACC 4, _I_ 2) lies inside
    px4 = ResponseDraw(1.8, 0.4, 4.0, 2.0, 0.0).as_dict()
    assert all(lo <= px4[k] <= hi for k, (lo, hi) in RESPONSE_RANGES.items())
    # the nominal draw is the cascaded controller itself
    assert measure_response(NOMINAL_RESPONSE) == both[0]


@pytest.mark.parametrize("argv, needle", [
    (["--response-spread", "nan"], "--response-spread"),
    (["--response-spread", "1.5"], "--response-spread"),
    (["--response-spread", "0.5", "--transport", "mavlink"], "--response-spread"),
    (["--response-spread", "0.5", "--controller", "dsl-pid"], "--response-spread"),
])
def test_uav_eval_refuses_a_bad_spread_naming_the_flag(argv: list[str], needle: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from policies.commands.uav_eval import main

    try:
        rc = main(["--methods", "goal-shield", "--scenarios", "a", "--episodes", "1", *argv], out=io.StringIO())
    except SystemExit as exc:  # argparse's own refusals
        rc = exc.code
    assert rc == 2
    assert needle in capsys.readouterr().err
