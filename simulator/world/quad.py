"""The Crazyflie-2.x-like quadrotor (docs/design.md §4) and its lean cascaded PID.

Control chain at 240 Hz, all in the ENU world frame:
velocity error → desired acceleration and thrust vector (PI) → desired attitude
(geometric, yaw held) → body-rate setpoint (P on the SO(3) error) → torque (P on the rate
error, scaled by inertia) → motor speeds through the X mixer, saturated at the
thrust-to-weight limit → total thrust and torque actually produced.

The inner function is compiled with numba and takes plain tuples, because
gym-pybullet-drones' scipy-based controller costs ~212 µs a call, more than the whole
decision budget here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from companion.core.frames import quat_to_matrix

GRAVITY_M_S2 = 9.8


@dataclass(frozen=True)
class QuadParams:
    """Physical constants (gym-pybullet-drones' cf2x asset)."""

    mass_kg: float = 0.027
    arm_m: float = 0.0397
    kf: float = 3.16e-10
    km: float = 7.94e-12
    thrust_to_weight: float = 2.25
    ixx: float = 1.4e-5
    iyy: float = 1.4e-5
    izz: float = 2.17e-5
    collision_radius_m: float = 0.06
    collision_height_m: float = 0.025

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    @property
    def max_motor_speed_sq(self) -> float:
        """Max ω² per motor (gym-pybullet-drones' RPM units)."""
        return self.thrust_to_weight * self.hover_thrust_n / (4.0 * self.kf)


@dataclass(frozen=True)
class PIDGains:
    """Gains of the cascade; rates in 1/s.

    ``vel_p`` and ``vel_i`` act on the horizontal velocity error (m/s² per m/s, and per m of
    its integral); ``vel_p_z`` and ``vel_i_z`` on the vertical one, the horizontal gains when
    None. They are the structure of PX4's MPC_XY_VEL_P_ACC / MPC_XY_VEL_I_ACC and
    MPC_Z_VEL_P_ACC / MPC_Z_VEL_I_ACC (:class:`simulator.world.perturb.ResponsePerturbation`).
    """

    vel_p: float = 5.0
    vel_i: float = 0.5
    vel_i_limit_m_s2: float = 2.0
    max_tilt_rad: float = 0.6
    att_p_rp: float = 16.0
    att_p_yaw: float = 6.0
    rate_p_rp: float = 120.0
    rate_p_yaw: float = 40.0
    vel_p_z: float | None = None
    vel_i_z: float | None = None

    def as_array(self) -> np.ndarray:
        return np.array(
            [
                self.vel_p,
                self.vel_i,
                self.vel_i_limit_m_s2,
                self.max_tilt_rad,
                self.att_p_rp,
                self.att_p_yaw,
                self.rate_p_rp,
                self.rate_p_yaw,
                self.vel_p if self.vel_p_z is None else self.vel_p_z,
                self.vel_i if self.vel_i_z is None else self.vel_i_z,
            ]
        )


def write_urdf(path: Path, params: QuadParams = QuadParams()) -> Path:
    """Write the quad's URDF (one rigid link, collision cylinder) from ``params``."""
    text = f"""<?xml version="1.0"?>
<robot name="cf2x_like">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="{params.mass_kg}"/>
      <inertia ixx="{params.ixx}" ixy="0" ixz="0" iyy="{params.iyy}" iyz="0" izz="{params.izz}"/>
    </inertial>
    <visual>
      <geometry><cylinder radius="{params.collision_radius_m}" length="{params.collision_height_m}"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
    <collision>
      <geometry><cylinder radius="{params.collision_radius_m}" length="{params.collision_height_m}"/></geometry>
    </collision>
  </link>
</robot>
"""
    path.write_text(text)
    return path


#: :func:`companion.core.frames.quat_to_matrix` compiled for the controllers' jitted steps
quat_matrix = njit(cache=True)(quat_to_matrix)


@njit(cache=True)
def _pid_step(pos, quat, vel, angvel, v_ref, yaw_ref, integ, gains, phys, dt):  # pragma: no cover - jitted
    """One control tick. Returns (thrust_n, tx, ty, tz) with torque in the world frame.

    ``integ`` (3,) is the velocity integrator, updated in place. ``phys`` =
    [mass, g, arm, kf, km, ixx, iyy, izz, max_w2].
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_matrix(quat[0], quat[1], quat[2], quat[3])  # body→world
    mass = phys[0]
    g = phys[1]
    # velocity PI → desired acceleration
    ex = v_ref[0] - vel[0]
    ey = v_ref[1] - vel[1]
    ez = v_ref[2] - vel[2]
    lim = gains[2]
    integ[0] = min(max(integ[0] + ex * dt * gains[1], -lim), lim)
    integ[1] = min(max(integ[1] + ey * dt * gains[1], -lim), lim)
    integ[2] = min(max(integ[2] + ez * dt * gains[9], -lim), lim)
    ax = gains[0] * ex + integ[0]
    ay = gains[0] * ey + integ[1]
    az = gains[8] * ez + integ[2] + g
    if az < 0.2 * g:
        az = 0.2 * g
    # tilt limit
    h = math.sqrt(ax * ax + ay * ay)
    hmax = az * math.tan(gains[3])
    if h > hmax:
        ax *= hmax / h
        ay *= hmax / h
    fx = mass * ax
    fy = mass * ay
    fz = mass * az
    thrust = fx * r02 + fy * r12 + fz * r22
    # desired attitude: z_d along F, heading from yaw_ref
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    zdx = fx / fn
    zdy = fy / fn
    zdz = fz / fn
    xcx = math.cos(yaw_ref)
    xcy = math.sin(yaw_ref)
    # y_d = z_d × x_c
    ydx = zdy * 0.0 - zdz * xcy
    ydy = zdz * xcx - zdx * 0.0
    ydz = zdx * xcy - zdy * xcx
    yn = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    ydx /= yn
    ydy /= yn
    ydz /= yn
    # x_d = y_d × z_d
    xdx = ydy * zdz - ydz * zdy
    xdy = ydz * zdx - ydx * zdz
    xdz = ydx * zdy - ydy * zdx
    # E = R_dᵀ R − Rᵀ R_d ; e_R = 0.5 vee(E). Compute M = R_dᵀ R.
    m01 = xdx * r01 + xdy * r11 + xdz * r21
    m02 = xdx * r02 + xdy * r12 + xdz * r22
    m10 = ydx * r00 + ydy * r10 + ydz * r20
    m12 = ydx * r02 + ydy * r12 + ydz * r22
    m20 = zdx * r00 + zdy * r10 + zdz * r20
    m21 = zdx * r01 + zdy * r11 + zdz * r21
    erx = 0.5 * (m21 - m12)
    ery = 0.5 * (m02 - m20)
    erz = 0.5 * (m10 - m01)
    # body rates
    wbx = r00 * angvel[0] + r10 * angvel[1] + r20 * angvel[2]
    wby = r01 * angvel[0] + r11 * angvel[1] + r21 * angvel[2]
    wbz = r02 * angvel[0] + r12 * angvel[1] + r22 * angvel[2]
    wdx = -gains[4] * erx
    wdy = -gains[4] * ery
    wdz = -gains[5] * erz
    tbx = phys[5] * gains[6] * (wdx - wbx)
    tby = phys[6] * gains[6] * (wdy - wby)
    tbz = phys[7] * gains[7] * (wdz - wbz)
    # X mixer: motors at 45°, 135°, 225°, 315°; spin +,-,+,- (yaw reaction km/kf)
    kf = phys[3]
    km = phys[4]
    lx = phys[2] / math.sqrt(2.0)
    t = max(thrust, 0.0) / kf
    a = tbx / (lx * kf)
    b = tby / (lx * kf)
    c = tbz / km
    # f = kf w²; tx = lx(f0 + f1 - f2 - f3)·kf-scaled ; ty = lx(-f0 + f1 + f2 - f3)
    w0 = 0.25 * (t + a - b + c)
    w1 = 0.25 * (t + a + b - c)
    w2 = 0.25 * (t - a + b + c)
    w3 = 0.25 * (t - a - b - c)
    wmax = phys[8]
    w0 = min(max(w0, 0.0), wmax)
    w1 = min(max(w1, 0.0), wmax)
    w2 = min(max(w2, 0.0), wmax)
    w3 = min(max(w3, 0.0), wmax)
    thrust_out = kf * (w0 + w1 + w2 + w3)
    tbx = lx * kf * (w0 + w1 - w2 - w3)
    tby = lx * kf * (-w0 + w1 + w2 - w3)
    tbz = km * (w0 - w1 + w2 - w3)
    # torque to world frame
    twx = r00 * tbx + r01 * tby + r02 * tbz
    twy = r10 * tbx + r11 * tby + r12 * tbz
    twz = r20 * tbx + r21 * tby + r22 * tbz
    return thrust_out, twx, twy, twz


class CascadedPID:
    """Velocity-tracking, yaw-holding controller for :class:`QuadParams`."""

    def __init__(self, params: QuadParams = QuadParams(), gains: PIDGains = PIDGains(),
                 dt_s: float = 1.0 / 240.0) -> None:
        self.params = params
        self.gains = gains
        self.dt_s = dt_s
        self._gains = gains.as_array()
        self._phys = np.array(
            [params.mass_kg, GRAVITY_M_S2, params.arm_m, params.kf, params.km,
             params.ixx, params.iyy, params.izz, params.max_motor_speed_sq]
        )
        self._integ = np.zeros(3)

    def reset(self) -> None:
        self._integ[:] = 0.0

    def set_velocity_gains(self, p_xy: float, i_xy: float, p_z: float, i_z: float) -> None:
        """Replace the velocity loop's gains in place (the compiled step reads this array)."""
        g = self._gains
        g[0], g[1], g[8], g[9] = p_xy, i_xy, p_z, i_z

    def restore_gains(self) -> None:
        """Back to the gains the controller was built with."""
        self._gains[:] = self.gains.as_array()

    def control(self, pos, quat, vel, angvel, v_ref, yaw_ref: float) -> tuple[float, float, float, float]:
        """(thrust N along body z, torque N·m world frame) for ENU state tuples."""
        return _pid_step(tuple(pos), tuple(quat), tuple(vel), tuple(angvel), v_ref,
                         float(yaw_ref), self._integ, self._gains, self._phys, self.dt_s)
