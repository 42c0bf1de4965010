"""Ray-cast spinning LiDAR: beams at fixed elevations swept over 360 degrees of azimuth.

A return at range ``r`` along the unit ray ``d`` (sensor frame) is the point ``(r + e) d``
with range noise ``e ~ N(0, range_sigma)``; it is dropped with probability ``dropout``, beyond
``max_range``, at grazing incidence, and half of the time on dark (low reflectivity) surfaces.
Intensity ``= refl (0.35 + 0.65 |cos(incidence)|) (1 - 0.25 min(r / 80, 1)) + noise`` in [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .. import exact
from .camera import cast
from .scene import Caster, Scene
from .textures import EGO, shade


@dataclass(frozen=True)
class LidarModel:
    """Beam elevations (degrees, top to bottom), azimuth step, range limits and noise."""

    elevations_deg: tuple[float, ...]
    az_step_deg: float
    min_range: float
    max_range: float
    range_sigma: float = 0.02
    dropout: float = 0.03

    @property
    def n_beams(self) -> int:
        return len(self.elevations_deg)


def hdl64(az_step_deg: float = 0.2) -> LidarModel:
    """Velodyne HDL-64E as in KITTI: 64 beams from +2 to -24.9 deg (upper block of 32 at about
    1/3 deg, lower block of 32 at about 1/2 deg), 0.2 deg azimuth (coarser: fewer points)."""
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.83, -24.9, 32)
    return LidarModel(tuple(np.r_[upper, lower].tolist()), az_step_deg, 2.0, 120.0, 0.02, 0.03)


def hdl32(az_step_deg: float = 1 / 3) -> LidarModel:
    """Velodyne HDL-32E as nuScenes' LIDAR_TOP: 32 beams from +10.67 to -30.67 deg (1.33 deg
    apart), 1/3 deg azimuth at 20 Hz (1080 columns, about 34,560 rays)."""
    return LidarModel(tuple(np.linspace(10.67, -30.67, 32).tolist()), az_step_deg, 0.3, 100.0,
                      0.02, 0.02)


@lru_cache(maxsize=4)
def _beam_rays(model: LidarModel) -> tuple[np.ndarray, np.ndarray]:
    el = np.radians(np.asarray(model.elevations_deg))
    n_az = int(round(360.0 / model.az_step_deg))
    az = np.radians(np.arange(n_az) * 360.0 / n_az)
    E, A = np.meshgrid(el, az, indexing="ij")
    (sE, sA), (cE, cA) = exact.sincos(np.stack([E, A]))
    d = np.stack([cE * cA, cE * sA, sE], axis=-1)
    ring = np.broadcast_to(np.arange(len(el))[:, None], E.shape)
    return d.reshape(-1, 3), ring.reshape(-1)


def scan(scene: Scene, T_map_sensor: np.ndarray, model: LidarModel, rng: np.random.Generator,
         ego: tuple[Caster, int] | None = None) -> dict[str, np.ndarray]:
    """One sweep of the LiDAR at pose ``T_map_sensor``.

    Args:
        ego: optional (caster of the vehicle body in the sensor frame, its object id):
            the sensor then also sees its own vehicle.
    Returns:
        dict with ``points`` (N, 3) float32 in the sensor frame, ``intensity`` (N,) float32 in
        [0, 1], ``ring`` (N,) int (beam index, 0 = top), ``obj`` (N,) int32 object ids,
        ordered by beam then azimuth.
    """
    d_s, ring = _beam_rays(model)
    R, c = T_map_sensor[:3, :3], T_map_sensor[:3, 3]
    d = exact.matmul(d_s, R.T).astype(np.float32)
    o = np.broadcast_to(c.astype(np.float32), d.shape)
    t, prim, n = cast(scene, o, d)
    hit = prim >= 0
    obj = np.zeros(len(d), np.int32)
    obj[hit] = scene.tri_obj[prim[hit]]
    mat = np.zeros(len(d), np.int16)
    mat[hit] = scene.tri_mat[prim[hit]]
    p_shade = o + np.where(hit, t, 0)[:, None] * d
    if ego is not None:
        te, prim_e, n_e = ego[0].cast(np.zeros_like(d_s), d_s)
        on_ego = (prim_e >= 0) & (te < np.where(hit, t, np.inf))
        t = np.where(on_ego, te, t)
        n_e = exact.matmul(n_e, R.T)
        n_e *= -np.sign(np.sum(n_e * d, axis=1, keepdims=True) + 1e-12)
        n = np.where(on_ego[:, None], n_e, n)
        obj[on_ego], mat[on_ego] = ego[1], EGO
        p_shade[on_ego] = d_s[on_ego] * te[on_ego, None]
        hit = hit | on_ego
    _, refl, _ = shade(scene, p_shade[hit], n[hit], obj[hit], mat[hit], night=False)
    cos_inc = np.abs(np.sum(n[hit] * d[hit], axis=1))
    r = t[hit]
    inten = refl * (0.35 + 0.65 * cos_inc) * (1 - 0.25 * np.minimum(r / 80.0, 1.0))
    inten = np.clip(inten + rng.normal(0, 0.015, len(r)), 0, 1)
    u = rng.random((2, len(r)))
    keep = (r >= model.min_range) & (r <= model.max_range) & (cos_inc > 0.03)
    keep &= u[0] >= model.dropout
    keep &= ~((refl < 0.08) & (u[1] < 0.5))
    r_noisy = r + rng.normal(0, model.range_sigma, len(r))
    idx = np.flatnonzero(hit)[keep]
    return {
        "points": (d_s[idx] * r_noisy[keep, None]).astype(np.float32),
        "intensity": inten[keep].astype(np.float32),
        "ring": ring[idx],
        "obj": obj[idx],
    }
