"""Corruptions of one prepared test pair, each at three severities (docs/ROBUSTNESS.md).

A corruption is a pure function of a pair (the fields of docs/FORMAT.md), its severity and a
generator seeded per pair (``rng_for(seed, pair_id, "corrupt/<name>")``, the same draws at
every severity, so that a more severe set is the same corruption, stronger); severity 0
returns the pair unchanged. Every corruption changes only the fields it names
(:attr:`Corruption.changes`) and keeps the shapes and dtypes of the file:

- **pose** (``points``, ``normals``, ``T_cam_pc``): the cloud is mapped back into the camera
  frame by its ``T_cam_pc`` and perturbed again by a new random transform ``G``
  (``X_pc = G X_cam``, ``T_cam_pc = inv(G)``): ``translation`` with the paper's yaw and
  ``tx, tz ~ U(-m, m)`` for m = 2, 5, 20 m (the clean set is 10 m); ``six_dof`` adds pitch
  (about camera x) and roll (about camera z) ``~ U(-a, a)`` for a = 5, 10, 20 deg to the
  paper's yaw and 10 m, ``R = R_y(yaw) R_x(pitch) R_z(roll)``.
- **lidar**: ``point_drop`` keeps a random 50 / 25 / 10 % of the distinct points;
  ``beam_drop`` keeps every 2nd / 4th / 8th ring; ``sector_block`` removes the points of an
  azimuth sector 30 / 60 / 90 deg wide about the camera centre, centred at a random azimuth
  within the camera's horizontal field of view (so that it always hides part of the overlap);
  ``range_noise`` moves each distinct point along its ray from the camera centre by
  ``N(0, s r / 10 m)``, s = 0.05, 0.1, 0.2 m. The points kept are the stored rows
  themselves (bit-identical coordinates, intensity and normals), tiled to the file's point
  count as the prep tiles a small scan (:func:`corri2p.data.cloud.sample_fixed`).
  Rings: the file has none, so a point's ring is its elevation band about the camera centre,
  ``floor((top - elevation) / spacing)`` at the sensor's beam spacing (KITTI's HDL-64E
  0.43 deg from +2 deg; nuScenes' HDL-32E 1.33 deg from +10.67 deg).
- **image** (``image`` only; the calibration ``K`` is kept): ``gaussian_noise`` (sigma 0.08 /
  0.18 / 0.38 of full scale, ImageNet-C's severities 1, 3, 5), ``motion_blur`` (a line kernel
  of 5 / 9 / 15 px at a random angle), ``low_light`` (``b x^g + N(0, 0.02)`` for (b, g) = (0.5,
  1.5), (0.3, 2), (0.15, 2.5)), ``fog`` (ImageNet-C's ``(x + c F) max(x) / (max(x) + c)``
  with a fractal noise map F and c = 1.5, 2.5, 3), ``jpeg`` (OpenCV's encoder at quality 20,
  10, 5).
- **extrinsic** (``points``, ``normals``): ``calib_rotation``: the camera-LiDAR calibration
  that built the cloud is wrong by a rotation of 1 / 2 / 5 deg about a random axis through the
  camera centre, while the ground truth ``T_cam_pc`` stays the true one: the cloud is
  ``inv(T_cam_pc) R_err T_cam_pc X_pc``. (The sensor's own position would be the exact centre;
  the file does not record it, and KITTI's is 0.3 m from the camera: under 1 cm of difference
  per degree.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import exact
from ..data.cloud import sample_fixed
from ..data.pairs import distinct_points
from ..geometry import (
    random_ground_plane_transform,
    rng_for,
    rotation_about_y,
    se3_from_Rt,
    se3_inverse,
    transform_points,
)

__all__ = ["Corruption", "CORRUPTIONS", "FAMILIES", "corrupt", "corruption", "SEVERITIES",
           "select_corruptions", "describe_corruptions"]

SEVERITIES = (1, 2, 3)
FAMILIES = ("pose", "lidar", "image", "extrinsic")
# (top elevation deg, beam spacing deg) of the sensor, by the prepared file's data kind
_RINGS = {"kitti": (2.0, (2.0 + 24.9) / 63), "nuscenes": (10.67, (10.67 + 30.67) / 31)}


@dataclass(frozen=True)
class Corruption:
    """One corruption: its family, its parameter at severities 1, 2, 3 (``levels``; ``unit``
    formats one as text), the pair fields it changes, and ``apply(pair, level, rng, kind)``."""

    name: str
    family: str
    levels: tuple[Any, Any, Any]
    unit: str
    changes: tuple[str, ...]
    apply: Callable[[dict[str, Any], Any, np.random.Generator, str], dict[str, Any]]
    what: str

    def level_text(self, severity: int) -> str:
        """The level of ``severity`` as text: ``unit`` formatted with the level (its items
        for a tuple), e.g. ``1 in 4 rings``."""
        if severity == 0:
            return "clean"
        v = self.levels[severity - 1]
        return self.unit.format(*(v if isinstance(v, tuple) else (v,)))


# --- pose ---------------------------------------------------------------------------------------

def _camera_frame(pair: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The cloud and its normals in the camera frame (float64)."""
    T = np.asarray(pair["T_cam_pc"], np.float64)
    X = transform_points(T, np.asarray(pair["points"], np.float64))
    n = exact.matmul(np.asarray(pair["normals"], np.float64), T[:3, :3].T)
    return X, n


def _reposed(pair: dict[str, Any], G: np.ndarray) -> dict[str, Any]:
    """The pair perturbed by ``G`` (``X_pc = G X_cam``) instead of its own transform."""
    X, n = _camera_frame(pair)
    return {**pair, "points": transform_points(G, X).astype(np.float32),
            "normals": exact.matmul(n, G[:3, :3].T).astype(np.float32),
            "T_cam_pc": se3_inverse(G)}


def _translation(pair: dict[str, Any], m: float, rng: np.random.Generator, kind: str
                 ) -> dict[str, Any]:
    return _reposed(pair, random_ground_plane_transform(rng, float(m)))


def _rotation_x(a: float) -> np.ndarray:
    s, c = (float(v) for v in exact.sincos(a))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _six_dof(pair: dict[str, Any], deg: float, rng: np.random.Generator, kind: str
             ) -> dict[str, Any]:
    yaw = rng.uniform(-2 * np.pi, 2 * np.pi)
    tx, tz = rng.uniform(-10.0, 10.0), rng.uniform(-10.0, 10.0)
    a = np.radians(float(deg))
    pitch, roll = rng.uniform(-a, a), rng.uniform(-a, a)
    R = exact.compose(rotation_about_y(yaw), _rotation_x(pitch),
                      exact.rotation_z(roll))
    return _reposed(pair, se3_from_Rt(R, [tx, 0.0, tz]))


# --- lidar --------------------------------------------------------------------------------------

def _keep(pair: dict[str, Any], keep: np.ndarray, rng: np.random.Generator) -> dict[str, Any]:
    """The pair with only the stored rows ``keep`` (sorted indices; at least one), tiled to
    the file's point count."""
    n = len(pair["points"])
    keep = np.asarray(keep, np.int64)
    if keep.size == 0:  # never an empty cloud: the point nearest the camera centre stays
        X, _ = _camera_frame(pair)
        keep = np.array([int(np.argmin(exact.norm(X)))])
    idx = keep[sample_fixed(len(keep), n, rng)]
    return {**pair, **{k: np.asarray(pair[k])[idx] for k in ("points", "intensity", "normals")}}


def _point_drop(pair: dict[str, Any], frac_kept: float, rng: np.random.Generator, kind: str
                ) -> dict[str, Any]:
    pool = distinct_points(np.asarray(pair["points"]))
    k = max(1, int(round(len(pool) * float(frac_kept))))
    return _keep(pair, np.sort(pool[rng.permutation(len(pool))[:k]]), rng)


def _elevation_deg(X: np.ndarray) -> np.ndarray:
    """Elevation above the camera's horizontal plane (camera y points down), degrees."""
    horiz = exact.norm(X[:, [0, 2]])
    return np.degrees(exact.atan2(-X[:, 1], horiz))


def rings(X_cam: np.ndarray, kind: str) -> np.ndarray:
    """The ring of each camera-frame point: its elevation band (module doc)."""
    top, spacing = _RINGS.get(kind, _RINGS["kitti"])
    return np.floor((top - _elevation_deg(X_cam)) / spacing).astype(np.int64)


def _beam_drop(pair: dict[str, Any], every: int, rng: np.random.Generator, kind: str
               ) -> dict[str, Any]:
    X, _ = _camera_frame(pair)
    pool = distinct_points(np.asarray(pair["points"]))
    keep = pool[rings(X[pool], kind) % int(every) == 0]
    return _keep(pair, keep, rng)


def _azimuth_deg(X: np.ndarray) -> np.ndarray:
    """Azimuth about the camera's vertical axis, 0 on the optical axis, + to the right."""
    return np.degrees(exact.atan2(X[:, 0], X[:, 2]))


def _sector_block(pair: dict[str, Any], width: float, rng: np.random.Generator, kind: str
                  ) -> dict[str, Any]:
    X, _ = _camera_frame(pair)
    K = np.asarray(pair["K"], np.float64)
    W = np.asarray(pair["image"]).shape[1]
    half_fov = float(np.degrees(exact.atan2(W / 2.0, K[0, 0])))
    centre = rng.uniform(-half_fov, half_fov)
    pool = distinct_points(np.asarray(pair["points"]))
    off = (_azimuth_deg(X[pool]) - centre + 180.0) % 360.0 - 180.0
    return _keep(pair, pool[np.abs(off) >= float(width) / 2.0], rng)


def _range_noise(pair: dict[str, Any], s: float, rng: np.random.Generator, kind: str
                 ) -> dict[str, Any]:
    pts = np.asarray(pair["points"])
    _, first, inverse = np.unique(np.ascontiguousarray(pts), axis=0, return_index=True,
                                  return_inverse=True)
    T = np.asarray(pair["T_cam_pc"], np.float64)
    X = transform_points(T, pts[first].astype(np.float64))  # one draw per distinct point
    r = exact.norm(X)
    e = rng.normal(0.0, 1.0, len(r)) * (float(s) * r / 10.0)
    scale = np.where(r > 0, (r + e) / np.where(r > 0, r, 1.0), 1.0)
    Xn = X * scale[:, None]
    moved = transform_points(se3_inverse(T), Xn).astype(np.float32)
    return {**pair, "points": moved[inverse.reshape(-1)]}


# --- image --------------------------------------------------------------------------------------

def _to_uint8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)


def _gaussian_noise(pair: dict[str, Any], sigma: float, rng: np.random.Generator, kind: str
                    ) -> dict[str, Any]:
    x = np.asarray(pair["image"], np.float64) / 255.0
    return {**pair, "image": _to_uint8(x + rng.normal(0.0, float(sigma), x.shape))}


def _line_kernel(length: int, angle: float) -> np.ndarray:
    """A normalised line of ``length`` px through the centre at ``angle`` (radians)."""
    k = np.zeros((length, length), np.float64)
    c = (length - 1) / 2.0
    for t in np.linspace(-c, c, 4 * length):
        x, y = int(round(c + t * np.cos(angle))), int(round(c + t * np.sin(angle)))
        k[y, x] = 1.0
    return k / k.sum()


def _motion_blur(pair: dict[str, Any], length: int, rng: np.random.Generator, kind: str
                 ) -> dict[str, Any]:
    import cv2

    k = _line_kernel(int(length), rng.uniform(0.0, np.pi))
    img = cv2.filter2D(np.asarray(pair["image"], np.float64), -1, k,
                       borderType=cv2.BORDER_REFLECT)
    return {**pair, "image": _to_uint8(img / 255.0)}


def _low_light(pair: dict[str, Any], level: tuple[float, float], rng: np.random.Generator,
               kind: str) -> dict[str, Any]:
    b, g = level
    x = np.asarray(pair["image"], np.float64) / 255.0
    return {**pair, "image": _to_uint8(b * x ** g + rng.normal(0.0, 0.02, x.shape))}


def _fractal(shape: tuple[int, int], rng: np.random.Generator, decay: float = 2.0
             ) -> np.ndarray:
    """A fractal noise map in [0, 1]: octaves of bilinearly upsampled uniform noise, octave o
    weighted ``decay^-o`` (finer octaves weaker)."""
    import cv2

    H, W = shape
    out = np.zeros((H, W), np.float64)
    octaves = int(np.ceil(np.log2(max(H, W)))) - 1
    for o in range(1, octaves + 1):
        n = 2 ** o + 1
        grid = rng.uniform(0.0, 1.0, (n, n))
        out += cv2.resize(grid, (W, H), interpolation=cv2.INTER_LINEAR) / decay ** o
    out -= out.min()
    return out / max(out.max(), 1e-12)


def _fog(pair: dict[str, Any], c: float, rng: np.random.Generator, kind: str
         ) -> dict[str, Any]:
    x = np.asarray(pair["image"], np.float64) / 255.0
    m = x.max()
    F = _fractal(x.shape[:2], rng)[..., None]
    return {**pair, "image": _to_uint8((x + float(c) * F) * m / (m + float(c)))}


def _jpeg(pair: dict[str, Any], quality: int, rng: np.random.Generator, kind: str
          ) -> dict[str, Any]:
    import cv2

    bgr = np.ascontiguousarray(np.asarray(pair["image"])[..., ::-1])
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("OpenCV could not encode the image as JPEG")
    return {**pair, "image": np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])}


# --- extrinsic ----------------------------------------------------------------------------------

def _calib_rotation(pair: dict[str, Any], deg: float, rng: np.random.Generator, kind: str
                    ) -> dict[str, Any]:
    axis = rng.normal(0.0, 1.0, 3)
    axis = axis / exact.norm(axis)
    R_err = exact.rotation_from_rotvec(axis * np.radians(float(deg)))
    T = np.asarray(pair["T_cam_pc"], np.float64)
    M = exact.compose(se3_inverse(T), se3_from_Rt(R_err, np.zeros(3)), T)
    return {**pair, "points": transform_points(M, np.asarray(pair["points"], np.float64)
                                               ).astype(np.float32),
            "normals": exact.matmul(np.asarray(pair["normals"], np.float64), M[:3, :3].T
                                    ).astype(np.float32)}


_CLOUD = ("points", "intensity", "normals")
CORRUPTIONS: dict[str, Corruption] = {c.name: c for c in (
    Corruption("translation", "pose", (2.0, 5.0, 20.0), "{:g} m",
               ("points", "normals", "T_cam_pc"), _translation,
               "initial translation within m (tx, tz; the clean set: 10 m)"),
    Corruption("six_dof", "pose", (5.0, 10.0, 20.0), "{:g} deg",
               ("points", "normals", "T_cam_pc"), _six_dof,
               "pitch and roll within a on top of the paper's yaw and 10 m"),
    Corruption("point_drop", "lidar", (0.5, 0.25, 0.1), "{:.0%} kept", _CLOUD,
               _point_drop, "a random fraction of the distinct points kept"),
    Corruption("beam_drop", "lidar", (2, 4, 8), "1 in {} rings", _CLOUD,
               _beam_drop, "every k-th ring kept"),
    Corruption("sector_block", "lidar", (30.0, 60.0, 90.0), "{:g} deg", _CLOUD, _sector_block,
               "an azimuth sector in the camera's view removed"),
    Corruption("range_noise", "lidar", (0.05, 0.1, 0.2), "{:g} m at 10 m", ("points",),
               _range_noise, "Gaussian noise along the ray, proportional to range"),
    Corruption("gaussian_noise", "image", (0.08, 0.18, 0.38), "sigma {:g}", ("image",),
               _gaussian_noise, "additive Gaussian pixel noise"),
    Corruption("motion_blur", "image", (5, 9, 15), "{} px", ("image",), _motion_blur,
               "a line blur kernel at a random angle"),
    Corruption("low_light", "image", ((0.5, 1.5), (0.3, 2.0), (0.15, 2.5)), "gain {:g}, gamma {:g}",
               ("image",), _low_light, "darker, gamma, sensor noise"),
    Corruption("fog", "image", (1.5, 2.5, 3.0), "c {:g}", ("image",), _fog,
               "ImageNet-C fog over a fractal noise map"),
    Corruption("jpeg", "image", (20, 10, 5), "quality {}", ("image",), _jpeg,
               "JPEG compression"),
    Corruption("calib_rotation", "extrinsic", (1.0, 2.0, 5.0), "{:g} deg", ("points", "normals"),
               _calib_rotation, "the calibration that built the cloud rotated"),
)}


def corruption(name: str) -> Corruption:
    """The corruption called ``name``, or an error naming the known ones."""
    from ..errors import Corri2pError

    if name not in CORRUPTIONS:
        raise Corri2pError(f"unknown corruption {name!r}; known: {', '.join(CORRUPTIONS)}")
    return CORRUPTIONS[name]


def select_corruptions(tokens: list[str] | tuple[str, ...]) -> list[str]:
    """Corruption names of ``tokens`` (names, families or ``all``), each once, in order; an
    unknown token raises naming the known ones."""
    from ..errors import Corri2pError

    names: list[str] = []
    for token in (str(t) for t in tokens):
        if token == "all":
            found = list(CORRUPTIONS)
        elif token in FAMILIES:
            found = [n for n, c in CORRUPTIONS.items() if c.family == token]
        elif token in CORRUPTIONS:
            found = [token]
        else:
            raise Corri2pError(f"unknown corruption {token!r}; known: all, "
                               f"{', '.join(FAMILIES)}, {', '.join(CORRUPTIONS)}")
        names += [n for n in found if n not in names]
    return names


def describe_corruptions() -> str:
    """One line per corruption: family, name, its levels, what it does."""
    return "\n".join(f"{c.family:9s} {c.name:15s} "
                     f"{' / '.join(c.level_text(s) for s in SEVERITIES):48s} {c.what}"
                     for c in CORRUPTIONS.values())


def corrupt(pair: dict[str, Any], name: str, severity: int, seed: int, kind: str = "kitti"
            ) -> dict[str, Any]:
    """``pair`` under corruption ``name`` at ``severity`` (0: unchanged; 1 to 3), drawn from
    ``rng_for(seed, pair_id, "corrupt/<name>")``: the same draws at every severity, which only
    scales them (a sector at the same place, wider; the points dropped at severity 1 dropped
    at 2 too); ``kind``: the data kind (``kitti`` / ``nuscenes``: the LiDAR's rings)."""
    c = corruption(name)
    if severity == 0:
        return dict(pair)
    if severity not in SEVERITIES:
        raise ValueError(f"severity must be 0 or one of {SEVERITIES}; got {severity}")
    rng = rng_for(seed, str(pair["pair_id"]), f"corrupt/{name}")
    return c.apply(dict(pair), c.levels[severity - 1], rng, kind)
