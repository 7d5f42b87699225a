"""The PyBullet world: ground, fence, the quad with its PID, and the obstacle field.

PyBullet integrates the quad's rigid-body dynamics at 240 Hz. The obstacle field is
exact analytic geometry (:mod:`simulator.world.obstacles`); it is mirrored into PyBullet bodies
only when asked (GUI, or the rayTestBatch cross-check), because every body in the
PyBullet world adds ~0.5 µs to each physics step even with collisions masked off.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from importlib import resources
from typing import Literal

import numpy as np
from numba import njit

from companion.core import frames
from companion.core.types import VehicleState
from simulator.world.dsl_pid import DSLPID, DSLPIDGains, _dsl_step
from simulator.world.obstacles import ObstacleField, _advance, _first_contact
from simulator.world.pybullet_quiet import p
from simulator.world.quad import CascadedPID, PIDGains, QuadParams, _pid_step
from simulator.world.scenarios import ArenaConfig

CollisionKind = Literal["obstacle", "fence", "ground", "altitude"]
Controller = Literal["cascaded", "dsl-pid"]
CONTROLLERS: tuple[Controller, ...] = ("cascaded", "dsl-pid")
_KINDS: tuple[CollisionKind | None, ...] = (None, "fence", "altitude", "obstacle")


@njit(cache=True)
def _contact_code(x, y, z, fence_lim, band_lo, band_hi, centres, radii, height, quad_r):  # pragma: no cover
    """0 none, 1 fence, 2 altitude band, 3 obstacle (index into _KINDS)."""
    if abs(x) >= fence_lim or abs(y) >= fence_lim:
        return 1
    if z < band_lo or z > band_hi:
        return 2
    if z <= height + quad_r and _first_contact(x, y, centres, radii, quad_r) >= 0:
        return 3
    return 0


@njit(cache=True)
def _tick(first, pos, orn, vel, ang, v_ref, yaw_ref, integ, gains, phys, dt, move,
          centres, obs_vel, radii, height, bound, quad_r, fence_lim, band_lo, band_hi):  # pragma: no cover
    """One 240 Hz tick's work apart from PyBullet itself.

    Finishes the previous tick (moves the obstacles by dt, tests contact at the new pose)
    unless ``first``, then runs the PID. Returns (contact code, thrust, tx, ty, tz).
    """
    if not first:
        if move:
            _advance(centres, obs_vel, radii, dt, bound)
        code = _contact_code(pos[0], pos[1], pos[2], fence_lim, band_lo, band_hi, centres, radii,
                             height, quad_r)
        if code != 0:
            return code, 0.0, 0.0, 0.0, 0.0
    thrust, tx, ty, tz = _pid_step(pos, orn, vel, ang, v_ref, yaw_ref, integ, gains, phys, dt)
    return 0, thrust, tx, ty, tz


@njit(cache=True)
def _tick_dsl(first, pos, orn, vel, ang, v_ref, yaw_ref, state, gains, phys, dt, move,
              centres, obs_vel, radii, height, bound, quad_r, fence_lim, band_lo, band_hi):  # pragma: no cover
    """:func:`_tick` with gym-pybullet-drones' DSLPIDControl (:mod:`simulator.world.dsl_pid`)."""
    if not first:
        if move:
            _advance(centres, obs_vel, radii, dt, bound)
        code = _contact_code(pos[0], pos[1], pos[2], fence_lim, band_lo, band_hi, centres, radii,
                             height, quad_r)
        if code != 0:
            return code, 0.0, 0.0, 0.0, 0.0
    thrust, tx, ty, tz = _dsl_step(pos, orn, vel, v_ref, yaw_ref, state, gains, phys, dt)
    return 0, thrust, tx, ty, tz


@dataclass(frozen=True)
class QuadSnapshot:
    """Raw ENU state read from PyBullet."""

    position_enu_m: np.ndarray
    quaternion_xyzw: np.ndarray
    velocity_enu_m_s: np.ndarray
    angular_velocity_enu_rad_s: np.ndarray

    @property
    def yaw_enu_rad(self) -> float:
        return frames.quat_to_yaw(self.quaternion_xyzw)

    def to_vehicle_state(self, time_s: float = 0.0) -> VehicleState:
        return VehicleState(
            position_ned_m=frames.enu_to_ned(self.position_enu_m),
            velocity_ned_m_s=frames.enu_to_ned(self.velocity_enu_m_s),
            yaw_ned_rad=frames.yaw_enu_to_ned(self.yaw_enu_rad),
            time_s=time_s,
        )

    @classmethod
    def from_pybullet(cls, pos, orn, vel, ang) -> QuadSnapshot:
        return cls(np.array(pos), np.array(orn), np.array(vel), np.array(ang))


class World:
    """One PyBullet client holding one quad; every PyBullet call names the client id.

    ``controller`` picks what turns the velocity command into thrust and torque: "cascaded"
    (:class:`simulator.world.quad.CascadedPID`, the default) or "dsl-pid" (gym-pybullet-drones'
    DSLPIDControl under its VEL action, :class:`simulator.world.dsl_pid.DSLPID`; ``gains`` must then
    be a :class:`DSLPIDGains` or None). Both run at ``physics_hz``. With "dsl-pid" the quad
    also takes the cf2x's inertia from :class:`QuadParams`, as gym-pybullet-drones loads it;
    "cascaded" keeps the inertia PyBullet derives from the collision cylinder (docs/vehicle.md).
    """

    def __init__(
        self,
        arena: ArenaConfig | None = None,
        quad: QuadParams | None = None,
        gains: PIDGains | DSLPIDGains | None = None,
        physics_hz: int = 240,
        gui: bool = False,
        mirror_obstacles: bool | None = None,
        controller: Controller = "cascaded",
    ) -> None:
        self.arena = arena or ArenaConfig()
        self.quad = quad or QuadParams()
        self.physics_hz = physics_hz
        self.dt_s = 1.0 / physics_hz
        self.gui = gui
        self.mirror_obstacles = gui if mirror_obstacles is None else mirror_obstacles
        self.controller = controller
        self.pid: CascadedPID | DSLPID
        if controller == "cascaded":
            if isinstance(gains, DSLPIDGains):
                raise ValueError("controller: 'cascaded' takes PIDGains, got DSLPIDGains")
            self.pid = CascadedPID(self.quad, gains or PIDGains(), self.dt_s)
            self._tick = _tick
        elif controller == "dsl-pid":
            if isinstance(gains, PIDGains):
                raise ValueError("controller: 'dsl-pid' takes DSLPIDGains, got PIDGains")
            self.pid = DSLPID(self.quad, gains or DSLPIDGains(), self.dt_s)
            self._tick = _tick_dsl
        else:
            raise ValueError(f"controller: unknown {controller!r}; known: {', '.join(CONTROLLERS)}")
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -9.8, physicsClientId=c)
        p.setTimeStep(self.dt_s, physicsClientId=c)
        ground = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.ground_id = p.createMultiBody(0, ground, physicsClientId=c)
        # The plane's narrow phase costs ~6 µs a tick; it is switched on only near it.
        self._ground_active = True
        self.ground_contact_altitude_m = 0.5
        self._build_fence()
        urdf = resources.files("simulator.world") / "assets" / "cf2x_like.urdf"
        with resources.as_file(urdf) as path:
            self.quad_id = p.loadURDF(str(path), [0, 0, 0.1], physicsClientId=c)
        p.changeDynamics(self.quad_id, -1, linearDamping=0.0, angularDamping=0.0,
                         physicsClientId=c)
        if controller == "dsl-pid":
            # gym-pybullet-drones loads cf2x.urdf with URDF_USE_INERTIA_FROM_FILE; without it PyBullet
            # derives the inertia from the collision cylinder (3.79e-5, 3.79e-5, 7.14e-5 kg·m², the
            # cascaded default), 2.7x the cf2x's roll and pitch inertia DSLPIDControl's gains are for.
            q = self.quad
            p.changeDynamics(self.quad_id, -1, localInertiaDiagonal=[q.ixx, q.iyy, q.izz], physicsClientId=c)
        p.setCollisionFilterGroupMask(self.quad_id, -1, 1, 1, physicsClientId=c)
        self.obstacles = ObstacleField.empty()
        self._bodies: list[int] = []
        self.time_s = 0.0
        self.yaw_ref_enu_rad = 0.0
        self._snapshot: QuadSnapshot | None = None

    # -- construction ---------------------------------------------------------------
    def _build_fence(self) -> None:
        c = self.client
        a = self.arena
        half_t = 0.05
        h = a.fence_height_m / 2.0
        f = a.fence_half_m + half_t
        shapes, positions = [], []
        for pos, ext in [
            ((f, 0, h), (half_t, f, h)),
            ((-f, 0, h), (half_t, f, h)),
            ((0, f, h), (f, half_t, h)),
            ((0, -f, h), (f, half_t, h)),
        ]:
            shapes.append(p.createCollisionShape(p.GEOM_BOX, halfExtents=ext, physicsClientId=c))
            positions.append(pos)
        vis = -1
        self.fence_ids = []
        for s, pos, ext in zip(shapes, positions, [(half_t, f, h), (half_t, f, h), (f, half_t, h), (f, half_t, h)], strict=True):
            if self.gui:
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=ext, rgbaColor=[0.8, 0.8, 0.8, 0.3],
                                          physicsClientId=c)
            body = p.createMultiBody(0, s, vis, pos, physicsClientId=c)
            self._mirror_filter(body)
            self.fence_ids.append(body)

    def _mirror_filter(self, body: int) -> None:
        """Keep fence and obstacle bodies out of the quad's contacts (decided analytically).

        Mirrored, they sit in group 2 with mask 1: the quad (group 1, mask 1) never pairs
        with them, while PyBullet's rays (group 1, mask all) still hit them. Otherwise
        group 0 takes them out of the broad phase altogether.
        """
        group, mask = (2, 1) if self.mirror_obstacles else (0, 0)
        p.setCollisionFilterGroupMask(body, -1, group, mask, physicsClientId=self.client)

    def set_obstacles(self, obstacles: ObstacleField) -> None:
        """Adopt an obstacle field (the world moves it); mirror it into PyBullet if enabled."""
        self.obstacles = obstacles
        c = self.client
        for b in self._bodies:
            p.removeBody(b, physicsClientId=c)
        self._bodies = []
        if not self.mirror_obstacles:
            return
        for i in range(len(obstacles)):
            col = p.createCollisionShape(p.GEOM_CYLINDER, radius=float(obstacles.radii_m[i]),
                                         height=obstacles.height_m, physicsClientId=c)
            vis = -1
            if self.gui:
                rgba = [1.0, 0.55, 0.1, 1] if obstacles.dynamic[i] else [0.45, 0.5, 0.6, 1]
                vis = p.createVisualShape(p.GEOM_CYLINDER, radius=float(obstacles.radii_m[i]),
                                          length=obstacles.height_m, rgbaColor=rgba, physicsClientId=c)
            x, y = obstacles.centres_m[i]
            b = p.createMultiBody(0, col, vis, [x, y, obstacles.height_m / 2.0], physicsClientId=c)
            self._mirror_filter(b)
            self._bodies.append(b)

    def sync_mirror(self) -> None:
        """Move the mirrored PyBullet bodies to the obstacle field's current positions."""
        c = self.client
        h = self.obstacles.height_m / 2.0
        for i, b in enumerate(self._bodies):
            if self.obstacles.dynamic[i]:
                x, y = self.obstacles.centres_m[i]
                p.resetBasePositionAndOrientation(b, [x, y, h], [0, 0, 0, 1], physicsClientId=c)

    def set_velocity_gains(self, p_xy: float, i_xy: float, p_z: float, i_z: float) -> None:
        """The cascaded controller's velocity-loop gains from the next tick (m/s² per m/s, and per
        m of the integral); :meth:`restore_gains` puts its own back. Only "cascaded" has them."""
        if not isinstance(self.pid, CascadedPID):
            raise ValueError(f"controller: velocity-loop gains are the cascaded controller's, not {self.controller!r}'s")
        self.pid.set_velocity_gains(p_xy, i_xy, p_z, i_z)

    def restore_gains(self) -> None:
        """The controller's own gains back (after :meth:`set_velocity_gains`)."""
        if isinstance(self.pid, CascadedPID):
            self.pid.restore_gains()

    def _set_ground(self, active: bool) -> None:
        g = 1 if active else 0
        p.setCollisionFilterGroupMask(self.ground_id, -1, g, g, physicsClientId=self.client)
        self._ground_active = active

    def reset_vehicle(self, position_enu_m: np.ndarray, yaw_enu_rad: float) -> None:
        """Place the quad at rest, level, with the given yaw; the PID holds that yaw."""
        q = p.getQuaternionFromEuler([0.0, 0.0, yaw_enu_rad])
        p.resetBasePositionAndOrientation(self.quad_id, list(position_enu_m), q, physicsClientId=self.client)
        p.resetBaseVelocity(self.quad_id, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self.pid.reset()
        self.yaw_ref_enu_rad = float(yaw_enu_rad)
        self.time_s = 0.0
        self._snapshot = None

    # -- state ----------------------------------------------------------------------
    def snapshot(self) -> QuadSnapshot:
        if self._snapshot is None:
            c = self.client
            pos, orn = p.getBasePositionAndOrientation(self.quad_id, physicsClientId=c)
            vel, ang = p.getBaseVelocity(self.quad_id, physicsClientId=c)
            self._snapshot = QuadSnapshot(np.array(pos), np.array(orn), np.array(vel), np.array(ang))
        return self._snapshot

    def collision(self, position_enu_m: np.ndarray, altitude_band: tuple[float, float] | None) -> CollisionKind | None:
        """What the quad at ``position_enu_m`` touches, if anything."""
        lo, hi = altitude_band if altitude_band is not None else (-np.inf, np.inf)
        o = self.obstacles
        r = self.quad.collision_radius_m
        x, y, z = (float(v) for v in position_enu_m)
        return _KINDS[_contact_code(x, y, z, self.arena.fence_half_m - r, lo, hi, o.centres_m,
                                    o.radii_m, o.height_m, r)]

    # -- stepping -------------------------------------------------------------------
    def step(
        self,
        velocity_enu_m_s: np.ndarray,
        substeps: int,
        altitude_band: tuple[float, float] | None = None,
        move_obstacles: bool = True,
        thrust_enabled: bool = True,
    ) -> CollisionKind | None:
        """Track ``velocity_enu_m_s`` for ``substeps`` physics ticks.

        Stops at the first tick that ends in contact and returns its kind. With
        ``thrust_enabled=False`` (disarmed) no force is applied.
        """
        c = self.client
        qid = self.quad_id
        v_ref = np.asarray(velocity_enu_m_s, dtype=np.float64)
        yaw_ref = self.yaw_ref_enu_rad
        pid = self.pid
        o = self.obstacles
        lo, hi = altitude_band if altitude_band is not None else (-np.inf, np.inf)
        fence_lim = self.arena.fence_half_m - self.quad.collision_radius_m
        qr = self.quad.collision_radius_m
        integ, gains, phys, dt = pid._integ, pid._gains, pid._phys, self.dt_s
        zero = (0.0, 0.0, 0.0)
        code = 0
        # Locals: this loop runs 240 times a simulated second; attribute lookups add up.
        get_pose, get_vel = p.getBasePositionAndOrientation, p.getBaseVelocity
        apply_force, apply_torque, step = p.applyExternalForce, p.applyExternalTorque, p.stepSimulation
        link, world = p.LINK_FRAME, p.WORLD_FRAME
        ground_z = self.ground_contact_altitude_m
        centres, obs_vel, radii, height, bound = o.centres_m, o.velocities_m_s, o.radii_m, o.height_m, o.bound_m
        thrust = tx = ty = tz = 0.0
        tick = self._tick
        for i in range(substeps):
            pos, orn = get_pose(qid, physicsClientId=c)
            if (pos[2] < ground_z) != self._ground_active:
                self._set_ground(not self._ground_active)
            if thrust_enabled:
                vel, ang = get_vel(qid, physicsClientId=c)
            else:
                vel = ang = zero
            code, thrust, tx, ty, tz = tick(
                i == 0, pos, orn, vel, ang, v_ref, yaw_ref, integ, gains, phys, dt, move_obstacles,
                centres, obs_vel, radii, height, bound, qr, fence_lim, lo, hi)
            if code:
                break
            if thrust_enabled:
                apply_force(qid, -1, (0.0, 0.0, thrust), zero, link, physicsClientId=c)
                apply_torque(qid, -1, (tx, ty, tz), world, physicsClientId=c)
            step(physicsClientId=c)
        self.time_s += dt * (i + 1 if code == 0 else i)
        self._snapshot = None
        if code == 0:
            if move_obstacles:
                o.advance(dt)
            x, y, z = self.snapshot().position_enu_m
            code = _contact_code(x, y, z, fence_lim, lo, hi, o.centres_m, o.radii_m, o.height_m, qr)
        hit = _KINDS[code]
        if self.mirror_obstacles and move_obstacles:
            self.sync_mirror()
        return hit

    def close(self) -> None:
        if self.client >= 0:
            with contextlib.suppress(p.error):
                p.disconnect(physicsClientId=self.client)
            self.client = -1

    def __del__(self) -> None:  # pragma: no cover - interpreter teardown order varies
        try:  # noqa: SIM105 - no contextlib here: at interpreter exit it may already be gone
            self.close()
        except Exception:
            pass

