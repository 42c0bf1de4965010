"""Geometric ground truth of a generated dataset, for tests: object ids of pixels and points.

A generated root holds ``synth.json`` (seed and sizes), from which the scene and every sensor
pose are rebuilt exactly. Object ids index :attr:`Scene.obj_class`; 0 is the sky / nothing.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import open3d as o3d

from .. import exact
from ..errors import InputError
from ..geometry import transform_points
from .camera import pixel_rays
from .scene import INVALID, Scene

META = "synth.json"


def read_meta(root: str | Path) -> dict:
    path = Path(root) / META
    if not path.exists():
        raise InputError(path, "missing: not a dataset written by corri2p.synth")
    return json.loads(path.read_text())


def update_meta(root: Path, key: str, entries: dict, **fields) -> None:
    """Merge ``entries`` into ``meta[key]`` and set ``fields`` (root's ``synth.json``)."""
    path = root / META
    meta = json.loads(path.read_text()) if path.exists() else {"generator": "corri2p.synth"}
    meta.update(fields)
    meta.setdefault(key, {}).update(entries)
    root.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(meta, indent=1, sort_keys=True))


def id_image(scene: Scene, K: np.ndarray, width: int, height: int,
             T_map_cam: np.ndarray) -> np.ndarray:
    """(height, width) int32 object id seen at each pixel centre (0 = sky)."""
    d = exact.matmul(pixel_rays(K, width, height), T_map_cam[:3, :3].T).astype(np.float32)
    o = np.broadcast_to(T_map_cam[:3, 3].astype(np.float32), d.shape)
    ans = scene.raycaster.cast_rays(o3d.core.Tensor(np.concatenate([o, d], axis=1)))
    prim = ans["primitive_ids"].numpy()
    ids = np.where(prim == INVALID, 0, scene.tri_obj[np.minimum(prim, len(scene.tri_obj) - 1)])
    return ids.reshape(height, width).astype(np.int32)


def point_ids(scene: Scene, points_map: np.ndarray) -> np.ndarray:
    """(N,) int32 object id of the surface closest to each map-frame point (N, 3)."""
    ans = scene.raycaster.compute_closest_points(
        o3d.core.Tensor(np.asarray(points_map, np.float32)))
    return scene.tri_obj[ans["primitive_ids"].numpy().astype(np.int64)]


def visible(scene: Scene, T_map_cam: np.ndarray, points_cam: np.ndarray,
            tol: float = 0.15) -> np.ndarray:
    """(N,) bool: the camera's ray to each camera-frame point (N, 3) reaches it unoccluded
    (first hit no nearer than ``tol`` metres before the point)."""
    p = transform_points(T_map_cam, np.asarray(points_cam, float))
    c = T_map_cam[:3, 3]
    d = p - c
    dist = np.linalg.norm(d, axis=1)
    d /= np.maximum(dist, 1e-9)[:, None]
    rays = np.concatenate([np.broadcast_to(c, d.shape), d], axis=1).astype(np.float32)
    t = scene.raycaster.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return t > dist - tol


def kitti_visible(root: str | Path, sequence: str, frame: int | str, camera: str | int,
                  points_cam: np.ndarray, tol: float = 0.15) -> np.ndarray:
    """:func:`visible` for a KITTI camera (arguments as :func:`render_object_ids`)."""
    st = _kitti_setup(str(Path(root)), str(sequence))
    cam = int(str(camera).replace("image_", ""))
    return visible(st.scene, st.T_map_cam(int(frame), cam), points_cam, tol)


@lru_cache(maxsize=4)
def _kitti_setup(root: str, seq: str):
    from .kitti_writer import setup_sequence

    meta = read_meta(root)["sequences"][seq]
    return setup_sequence(seq, int(meta["frames"]), int(meta["seed"]))


def render_object_ids(root: str | Path, sequence: str, frame: int | str, camera: str | int,
                      K: np.ndarray, image_hw: tuple[int, int], points_cam: np.ndarray):
    """Object ids of a (resized / cropped) KITTI camera image and of points in its frame.

    Args:
        root: a synthetic KITTI root; sequence: e.g. ``"00"``; frame: index or ``"000123"``;
        camera: ``"image_2"``, ``"image_3"``, 2 or 3; K: (3, 3) intrinsics of the image;
        image_hw: (H, W); points_cam: (N, 3) points in that camera's frame.
    Returns:
        (ids_img (H, W) int32, ids_pts (N,) int32).
    """
    st = _kitti_setup(str(Path(root)), str(sequence))
    cam = int(str(camera).replace("image_", ""))
    T_map_cam = st.T_map_cam(int(frame), cam)
    ids_img = id_image(st.scene, np.asarray(K, float), int(image_hw[1]), int(image_hw[0]),
                       T_map_cam)
    return ids_img, point_ids(st.scene, transform_points(T_map_cam, np.asarray(points_cam)))


@lru_cache(maxsize=4)
def _nus_scene(root: str, name: str) -> tuple[Scene, np.ndarray]:
    from .nuscenes_writer import scene_for

    meta = read_meta(root)
    return scene_for(name, int(meta["scenes"][name]), int(meta["seed"]))


def render_object_ids_nuscenes(root: str | Path, scene_name: str, T_global_cam: np.ndarray,
                               K: np.ndarray, image_hw: tuple[int, int],
                               points_cam: np.ndarray):
    """As :func:`render_object_ids` for a nuScenes camera at global pose ``T_global_cam``
    (ego pose times camera calibration, as the tables state them) in scene ``scene_name``."""
    scene, offset = _nus_scene(str(Path(root)), scene_name)
    T_map_cam = np.array(T_global_cam, float)
    T_map_cam[:3, 3] -= offset
    ids_img = id_image(scene, np.asarray(K, float), int(image_hw[1]), int(image_hw[0]),
                       T_map_cam)
    return ids_img, point_ids(scene, transform_points(T_map_cam, np.asarray(points_cam)))


__all__ = ["render_object_ids", "render_object_ids_nuscenes", "id_image", "point_ids",
           "visible", "kitti_visible",
           "read_meta"]
