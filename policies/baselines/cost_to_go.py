"""A privileged cost-to-go planner: the teacher for ``uav-pretrain --set expert="cost-to-go"``.

It sees what no flight policy may see — the true positions and velocities of every
cylinder, static and moving — and is meant only to label training data (DAgger's expert,
"learning by cheating"); the student that flies it learns from the LiDAR alone. It can
also be evaluated in-process as a reference (``uav-eval --methods cost-to-go``), an upper
bound of what the observation-only policies are asked to imitate.

Each decision, from scratch (it keeps no plan, so its label is a function of the state):

1. a cost grid over the fenced arena (cells of ``cell_m``): 1 per metre of free space,
   plus ``soft_cost`` × (1 − c/``soft_m``)² where the clearance c to the nearest obstacle
   or fence is under ``soft_m``, and ``blocked_cost`` where c < ``blocked_m``. A moving
   cylinder is swept into a capsule along its velocity over the time the vehicle needs to
   get there (``distance / v_max``, at most ``horizon_s``), so the plan leaves room for
   where it will be, not where it is;
2. Dijkstra (8-connected) from the goal gives the cost to go of every cell — blocked cells
   have a high but finite cost, so a vehicle already inside one is led out by the cheapest
   way, never left without an answer;
3. from the vehicle, the steepest descent of that field is followed for ``lookahead_m``
   and the vehicle heads for where it ends at full speed (tapered in the last
   ``slow_radius_m`` to the goal); the altitude is held by the same proportional law as
   the other baselines.

The vehicle position comes from the goal and the observation's goal vector (the yaw is
held all flight), as in RRT-DWA; the obstacle field is the episode's own (live) one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.core.frames import enu_to_heading, heading_to_enu
from companion.core.geodesic import cost_to_go
from companion.core.spec import ACTION
from policies.baselines.common import altitude_action, goal_relative_m, velocity_action


@njit(cache=True, nogil=True)
def _cost_grid(fence_clearance: np.ndarray, origin: float, cell: float, px: float, py: float,
               centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray, v_max: float,
               horizon: float, soft_m: float, soft_cost: float, blocked_m: float, blocked_cost: float,
               cost: np.ndarray) -> None:  # pragma: no cover - compiled
    """The (n, n) per-cell cost into ``cost``, cell (i, j) centred at (origin + i·cell, origin +
    j·cell); ``fence_clearance`` is each cell's distance to the fence. Each cylinder only touches
    the cells within ``soft_m`` of its swept capsule. (Kernels here write arrays into the
    caller's and return scalars: see the note above :func:`companion.core.lidar._fill`.)"""
    n = fence_clearance.shape[0]
    c = fence_clearance.copy()
    for k in range(centres.shape[0]):
        ax = centres[k, 0]
        ay = centres[k, 1]
        t = min(horizon, math.hypot(ax - px, ay - py) / v_max)
        dx = velocities[k, 0] * t
        dy = velocities[k, 1] * t
        l2 = dx * dx + dy * dy
        reach = radii[k] + soft_m
        i0 = max(0, math.floor((min(ax, ax + dx) - reach - origin) / cell))
        i1 = min(n - 1, math.ceil((max(ax, ax + dx) + reach - origin) / cell))
        j0 = max(0, math.floor((min(ay, ay + dy) - reach - origin) / cell))
        j1 = min(n - 1, math.ceil((max(ay, ay + dy) + reach - origin) / cell))
        for i in range(i0, i1 + 1):
            x = origin + i * cell - ax
            for j in range(j0, j1 + 1):
                y = origin + j * cell - ay
                s = 0.0
                if l2 > 0.0:
                    s = min(1.0, max(0.0, (x * dx + y * dy) / l2))
                d = math.sqrt((x - s * dx) ** 2 + (y - s * dy) ** 2) - radii[k]
                if d < c[i, j]:
                    c[i, j] = d
    for i in range(n):
        for j in range(n):
            w = 1.0
            if c[i, j] < blocked_m:
                w += blocked_cost
            elif c[i, j] < soft_m:
                f = 1.0 - c[i, j] / soft_m
                w += soft_cost * f * f
            cost[i, j] = w


@njit(cache=True, nogil=True)
def _descend(g: np.ndarray, i: int, j: int, steps: int) -> tuple[int, int]:  # pragma: no cover - compiled
    """Follow the steepest descent of ``g`` from cell (i, j) for up to ``steps`` cells."""
    n = g.shape[0]
    for _ in range(steps):
        best = g[i, j]
        bi, bj = i, j
        for a in range(max(0, i - 1), min(n, i + 2)):
            for b in range(max(0, j - 1), min(n, j + 2)):
                if g[a, b] < best:
                    best = g[a, b]
                    bi, bj = a, b
        if bi == i and bj == j:
            break
        i, j = bi, bj
    return i, j


class CostToGoExpert:
    """See the module doc. Needs the episode (``begin_episode``): in-process only."""

    name = "cost-to-go"
    frames = 2  # it reads the current frame; the env stacks two as for the shipped policy

    def __init__(self, cell_m: float = 0.1, soft_m: float = 0.7, soft_cost: float = 6.0,
                 blocked_m: float = 0.22, blocked_cost: float = 60.0, horizon_s: float = 1.5,
                 lookahead_m: float = 0.6, slow_radius_m: float = 0.6, altitude_gain_s: float = 1.5,
                 fence_m: float = 5.0) -> None:
        self.cell_m = cell_m
        self.soft_m = soft_m
        self.soft_cost = soft_cost
        self.blocked_m = blocked_m
        self.blocked_cost = blocked_cost
        self.horizon_s = horizon_s
        self.lookahead_m = lookahead_m
        self.slow_radius_m = slow_radius_m
        self.altitude_gain_s = altitude_gain_s
        self.fence_m = fence_m
        self._n = round(2.0 * fence_m / cell_m) + 1
        axis = -fence_m + cell_m * np.arange(self._n)
        self._fence_clearance = fence_m - np.maximum(np.abs(axis)[:, None], np.abs(axis)[None, :])
        self._episode = None
        self._goal_xy = np.zeros(2)
        self._yaw = 0.0

    def reset(self) -> None:
        self._episode = None

    def begin_episode(self, episode) -> None:
        self._episode = episode
        self._goal_xy = np.asarray(episode.goal_enu_m[:2], dtype=np.float64)
        self._yaw = float(episode.start_yaw_enu_rad)

    def _cell(self, xy: np.ndarray) -> tuple[int, int]:
        k = np.clip(np.rint((xy + self.fence_m) / self.cell_m), 0, self._n - 1).astype(int)
        return int(k[0]), int(k[1])

    def plan_enu(self, pos_xy: np.ndarray) -> np.ndarray:
        """The ENU point (2,) the vehicle at ``pos_xy`` should head for."""
        obst = self._episode.obstacles
        cost = np.empty(self._fence_clearance.shape)
        _cost_grid(self._fence_clearance, -self.fence_m, self.cell_m, float(pos_xy[0]), float(pos_xy[1]),
                   obst.centres_m, obst.velocities_m_s, obst.radii_m, ACTION.v_max_m_s, self.horizon_s,
                   self.soft_m, self.soft_cost, self.blocked_m, self.blocked_cost, cost)
        here = self._cell(pos_xy)
        g = cost_to_go(cost, *self._cell(self._goal_xy), *here)
        i, j = _descend(g, *here, max(1, round(self.lookahead_m / self.cell_m)))
        target = np.array([-self.fence_m + i * self.cell_m, -self.fence_m + j * self.cell_m])
        # close enough that the grid's resolution matters: head for the goal itself
        if float(np.linalg.norm(self._goal_xy - pos_xy)) <= self.lookahead_m:
            target = self._goal_xy
        return target

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self._episode is None:
            raise RuntimeError("cost-to-go needs begin_episode(episode) first (in-process only)")
        goal = goal_relative_m(obs)
        goal_enu = heading_to_enu(goal, self._yaw)[:2]
        pos = self._goal_xy - goal_enu
        d = self.plan_enu(pos) - pos
        n = float(np.linalg.norm(d))
        dist = float(np.linalg.norm(goal_enu))
        speed = ACTION.v_max_m_s * min(1.0, dist / self.slow_radius_m)
        v_enu = d / n * speed if n > 1e-9 else np.zeros(2)
        v_h = enu_to_heading(v_enu, self._yaw)
        return velocity_action(v_h, altitude_action(goal, self.altitude_gain_s))
