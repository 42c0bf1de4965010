"""Procedural materials: albedo, LiDAR reflectivity and night-time emission of a surface hit.

Every texture is a pure function of the world hit point, the surface normal and the object's
parameters, so the camera and the LiDAR see the same pattern (a lane marking is bright in the
image *and* in the intensity channel). All functions are vectorised over N hits.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

# Materials (per triangle).
ROAD, BLOCK_TOP, KERB, FACADE, ROOF, POLE, SIGN, LAMP = range(8)
TRUNK, FOLIAGE, CAR_BODY, CAR_GLASS, TIRE, FENCE, EGO = range(8, 15)

_MASK32 = 0xFFFFFFFF


@lru_cache(maxsize=1024)
def _table(seed: int) -> np.ndarray:
    return np.random.default_rng(seed & _MASK32).random(1 << 16, dtype=np.float32)


def hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray | int, seed: int) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) of integer lattice points (a table of
    256 x 256 values per seed, so the pattern repeats every 256 lattice units)."""
    ix = np.asarray(ix).astype(np.int32, copy=False)
    iy = np.asarray(iy).astype(np.int32, copy=False)
    a = (ix + 97 * iz) & 255 if np.ndim(iz) or iz else ix & 255
    b = (iy + 31 * iz + (ix >> 8) * 17) & 255
    return np.take(_table(seed), (a << 8) | b)


def value_noise2(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1] on a unit lattice (bilinear with smoothstep)."""
    ix, iy = np.floor(x), np.floor(y)
    fx, fy = x - ix, y - iy
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ix, iy = ix.astype(np.int32), iy.astype(np.int32)
    a, b = hash01(ix, iy, 0, seed), hash01(ix + 1, iy, 0, seed)
    c, d = hash01(ix, iy + 1, 0, seed), hash01(ix + 1, iy + 1, 0, seed)
    return ((a + (b - a) * fx) * (1 - fy) + (c + (d - c) * fx) * fy).astype(np.float32)


def value_noise3(p: np.ndarray, seed: int) -> np.ndarray:
    """Smooth 3-D value noise in [0, 1] of points (N, 3) on a unit lattice."""
    i = np.floor(p)
    f = p - i
    f = f * f * (3 - 2 * f)
    i = i.astype(np.int32)
    out = np.zeros(len(p), np.float32)
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1 - f[:, 2]
                out += wx * wy * wz * hash01(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, seed)
    return out


def fbm2(x: np.ndarray, y: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Fractal sum of :func:`value_noise2` octaves (frequency x2, amplitude /2), in [0, 1]."""
    total, amp, norm = np.zeros(np.shape(x), np.float32), 1.0, 0.0
    for o in range(octaves):
        total += amp * value_noise2(x * 2**o, y * 2**o, seed + 101 * o)
        norm += amp
        amp *= 0.5
    return total / norm


def _street_frame(city, x: np.ndarray, y: np.ndarray):
    """Street coordinates of ground points: lateral offset, along-street coordinate, half width,
    distance to the nearest crossing street's edge, stop-line side, masks (segment, crossing)."""
    j = np.clip(np.searchsorted(city.xs, x), 1, len(city.xs) - 1)
    j = np.where(np.abs(x - city.xs[j - 1]) < np.abs(x - city.xs[j]), j - 1, j)
    k = np.clip(np.searchsorted(city.ys, y), 1, len(city.ys) - 1)
    k = np.where(np.abs(y - city.ys[k - 1]) < np.abs(y - city.ys[k]), k - 1, k)
    dxv, dyh = x - city.xs[j], y - city.ys[k]
    hwv, hwh = city.hw_x[j], city.hw_y[k]
    in_v, in_h = np.abs(dxv) < hwv, np.abs(dyh) < hwh
    seg_v = in_v & ~in_h
    lat = np.where(seg_v, dxv, dyh)
    along = np.where(seg_v, y, x)
    hw = np.where(seg_v, hwv, hwh)
    d_cross = np.where(seg_v, np.abs(dyh) - hwh, np.abs(dxv) - hwv)
    stop_side = np.where(seg_v, dxv * dyh < 0, dyh * dxv > 0)
    return lat, along, hw, d_cross, stop_side, seg_v | (in_h & ~in_v), in_v & in_h


def _road(city, p: np.ndarray, seed: int):
    x, y = p[:, 0], p[:, 1]
    g = 0.2 + 0.08 * fbm2(x * 1.5, y * 1.5, seed + 1) + 0.05 * value_noise2(x * 6, y * 6, seed + 2)
    g = g - 0.05 * (value_noise2(x / 7, y / 7, seed + 3) > 0.72)
    lat, along, hw, d_cross, stop_side, seg, _ = _street_frame(city, x, y)
    alat = np.abs(lat)
    far = d_cross > 5.0
    mark = far & (alat < 0.075) & (np.mod(along, 9.0) < 3.0)
    mark |= far & (np.abs(alat - (hw - 2.1)) < 0.06)
    mark |= (d_cross > 0.8) & (d_cross < 4.0) & (np.mod(lat, 0.9) < 0.45) & (alat < hw - 0.3)
    mark |= (d_cross > 4.4) & (d_cross < 4.8) & stop_side & (alat > 0.1) & (alat < hw - 2.1)
    mark &= seg
    g = np.where(mark, 0.82 + 0.05 * value_noise2(x * 4, y * 4, seed + 4), g)
    albedo = np.stack([g, g, g * 1.02], axis=1)
    refl = np.where(mark, 0.62, 0.12 + 0.1 * g)
    return albedo, refl


def _block_top(params, p: np.ndarray, seed: int):
    x, y = p[:, 0], p[:, 1]
    x0, y0, x1, y1, sw, tint = (params[:, i] for i in range(6))
    d_edge = np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y])
    tile = 0.6
    tx, ty = np.floor(x / tile), np.floor(y / tile)
    joint = (np.mod(x, tile) < 0.04) | (np.mod(y, tile) < 0.04)
    g = 0.5 + 0.08 * tint + 0.07 * hash01(tx, ty, 7, seed) + 0.04 * value_noise2(x * 5, y * 5, seed)
    g = np.where(joint, g - 0.18, g)
    side = np.stack([g, g * 0.98, g * 0.94], axis=1)
    n = fbm2(x * 0.8, y * 0.8, seed + 5)
    grass = np.stack([0.18 + 0.12 * n, 0.32 + 0.2 * n, 0.1 + 0.06 * n], axis=1)
    is_side = (d_edge < sw)[:, None]
    return np.where(is_side, side, grass), np.where(is_side[:, 0], 0.32, 0.22)


def _facade(params, color, p: np.ndarray, n: np.ndarray, seed: int, night: bool):
    """Walls with floors of windows: ``params`` = (x0, y0, x1, y1, height, style, floor_h,
    win_w, win_h, spacing, sill, margin) of the object's axis-aligned box."""
    x0, y0, x1, y1, height, style, fh, ww, wh, sp, sill, margin = (params[:, i] for i in range(12))
    along_y = np.abs(n[:, 0]) > np.abs(n[:, 1])
    s = np.where(along_y, p[:, 1] - y0, p[:, 0] - x0)
    length = np.where(along_y, y1 - y0, x1 - x0)
    h = p[:, 2]
    floor = np.floor(h / fh)
    v = h - floor * fh
    usable = length - 2 * margin
    ncols = np.maximum(np.floor(usable / sp), 1)
    start = margin + 0.5 * (usable - ncols * sp)
    col = np.floor((s - start) / sp)
    u = s - start - col * sp - 0.5 * (sp - ww)
    in_cols = (col >= 0) & (col < ncols) & (h < height - 0.8)
    upper = floor >= 1
    win = in_cols & upper & (u > 0) & (u < ww) & (v > sill) & (v < sill + wh)
    frame = in_cols & upper & (u > -0.08) & (u < ww + 0.08) & (v > sill - 0.08)
    frame &= v < sill + wh + 0.1
    shop = (floor == 0) & (h > 0.6) & (h < fh - 0.5) & (np.mod(s - start, 4.0) < 3.0) & (s > 0.8)
    shop &= s < length - 0.8
    # wall textures by style: 0 plaster, 1 brick-like courses, 2 concrete panels, 3 glass tower
    base = color * (0.85 + 0.15 * fbm2(s * 0.7, h * 0.7, seed + 11))[:, None]
    course = (np.mod(h, 0.3) < 0.03) | (np.mod(s + 0.3 * np.mod(np.floor(h / 0.3), 2), 0.6) < 0.03)
    panel = (np.mod(h, fh / 2) < 0.05) | (np.mod(s, 1.5) < 0.05)
    band = v < 0.18
    dark = np.where(style == 1, course, np.where(style == 2, panel, band))
    wall = np.where(dark[:, None], base * 0.7, base)
    tower = style == 3
    win = np.where(tower, upper & (h < height - 0.3) & (np.mod(s, 1.6) > 0.1) & (v > 0.4), win)
    frame = np.where(tower, upper & (h < height - 0.3), frame)
    wid = hash01(np.floor(s / sp), floor, 3, seed)
    glass = np.stack([0.1 + 0.12 * wid, 0.13 + 0.12 * wid, 0.18 + 0.14 * wid], axis=1)
    albedo = np.where(frame[:, None], np.float32(0.75) * np.ones_like(wall), wall)
    albedo = np.where((win | shop)[:, None], glass, albedo)
    refl = np.where(win | shop, 0.06, np.where(frame, 0.5, 0.3 + 0.25 * color.mean(1)))
    emis = np.zeros_like(albedo)
    if night:
        lit = (win | shop) & (hash01(np.floor(s / sp), floor, 9, seed + 1) > 0.55)
        emis[lit] = (0.85, 0.7, 0.4)
    return albedo, refl, emis


def _sign(params, p: np.ndarray, seed: int):
    c = params[:, 0:3]
    r = np.linalg.norm(p - c, axis=1)
    shape = params[:, 3]
    inner = np.where(shape == 0, r < 0.24, r < 0.3)
    ring = r < 0.3
    white = np.array([0.9, 0.9, 0.88], np.float32)
    red = np.array([0.75, 0.08, 0.07], np.float32)
    blue = np.array([0.1, 0.2, 0.7], np.float32)
    face = np.where((shape == 0)[:, None], np.where(inner[:, None], white, red), blue)
    bar = (shape == 1) & (np.abs(p[:, 2] - c[:, 2]) < 0.06)
    face = np.where(bar[:, None], white, face)
    back = np.full_like(face, 0.5)
    albedo = np.where(ring[:, None], face, back)
    return albedo, np.where(ring, 0.95, 0.4)


_FIXED = {TRUNK: (0.36, 0.26, 0.17), LAMP: (0.85, 0.85, 0.8), TIRE: (0.05, 0.05, 0.05),
          ROOF: (0.3, 0.3, 0.32), KERB: (0.7, 0.7, 0.68), EGO: (0.9, 0.9, 0.9)}


def shade(scene, p: np.ndarray, n: np.ndarray, obj: np.ndarray, mat: np.ndarray, night: bool):
    """Albedo (N, 3) in [0, 1], LiDAR reflectivity (N,) in [0, 1] and emission (N, 3).

    Args:
        scene: a :class:`corri2p.synth.scene.Scene` (object parameters, street grid).
        p: (N, 3) world hit points; n: (N, 3) unit normals facing the viewer;
        obj: (N,) object ids; mat: (N,) material ids.
    """
    N = len(p)
    albedo = np.zeros((N, 3), np.float32)
    refl = np.zeros(N, np.float32)
    emis = np.zeros((N, 3), np.float32)
    seed = scene.texture_seed
    order = np.argsort(mat, kind="stable")
    bounds = np.searchsorted(mat[order], np.arange(EGO + 2))
    groups = {m: order[bounds[m]:bounds[m + 1]] for m in range(EGO + 1)
              if bounds[m + 1] > bounds[m]}

    def put(i, a, r, e=None):
        albedo[i], refl[i] = a, r
        if e is not None:
            emis[i] = e

    if ROAD in groups:
        i = groups[ROAD]
        put(i, *_road(scene.city, p[i], seed))
    if BLOCK_TOP in groups:
        i = groups[BLOCK_TOP]
        put(i, *_block_top(scene.obj_params[obj[i]], p[i], seed))
    if FACADE in groups:
        i = groups[FACADE]
        o = obj[i]
        put(i, *_facade(scene.obj_params[o], scene.obj_color[o], p[i], n[i], seed, night))
    if SIGN in groups:
        i = groups[SIGN]
        put(i, *_sign(scene.obj_params[obj[i]], p[i], seed))
    simple = {  # material: (noise scale in 1/m, noise amount, reflectivity)
        KERB: (3.0, 0.15, 0.35), ROOF: (1.0, 0.2, 0.2), POLE: (2.0, 0.1, 0.5),
        LAMP: (1.0, 0.05, 0.5), TRUNK: (4.0, 0.4, 0.3), FOLIAGE: (2.2, 0.7, 0.35),
        CAR_BODY: (1.0, 0.08, 0.5), CAR_GLASS: (2.0, 0.2, 0.05), TIRE: (3.0, 0.2, 0.05),
        FENCE: (2.0, 0.3, 0.3), EGO: (1.0, 0.05, 0.3),
    }
    for material, (freq, amount, r) in simple.items():
        if material not in groups:
            continue
        m = groups[material]
        q = p[m] * freq
        if material in _FIXED:
            base = np.asarray(_FIXED[material], np.float32)
        else:
            base = scene.obj_color[obj[m]]
        noise = value_noise3(q, seed + material) * 0.6 + value_noise3(q * 2.7, seed + 50) * 0.4
        a = base * (1 - amount + 2 * amount * noise)[:, None]
        if material == CAR_BODY:
            a = np.where((p[m, 2] < 0.45)[:, None], np.float32(0.08), a)
        if material == CAR_GLASS:
            dark = (0.06 + 0.1 * noise)[:, None] * np.array([1.0, 1.1, 1.3], np.float32)
            a = np.where((n[m, 2] > 0.7)[:, None], a, dark)
        put(m, a, r * (0.8 + 0.4 * noise))
        if night and material == LAMP:
            emis[m] = (1.0, 0.9, 0.7)
    return np.clip(albedo, 0, 1), np.clip(refl, 0, 1), emis
