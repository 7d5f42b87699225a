"""The 5-layer 360° LiDAR: an exact analytic caster, a numpy reference, and a PyBullet
rayTestBatch path kept as a cross-check.

The scanner is gravity-aligned and yawed with the vehicle, so ranges are in the heading
frame (ray 0 forward, counter-clockwise). The scene is vertical cylinders standing on
the ground, the four inner faces of the fence (|x| = |y| = fence_m, fence_height_m tall)
and the ground plane z = 0.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from companion.core.lidar import ray_directions
from companion.core.spec import LIDAR, LidarGeometry
from simulator.world.obstacles import ObstacleField


@njit(cache=True)
def _cast(ox, oy, oz, cos_az, sin_az, cos_p, sin_p, yaw, centres, radii, height, fence, fence_h,
          rmin, rmax, out):  # pragma: no cover - jitted
    """Fill ``out`` (layers*rays,) with ranges. Azimuths are heading-frame, evenly spaced."""
    n_layers = cos_p.shape[0]
    n_rays = cos_az.shape[0]
    step = 2.0 * math.pi / n_rays
    cy = math.cos(yaw)
    sy = math.sin(yaw)
    # ground and fence, per ray
    for k in range(n_rays):
        ux = cy * cos_az[k] - sy * sin_az[k]
        uy = sy * cos_az[k] + cy * sin_az[k]
        # horizontal distance to the fence along this azimuth
        th = 1e30
        if ux > 0.0:
            th = min(th, (fence - ox) / ux)
        elif ux < 0.0:
            th = min(th, (-fence - ox) / ux)
        if uy > 0.0:
            th = min(th, (fence - oy) / uy)
        elif uy < 0.0:
            th = min(th, (-fence - oy) / uy)
        for l in range(n_layers):
            best = rmax
            t = th / cos_p[l]
            if t < best and 0.0 <= oz + t * sin_p[l] <= fence_h:
                best = t
            if sin_p[l] < 0.0:
                t = -oz / sin_p[l]
                if t < best:
                    best = t
            out[l * n_rays + k] = best
    # cylinders: only the azimuth window each one subtends
    for i in range(centres.shape[0]):
        dx = centres[i, 0] - ox
        dy = centres[i, 1] - oy
        r = radii[i]
        rho2 = dx * dx + dy * dy
        rho = math.sqrt(rho2)
        if rho - r > rmax:
            continue
        if rho <= r:
            for j in range(out.shape[0]):
                out[j] = 0.0
            break
        bearing = math.atan2(dy, dx) - yaw
        half = math.asin(r / rho)
        k0 = int(math.ceil((bearing - half) / step))  # noqa: RUF046 - numba ceil is float
        k1 = int(math.floor((bearing + half) / step))  # noqa: RUF046
        c = rho2 - r * r
        for kk in range(k0, k1 + 1):
            k = kk % n_rays
            ux = cy * cos_az[k] - sy * sin_az[k]
            uy = sy * cos_az[k] + cy * sin_az[k]
            b = ux * dx + uy * dy
            disc = b * b - c
            if b <= 0.0 or disc < 0.0:
                continue
            th = b - math.sqrt(disc)
            for l in range(n_layers):
                t = th / cos_p[l]
                j = l * n_rays + k
                if t < out[j]:
                    z = oz + t * sin_p[l]
                    if 0.0 <= z <= height:
                        out[j] = t
    for j in range(out.shape[0]):
        if out[j] < rmin:
            out[j] = rmin


class AnalyticLidar:
    """Exact ray–primitive caster, compiled with numba.

    Each cylinder is tested only against the rays inside the azimuth window it subtends
    (±asin(r/ρ) about its bearing), since every layer shares the same azimuths.
    """

    def __init__(self, geometry: LidarGeometry = LIDAR, fence_m: float = 5.0,
                 fence_height_m: float = 4.0) -> None:
        self.geometry = geometry
        self.fence_m = fence_m
        self.fence_height_m = fence_height_m
        az = geometry.ray_azimuths_rad()
        pitch = geometry.layer_pitches_rad()
        self._cos_az, self._sin_az = np.cos(az), np.sin(az)
        self._cos_p, self._sin_p = np.cos(pitch), np.sin(pitch)
        self._out = np.empty(geometry.n_layers * geometry.rays_per_layer)

    def scan(self, origin_enu_m: np.ndarray, yaw_enu_rad: float, obstacles: ObstacleField) -> np.ndarray:
        """Ranges (layers, rays) in metres, heading frame, clipped to [min, max] range."""
        g = self.geometry
        _cast(float(origin_enu_m[0]), float(origin_enu_m[1]), float(origin_enu_m[2]),
              self._cos_az, self._sin_az, self._cos_p, self._sin_p, float(yaw_enu_rad),
              obstacles.centres_m, obstacles.radii_m, obstacles.height_m, self.fence_m,
              self.fence_height_m, g.min_range_m, g.max_range_m, self._out)
        return self._out.reshape(g.n_layers, g.rays_per_layer).copy()


def world_ray_directions(yaw_enu_rad: float, geometry: LidarGeometry = LIDAR) -> np.ndarray:
    """Ray unit vectors in ENU for a vehicle at ``yaw_enu_rad``, shape (layers*rays, 3)."""
    h = ray_directions(geometry).reshape(-1, 3)
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    return np.stack([c * h[:, 0] - s * h[:, 1], s * h[:, 0] + c * h[:, 1], h[:, 2]], axis=-1)


def numpy_scan(origin_enu_m: np.ndarray, yaw_enu_rad: float, obstacles: ObstacleField,
               geometry: LidarGeometry = LIDAR, fence_m: float = 5.0,
               fence_height_m: float = 4.0) -> np.ndarray:
    """Vectorised numpy reference of :class:`AnalyticLidar` (same geometry, ~0.4 ms)."""
    o = np.asarray(origin_enu_m, dtype=np.float64)
    d = world_ray_directions(yaw_enu_rad, geometry)
    best = np.full(d.shape[0], geometry.max_range_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        best = np.minimum(best, t)
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                t = (sign * fence_m - o[axis]) / d[:, axis]
                z = o[2] + t * d[:, 2]
                ok = (t > 0) & (np.sign(d[:, axis]) == sign) & (z >= 0) & (z <= fence_height_m)
                best = np.where(ok, np.minimum(best, t), best)
        if len(obstacles):
            p = o[None, :2] - obstacles.centres_m  # (M, 2)
            a = d[:, 0] ** 2 + d[:, 1] ** 2  # (N,)
            b = p @ d[:, :2].T  # (M, N)
            c = (p ** 2).sum(1) - obstacles.radii_m ** 2  # (M,)
            disc = b ** 2 - a[None, :] * c[:, None]
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a[None, :]
            z = o[2] + t * d[None, :, 2]
            hit = (disc >= 0) & (b < 0) & (z >= 0) & (z <= obstacles.height_m)
            t = np.where(c[:, None] <= 0, 0.0, np.where(hit, t, np.inf))
            best = np.minimum(best, t.min(axis=0))
    best = np.clip(best, geometry.min_range_m, geometry.max_range_m)
    return best.reshape(geometry.n_layers, geometry.rays_per_layer)


def pybullet_scan(client_id: int, origin_enu_m: np.ndarray, yaw_enu_rad: float,
                  geometry: LidarGeometry = LIDAR) -> np.ndarray:
    """The same scan with PyBullet's rayTestBatch on the mirrored bodies (~13 ms).

    Used only as a cross-check: PyBullet's cylinder test misreports some grazing rays.
    """
    from simulator.world.pybullet_quiet import p

    o = np.asarray(origin_enu_m, dtype=np.float64)
    d = world_ray_directions(yaw_enu_rad, geometry)
    starts = np.broadcast_to(o, d.shape)
    ends = o + d * geometry.max_range_m
    results = p.rayTestBatch(starts.tolist(), ends.tolist(), physicsClientId=client_id)
    frac = np.array([r[2] if r[0] >= 0 else 1.0 for r in results])
    ranges = np.clip(frac * geometry.max_range_m, geometry.min_range_m, geometry.max_range_m)
    return ranges.reshape(geometry.n_layers, geometry.rays_per_layer)
