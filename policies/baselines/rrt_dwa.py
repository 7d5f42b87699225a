"""RRT-DWA: a global RRT on the static map at mission start, DWA on the LiDAR toward its
sub-goals (the paper's RRT-DWA baseline).

At :meth:`RrtDwaPolicy.begin_episode` the planner gets what a mission planner has before
take-off: start, goal, the vehicle's yaw and the *static* cylinders (the dynamic ones are
unknown to it). RRT (goal bias, fixed step) grows a collision-free tree in the plane over
the cylinders inflated by ``inflation_m``, the path is shortened by greedy shortcutting,
and its vertices become sub-goals. Each decision the vehicle position follows from the
goal and the observation's goal vector (the yaw is held all flight), and the dynamic
window approach picks the velocity: candidates within ``accel_m_s2 · window_s`` of the
current velocity, each rolled out at constant velocity for ``horizon_s`` against the LiDAR
points of the near-horizontal layers (static and moving obstacles alike); those passing
closer than ``safety_m`` are dropped and the rest scored by heading to the sub-goal,
clearance and speed. No admissible velocity: stop (the shield then holds it off).

Needs the episode, so it runs in-process only (``uav-eval --transport inprocess``).
"""

from __future__ import annotations

import numpy as np

from companion.core.frames import enu_to_heading, heading_to_enu
from companion.core.spec import ACTION
from policies.baselines.common import (
    altitude_action,
    goal_relative_m,
    obstacle_points_xy,
    velocity_action,
    velocity_m_s,
)


def _segment_clear(a: np.ndarray, b: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> bool:
    """True if segment a→b stays outside every circle (centres (N,2), radii (N,))."""
    if not len(radii):
        return True
    ab = b - a
    L2 = float(ab @ ab)
    t = np.clip(((centres - a) @ ab) / L2, 0.0, 1.0) if L2 > 0.0 else np.zeros(len(radii))
    closest = a + t[:, None] * ab
    return bool(np.all(np.sum((centres - closest) ** 2, axis=1) > radii ** 2))


def rrt_path(start: np.ndarray, goal: np.ndarray, centres: np.ndarray, radii: np.ndarray,
             bound_m: float, rng: np.random.Generator, *, step_m: float = 0.4,
             goal_bias: float = 0.1, max_nodes: int = 4000) -> list[np.ndarray] | None:
    """A shortcut-smoothed RRT path start→goal in the square ``±bound_m``, or None."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if _segment_clear(start, goal, centres, radii):
        return [start, goal]
    nodes = [start]
    parent = [-1]
    arr = np.empty((max_nodes + 1, 2))
    arr[0] = start
    for _ in range(max_nodes):
        target = goal if rng.random() < goal_bias else rng.uniform(-bound_m, bound_m, 2)
        k = int(np.argmin(np.sum((arr[:len(nodes)] - target) ** 2, axis=1)))
        d = target - nodes[k]
        n = float(np.linalg.norm(d))
        if n < 1e-9:
            continue
        new = nodes[k] + d / n * min(step_m, n)
        if not _segment_clear(nodes[k], new, centres, radii):
            continue
        arr[len(nodes)] = new
        nodes.append(new)
        parent.append(k)
        if _segment_clear(new, goal, centres, radii):
            path = [goal]
            i = len(nodes) - 1
            while i >= 0:
                path.append(nodes[i])
                i = parent[i]
            path.reverse()
            return _shortcut(path, centres, radii)
    return None


def _shortcut(path: list[np.ndarray], centres: np.ndarray, radii: np.ndarray) -> list[np.ndarray]:
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not _segment_clear(path[i], path[j], centres, radii):
            j -= 1
        out.append(path[j])
        i = j
    return out


class RrtDwaPolicy:
    name = "rrt-dwa"
    frames = 2  # it reads the current frame; the env stacks two as for the shipped policy

    def __init__(self, inflation_m: float = 0.35, waypoint_radius_m: float = 0.4, accel_m_s2: float = 1.5,
                 window_s: float = 0.2, horizon_s: float = 1.0, samples: int = 9, safety_m: float = 0.2,
                 w_heading: float = 1.0, w_clearance: float = 0.5, w_speed: float = 0.3,
                 altitude_gain_s: float = 1.5, seed: int = 0) -> None:
        self.inflation_m = inflation_m
        self.waypoint_radius_m = waypoint_radius_m
        self.accel_m_s2 = accel_m_s2
        self.window_s = window_s
        self.samples = samples
        self.safety_m = safety_m
        self.weights = (w_heading, w_clearance, w_speed)
        self.altitude_gain_s = altitude_gain_s
        self.seed = seed
        self._t = np.linspace(horizon_s / 10.0, horizon_s, 10)
        self._path: list[np.ndarray] = []
        self._goal_xy = np.zeros(2)
        self._yaw = 0.0
        self._next = 0

    def reset(self) -> None:
        self._path, self._next = [], 0

    def begin_episode(self, episode) -> None:
        """Plan on the episode's static cylinders (ENU); see the module doc."""
        obst = episode.obstacles
        static = ~np.asarray(obst.dynamic, bool)
        centres = np.asarray(obst.centres_m)[static]
        radii = np.asarray(obst.radii_m)[static] + self.inflation_m
        self._goal_xy = np.asarray(episode.goal_enu_m[:2], float)
        self._yaw = float(episode.start_yaw_enu_rad)
        rng = np.random.default_rng([self.seed, int(episode.seed) & 0x7FFFFFFF])
        path = rrt_path(np.asarray(episode.start_enu_m[:2], float), self._goal_xy, centres, radii,
                        bound_m=obst.bound_m + 0.5, rng=rng)
        self._path = path[1:] if path else [self._goal_xy]
        self._next = 0

    @property
    def waypoints_enu(self) -> list[np.ndarray]:
        return list(self._path)

    def subgoal_heading(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The current sub-goal relative to the vehicle, heading frame (2,)."""
        goal = goal_relative_m(obs)
        if not self._path:
            return goal[:2]
        pos = self._goal_xy - heading_to_enu(goal[:2], self._yaw)
        while self._next < len(self._path) - 1 and np.linalg.norm(self._path[self._next] - pos) < self.waypoint_radius_m:
            self._next += 1
        return enu_to_heading(self._path[self._next] - pos, self._yaw)

    def dwa(self, sub: np.ndarray, v: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The best admissible horizontal velocity (heading frame) toward ``sub``."""
        vm = ACTION.v_max_m_s
        dv = self.accel_m_s2 * self.window_s
        g = np.linspace(-dv, dv, self.samples)
        cand = np.stack(np.meshgrid(v[0] + g, v[1] + g), axis=-1).reshape(-1, 2)
        cand = np.vstack([cand, np.zeros((1, 2))])
        speed = np.linalg.norm(cand, axis=1)
        over = speed > vm
        cand[over] *= (vm / speed[over])[:, None]
        speed = np.minimum(speed, vm)
        dist = float(np.linalg.norm(sub))
        taper = min(1.0, dist / 0.6)
        if len(points):
            traj = cand[:, None, :] * self._t[None, :, None]  # (C, T, 2)
            diff = traj[:, :, None, :] - points[None, None, :, :]
            clearance = np.sqrt(np.einsum("ctpk,ctpk->ctp", diff, diff).min(axis=(1, 2)))
        else:
            clearance = np.full(len(cand), np.inf)
        ok = clearance > self.safety_m
        if not ok.any():
            return np.zeros(2)
        u = sub / dist if dist > 1e-9 else np.zeros(2)
        heading = np.where(speed > 1e-9, (cand @ u) / np.maximum(speed, 1e-9), 0.0)
        w_h, w_c, w_s = self.weights
        score = w_h * heading + w_c * np.minimum(clearance, 1.0) - w_s * np.abs(speed / vm - taper)
        score[~ok] = -np.inf
        return cand[int(np.argmax(score))]

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        goal = goal_relative_m(obs)
        sub = self.subgoal_heading(obs)
        # clearance is scored up to 1 m, so points beyond the horizon's reach + 1 m cannot matter
        reach = ACTION.v_max_m_s * float(self._t[-1]) + 1.0
        v = self.dwa(sub, velocity_m_s(obs)[:2], obstacle_points_xy(obs, max_range_m=reach))
        return velocity_action(v, altitude_action(goal, self.altitude_gain_s))
