"""Ray-cast pinhole colour camera: albedo with Lambertian sun light, cast shadows, a hemisphere
ambient term, a sky; at night a dark sky, the vehicle's headlights and lit windows and lamps.

Pixel ``(u, v)`` is the centre of column u, row v: the ray of pixel (u, v) is
``K^-1 (u, v, 1)`` in the camera frame (x right, y down, z forward), so a point rendered at
pixel (u, v) projects back to (u, v) under ``K`` (see ``docs/CONVENTIONS.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d

from .. import exact
from .scene import Scene
from .textures import shade, value_noise2


@dataclass(frozen=True)
class Lighting:
    """Illumination of a scene: ``sun_dir`` points towards the sun (map frame)."""

    night: bool
    sun_dir: tuple[float, float, float]
    sun: float = 0.75
    ambient: float = 0.42
    noise_sigma: float = 0.012
    shadows: bool = True


def random_lighting(rng: np.random.Generator, night: bool = False) -> Lighting:
    """A sun at 25 to 65 degrees elevation and a random azimuth (unused at night)."""
    el, az = np.radians(rng.uniform(25, 65)), rng.uniform(0, 2 * np.pi)
    (s_el, s_az), (c_el, c_az) = exact.sincos(np.array([el, az]))
    sun = (float(c_el * c_az), float(c_el * s_az), float(s_el))
    if night:
        return Lighting(night=True, sun_dir=sun, sun=0.0, ambient=0.035, noise_sigma=0.01)
    return Lighting(night=False, sun_dir=sun, sun=float(rng.uniform(0.65, 0.85)),
                    ambient=float(rng.uniform(0.36, 0.46)))


def cast(scene: Scene, origins: np.ndarray, dirs: np.ndarray):
    """Closest hits of rays, map frame: :meth:`Scene.caster.cast <.scene.Caster.cast>`."""
    return scene.caster.cast(origins, dirs)


@lru_cache(maxsize=8)
def _pixel_rays(K_key: tuple, width: int, height: int) -> np.ndarray:
    (fx, skew, cx), (_, fy, cy) = np.array(K_key).reshape(3, 3)[:2]
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    y = (v.ravel() - cy) / fy  # K^-1 (u, v, 1) of an upper-triangular K, exactly rounded
    d = np.stack([(u.ravel() - cx - skew * y) / fx, y, np.ones(u.size)], axis=1)
    return d / exact.norm(d, keepdims=True)


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unit ray directions (H*W, 3), row-major, of the pixel centres in the camera frame."""
    return _pixel_rays(tuple(np.asarray(K, float).ravel().tolist()), width, height)


def _sky(d: np.ndarray, light: Lighting, seed: int) -> np.ndarray:
    e = np.clip(d[:, 2], -1, 1)
    if light.night:
        g = np.clip(e * 3, 0, 1)[:, None]
        return (1 - g) * np.array([0.035, 0.035, 0.05]) + g * np.array([0.01, 0.012, 0.03])
    g = np.clip(e * 2.5, 0, 1)[:, None]
    sky = (1 - g) * np.array([0.78, 0.84, 0.9]) + g * np.array([0.36, 0.55, 0.85])
    z = np.maximum(e, 0.03)
    cloud = value_noise2(d[:, 0] / z * 1.5, d[:, 1] / z * 1.5, seed + 9)
    cloud = np.clip((cloud - 0.55) * 3, 0, 1)[:, None] * (e > 0)[:, None]
    return sky * (1 - 0.7 * cloud) + 0.95 * 0.7 * cloud


def render(scene: Scene, K: np.ndarray, width: int, height: int, T_map_cam: np.ndarray,
           light: Lighting, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Render a (height, width) view of the camera at ``T_map_cam`` with intrinsics ``K``.

    Returns ``(rgb, obj_ids)``: rgb (H, W, 3) uint8, obj_ids (H, W) int32 (0 = sky).
    """
    d_cam = pixel_rays(K, width, height)
    R, c = T_map_cam[:3, :3], T_map_cam[:3, 3]
    d = exact.matmul(d_cam, R.T).astype(np.float32)
    o = np.broadcast_to(c.astype(np.float32), d.shape)
    t, prim, n = cast(scene, o, d)
    hit = prim >= 0
    out = np.empty((len(d), 3), np.float32)
    out[~hit] = _sky(d[~hit], light, scene.texture_seed)
    ph = o[hit] + t[hit, None] * d[hit]
    nh, obj, mat = n[hit], scene.tri_obj[prim[hit]], scene.tri_mat[prim[hit]]
    albedo, _, emis = shade(scene, ph, nh, obj, mat, light.night)
    l = np.asarray(light.sun_dir, np.float32)
    hemi = light.ambient * (0.75 + 0.25 * nh[:, 2])
    if light.night:
        fwd = R[:, 2].astype(np.float32)
        beam = np.clip((exact.matmul(d[hit], fwd[:, None])[:, 0] - 0.88) / 0.1, 0, 1)
        lambert = np.clip(-np.sum(nh * d[hit], axis=1), 0, 1)
        head = 2.5 * beam * lambert / (1 + (t[hit] / 9.0) ** 2)
        col = albedo * (hemi + head)[:, None] + emis
    else:
        direct = np.clip(exact.matmul(nh, l[:, None])[:, 0], 0, None)
        if light.shadows:
            lit = direct > 0
            origin = ph[lit] + 0.02 * nh[lit]
            rays = np.concatenate([origin, np.broadcast_to(l, origin.shape)], axis=1)
            occ = scene.raycaster.test_occlusions(o3d.core.Tensor(rays.astype(np.float32)))
            direct[np.flatnonzero(lit)[occ.numpy().astype(bool)]] = 0
        col = albedo * (hemi + light.sun * direct)[:, None]
        haze = (1 - exact.exp(-t[hit] / 500.0).astype(np.float32))[:, None]
        col = col * (1 - haze) + haze * np.array([0.78, 0.84, 0.9], np.float32)
    out[hit] = col
    out += np.float32(light.noise_sigma) * rng.standard_normal(out.shape, dtype=np.float32)
    rgb = np.clip(out * 255 + 0.5, 0, 255).astype(np.uint8).reshape(height, width, 3)
    ids = np.zeros(len(d), np.int32)
    ids[hit] = obj
    return rgb, ids.reshape(height, width)
