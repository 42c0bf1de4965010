"""Prep presets: one dataclass of defaults, named YAML presets in ``corri2p/configs/prep/``,
``key=value`` overrides; the preset name encodes its parameters so caches never collide."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig

from ..conf import above, at_least, between, build_conf, check_bounds
from ..errors import Corri2pError

__all__ = ["PrepPreset", "load_preset", "preset_name", "list_presets", "PRESET_DIR"]

PRESET_DIR = Path(__file__).resolve().parent.parent / "configs" / "prep"


@dataclass
class PrepPreset:
    """The defaults are the preset ``kitti``: the paper's KITTI setting (official code):
    81920 points stored per cloud (twice the 40960 a network sees, so that the official
    protocol's loader draws a fresh subset on every read, as the cpu preset's 8192 for 4096),
    0.1 m voxels, normals r=0.6 / 30 nn, images resized by 0.5 and cropped to 160x512 (random
    in training, centred in testing)."""

    dataset: str = "kitti"  # kitti | nuscenes
    num_points: int = 81920  # stored per cloud (the networks see 40960)
    voxel_size: float = 0.1  # metres
    normals: bool = True
    normal_radius: float = 0.6
    normal_max_nn: int = 30
    top_crop: int = 0  # rows cut from the top of the raw image before resizing
    resize: float = 0.5
    crop_hw: list[int] = field(default_factory=lambda: [160, 512])  # test crop / train crop
    store_hw: list[int] = field(default_factory=lambda: [184, 608])  # train images as stored
    max_translation: float = 10.0
    compression: str | None = None  # HDF5 filter for images
    # nuScenes only
    sweep_step: int = 2  # keep every n-th LIDAR_TOP sweep
    accumulate_offsets: list[int] = field(default_factory=lambda: [4, 8, 12])
    cam_max_dist: float = 10.0  # metres between the sweep's and the image's ego poses
    ego_box: list[float] = field(default_factory=lambda: [0.8, 2.7])  # |x|, |y| in LiDAR frame
    min_points: int = 45000  # after accumulation and voxels
    min_in_image: int = 6000  # points projecting into the image with z > 0
    label: str = ""  # a free tag appended to the name (e.g. "cpu")


def preset_name(p: PrepPreset | DictConfig) -> str:
    """A name that encodes the parameters, e.g. ``kitti-n81920-160x512-r0.5-v0.1``."""
    h, w = p.crop_hw
    name = f"{p.dataset}-n{p.num_points}-{h}x{w}-r{p.resize:g}-v{p.voxel_size:g}"
    if p.top_crop:
        name += f"-t{p.top_crop}"
    if p.label:
        name += f"-{p.label}"
    return name


DEFAULT_PRESET = "kitti"  # PrepPreset's own defaults (no YAML file)


def list_presets() -> list[str]:
    return sorted({DEFAULT_PRESET, *(f.stem for f in PRESET_DIR.glob("*.yaml"))})


def load_preset(name: str, overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
    """Load a named preset (``kitti``: the defaults; ``kitti-cpu``, ``nuscenes``,
    ``nuscenes-cpu``: YAML files in ``corri2p/configs/prep/``) with ``key=value`` overrides."""
    path = PRESET_DIR / f"{name}.yaml"
    if name != DEFAULT_PRESET and not path.exists():
        raise Corri2pError(f"unknown preset {name!r}; known: {', '.join(list_presets())}")
    conf = build_conf(PrepPreset, path if path.exists() else None, overrides=overrides)
    check_bounds(conf, PREP_BOUNDS, f"prep preset {name}: ")
    for key in ("crop_hw", "store_hw"):
        hw = list(conf[key])
        if len(hw) != 2 or not all(isinstance(x, int) and x > 0 for x in hw):
            raise Corri2pError(f"prep preset {name}: {key}: {hw} is not two positive integers "
                               "(height, width)")
    return conf


# the numeric keys of PrepPreset and the values they may take
PREP_BOUNDS = {"num_points": at_least(1), "voxel_size": at_least(0),
               "normal_radius": above(0), "normal_max_nn": at_least(1), "top_crop": at_least(0),
               "resize": between(0, 1, open_lo=True), "max_translation": at_least(0),
               "sweep_step": at_least(1), "cam_max_dist": at_least(0),
               "min_points": at_least(0), "min_in_image": at_least(0)}
