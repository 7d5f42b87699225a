"""gym-pybullet-drones' DSLPIDControl, rewritten for this world as a compiled pure function.

The structure and every gain come from utiasDSL/gym-pybullet-drones,
``gym_pybullet_drones/control/DSLPIDControl.py`` (the CF2X gains: force P 0.4/0.4/1.25,
I 0.05, D 0.2/0.2/0.5; torque P 70000/70000/60000, I 0/0/500, D 20000/20000/12000; PWM ↔ RPM
``rpm = 0.2685 · pwm + 4070.3``, PWM clipped to 20000–65535, torques to ±3200 PWM), with
``control/BaseControl.py`` (gravity as the force m·g), ``envs/BaseRLAviary.py`` (the VEL action)
and ``assets/cf2x.urdf`` (kf, km, propellers at (±0.028, ±0.028) m, 0.027 kg). No code is copied;
the chain, per control step:

* position PID on forces: ``F = P∘(p_ref − p) + I∘∫(p_ref − p) + D∘(v_ref − v) + (0, 0, m·g)``,
  the position integral clipped to ±2 m·s (±0.15 m·s in z);
* collective: ``F·z_body`` (≥ 0) → per-motor RPM ``sqrt(F / 4kf)`` → PWM;
* desired attitude: body z along F, heading from the yaw target;
* attitude PID in PWM units: ``τ = −P∘e_R + D∘(ṙpy_ref − ṙpy) + I∘∫(−e_R)`` with
  ``e_R = vee(R_dᵀR − RᵀR_d)`` (no ½), the Euler-angle rates by finite difference of
  successive roll/pitch/yaw, the attitude integral clipped to ±1 (roll, pitch) and ±1500 (yaw);
* X mixer in PWM, clip, back to RPM; forces ``kf·rpm²`` at the propellers, yaw torque
  ``km·(−rpm₀² + rpm₁² − rpm₂² + rpm₃²)``.

The VEL action (BaseRLAviary) commands it with the *current* position as the position target
(so the P and I force terms see zero error: a velocity loop through the D gains) and the
velocity ``SPEED_LIMIT · |a₃| · â`` as the velocity target; :func:`_dsl_tick` does the same
with the world's velocity command. Two departures, both invisible from a level start at yaw 0:
the Euler-rate memory starts at the attitude of the first tick after a reset (DSLPIDControl
starts it at zero, which kicks the first tick at any other yaw), and the yaw difference is
wrapped to (−π, π] (unwrapped, a yaw crossing ±π reads as a 2π/dt rate). The yaw target is the
world's held yaw (the VEL action passes the current yaw; with nothing disturbing yaw here both
hold the start heading).

``ticks_per_control`` > 1 runs the controller once every that many physics ticks and holds the
motor RPMs in between (gym-pybullet-drones with ``ctrl_freq`` below ``pyb_freq``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from simulator.world.quad import GRAVITY_M_S2, QuadParams, quat_matrix

STATE_SIZE = 15  # ∫pos_e (3), ∫rot_e (3), last rpy (3), rpy memory set, tick count, held RPM (4)


@dataclass(frozen=True)
class DSLPIDGains:
    """DSLPIDControl's CF2X constants (forces in N, torques and thrust in PWM counts)."""

    p_force: tuple[float, float, float] = (0.4, 0.4, 1.25)
    i_force: tuple[float, float, float] = (0.05, 0.05, 0.05)
    d_force: tuple[float, float, float] = (0.2, 0.2, 0.5)
    p_torque: tuple[float, float, float] = (70000.0, 70000.0, 60000.0)
    i_torque: tuple[float, float, float] = (0.0, 0.0, 500.0)
    d_torque: tuple[float, float, float] = (20000.0, 20000.0, 12000.0)
    pwm_to_rpm_scale: float = 0.2685
    pwm_to_rpm_const: float = 4070.3
    min_pwm: float = 20000.0
    max_pwm: float = 65535.0
    torque_limit_pwm: float = 3200.0
    pos_integral_limit_m_s: float = 2.0
    pos_integral_limit_z_m_s: float = 0.15
    att_integral_limit: float = 1500.0
    att_integral_limit_rp: float = 1.0
    ticks_per_control: int = 1

    def as_array(self) -> np.ndarray:
        return np.array(
            [*self.p_force, *self.i_force, *self.d_force, *self.p_torque, *self.i_torque, *self.d_torque,
             self.pwm_to_rpm_scale, self.pwm_to_rpm_const, self.min_pwm, self.max_pwm, self.torque_limit_pwm,
             self.pos_integral_limit_m_s, self.pos_integral_limit_z_m_s, self.att_integral_limit,
             self.att_integral_limit_rp, float(self.ticks_per_control)]
        )

    def rpm_range(self) -> tuple[float, float]:
        """The motor RPMs at the PWM limits."""
        s, c = self.pwm_to_rpm_scale, self.pwm_to_rpm_const
        return s * self.min_pwm + c, s * self.max_pwm + c


@njit(cache=True)
def _clip(x, lo, hi):  # pragma: no cover - jitted
    return min(max(x, lo), hi)


@njit(cache=True)
def _wrap_pi(a):  # pragma: no cover - jitted
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True)
def _dsl_motors(pos, quat, vel, pos_ref, vel_ref, yaw_ref, state, gains, phys, dt):  # pragma: no cover - jitted
    """One DSLPIDControl step: the four motor RPMs. ``state`` (STATE_SIZE,) updated in place.

    ``phys`` = [mass, g, arm, kf, km]; ``dt`` is the control period.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_matrix(quat[0], quat[1], quat[2], quat[3])
    kf = phys[3]
    # -- position PID on forces -------------------------------------------------------
    lim, lim_z = gains[23], gains[24]
    f = np.empty(3)
    for k in range(3):
        pe = pos_ref[k] - pos[k]
        li = lim_z if k == 2 else lim
        state[k] = _clip(_clip(state[k] + pe * dt, -lim, lim), -li, li)
        f[k] = gains[k] * pe + gains[3 + k] * state[k] + gains[6 + k] * (vel_ref[k] - vel[k])
    f[2] += phys[0] * phys[1]
    scalar = max(0.0, f[0] * r02 + f[1] * r12 + f[2] * r22)
    scale, const = gains[18], gains[19]
    thrust_pwm = (math.sqrt(scalar / (4.0 * kf)) - const) / scale
    # -- desired attitude: z along F, x from the yaw target ---------------------------
    fn = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    zdx, zdy, zdz = f[0] / fn, f[1] / fn, f[2] / fn
    xcx, xcy = math.cos(yaw_ref), math.sin(yaw_ref)
    ydx, ydy, ydz = -zdz * xcy, zdz * xcx, zdx * xcy - zdy * xcx  # z_d × x_c
    yn = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    ydx, ydy, ydz = ydx / yn, ydy / yn, ydz / yn
    xdx, xdy, xdz = ydy * zdz - ydz * zdy, ydz * zdx - ydx * zdz, ydx * zdy - ydy * zdx
    # -- attitude error e_R = vee(R_dᵀR − RᵀR_d), M = R_dᵀR -----------------------------
    m01 = xdx * r01 + xdy * r11 + xdz * r21
    m02 = xdx * r02 + xdy * r12 + xdz * r22
    m10 = ydx * r00 + ydy * r10 + ydz * r20
    m12 = ydx * r02 + ydy * r12 + ydz * r22
    m20 = zdx * r00 + zdy * r10 + zdz * r20
    m21 = zdx * r01 + zdy * r11 + zdz * r21
    e0, e1, e2 = m21 - m12, m02 - m20, m10 - m01
    # -- Euler angles (roll about x, pitch about y, yaw about z; R = Rz Ry Rx) -----------
    roll = math.atan2(r21, r22)
    pitch = math.asin(_clip(-r20, -1.0, 1.0))
    yaw = math.atan2(r10, r00)
    if state[9] == 0.0:
        state[6], state[7], state[8], state[9] = roll, pitch, yaw, 1.0
    rate0 = (roll - state[6]) / dt
    rate1 = (pitch - state[7]) / dt
    rate2 = _wrap_pi(yaw - state[8]) / dt
    state[6], state[7], state[8] = roll, pitch, yaw
    ai, ai_rp = gains[25], gains[26]
    state[3] = _clip(_clip(state[3] - e0 * dt, -ai, ai), -ai_rp, ai_rp)
    state[4] = _clip(_clip(state[4] - e1 * dt, -ai, ai), -ai_rp, ai_rp)
    state[5] = _clip(state[5] - e2 * dt, -ai, ai)
    tl = gains[22]
    t0 = _clip(-gains[9] * e0 - gains[15] * rate0 + gains[12] * state[3], -tl, tl)
    t1 = _clip(-gains[10] * e1 - gains[16] * rate1 + gains[13] * state[4], -tl, tl)
    t2 = _clip(-gains[11] * e2 - gains[17] * rate2 + gains[14] * state[5], -tl, tl)
    # -- X mixer in PWM: motor 0 (+x, +y), 1 (−x, +y), 2 (−x, −y), 3 (+x, −y) ------------
    lo, hi = gains[20], gains[21]
    p0 = _clip(thrust_pwm + 0.5 * t0 - 0.5 * t1 - t2, lo, hi)
    p1 = _clip(thrust_pwm + 0.5 * t0 + 0.5 * t1 + t2, lo, hi)
    p2 = _clip(thrust_pwm - 0.5 * t0 + 0.5 * t1 - t2, lo, hi)
    p3 = _clip(thrust_pwm - 0.5 * t0 - 0.5 * t1 + t2, lo, hi)
    return scale * p0 + const, scale * p1 + const, scale * p2 + const, scale * p3 + const


@njit(cache=True)
def _dsl_step(pos, quat, vel, v_ref, yaw_ref, state, gains, phys, dt):  # pragma: no cover - jitted
    """One physics tick under the VEL action: (thrust N along body z, torque N·m world frame).

    Every ``ticks_per_control``-th tick runs :func:`_dsl_motors` with the current position as
    the position target and ``v_ref`` as the velocity target; the RPMs are held in between.
    """
    n = int(gains[27])
    if int(state[10]) % n == 0:
        r = _dsl_motors(pos, quat, vel, pos, v_ref, yaw_ref, state, gains, phys, dt * n)
        state[11], state[12], state[13], state[14] = r
    state[10] += 1.0
    kf, km = phys[3], phys[4]
    f0, f1, f2, f3 = kf * state[11] ** 2, kf * state[12] ** 2, kf * state[13] ** 2, kf * state[14] ** 2
    lx = phys[2] / math.sqrt(2.0)
    tbx = lx * (f0 + f1 - f2 - f3)
    tby = lx * (-f0 + f1 + f2 - f3)
    tbz = km * (-state[11] ** 2 + state[12] ** 2 - state[13] ** 2 + state[14] ** 2)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_matrix(quat[0], quat[1], quat[2], quat[3])
    twx = r00 * tbx + r01 * tby + r02 * tbz
    twy = r10 * tbx + r11 * tby + r12 * tbz
    twz = r20 * tbx + r21 * tby + r22 * tbz
    return f0 + f1 + f2 + f3, twx, twy, twz


class DSLPID:
    """DSLPIDControl under the VEL action for :class:`QuadParams` (see module docstring).

    Holds the same three arrays as :class:`simulator.world.quad.CascadedPID` (controller state,
    gains, physical constants) so :class:`simulator.world.world.World` can pass either to its tick.
    """

    def __init__(self, params: QuadParams | None = None, gains: DSLPIDGains | None = None,
                 dt_s: float = 1.0 / 240.0) -> None:
        params = params or QuadParams()
        gains = gains or DSLPIDGains()
        if gains.ticks_per_control < 1:
            raise ValueError("ticks_per_control: must be >= 1")
        self.params = params
        self.gains = gains
        self.dt_s = dt_s
        self._gains = gains.as_array()
        self._phys = np.array([params.mass_kg, GRAVITY_M_S2, params.arm_m, params.kf, params.km])
        self._integ = np.zeros(STATE_SIZE)  # named as CascadedPID's, for World.step

    def reset(self) -> None:
        self._integ[:] = 0.0

    def control(self, pos, quat, vel, angvel, v_ref, yaw_ref: float) -> tuple[float, float, float, float]:
        """(thrust N along body z, torque N·m world frame) for ENU state tuples (``angvel`` unused,
        as in DSLPIDControl)."""
        return _dsl_step(tuple(pos), tuple(quat), tuple(vel), np.asarray(v_ref, dtype=np.float64),
                         float(yaw_ref), self._integ, self._gains, self._phys, self.dt_s)

    def motor_rpm(self, pos, quat, vel, pos_ref, vel_ref, yaw_ref: float) -> tuple[float, float, float, float]:
        """One control step's four motor RPMs for a position and velocity target."""
        return _dsl_motors(tuple(pos), tuple(quat), tuple(vel), np.asarray(pos_ref, dtype=np.float64),
                           np.asarray(vel_ref, dtype=np.float64), float(yaw_ref), self._integ, self._gains,
                           self._phys, self.dt_s * self.gains.ticks_per_control)
