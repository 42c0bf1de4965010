"""A tiny synthetic image / point-cloud world for tests and the ``cpu`` profile.

Each pair is a textured room (ground plane and four walls) around the camera: the image is
ray-cast through ``K``, the 360-degree cloud samples the same surfaces, with intensity equal to
the texture's brightness, so image and points share appearance. Points are stored in a randomly
transformed frame (the protocol's ground-plane perturbation) and written as a pair file.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

from ..geometry import random_ground_plane_transform, se3_inverse, transform_points

__all__ = ["synthetic_pair", "write_synthetic_pairs"]

CAMERA_HEIGHT = 1.6  # ground plane at y = +1.6 (camera y points down)
WALL_HEIGHT = 4.0


def _surfaces(rng: np.random.Generator) -> list[dict]:
    a, b, c, d = rng.uniform(6.0, 14.0, size=4)
    hues = rng.permutation(5) / 5.0 + rng.uniform(0, 0.05)
    freq = rng.uniform(0.25, 0.8, size=(5, 2))
    y0, y1 = CAMERA_HEIGHT - WALL_HEIGHT, CAMERA_HEIGHT
    # each: axis fixed, value, normal (inward), extent of the other two axes
    return [
        {"axis": 1, "value": y1, "normal": (0, -1, 0), "u": (0, -a, b), "v": (2, -d, c)},
        {"axis": 0, "value": -a, "normal": (1, 0, 0), "u": (2, -d, c), "v": (1, y0, y1)},
        {"axis": 0, "value": b, "normal": (-1, 0, 0), "u": (2, -d, c), "v": (1, y0, y1)},
        {"axis": 2, "value": c, "normal": (0, 0, -1), "u": (0, -a, b), "v": (1, y0, y1)},
        {"axis": 2, "value": -d, "normal": (0, 0, 1), "u": (0, -a, b), "v": (1, y0, y1)},
    ], hues, freq


def _texture(uv: np.ndarray, hue: float, freq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RGB (M, 3) in [0, 1] and brightness (M,) of a surface at surface coordinates (M, 2)."""
    val = 0.55 + 0.4 * np.sin(2 * np.pi * freq[0] * uv[:, 0]) * np.cos(2 * np.pi * freq[1]
                                                                        * uv[:, 1])
    rgb = np.array([colorsys.hsv_to_rgb(hue % 1.0, 0.7, v) for v in val])
    return rgb, val


def synthetic_pair(rng: np.random.Generator, image_hw: tuple[int, int], num_points: int,
                   fov_deg: float = 71.0, pair_id: str = "synthetic/0") -> dict:
    """One pair of the pair-file contract (numpy arrays): image uint8 (H, W, 3), K, points,
    intensity, normals in frame pc, T_cam_pc."""
    H, W = image_hw
    f = (W / 2) / np.tan(np.radians(fov_deg) / 2)
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    surfaces, hues, freq = _surfaces(rng)

    # image by ray casting
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack(((u - K[0, 2]) / f, (v - K[1, 2]) / f, np.ones_like(u, float)), -1)
    rays = rays.reshape(-1, 3)
    best_t = np.full(len(rays), np.inf)
    best_s = np.full(len(rays), -1)
    for i, s in enumerate(surfaces):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = s["value"] / rays[:, s["axis"]]
        hit = rays * t[:, None]
        ok = (t > 0) & np.isfinite(t)
        for ax, lo, hi in (s["u"], s["v"]):
            ok &= (hit[:, ax] >= lo - 1e-6) & (hit[:, ax] <= hi + 1e-6)
        better = ok & (t < best_t)
        best_t[better], best_s[better] = t[better], i
    rgb = np.tile(np.array([0.6, 0.75, 0.95]), (len(rays), 1))  # sky
    for i, s in enumerate(surfaces):
        m = best_s == i
        if m.any():
            hit = rays[m] * best_t[m, None]
            rgb[m] = _texture(hit[:, [s["u"][0], s["v"][0]]], hues[i], freq[i])[0]
    image = (rgb.reshape(H, W, 3) * 255).round().astype(np.uint8)

    # 360-degree cloud on the same surfaces, area-weighted
    areas = np.array([(s["u"][2] - s["u"][1]) * (s["v"][2] - s["v"][1]) for s in surfaces])
    counts = rng.multinomial(num_points, areas / areas.sum())
    pts, nrm, inten = [], [], []
    for i, (s, n) in enumerate(zip(surfaces, counts, strict=True)):
        p = np.zeros((n, 3))
        p[:, s["axis"]] = s["value"]
        p[:, s["u"][0]] = rng.uniform(s["u"][1], s["u"][2], n)
        p[:, s["v"][0]] = rng.uniform(s["v"][1], s["v"][2], n)
        pts.append(p)
        nrm.append(np.tile(np.asarray(s["normal"], float), (n, 1)))
        inten.append(_texture(p[:, [s["u"][0], s["v"][0]]], hues[i], freq[i])[1])
    points_cam = np.concatenate(pts)
    normals_cam = np.concatenate(nrm)
    intensity = np.concatenate(inten)
    perm = rng.permutation(num_points)
    T_pc_cam = random_ground_plane_transform(rng)
    return {
        "pair_id": pair_id,
        "image": image,
        "K": K,
        "points": transform_points(T_pc_cam, points_cam[perm]).astype(np.float32),
        "intensity": intensity[perm].astype(np.float32),
        "normals": (normals_cam[perm] @ T_pc_cam[:3, :3].T).astype(np.float32),
        "T_cam_pc": se3_inverse(T_pc_cam),
        "source": "synthetic",
    }


def write_synthetic_pairs(path: str | Path, num_pairs: int, image_hw: tuple[int, int],
                          num_points: int, seed: int = 0, split: str = "train",
                          crop_hw: tuple[int, int] | None = None) -> Path:
    """Write ``num_pairs`` synthetic pairs to a pair file (``corri2p.data.pairs`` format)."""
    from ..data.pairs import write_pairs

    rng = np.random.default_rng(seed)
    pairs = (synthetic_pair(rng, image_hw, num_points, pair_id=f"synthetic/{split}/{i:04d}")
             for i in range(num_pairs))
    attrs = {"dataset": "synthetic", "split": split, "preset": f"synthetic-s{seed}",
             "seed": seed}
    if crop_hw is not None:
        attrs["crop_hw"] = list(crop_hw)
    return write_pairs(path, pairs, attrs)
