"""``uav-fly``: a simulated flight as two processes, ``uav-sim`` and ``companion``, over
MAVLink UDP on loopback — the hardware-in-the-loop layout, with the simulator standing in
for PX4 — and print the outcome.

    uav-fly --scenario a --instance 0 --episode-seed 7

The goal handed to the companion (local NED) is the scenario episode's goal; the
companion arms, takes off, streams setpoints, switches to OFFBOARD and flies there. With
``--mission`` (or a large ``--scenario``) the flight is a large world's 3-leg mission of
``--episode-seed``: uav-sim preloads it, ``companion --goal mission`` flies it leg by leg, and
the mission's outcome and its legs are printed.
Bad flags end it with exit 2 and one line naming the flag before either process starts.
"""

from __future__ import annotations

import sys
from pathlib import Path

from companion.core import cli_args
from companion.core.errors import ConfigError
from simulator.flight import EPISODE_SCENARIOS, EPISODE_TIMEOUT_S, MISSION_SCENARIOS, MISSION_TIMEOUT_S, fly


def main(argv: list[str] | None = None) -> int:
    ap = cli_args.ArgumentParser(prog="uav-fly", description=__doc__)
    ap.add_argument("--scenario", default=None, choices=[*EPISODE_SCENARIOS, *MISSION_SCENARIOS],
                    metavar="SCENARIO",
                    help=f"one of: {', '.join(EPISODE_SCENARIOS)} (uav-sim's scenarios with an episode; "
                         f"its 'empty' is free flight, without one), or a large world, {', '.join(MISSION_SCENARIOS)} "
                         "(a mission) (default: a; with --mission large-a)")
    ap.add_argument("--mission", action="store_true",
                    help="fly a large world's 3-leg mission with companion --goal mission (a large --scenario "
                         "implies it; docs/design.md §12)")
    ap.add_argument("--instance", type=cli_args.non_negative_int, default=0, help="static layout seed")
    ap.add_argument("--episode-seed", type=cli_args.non_negative_int, default=0,
                    help="start, goal, moving obstacles, as uav-sim's; of a mission: its legs and moving obstacles")
    ap.add_argument("--split", default="test", choices=["train", "validation", "test"], help="seed stream")
    ap.add_argument("--policy", default="proposed", choices=["proposed", "goal-shield"], help="which policy flies")
    ap.add_argument("--weights", default=None, help="weights of the proposed policy (default: the shipped ones)")
    ap.add_argument("--realtime", action="store_true", help="pace the sim to the wall clock (default lockstep)")
    ap.add_argument("--log-dir", type=Path, help="companion logs (flight.tlog, decisions.jsonl) (default: a temporary folder, deleted after the flight)")
    ap.add_argument("--timeout-s", type=cli_args.finite_float, default=None,
                    help=f"give up after this long (default: {EPISODE_TIMEOUT_S:g} s, a mission "
                         f"{MISSION_TIMEOUT_S:g} s)")
    args = ap.parse_args(argv)
    try:
        if args.mission and args.scenario is not None and args.scenario not in MISSION_SCENARIOS:
            raise ConfigError(f"--mission: flies a large world's mission ({', '.join(MISSION_SCENARIOS)}); "
                              f"--scenario {args.scenario} is an arena episode")
        scenario = args.scenario or ("large-a" if args.mission else "a")
        mission = scenario in MISSION_SCENARIOS
        timeout_s = (args.timeout_s if args.timeout_s is not None
                     else MISSION_TIMEOUT_S if mission else EPISODE_TIMEOUT_S)
        if args.weights is not None:
            if args.policy != "proposed":
                raise ConfigError(f"--weights: does nothing for --policy {args.policy} (it has no network)")
            cli_args.input_file(args.weights, "--weights")
        if args.log_dir is not None:
            cli_args.output_dir(args.log_dir, "--log-dir")
        if not 1.0 <= timeout_s <= 86_400:
            raise ConfigError(f"--timeout-s: must lie within 1-86400 s, got {timeout_s:g}")
    except ConfigError as exc:
        print(f"uav-fly: {exc}", file=sys.stderr)
        return 2
    try:
        out = fly(scenario, args.instance, args.episode_seed, args.split, not args.realtime,
                  args.policy, args.weights, args.log_dir, timeout_s)
    except FileNotFoundError as exc:
        print(f"uav-fly: {exc}", file=sys.stderr)
        return 2
    sim = out.sim
    print(f"simulator: outcome={sim.get('outcome')} path_m={sim.get('path_length_m', float('nan')):.2f} "
          f"policy_sim_s={sim.get('episode_time_s', float('nan')):.1f}  (simulated seconds the policy flew)")
    if mission:
        _print_mission(sim)
    print(f"companion: {out.companion_line} (exit {out.companion_rc}; flight_s: its wall-clock seconds in OFFBOARD"
          f"{', lockstep runs faster than real time' if not args.realtime else ''})")
    print(f"logs: {args.log_dir}" if args.log_dir is not None else
          "logs: not kept (the run's temporary folder is deleted; --log-dir DIR keeps flight.tlog and decisions.jsonl)")
    print(f"wall-clock: {out.wall_s:.1f} s for takeoff, flight and shutdown")
    return 0 if sim.get("outcome") == "goal" else 1


def _print_mission(sim: dict) -> None:
    """The mission's success and its legs, as uav-sim scored them."""
    legs = sim.get("legs") or []
    total = sim.get("legs_total", len(legs))
    verdict = "success" if sim.get("outcome") == "goal" else f"failed ({sim.get('outcome')})"
    print(f"mission: {verdict}, {sim.get('legs_completed', 0)} of {total} legs reached; path "
          f"{sim.get('path_length_m', float('nan')):.1f} m over a straight line of "
          f"{sim.get('straight_line_m', float('nan')):.1f} m")
    for r in legs:
        print(f"  leg {r['leg']}: {r['outcome']:9s} {r['length_m']:5.1f} m long, flown {r['path_length_m']:5.1f} m "
              f"in {r['time_s']:5.1f} s")


if __name__ == "__main__":
    raise SystemExit(main())
