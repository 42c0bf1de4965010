"""Rigid transforms, pinhole projection and the seeded random ground-plane transform.

Conventions (see ``docs/CONVENTIONS.md``):

- ``T_a_b`` is a 4x4 homogeneous matrix that maps points of frame ``b`` into frame ``a``:
  ``X_a = R_a_b @ X_b + t_a_b``.
- Camera frame: x right, y down, z forward. Pixel ``(u, v) = (fx X/Z + cx, fy Y/Z + cy)``;
  integer pixel ``(i, j)`` is the *centre* of column ``i``, row ``j`` (OpenCV convention), so the
  image covers ``u in [-0.5, W - 0.5)`` and ``v in [-0.5, H - 0.5)``.
- Resizing an image by ``s`` (as ``cv2.resize`` does, half-pixel aligned) maps
  ``u' = s (u + 0.5) - 0.5``, so ``fx' = s fx``, ``cx' = s (cx + 0.5) - 0.5`` (same for y).
- Cropping at offset ``(dx, dy)`` (the crop's top-left pixel) maps ``u' = u - dx``.

Every function here is pure numpy and accepts leading batch axes where it says so. Products
and trigonometry go through :mod:`corri2p.exact`, so the results are the same bits on every
machine (no BLAS kernel or SIMD choice enters).
"""

from __future__ import annotations

import hashlib

import numpy as np

from . import exact

__all__ = [
    "se3_inverse",
    "se3_from_Rt",
    "transform_points",
    "project",
    "in_image_mask",
    "scale_intrinsics",
    "CELL_CONVENTIONS",
    "grid_intrinsics",
    "crop_intrinsics",
    "rotation_about_y",
    "ground_plane_transform",
    "random_ground_plane_transform",
    "pair_seed",
    "rng_for",
]


def _check_se3(T: np.ndarray, name: str = "T") -> np.ndarray:
    T = np.asarray(T)
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must have shape (..., 4, 4), got {T.shape}")
    return T


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms.

    ``inv([R | t]) = [R^T | -R^T t]``.

    Args:
        T: (..., 4, 4) rigid transforms.
    Returns:
        (..., 4, 4) inverses, same dtype.

    >>> T = se3_from_Rt(np.eye(3), [1.0, 2.0, 3.0])
    >>> se3_inverse(T)[:3, 3].tolist()
    [-1.0, -2.0, -3.0]
    """
    T = _check_se3(T)
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -exact.matmul(Rt, t)
    out[..., 3, 3] = 1
    return out


def se3_from_Rt(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Stack rotations (..., 3, 3) and translations (..., 3) into (..., 4, 4) transforms."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape[-2:] != (3, 3) or t.shape[-1] != 3:
        raise ValueError(f"R must be (..., 3, 3) and t (..., 3); got {R.shape} and {t.shape}")
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(batch + (4, 4), dtype=np.float64)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map points of frame b into frame a: ``X_a = R_a_b X_b + t_a_b``.

    Args:
        T_a_b: (4, 4) or (B, 4, 4).
        points_b: (N, 3) or (B, N, 3).
    Returns:
        points_a with the shape of ``points_b``, in the dtype of ``points_b``.
    """
    T_a_b = _check_se3(T_a_b, "T_a_b")
    points_b = np.asarray(points_b)
    if points_b.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., N, 3), got {points_b.shape}")
    R = T_a_b[..., :3, :3].astype(points_b.dtype, copy=False)
    t = T_a_b[..., None, :3, 3].astype(points_b.dtype, copy=False)
    return exact.matmul(points_b, np.swapaxes(R, -1, -2)) + t


def project(K: np.ndarray, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection of camera-frame points.

    ``u = fx X / Z + cx``, ``v = fy Y / Z + cy`` (plus skew ``K[0, 1] Y / Z`` if present).

    Args:
        K: (3, 3) or (B, 3, 3) intrinsics.
        points_cam: (N, 3) or (B, N, 3) points in the camera frame (metres).
    Returns:
        uv: (..., N, 2) pixel coordinates (undefined where ``z <= 0``; no division by zero
        warnings are raised, the values are ``inf``/``nan`` there), and z: (..., N) depths.
    """
    K = np.asarray(K)
    points_cam = np.asarray(points_cam)
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"K must have shape (..., 3, 3), got {K.shape}")
    if points_cam.shape[-1] != 3:
        raise ValueError(f"points_cam must have shape (..., N, 3), got {points_cam.shape}")
    p = exact.matmul(points_cam, np.swapaxes(K, -1, -2).astype(points_cam.dtype, copy=False))
    z = points_cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = p[..., :2] / p[..., 2:3]
    return uv, z


def in_image_mask(uv: np.ndarray, z: np.ndarray, width: int, height: int) -> np.ndarray:
    """Points in front of the camera (z > 0) whose projection lies inside a W x H image.

    With pixel centres at integers the image covers ``[-0.5, W - 0.5) x [-0.5, H - 0.5)``.
    """
    u, v = uv[..., 0], uv[..., 1]
    with np.errstate(invalid="ignore"):
        return (z > 0) & (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


def scale_intrinsics(K: np.ndarray, sx: float, sy: float | None = None) -> np.ndarray:
    """Intrinsics of an image resized by (sx, sy), half-pixel aligned as ``cv2.resize``.

    ``fx' = sx fx``, ``cx' = sx (cx + 0.5) - 0.5`` (likewise y). Also valid for the output
    grid of a network at stride ``1/s``: cell ``i`` covers pixels ``[i/s - 0.5, (i+1)/s - 0.5)``
    and its centre is cell coordinate ``i``.
    """
    sy = sx if sy is None else sy
    K = np.array(K, dtype=np.float64, copy=True)
    K[..., 0, :] *= sx
    K[..., 1, :] *= sy
    K[..., 0, 2] += 0.5 * (sx - 1.0)
    K[..., 1, 2] += 0.5 * (sy - 1.0)
    return K


CELL_CONVENTIONS = ("centre", "corner")


def grid_intrinsics(K: np.ndarray, stride: int, convention: str = "centre") -> np.ndarray:
    """Intrinsics of a grid of ``stride``-pixel cells in which cell (i, j) is the pixel
    coordinate (i, j).

    ``centre`` (this suite): ``scale_intrinsics(K, 1/stride)``, so coordinate (i, j) is the
    cell's centre. ``corner`` (the official CorrI2P / DeepI2P code): ``K / stride`` on rows 0
    and 1, so coordinate (i, j) is the input pixel ``(i stride, j stride)``, the cell's
    top-left corner: half a cell (``stride / 2`` pixels) up and left of the points that fall
    in the cell.
    """
    if convention == "centre":
        return scale_intrinsics(K, 1.0 / stride)
    if convention == "corner":
        Kc = np.array(K, dtype=np.float64, copy=True)
        Kc[..., :2, :] *= 1.0 / stride
        return Kc
    raise ValueError(f"cell convention {convention!r}; valid: {', '.join(CELL_CONVENTIONS)}")


def crop_intrinsics(K: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Intrinsics of the crop whose top-left pixel is (dx, dy).

    ``cx' = cx - dx``, ``cy' = cy - dy``.
    """
    K = np.array(K, dtype=np.float64, copy=True)
    K[..., 0, 2] -= dx
    K[..., 1, 2] -= dy
    return K


def rotation_about_y(yaw: np.ndarray | float) -> np.ndarray:
    """Rotation by ``yaw`` radians about the camera's vertical y axis, shape (..., 3, 3).

    ``R = [[cos, 0, sin], [0, 1, 0], [-sin, 0, cos]]``.
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    s, c = exact.sincos(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 2] = s
    R[..., 1, 1] = 1.0
    R[..., 2, 0] = -s
    R[..., 2, 2] = c
    return R


def ground_plane_transform(yaw: float, tx: float, tz: float) -> np.ndarray:
    """The 4x4 transform ``[R_y(yaw) | (tx, 0, tz)]`` of the ground-plane perturbation."""
    return se3_from_Rt(rotation_about_y(yaw), [tx, 0.0, tz])


def random_ground_plane_transform(
    rng: np.random.Generator,
    max_translation: float = 10.0,
    yaw_range: tuple[float, float] = (-2 * np.pi, 2 * np.pi),
) -> np.ndarray:
    """Draw the protocol's random perturbation ``T_pc_cam`` applied to camera-frame points.

    yaw ~ U(yaw_range) about camera y (official code: U(-2 pi, 2 pi)), tx, tz ~ U(-m, m),
    ty = 0. Points are stored as ``X_pc = R X_cam + t``; the ground truth ``T_cam_pc`` is the
    inverse of the returned matrix. The draw order (yaw, tx, tz) is part of the format: keep it.
    """
    yaw = rng.uniform(*yaw_range)
    tx = rng.uniform(-max_translation, max_translation)
    tz = rng.uniform(-max_translation, max_translation)
    return ground_plane_transform(yaw, tx, tz)


def pair_seed(seed: int, pair_id: str, stream: str = "") -> int:
    """A 64-bit seed derived from (global seed, pair_id, stream) by BLAKE2b.

    Independent of worker count and processing order: the same inputs always give the same
    seed, and different pair_ids give unrelated seeds.
    """
    h = hashlib.blake2b(f"{int(seed)}|{pair_id}|{stream}".encode(), digest_size=8)
    return int.from_bytes(h.digest(), "little")


def rng_for(seed: int, pair_id: str, stream: str = "") -> np.random.Generator:
    """A numpy Generator seeded by :func:`pair_seed`."""
    return np.random.default_rng(pair_seed(seed, pair_id, stream))
