"""A drive through the street grid: a random walk over intersections, corners rounded by arcs,
in the right-hand lane, with a speed that slows down for turns.

:class:`Trajectory` gives the vehicle pose ``T_map_base`` at any time: the base frame sits on
the road under the vehicle's reference point, x forward, y left, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d

from .. import exact
from .scene import City

LANE_OFFSET = 1.75


def _walk(rng: np.random.Generator, city: City, length: float) -> np.ndarray:
    """Centre-line polyline (K, 2) through intersections, at least ``length`` metres long."""
    nx, ny = len(city.xs), len(city.ys)
    node = np.array([rng.integers(nx), rng.integers(ny)])
    dirs = [np.array(d) for d in ((1, 0), (0, 1), (-1, 0), (0, -1))]

    def ok(n, d):
        m = n + d
        return 0 <= m[0] < nx and 0 <= m[1] < ny

    d = dirs[rng.integers(4)]
    while not ok(node, d):
        d = dirs[rng.integers(4)]
    xy = lambda n: np.array([city.xs[n[0]], city.ys[n[1]]])  # noqa: E731
    first = xy(node + d)
    start = xy(node) + (first - xy(node)) * rng.uniform(0.1, 0.5)
    pts, total = [start, first], float(exact.norm(first - start))
    node = node + d
    while total < length:
        left, right = np.array([-d[1], d[0]]), np.array([d[1], -d[0]])
        options = [o for o in (d, d, left, right) if ok(node, o)]
        if rng.random() < 0.3:
            turns = [o for o in options if not np.array_equal(o, d)]
            options = turns or options
        d = options[rng.integers(len(options))]
        node = node + d
        nxt = xy(node)
        total += float(exact.norm(nxt - pts[-1]))
        pts.append(nxt)
    return np.array(pts)


def _densify(poly: np.ndarray, radius: float, step: float = 0.05) -> np.ndarray:
    """Sample the polyline every ``step`` metres with its 90-degree corners filleted."""
    out = [poly[0][None]]
    cur = poly[0]
    for i in range(1, len(poly)):
        a, b = poly[i - 1], poly[i]
        d_in = (b - a) / exact.norm(b - a)
        corner = i < len(poly) - 1 and abs(np.cross(d_in, poly[i + 1] - b)) > 1e-6
        end = b - d_in * radius if corner else b
        n = max(int(exact.norm(end - cur) / step), 1)
        out.append(cur + (end - cur) * (np.arange(1, n + 1) / n)[:, None])
        cur = end
        if corner:
            d_out = (poly[i + 1] - b) / exact.norm(poly[i + 1] - b)
            centre = end + d_out * radius
            phi = np.linspace(0, np.pi / 2, max(int(np.pi / 2 * radius / step), 2))[1:]
            r0 = end - centre
            s_phi, c_phi = exact.sincos(phi)
            out.append(centre + c_phi[:, None] * r0 + s_phi[:, None] * d_in * radius)
            cur = out[-1][-1]
    return np.concatenate(out)


@dataclass
class Trajectory:
    """Vehicle path sampled by arc length, with the time at which each sample is passed."""

    xy: np.ndarray  # (S, 2) lane path
    yaw: np.ndarray  # (S,) heading, unwrapped
    s: np.ndarray  # (S,) arc length
    t: np.ndarray  # (S,) time of passage, seconds
    phase: np.ndarray  # (4,) phases of the small pitch and roll oscillations

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def pose(self, time: float) -> np.ndarray:
        """``T_map_base`` (4, 4) at ``time`` seconds: yaw from the path, small pitch and roll."""
        s = np.interp(time, self.t, self.s)
        x, y = np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])
        yaw = np.interp(s, self.s, self.yaw)
        a, b, c, d = self.phase
        w = exact.sin(2 * np.pi * s / np.array([23.0, 7.0, 31.0, 5.0]) + np.array([a, b, c, d]))
        pitch = 0.004 * w[0] + 0.002 * w[1]
        roll = 0.003 * w[2] + 0.0015 * w[3]
        T = np.eye(4)
        T[:3, :3] = exact.rotation_zyx(float(yaw), float(pitch), float(roll))
        T[:3, 3] = [x, y, 0.0]
        return T


def make_trajectory(rng: np.random.Generator, city: City, duration: float, v_max: float,
                    a_lat: float = 3.0) -> Trajectory:
    """A drive of at least ``duration`` seconds at up to ``v_max`` m/s, slowing to
    ``sqrt(a_lat / curvature)`` in turns (speed changes spread over about 8 m)."""
    poly = _walk(rng, city, duration * v_max + 40.0)
    centre = _densify(poly, radius=8.0)
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    lane = centre + LANE_OFFSET * np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    seg = np.linalg.norm(np.diff(lane, axis=0), axis=1)
    keep = np.r_[True, seg > 1e-6]
    lane = lane[keep]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(lane, axis=0), axis=1))]
    d = np.gradient(lane, s, axis=0)
    yaw = np.unwrap(exact.atan2(d[:, 1], d[:, 0]))
    kappa = np.abs(np.gradient(yaw, s))
    v = np.minimum(v_max, np.sqrt(a_lat / np.maximum(kappa, 1e-6)))
    win = max(int(8.0 / np.mean(np.diff(s))), 1)
    v = uniform_filter1d(minimum_filter1d(v, 2 * win + 1, mode="nearest"), 2 * win + 1,
                         mode="nearest")
    v = np.maximum(v, 1.5)
    t = np.r_[0.0, np.cumsum(np.diff(s) / (0.5 * (v[1:] + v[:-1])))]
    return Trajectory(xy=lane, yaw=yaw, s=s, t=t, phase=rng.uniform(0, 2 * np.pi, 4))
