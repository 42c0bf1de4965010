"""Procedural street scenes: a Manhattan grid of streets and blocks as one triangle mesh.

World ("map") frame: x east, y north, z up, metres, the road surface at z = 0. Streets run
along x and y; the blocks between them are raised 0.15 m slabs (kerb sides, sidewalk ring,
grass inside) carrying buildings, poles, signs, street lights, trees and fences; cars are
parked along the kerbs. Every triangle carries an object id and a material id
(:mod:`corri2p.synth.textures`); every object has a class id (:data:`CLASSES`), a colour and
twelve float parameters read by its material.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .. import exact
from . import textures as tx

CLASSES = ("none", "road", "sidewalk", "building", "pole", "sign", "tree", "car", "fence", "ego")
CLS = {name: i for i, name in enumerate(CLASSES)}
N_PARAMS = 12
KERB_HEIGHT = 0.15


@dataclass
class City:
    """The street grid: centre lines ``xs`` (streets along y) and ``ys`` (along x), half widths."""

    xs: np.ndarray
    ys: np.ndarray
    hw_x: np.ndarray
    hw_y: np.ndarray


INVALID = np.uint32(0xFFFFFFFF)


class Caster:
    """An open3d (Embree) ray caster whose hit distances and normals are recomputed here.

    Embree picks its SIMD kernel per CPU (SSE, AVX2, AVX-512) and its hit distances and
    normals differ in the last bits between kernels; only the choice of the hit triangle is
    taken from it. The distance to that triangle's plane, ``t = (c - n.o) / (n.d)`` with the
    unit normal ``n`` and offset ``c = n.v0`` computed once per triangle, and the normal come
    from :mod:`corri2p.exact`, the same on every machine (``docs/REPRODUCIBILITY.md``).
    """

    def __init__(self, verts: np.ndarray, tris: np.ndarray):
        verts = np.asarray(verts, np.float32)
        tris = np.asarray(tris, np.int64)
        self.raycaster = o3d.t.geometry.RaycastingScene()
        self.raycaster.add_triangles(o3d.core.Tensor(verts),
                                     o3d.core.Tensor(tris.astype(np.uint32)))
        v = verts.astype(np.float64)
        v0, e1, e2 = v[tris[:, 0]], v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]]
        n = np.stack([e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1],
                      e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2],
                      e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]], axis=1)
        length = exact.norm(n, keepdims=True)
        self.area_ok = length[:, 0] > 0
        self.normals = n / np.where(length > 0, length, 1.0)
        self.offsets = _dot3(self.normals, v0)

    def cast(self, origins: np.ndarray, dirs: np.ndarray):
        """Closest hits of rays (N, 3) origins and unit directions (N, 3).

        Returns ``(t, prim, normals)``: t (N,) float32 distance (inf on a miss), prim (N,)
        int64 triangle index (-1 on a miss), normals (N, 3) float32 unit normals facing the ray.
        """
        rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
        prim_u = self.raycaster.cast_rays(o3d.core.Tensor(rays))["primitive_ids"].numpy()
        prim = np.where(prim_u == INVALID, -1, prim_u.astype(np.int64))
        hit = prim >= 0
        hit[hit] = self.area_ok[prim[hit]]  # a zero-area triangle has no plane: a miss
        prim[~hit] = -1
        o, d = rays[hit, :3].astype(np.float64), rays[hit, 3:].astype(np.float64)
        n = self.normals[prim[hit]]
        nd = _dot3(n, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hit = (self.offsets[prim[hit]] - _dot3(n, o)) / nd
        t = np.full(len(rays), np.inf, np.float32)
        t[hit] = t_hit
        normals = np.zeros((len(rays), 3), np.float32)
        normals[hit] = np.where((nd > 0)[:, None], -n, n)
        return t, prim, normals


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]) + a[:, 2] * b[:, 2]


def cylinder(radius: float, height: float, resolution: int, split: int = 1
             ) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder about z, centred at the origin: ``(verts, tris)``; ``resolution``
    segments around, ``split`` bands along its height."""
    s, c = exact.sincos(np.arange(resolution) * (2 * np.pi / resolution))
    rings = [np.stack([radius * c, radius * s, np.full(resolution, z)], axis=1)
             for z in np.linspace(height / 2, -height / 2, split + 1)]
    verts = np.concatenate([[[0.0, 0.0, height / 2], [0.0, 0.0, -height / 2]], *rings])
    i = np.arange(resolution)
    j = (i + 1) % resolution
    tris = [np.stack([np.zeros_like(i), 2 + i, 2 + j], 1),
            np.stack([np.ones_like(i), 2 + split * resolution + j, 2 + split * resolution + i], 1)]
    for k in range(split):
        a, b = 2 + k * resolution, 2 + (k + 1) * resolution
        tris += [np.stack([a + i, b + i, b + j], 1), np.stack([a + i, b + j, a + j], 1)]
    return verts, np.concatenate(tris)


def uv_sphere(radius: float, resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """A UV sphere at the origin: ``(verts, tris)``, ``resolution`` bands from pole to pole and
    ``2 resolution`` segments around."""
    n_lon = 2 * resolution
    s_lat, c_lat = exact.sincos(np.arange(1, resolution) * (np.pi / resolution))
    s_lon, c_lon = exact.sincos(np.arange(n_lon) * (2 * np.pi / n_lon))
    ring = np.stack([s_lat[:, None] * c_lon[None], s_lat[:, None] * s_lon[None],
                     np.broadcast_to(c_lat[:, None], (resolution - 1, n_lon))], axis=-1)
    verts = radius * np.concatenate([[[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], ring.reshape(-1, 3)])
    i = np.arange(n_lon)
    j = (i + 1) % n_lon
    last = 2 + (resolution - 2) * n_lon
    tris = [np.stack([np.zeros_like(i), 2 + i, 2 + j], 1),
            np.stack([np.ones_like(i), last + j, last + i], 1)]
    for k in range(resolution - 2):
        a, b = 2 + k * n_lon, 2 + (k + 1) * n_lon
        tris += [np.stack([a + i, b + i, b + j], 1), np.stack([a + i, b + j, a + j], 1)]
    return verts, np.concatenate(tris)


@dataclass
class Scene:
    """A renderable scene: the ray caster plus per-triangle and per-object tables."""

    caster: Caster
    tri_obj: np.ndarray  # (T,) int32 object id of each triangle (0 = none)
    tri_mat: np.ndarray  # (T,) int16 material of each triangle
    obj_class: np.ndarray  # (O,) int16 class id (index into CLASSES)
    obj_color: np.ndarray  # (O, 3) float32 base colour
    obj_params: np.ndarray  # (O, N_PARAMS) float32 material parameters
    city: City
    texture_seed: int
    n_triangles: int
    ego_obj: int  # object id of the recording vehicle (no triangles in the scene mesh)

    @property
    def raycaster(self) -> o3d.t.geometry.RaycastingScene:
        return self.caster.raycaster


class MeshBuilder:
    """Collects triangles with their object and material ids; object 0 is reserved (none)."""

    def __init__(self):
        self.verts, self.tris, self.tri_obj, self.tri_mat = [], [], [], []
        self.n_verts = 0
        self.obj_class, self.obj_color, self.obj_params = [0], [np.zeros(3)], [np.zeros(N_PARAMS)]

    def new_object(self, cls: str, color, params=()) -> int:
        par = np.zeros(N_PARAMS)
        par[: len(params)] = params
        self.obj_class.append(CLS[cls])
        self.obj_color.append(np.asarray(color, float))
        self.obj_params.append(par)
        return len(self.obj_class) - 1

    def add(self, verts: np.ndarray, tris: np.ndarray, obj: int, mat) -> None:
        self.verts.append(np.asarray(verts, np.float32))
        self.tris.append(np.asarray(tris, np.int64) + self.n_verts)
        self.n_verts += len(verts)
        self.tri_obj.append(np.full(len(tris), obj, np.int32))
        self.tri_mat.append(np.broadcast_to(np.asarray(mat, np.int16), (len(tris),)))

    def box(self, center, size, yaw: float, obj: int, side_mat: int, top_mat: int | None = None):
        """An oriented box (yaw about z); ``center`` is the box centre, ``size`` (l, w, h)."""
        l, w, h = (0.5 * np.asarray(size, float)).tolist()
        corners = np.array([[sx * l, sy * w, sz * h] for sz in (-1, 1) for sy in (-1, 1)
                            for sx in (-1, 1)])
        R = exact.rotation_z(yaw)
        faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
        tris = np.array([t for a, b, cc, d in faces for t in ((a, b, cc), (a, cc, d))])
        mats = [side_mat] * 12
        top = side_mat if top_mat is None else top_mat
        mats[0:4] = [top] * 4  # bottom and top faces
        self.add(exact.matmul(corners, R.T) + np.asarray(center, float), tris, obj,
                 np.array(mats))

    def build(self, city: City, texture_seed: int, ego_obj: int = 0) -> Scene:
        verts = np.concatenate(self.verts)
        tris = np.concatenate(self.tris)
        return Scene(
            caster=Caster(verts, tris),
            tri_obj=np.concatenate(self.tri_obj),
            tri_mat=np.concatenate(self.tri_mat).astype(np.int16),
            obj_class=np.array(self.obj_class, np.int16),
            obj_color=np.array(self.obj_color, np.float32),
            obj_params=np.array(self.obj_params, np.float32),
            city=city,
            texture_seed=texture_seed,
            n_triangles=len(tris),
            ego_obj=ego_obj,
        )


_FACADE_COLORS = np.array([
    [0.72, 0.62, 0.48], [0.62, 0.32, 0.24], [0.78, 0.76, 0.7], [0.55, 0.56, 0.58],
    [0.82, 0.72, 0.55], [0.45, 0.35, 0.3], [0.7, 0.74, 0.78], [0.86, 0.84, 0.8],
])
_CAR_COLORS = np.array([
    [0.8, 0.8, 0.82], [0.1, 0.1, 0.12], [0.55, 0.05, 0.05], [0.1, 0.2, 0.5],
    [0.5, 0.52, 0.55], [0.9, 0.9, 0.88], [0.15, 0.35, 0.2], [0.7, 0.6, 0.2],
])


@dataclass(frozen=True)
class Layout:
    """How open the city is: street half widths (m), setback range (m), gap probability."""

    half_widths: tuple[float, ...] = (5.5, 6.0, 6.5, 7.0)
    setback: tuple[float, float] = (0.0, 1.5)
    gap_prob: float = 0.35


DENSE = Layout()  # KITTI-like residential streets
OPEN = Layout((6.5, 7.5, 8.5, 9.5, 11.0), (0.0, 14.0), 0.7)  # wider boulevards, sparser frontage


def make_city(rng: np.random.Generator, n_streets: int, layout: Layout = DENSE) -> City:
    """Street centre lines with blocks of 45 to 100 m between them."""
    def axis():
        hw = rng.choice(layout.half_widths, size=n_streets)
        gaps = rng.uniform(45, 100, size=n_streets - 1)
        pos = np.concatenate([[0.0], np.cumsum(gaps + hw[:-1] + hw[1:])])
        return pos, hw
    xs, hw_x = axis()
    ys, hw_y = axis()
    return City(xs=xs, ys=ys, hw_x=hw_x, hw_y=hw_y)


def _edge_frames(x0, y0, x1, y1):
    """The four block edges as (start point, unit direction along, unit inward normal, length)."""
    return [
        (np.array([x0, y0]), np.array([1.0, 0]), np.array([0, 1.0]), x1 - x0),
        (np.array([x1, y1]), np.array([-1.0, 0]), np.array([0, -1.0]), x1 - x0),
        (np.array([x0, y1]), np.array([0, -1.0]), np.array([1.0, 0]), y1 - y0),
        (np.array([x1, y0]), np.array([0, 1.0]), np.array([-1.0, 0]), y1 - y0),
    ]


def _building(b: MeshBuilder, rng, fx0, fy0, fx1, fy1, height):
    style = int(rng.integers(0, 4))
    fh = rng.uniform(3.0, 3.6)
    ww = rng.uniform(0.8, 1.6)
    sp = ww + rng.uniform(0.8, 2.0)
    params = (fx0, fy0, fx1, fy1, height, style, fh, ww, rng.uniform(1.2, 1.8), sp,
              rng.uniform(0.7, 1.0), rng.uniform(0.5, 1.5))
    color = _FACADE_COLORS[rng.integers(len(_FACADE_COLORS))] * rng.uniform(0.85, 1.1)
    if style == 3:
        color = np.array([0.5, 0.55, 0.6]) * rng.uniform(0.8, 1.1)
    obj = b.new_object("building", np.clip(color, 0, 1), params)
    b.box([(fx0 + fx1) / 2, (fy0 + fy1) / 2, height / 2 + KERB_HEIGHT / 2],
          [fx1 - fx0, fy1 - fy0, height + KERB_HEIGHT], 0.0, obj, tx.FACADE, tx.ROOF)


def _tree(b: MeshBuilder, rng, x, y):
    obj = b.new_object("tree", [0.25, 0.42, 0.15])
    h = rng.uniform(2.0, 3.5)
    v, tris = cylinder(rng.uniform(0.12, 0.22), h, resolution=8, split=1)
    b.add(v + [x, y, KERB_HEIGHT + h / 2], tris, obj, tx.TRUNK)
    r = rng.uniform(1.5, 2.8)
    v, crown = uv_sphere(1.0, resolution=8)
    bump = 1.0 + 0.25 * (tx.value_noise3(v * 1.7 + rng.uniform(0, 100, 3), 77) - 0.5) * 2
    v = v * bump[:, None] * np.array([r, r, r * rng.uniform(0.8, 1.2)])
    v += [x, y, KERB_HEIGHT + h + 0.7 * r]
    b.add(v, crown, obj, tx.FOLIAGE)


def _pole(b: MeshBuilder, rng, p, inward, along):
    kind = rng.choice(["light", "sign", "sign", "light", "bollard"])
    if kind == "bollard":
        obj = b.new_object("pole", [0.35, 0.35, 0.38])
        b.box([p[0], p[1], KERB_HEIGHT + 0.45], [0.18, 0.18, 0.9], 0.0, obj, tx.POLE)
        return
    h = rng.uniform(6.0, 8.0) if kind == "light" else rng.uniform(2.4, 3.0)
    obj = b.new_object("pole", [0.5, 0.52, 0.55])
    v, tris = cylinder(0.09, h, resolution=8, split=4)
    b.add(v + [p[0], p[1], KERB_HEIGHT + h / 2], tris, obj, tx.POLE)
    if kind == "light":
        arm = 1.6
        c = np.r_[p - inward * arm / 2, KERB_HEIGHT + h - 0.1]
        yaw = float(exact.atan2(inward[1], inward[0]))
        b.box(c, [arm, 0.12, 0.12], yaw, obj, tx.POLE)
        b.box(np.r_[p - inward * arm, KERB_HEIGHT + h - 0.25], [0.7, 0.35, 0.2], yaw, obj, tx.LAMP)
        return
    shape = int(rng.integers(0, 2))
    c = np.r_[p - 0.06 * along, KERB_HEIGHT + h - 0.25]
    sign = b.new_object("sign", [0.8, 0.8, 0.8], (c[0], c[1], c[2], shape))
    yaw = float(exact.atan2(along[1], along[0]))
    b.box(c, [0.03, 0.62, 0.62], yaw, sign, tx.SIGN)


def _fence(b: MeshBuilder, rng, start, along, length):
    obj = b.new_object("fence", [[0.45, 0.3, 0.18], [0.2, 0.32, 0.2], [0.5, 0.5, 0.52]][
        rng.integers(3)])
    h = rng.uniform(1.1, 1.8)
    yaw = float(exact.atan2(along[1], along[0]))
    n_posts = max(int(length / 2.0), 1) + 1
    for i in range(n_posts):
        q = start + along * (length * i / (n_posts - 1))
        b.box(np.r_[q, KERB_HEIGHT + h / 2], [0.1, 0.1, h], yaw, obj, tx.FENCE)
    mid = start + along * length / 2
    for z in (0.3, h - 0.15):
        b.box(np.r_[mid, KERB_HEIGHT + z], [length, 0.05, 0.08], yaw, obj, tx.FENCE)
    n_slats = int(length / 0.3)
    for i in range(1, n_slats):
        q = start + along * (0.3 * i)
        b.box(np.r_[q, KERB_HEIGHT + h / 2], [0.09, 0.02, h - 0.2], yaw, obj, tx.FENCE)


def _block(b: MeshBuilder, rng, x0, y0, x1, y1, layout: Layout):
    sw = rng.uniform(2.5, 4.5)
    blk = b.new_object("sidewalk", [0.6, 0.6, 0.6], (x0, y0, x1, y1, sw, rng.uniform(-1, 1)))
    b.box([(x0 + x1) / 2, (y0 + y1) / 2, KERB_HEIGHT / 2], [x1 - x0, y1 - y0, KERB_HEIGHT],
          0.0, blk, tx.KERB, tx.BLOCK_TOP)
    for start, along, inward, length in _edge_frames(x0, y0, x1, y1):
        depth_max = 0.5 * (abs(inward[0]) * (x1 - x0) + abs(inward[1]) * (y1 - y0)) - sw - 1.0
        s = rng.uniform(0, 6) + (sw + 2.0)
        while s < length - sw - 4.0:
            width = min(rng.uniform(8, 26), length - sw - 2.0 - s)
            if width < 4:
                break
            depth = min(rng.uniform(8, 18), depth_max)
            set_back = sw + rng.uniform(*layout.setback)
            a = start + along * s + inward * set_back
            c = start + along * (s + width) + inward * (set_back + depth)
            if depth > 3:
                _building(b, rng, min(a[0], c[0]), min(a[1], c[1]), max(a[0], c[0]),
                          max(a[1], c[1]), rng.uniform(6, 30))
            s += width
            gap = 0.0
            if rng.random() < layout.gap_prob:
                gap = rng.uniform(3, 6 + 20 * layout.gap_prob)
            if gap > 0 and s + gap < length - sw:
                g0 = start + along * s + inward * (sw + 0.2)
                if rng.random() < 0.6:
                    _fence(b, rng, g0, along, gap)
                else:
                    q = g0 + along * gap / 2 + inward * 2.0
                    _tree(b, rng, q[0], q[1])
            s += gap
        # street furniture on the sidewalk
        s = rng.uniform(3, 10)
        while s < length - 3:
            q = start + along * s + inward * 0.5
            _pole(b, rng, q, inward, along)
            s += rng.uniform(14, 28)
        if rng.random() < 0.6:
            s = rng.uniform(4, 10)
            while s < length - 4:
                q = start + along * s + inward * rng.uniform(1.2, sw - 0.8)
                _tree(b, rng, q[0], q[1])
                s += rng.uniform(8, 16)


def _car(b: MeshBuilder, rng, x, y, yaw):
    color = _CAR_COLORS[rng.integers(len(_CAR_COLORS))]
    l, w = rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.95)
    hb, hc = rng.uniform(0.65, 0.85), rng.uniform(0.45, 0.6)
    obj = b.new_object("car", color, (x, y, 0.0, yaw, l, w, 0.3 + hb + hc))
    s, c = (float(v) for v in exact.sincos(yaw))
    fwd, left = np.array([c, s]), np.array([-s, c])
    b.box([x, y, 0.3 + hb / 2], [l, w, hb], yaw, obj, tx.CAR_BODY)
    # the wheel's axis along the car's left: x by 90 degrees, then the car's yaw about z
    R_wheel = exact.matmul(exact.rotation_z(yaw), exact.rotation_zyx(0.0, 0.0, np.pi / 2))
    cab = np.array([x, y]) - fwd * rng.uniform(0.0, 0.4)
    b.box(np.r_[cab, 0.3 + hb + hc / 2], [l * 0.55, w * 0.88, hc], yaw, obj, tx.CAR_GLASS)
    for sx in (-1, 1):
        for sy in (-1, 1):
            v, tris = cylinder(0.32, 0.22, resolution=10, split=4)
            q = np.array([x, y]) + fwd * sx * (l / 2 - 0.75) + left * sy * (w / 2 - 0.08)
            b.add(exact.matmul(v, R_wheel.T) + [q[0], q[1], 0.32], tris, obj, tx.TIRE)
    b.obj_params[obj][7] = 0.3 + hb + hc  # roof height


def _parked_cars(b: MeshBuilder, rng, city: City):
    for axis, (centres, hws, cross, cross_hw) in enumerate(
            [(city.xs, city.hw_x, city.ys, city.hw_y), (city.ys, city.hw_y, city.xs, city.hw_x)]):
        for c, hw in zip(centres, hws):
            for side in (-1, 1):
                off = c + side * (hw - 1.1)
                for k in range(len(cross) - 1):
                    s = cross[k] + cross_hw[k] + 6.0
                    end = cross[k + 1] - cross_hw[k + 1] - 6.0
                    while s < end - 5:
                        if rng.random() < 0.5:
                            yaw = (np.pi / 2 if axis == 0 else 0.0) + rng.normal(0, 0.03)
                            yaw += np.pi if rng.random() < 0.5 else 0.0
                            xy = (off, s + 2.5) if axis == 0 else (s + 2.5, off)
                            _car(b, rng, xy[0], xy[1], yaw)
                        s += rng.uniform(5.5, 8.0)


def build_scene(seed: int, n_streets: int = 5, layout: Layout = DENSE) -> Scene:
    """Generate the scene of ``seed``: an ``n_streets x n_streets`` grid plus border blocks.

    Returns a :class:`Scene` ready for ray casting. Deterministic in ``seed``.
    """
    rng = np.random.default_rng(seed)
    city = make_city(rng, n_streets, layout)
    b = MeshBuilder()
    ego = b.new_object("ego", [0.9, 0.9, 0.9])
    ext = 60.0
    lo = np.array([city.xs[0] - ext, city.ys[0] - ext])
    hi = np.array([city.xs[-1] + ext, city.ys[-1] + ext])
    road = b.new_object("road", [0.3, 0.3, 0.3])
    big = 400.0
    gv = np.array([[lo[0] - big, lo[1] - big, 0], [hi[0] + big, lo[1] - big, 0],
                   [hi[0] + big, hi[1] + big, 0], [lo[0] - big, hi[1] + big, 0]])
    b.add(gv, np.array([[0, 1, 2], [0, 2, 3]]), road, tx.ROAD)
    xe = np.concatenate([[lo[0]], city.xs, [hi[0]]])
    hxe = np.concatenate([[0.0], city.hw_x, [0.0]])
    ye = np.concatenate([[lo[1]], city.ys, [hi[1]]])
    hye = np.concatenate([[0.0], city.hw_y, [0.0]])
    for i in range(len(xe) - 1):
        for j in range(len(ye) - 1):
            _block(b, rng, xe[i] + hxe[i], ye[j] + hye[j], xe[i + 1] - hxe[i + 1],
                   ye[j + 1] - hye[j + 1], layout)
    _parked_cars(b, rng, city)
    return b.build(city, texture_seed=int(rng.integers(1 << 30)), ego_obj=ego)
