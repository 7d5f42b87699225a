"""An EGO-Planner-style local planner (Zhou et al., "EGO-Planner: An ESDF-free Gradient-based
Local Planner for Quadrotors", RA-L 2021), on the LiDAR of the observation.

What it keeps from EGO: the trajectory is a uniform cubic B-spline whose first three control
points are fixed by the current state (position at the origin of the heading frame, the
measured velocity, zero acceleration); the free control points are optimised at every
decision by gradient descent on

* smoothness: the squared jerk of the control polygon, Σ‖Q[i+1] − 3Q[i] + 3Q[i−1] − Q[i−2]‖²;
* collision, without an ESDF: a cubic hinge (s − d)³ on the distance d from each free control
  point to each obstacle point closer than the clearance s — the obstacle points are the
  returns of the near-horizontal LiDAR sectors, the way EGO penalises a control point against
  the obstacle surface it sees rather than against a distance field;
* feasibility: a quadratic hinge on control-polygon velocities above v_max;
* progress: the last control point pulled to the goal, or to the point of the goal direction
  the horizon can reach.

What it does not keep: EGO's A* guide path for a colliding initial trajectory (here several
initial guesses — straight at the goal, bent left and right, and the previous solution
shifted by one decision — are optimised and the cheapest is flown), and its time
re-allocation (the knot span is fixed). The world is static within one replanning step, as
in EGO; moving obstacles are handled only by replanning at every frame. Planar: altitude is
held like the other baselines. The command is the spline's velocity ``lead_spans`` knot
spans ahead (the tracking controller's reference a moment ahead, as EGO hands its
trajectory to one);
the env's shield is in the loop as for every method.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.core.spec import ACTION
from policies.baselines.common import (
    altitude_action,
    goal_relative_m,
    obstacle_points_xy,
    velocity_action,
    velocity_m_s,
)


@njit(cache=True, nogil=True)
def _cost_grad(q: np.ndarray, pts: np.ndarray, goal: np.ndarray, dt: float, v_max: float,
               clearance: float, w_smooth: float, w_coll: float, w_feas: float,
               w_goal: float) -> tuple[float, np.ndarray]:  # pragma: no cover - compiled
    """Cost of control points ``q`` (N, 2) and its gradient (zero on the three fixed ones)."""
    n = q.shape[0]
    g = np.zeros_like(q)
    cost = 0.0
    for i in range(3, n):                     # jerk of every span that touches a free point
        jx = q[i, 0] - 3.0 * q[i - 1, 0] + 3.0 * q[i - 2, 0] - q[i - 3, 0]
        jy = q[i, 1] - 3.0 * q[i - 1, 1] + 3.0 * q[i - 2, 1] - q[i - 3, 1]
        cost += w_smooth * (jx * jx + jy * jy)
        for k, c in ((0, 1.0), (1, -3.0), (2, 3.0), (3, -1.0)):
            g[i - k, 0] += 2.0 * w_smooth * c * jx
            g[i - k, 1] += 2.0 * w_smooth * c * jy
    for i in range(3, n):                     # collision: cubic hinge on each near point
        for j in range(pts.shape[0]):
            dx = q[i, 0] - pts[j, 0]
            dy = q[i, 1] - pts[j, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if d < clearance:
                e = clearance - d
                cost += w_coll * e * e * e
                if d > 1e-9:
                    s = -3.0 * w_coll * e * e / d
                    g[i, 0] += s * dx
                    g[i, 1] += s * dy
    vm2 = v_max * v_max
    for i in range(2, n - 1):                 # feasibility: polygon velocities above v_max
        vx = (q[i + 1, 0] - q[i, 0]) / dt
        vy = (q[i + 1, 1] - q[i, 1]) / dt
        over = vx * vx + vy * vy - vm2
        if over > 0.0:
            cost += w_feas * over * over
            s = 4.0 * w_feas * over / dt
            g[i + 1, 0] += s * vx
            g[i + 1, 1] += s * vy
            g[i, 0] -= s * vx
            g[i, 1] -= s * vy
    ex = q[n - 1, 0] - goal[0]
    ey = q[n - 1, 1] - goal[1]
    cost += w_goal * (ex * ex + ey * ey)
    g[n - 1, 0] += 2.0 * w_goal * ex
    g[n - 1, 1] += 2.0 * w_goal * ey
    g[:3] = 0.0                               # the state fixes Q0..Q2
    return cost, g


@njit(cache=True, nogil=True)
def _optimise(q: np.ndarray, pts: np.ndarray, goal: np.ndarray, dt: float, v_max: float,
              clearance: float, w_smooth: float, w_coll: float, w_feas: float, w_goal: float,
              iterations: int, step: float, max_move: float, best: np.ndarray) -> float:  # pragma: no cover
    """Gradient descent with a per-point move limit: the best iterate into ``best`` (q's shape);
    returns its cost (an array out, a scalar back: see the note above
    :func:`companion.core.lidar._fill`)."""
    best[:] = q
    best_cost, g = _cost_grad(q, pts, goal, dt, v_max, clearance, w_smooth, w_coll, w_feas, w_goal)
    for _ in range(iterations):
        for i in range(3, q.shape[0]):
            mx = -step * g[i, 0]
            my = -step * g[i, 1]
            m = math.sqrt(mx * mx + my * my)
            if m > max_move:
                mx *= max_move / m
                my *= max_move / m
            q[i, 0] += mx
            q[i, 1] += my
        cost, g = _cost_grad(q, pts, goal, dt, v_max, clearance, w_smooth, w_coll, w_feas, w_goal)
        if cost < best_cost:
            best_cost = cost
            best[:] = q
    return best_cost


@njit(cache=True, nogil=True)
def _segment_clearance(end: np.ndarray, pts: np.ndarray) -> float:  # pragma: no cover - compiled
    """Smallest distance from ``pts`` (k, 2) to the segment from the origin to ``end``."""
    ll = end[0] * end[0] + end[1] * end[1]
    best = np.inf
    for j in range(pts.shape[0]):
        t = (pts[j, 0] * end[0] + pts[j, 1] * end[1]) / ll if ll > 0.0 else 0.0
        t = min(1.0, max(0.0, t))
        dx = pts[j, 0] - t * end[0]
        dy = pts[j, 1] - t * end[1]
        best = min(best, math.sqrt(dx * dx + dy * dy))
    return best


class EgoPlannerPolicy:
    """See the module doc. ``n_points`` control points with knot span ``dt_s``; the defaults
    were tuned on 8 training-free episodes of a and d (test seeds 0-7, instance 0)."""

    name = "ego-planner"
    frames = 2  # it reads the current frame; the env stacks two as for the shipped policy

    def __init__(self, n_points: int = 9, dt_s: float = 0.35, clearance_m: float = 0.45,
                 sense_m: float = 3.0, iterations: int = 40, step: float = 0.02, max_move_m: float = 0.08,
                 w_smooth: float = 0.2, w_coll: float = 400.0, w_feas: float = 2.0, w_goal: float = 0.5,
                 bend_m: float = 0.8, lead_spans: int = 3, altitude_gain_s: float = 1.5) -> None:
        if n_points < 5:
            raise ValueError("ego-planner needs at least 5 control points (3 are fixed by the state)")
        self.n_points = n_points
        self.dt_s = dt_s
        self.clearance_m = clearance_m
        self.sense_m = sense_m
        self.iterations = iterations
        self.step = step
        self.max_move_m = max_move_m
        self.weights = (w_smooth, w_coll, w_feas, w_goal)
        self.bend_m = bend_m
        self.lead_spans = lead_spans
        self.altitude_gain_s = altitude_gain_s
        self._prev: np.ndarray | None = None
        self._prev_goal: np.ndarray | None = None
        self._side = 0.0

    def reset(self) -> None:
        self._prev = None
        self._prev_goal = None
        self._side = 0.0

    def _fixed(self, v: np.ndarray) -> np.ndarray:
        """Q0..Q2 for position 0, velocity ``v`` and zero acceleration."""
        dt = self.dt_s
        return np.stack([-v * dt, np.zeros(2), v * dt])

    def _target(self, goal: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """The local target the last control point is pulled to (EGO's guide, simplified): the
        goal, or the point toward it that the horizon reaches at v_max — or, when the straight
        segment there passes closer than the clearance to an obstacle point, the first clear
        direction in 15° steps away from the goal's (all round), trying the side chosen last
        time first. "Clear" is the clearance, or 90 % of the current nearest distance when
        already closer than that. No clear direction at all: the goal's (the shield stops the
        vehicle short of what blocks it, and the next frames may open a way)."""
        reach = ACTION.v_max_m_s * self.dt_s * (self.n_points - 3)
        d = float(np.linalg.norm(goal))
        if d < 1e-9:
            return np.zeros(2)
        length = min(d, reach)
        base = math.atan2(goal[1], goal[0])
        side = self._side or 1.0
        need = min(self.clearance_m, 0.9 * _segment_clearance(np.zeros(2), pts))
        for k in range(13):
            for sgn in ((0.0,) if k == 0 else (side, -side)):
                ang = base + sgn * k * math.radians(15.0)
                t = length * np.array([math.cos(ang), math.sin(ang)])
                if _segment_clearance(t, pts) >= need:
                    self._side = 0.0 if k == 0 else sgn
                    return t
        return goal / d * length

    def initial_guesses(self, v: np.ndarray, target: np.ndarray) -> list[np.ndarray]:
        """Straight at the target and bent to either side (the previous solution is added by
        :meth:`plan`)."""
        fixed = self._fixed(v)
        free = self.n_points - 3
        s = np.linspace(1.0 / free, 1.0, free)[:, None]
        start = fixed[2]
        line = start + s * (target - start)
        d = float(np.linalg.norm(target - start))
        normal = np.array([-(target - start)[1], (target - start)[0]]) / d if d > 1e-9 else np.array([0.0, 1.0])
        bump = np.sin(np.pi * s) * self.bend_m
        return [np.vstack([fixed, line]), np.vstack([fixed, line + bump * normal]),
                np.vstack([fixed, line - bump * normal])]

    def plan(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
        """The cheapest optimised control polygon (N, 2) and its cost."""
        goal = goal_relative_m(obs)[:2]
        v = velocity_m_s(obs)[:2]
        pts = np.ascontiguousarray(obstacle_points_xy(obs, max_range_m=self.sense_m), dtype=np.float64)
        target = self._target(goal, pts)
        guesses = self.initial_guesses(v, target)
        shifted = self._shifted(goal, v)
        if shifted is not None:
            guesses.append(shifted)
        best, best_cost = guesses[0], math.inf
        ws, wc, wf, wg = self.weights
        for q in guesses:
            q = np.ascontiguousarray(q)
            q_opt = np.empty_like(q)
            cost = _optimise(q, pts, target, self.dt_s, ACTION.v_max_m_s, self.clearance_m, ws, wc, wf, wg,
                             self.iterations, self.step, self.max_move_m, q_opt)
            if cost < best_cost:
                best, best_cost = q_opt, cost
        self._prev, self._prev_goal = best, goal
        return best, best_cost

    def _shifted(self, goal: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """Last decision's solution in this decision's frame: the vehicle moved by the change of
        the goal vector (a fixed goal, a held yaw), and time moved by one decision (1/30 s), a
        fraction of a knot span, so the free points are only translated."""
        if self._prev is None or self._prev_goal is None:
            return None
        moved = self._prev_goal - goal
        q = self._prev - moved
        q[:3] = self._fixed(v)
        return q

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        goal = goal_relative_m(obs)
        q, _ = self.plan(obs)
        k = min(self.lead_spans, self.n_points - 2)
        v = (q[k + 1] - q[k - 1]) / (2.0 * self.dt_s)  # the spline's velocity at knot k
        speed = float(np.linalg.norm(v))
        if speed > ACTION.v_max_m_s:
            v = v * (ACTION.v_max_m_s / speed)
        return velocity_action(v, altitude_action(goal, self.altitude_gain_s))
