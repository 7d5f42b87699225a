#!/usr/bin/env python3
"""What the dsl-pid response would be with two of the world's modelling choices undone.

    .venv/bin/python tools/vehicle_whatif.py

Rows (``simulator.world.response.measure`` under each timing, docs/vehicle.md):

* ``cylinder-inertia``: the inertia PyBullet derives from the collision cylinder (what the
  cascaded world flies) instead of the cf2x's;
* ``pybullet-damping``: PyBullet's default linear and angular damping (0.04), which
  gym-pybullet-drones leaves in place, instead of the world's zero.

Also prints the inertia PyBullet reports for the cascaded world's quad.
"""

from __future__ import annotations

from simulator.world.pybullet_quiet import p
from simulator.world.response import format_table, measure
from simulator.world.world import World


def cylinder_inertia(world: World) -> None:
    plain = World()
    inertia = p.getDynamicsInfo(plain.quad_id, -1, physicsClientId=plain.client)[2]
    plain.close()
    p.changeDynamics(world.quad_id, -1, localInertiaDiagonal=list(inertia), physicsClientId=world.client)


def pybullet_damping(world: World) -> None:
    p.changeDynamics(world.quad_id, -1, linearDamping=0.04, angularDamping=0.04, physicsClientId=world.client)


def main() -> int:
    w = World()
    print("cascaded world's inertia (kg m^2):", p.getDynamicsInfo(w.quad_id, -1, physicsClientId=w.client)[2])
    w.close()
    rows = {}
    for name, setup in (("cylinder-inertia", cylinder_inertia), ("pybullet-damping", pybullet_damping)):
        for timing in ("decision", "control-30hz"):
            rows[f"dsl-pid/{timing}/{name}"] = measure("dsl-pid", timing, setup=setup)
    print(format_table({"rows": rows, "reference": {}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
