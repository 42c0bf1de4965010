"""Training configuration (OmegaConf dataclasses) and the profile presets.

``build_train_conf(method, profile, overrides)`` merges, in order: the :class:`TrainConf`
defaults, ``corri2p/configs/models/<method>-<profile>.yaml`` (under ``model``),
``corri2p/configs/train/<profile>.yaml`` and ``key=value`` overrides.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from ..conf import build_conf
from ..errors import Corri2pError
from ..losses import LossConf
from ..models.conf import ModelConf

__all__ = ["JitterConf", "ValConf", "TrainConf", "PROFILES", "preset_path", "build_train_conf"]

PROFILES = ("paper", "cpu")
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


@dataclass
class JitterConf:
    enabled: bool = True
    brightness: float = 0.2  # factors in [0.8, 1.2]
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.1  # shift in [-0.1, 0.1] turns


@dataclass
class ValConf:
    every_epochs: int = 1  # 0: never
    max_pairs: int = 64  # 0: all test pairs
    batch_size: int = 4
    score_threshold: float = 0.9
    solver: str = "epnp_ransac_paper"  # "none" skips pose estimation


@dataclass
class TrainConf:
    method: str = "corri2p"
    profile: str = "paper"
    data: str = ""  # folder with train.h5 and test.h5
    train_file: str = "train.h5"
    test_file: str = "test.h5"
    out: str = ""  # run folder; default outputs/train/<method>-<profile>-<conf hash>
    num_points: int = 0  # 0: every stored point
    redraw_transform: bool = True  # a new random ground-plane transform per training item
    epochs: int = 25
    batch_size: int = 24  # per process
    lr: float = 1e-3
    lr_gamma: float = 0.25
    lr_step_epochs: int = 5
    lr_min: float = 1e-5
    num_workers: int = 4
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda
    progress: bool = True
    max_steps_per_epoch: int = 0  # 0: the whole epoch
    stop_after_epochs: int = 0  # >0: stop (as if killed) after this many epochs of this run
    resume: bool = False
    threads: int = 0  # torch CPU threads per process (0: torch default)
    jitter: JitterConf = field(default_factory=JitterConf)
    val: ValConf = field(default_factory=ValConf)
    loss: LossConf = field(default_factory=LossConf)
    model: ModelConf = field(default_factory=ModelConf)


def preset_path(kind: str, name: str) -> Path:
    """``corri2p/configs/<kind>/<name>.yaml``."""
    return CONFIG_DIR / kind / f"{name}.yaml"


def build_train_conf(method: str = "corri2p", profile: str = "paper",
                     overrides: Iterable[str] = ()) -> DictConfig:
    """The frozen training config of a method at a profile, with ``key=value`` overrides."""
    if profile not in PROFILES:
        raise Corri2pError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    model_yaml = preset_path("models", f"{method}-{profile}")
    if not model_yaml.is_file():
        raise Corri2pError(f"no model preset {model_yaml.name} for method {method!r}")
    layers = [
        {"method": method, "profile": profile},
        {"model": OmegaConf.load(model_yaml)},
        preset_path("train", profile),
    ]
    return build_conf(TrainConf, *layers, overrides=list(overrides))
