#!/usr/bin/env python3
"""The response randomisation's vehicles measured: the corners of S x the ranges, and references.

    .venv/bin/python tools/response_ranges.py

Rows (``simulator.response``, decision timing, docs/vehicle.md): the two controllers; the
cascaded controller with PX4's default velocity-loop gains (MPC_XY_VEL_P_ACC 1.8,
MPC_XY_VEL_I_ACC 0.4, MPC_Z_VEL_P_ACC 4, MPC_Z_VEL_I_ACC 2, no delay); and at each spread S the
slowest corner (lowest gains, longest delay) and the most aggressive (highest gains, no delay) of
:class:`simulator.perturb.ResponsePerturbation`. Prints a markdown table.
"""

from __future__ import annotations

from simulator.perturb import ResponseDraw, ResponsePerturbation
from simulator.response import measure, measure_response

COLS = [("step_t50_s", "{:.3f}"), ("step_t90_s", "{:.3f}"), ("step_overshoot_pct", "{:.1f} %"),
        ("reversal_forward_m", "{:.3f} m"), ("reversal_min_velocity_m_s", "{:.2f} m/s"),
        ("reversal_max_tilt_deg", "{:.1f}°"), ("vertical_t90_s", "{:.3f} s")]


def _gains(d: ResponseDraw) -> str:
    return f"P/I xy {d.vel_p_xy:.2f}/{d.vel_i_xy:.2f}, z {d.vel_p_z:.2f}/{d.vel_i_z:.2f}, delay {d.delay_ms:.1f} ms"


def main() -> None:
    rows: list[tuple[str, str, dict[str, float]]] = [
        ("cascaded", "P/I xy 5/0.5, z 5/0.5", measure("cascaded", "decision")),
        ("dsl-pid", "DSLPIDControl", measure("dsl-pid", "decision")),
    ]
    px4 = ResponseDraw(1.8, 0.4, 4.0, 2.0, 0.0)
    rows.append(("PX4 defaults", _gains(px4), measure_response(px4)))
    for s in (0.25, 0.5, 0.75, 1.0):
        slow, fast = ResponsePerturbation(s).corners()
        rows.append((f"S = {s:g}, slowest", _gains(slow), measure_response(slow)))
        rows.append((f"S = {s:g}, most aggressive", _gains(fast), measure_response(fast)))
    print("| vehicle | velocity loop | step t50 / t90 | overshoot | reversal forward | most negative v "
          "| max tilt | climb t90 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, gains, f in rows:
        cells = [f"{f['step_t50_s']:.3f} / {f['step_t90_s']:.3f} s"]
        cells += [fmt.format(f[k]) for k, fmt in COLS[2:]]
        print(f"| {name} | {gains} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
