"""Geodesic distance to the goal around the static cylinders: the detour term of the progress reward.

The paper's progress reward pays k_p per metre the straight-line distance to the goal falls. In a
cluster whose gaps the shield will not let the vehicle through at speed, that pays for pressing
into the gap and charges for the detour around it (docs/training.md, "Where the plateau sits: one
layout"). :class:`DetourField` measures, once per episode, how much longer than the straight line
the way to the goal is around the episode's **static** cylinders, and the env adds it to the
distance the progress term differences (``UAVNav-v0 detour_progress``): a potential, so a whole
flight's progress still sums to k_p × (start distance + start detour − end distance − end detour)
and the episode's best path is unchanged; only where the reward arrives moves. It is training-only
and privileged (the true layout): the policy never sees it, as it never sees the reward.

The way is found on a grid of ``cell_m`` over the fenced arena. A cell costs 1 per metre, or
``1 + blocked_cost`` per metre where it is closer than ``clearance_m`` to a static cylinder or the
fence (finite, so the field has an answer inside such a cell too, and rises steeply but
continuously into it). Dijkstra over 16 neighbours (the knight's moves too) from the goal's cell
gives the cost to go g(x); on a grid without obstacles the same search gives the lattice distance
o(x) (:func:`lattice_distance`), so the **detour** g(x) − o(x) is exactly 0 wherever a shortest grid
path is unobstructed, and what is left of the grid's anisotropy (the 16-neighbour metric is up to
2.7 % longer than the Euclidean, 8 neighbours' up to 8.2 %) largely cancels out of it. Between
cell centres the detour is interpolated bilinearly. Moving cylinders are left out: where they
will be is the obstacle term's and the shield's business.

The Dijkstra kernel is shared with the privileged cost-to-go planner
(:mod:`policies.baselines.cost_to_go`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.core.spec import REWARD, RewardParams


@njit(cache=True, nogil=True)
def _cost_to_go(cost: np.ndarray, gi: int, gj: int, si: int, sj: int, neighbours: int,
                g: np.ndarray) -> None:  # pragma: no cover - compiled
    """Dijkstra from cell (gi, gj) over 8 neighbours (or 16, with the knight's moves: ``neighbours``)
    into ``g`` (n, n); an edge costs its length (cells) × the mean of its two cells' costs. It stops
    once cell (si, sj) is settled: every cell with a lower cost to go — all that a descent from
    (si, sj) can visit — is final by then."""
    n = cost.shape[0]
    g[:, :] = np.inf
    done = np.zeros((n, n), dtype=np.bool_)
    # binary heap of (key, flat index)
    cap = neighbours * n * n + 1
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    size = 0
    g[gi, gj] = 0.0
    hk[0] = 0.0
    hv[0] = gi * n + gj
    size = 1
    di = (-1, -1, -1, 0, 0, 1, 1, 1, -2, -2, -1, -1, 1, 1, 2, 2)
    dj = (-1, 0, 1, -1, 1, -1, 0, 1, -1, 1, -2, 2, -2, 2, -1, 1)
    while size > 0:
        key = hk[0]
        idx = hv[0]
        size -= 1
        if size > 0:  # sift the last element down from the root
            lk = hk[size]
            lv = hv[size]
            p = 0
            while True:
                c = 2 * p + 1
                if c >= size:
                    break
                if c + 1 < size and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] >= lk:
                    break
                hk[p] = hk[c]
                hv[p] = hv[c]
                p = c
            hk[p] = lk
            hv[p] = lv
        i = idx // n
        j = idx % n
        if done[i, j] or key > g[i, j]:
            continue
        done[i, j] = True
        if i == si and j == sj:
            break
        for e in range(neighbours):
            a = i + di[e]
            b = j + dj[e]
            if a < 0 or b < 0 or a >= n or b >= n or done[a, b]:
                continue
            length = 1.0
            if e >= 8:
                length = 2.23606797749979
            elif di[e] != 0 and dj[e] != 0:
                length = 1.4142135623730951
            nk = key + length * 0.5 * (cost[i, j] + cost[a, b])
            if nk < g[a, b]:
                g[a, b] = nk
                c = size  # sift up
                size += 1
                while c > 0:
                    p = (c - 1) // 2
                    if hk[p] <= nk:
                        break
                    hk[c] = hk[p]
                    hv[c] = hv[p]
                    c = p
                hk[c] = nk
                hv[c] = a * n + b


def cost_to_go(cost: np.ndarray, gi: int, gj: int, si: int, sj: int, neighbours: int = 8) -> np.ndarray:
    """:func:`_cost_to_go` into a new (n, n) array: the cost to go from every settled cell to
    (gi, gj), inf elsewhere; (si, sj) = (-1, -1) settles them all."""
    if neighbours not in (8, 16):
        raise ValueError(f"cost_to_go.neighbours: 8 or 16, got {neighbours!r}")
    g = np.empty(cost.shape)
    _cost_to_go(np.ascontiguousarray(cost, dtype=np.float64), gi, gj, si, sj, neighbours, g)
    return g


def lattice_distance(n: int, gi: int, gj: int) -> np.ndarray:
    """(n, n): the 16-neighbour search's cost to go to cell (gi, gj) on a grid without obstacles,
    in cells. The shortest walk of steps (1, 0), (1, 1) and (2, 1) to an offset (u, v), u ≥ v ≥ 0,
    takes the two steps whose directions bracket it: v knight's steps and u − 2v straight ones
    where v ≤ u / 2, else u − v knight's steps and 2v − u diagonal ones."""
    di = np.abs(np.arange(n) - gi)[:, None].astype(np.float64)
    dj = np.abs(np.arange(n) - gj)[None, :].astype(np.float64)
    u = np.maximum(di, dj)
    v = np.minimum(di, dj)
    return np.where(2.0 * v <= u, v * math.sqrt(5.0) + (u - 2.0 * v),
                    (u - v) * math.sqrt(5.0) + (2.0 * v - u) * math.sqrt(2.0))


class DetourField:
    """How much longer than the straight line the way from a point to one goal is, around one
    set of static cylinders (module doc). Built once per episode; :meth:`detour_m` is cheap."""

    def __init__(self, centres_m: np.ndarray, radii_m: np.ndarray, goal_xy_m: np.ndarray, *,
                 fence_half_m: float, clearance_m: float, blocked_cost: float, cell_m: float) -> None:
        for name, value in (("fence_half_m", fence_half_m), ("clearance_m", clearance_m),
                            ("blocked_cost", blocked_cost), ("cell_m", cell_m)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"detour.{name}: must be finite and > 0, got {value!r}")
        goal = np.asarray(goal_xy_m, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"detour.goal_xy_m: must be finite, got {goal!r}")
        self.cell_m = cell_m
        self.origin_m = -fence_half_m
        n = round(2.0 * fence_half_m / cell_m) + 1
        self.n = n
        axis = self.origin_m + cell_m * np.arange(n)
        clearance = fence_half_m - np.maximum(np.abs(axis)[:, None], np.abs(axis)[None, :])
        centres = np.asarray(centres_m, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(radii_m, dtype=np.float64).reshape(-1)
        for (cx, cy), r in zip(centres, radii, strict=True):
            surface = np.hypot(axis[:, None] - cx, axis[None, :] - cy) - r
            np.minimum(clearance, surface, out=clearance)
        cost = np.where(clearance < clearance_m, 1.0 + blocked_cost, 1.0)
        gi, gj = (int(k) for k in np.clip(np.rint((goal - self.origin_m) / cell_m), 0, n - 1))
        g = cost_to_go(cost, gi, gj, -1, -1, neighbours=16)
        #: (n, n) detour of each cell centre, metres (>= 0 up to rounding)
        self.grid_m = np.maximum(g - lattice_distance(n, gi, gj), 0.0) * cell_m

    @classmethod
    def around_static(cls, centres_m: np.ndarray, radii_m: np.ndarray, dynamic: np.ndarray, goal_xy_m: np.ndarray,
                      fence_half_m: float, p: RewardParams = REWARD) -> DetourField:
        """The field of one episode: around those of its cylinders that are not ``dynamic``, with
        the reward's detour parameters (``RewardParams.detour_*``) — what the env's
        ``detour_progress`` differences and ``uav-plot trajectories --detour`` draws."""
        static = ~np.asarray(dynamic, dtype=bool)
        return cls(np.asarray(centres_m)[static], np.asarray(radii_m)[static], goal_xy_m, fence_half_m=fence_half_m,
                   clearance_m=p.detour_clearance_m, blocked_cost=p.detour_blocked_cost, cell_m=p.detour_cell_m)

    def detour_m(self, xy_m: np.ndarray) -> float:
        """The detour at ENU ``xy_m`` (bilinear between cell centres; clamped to the grid)."""
        u = (float(xy_m[0]) - self.origin_m) / self.cell_m
        v = (float(xy_m[1]) - self.origin_m) / self.cell_m
        last = self.n - 1
        u = min(max(u, 0.0), float(last))
        v = min(max(v, 0.0), float(last))
        i = min(int(u), last - 1)
        j = min(int(v), last - 1)
        fu = u - i
        fv = v - j
        g = self.grid_m
        return float((1.0 - fu) * ((1.0 - fv) * g[i, j] + fv * g[i, j + 1])
                     + fu * ((1.0 - fv) * g[i + 1, j] + fv * g[i + 1, j + 1]))
