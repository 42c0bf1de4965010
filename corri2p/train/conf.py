"""Training configuration (OmegaConf dataclasses) and the profile presets.

``build_train_conf(family, profile, *layers, overrides)`` merges, in order: the
:class:`TrainConf` defaults (the paper profile) with the family's model and loss configs as
``model`` and ``loss``, ``corri2p/configs/train/<profile>.yaml`` (profiles other than
``paper``), the family's layer for the profile, ``layers`` and ``key=value`` overrides. The
family is anything with ``name``, ``model_conf``, ``loss_conf`` and ``profiles``
(:class:`corri2p.methods.family.Family`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ..conf import build_conf
from ..errors import Corri2pError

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
    max_pairs: int = 256  # 0: all test pairs
    batch_size: int = 8
    score_threshold: float = 0.9
    solver: str = "epnp_ransac_paper"  # "none" skips pose estimation


@dataclass
class TrainConf:
    """The paper profile / official code: 25 epochs, batch 24, Adam 1e-3 x0.25 every 5 epochs
    (floor 1e-5), colour jitter, 40960 points of the 81920 the paper preset stores."""

    family: str = "corri2p"
    profile: str = "paper"
    data: str = ""  # folder with train.h5 and test.h5
    train_file: str = "train.h5"
    test_file: str = "test.h5"
    out: str = ""  # run folder; default outputs/train/<family>-<profile>-<conf hash>
    num_points: int = 40960  # points the network sees (0: every stored point)
    # which of the stored points a training read gives the network: `fixed` (corrected: one
    # subset per pair, the one the test loader uses) | `per_read` (official: a fresh random
    # subset every time a pair is read, seeded by seed, pair and epoch)
    point_subset: str = "fixed"
    redraw_transform: bool = True  # a new random ground-plane transform per training item
    epochs: int = 25
    batch_size: int = 24  # per process
    lr: float = 1e-3
    lr_gamma: float = 0.25
    lr_step_epochs: int = 5
    lr_min: float = 1e-5
    # step: lr gamma^floor(e / step) | official: x gamma after each epoch e % step == 0, e > 0
    # (step + 1 epochs at lr first); both floored at lr_min (trainer.lr_factor)
    lr_schedule: str = "step"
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
    loss: Any = None  # the family's loss config
    model: Any = None  # the family's model config


def preset_path(kind: str, name: str) -> Path:
    """``corri2p/configs/<kind>/<name>.yaml``."""
    return CONFIG_DIR / kind / f"{name}.yaml"


def build_train_conf(family: Any, profile: str = "paper", *layers: Mapping[str, Any] | None,
                     overrides: Iterable[str] = (), where: str = "") -> DictConfig:
    """The frozen training config of a family's network at a profile (see module doc); a bad
    key or value raises one line naming it (prefixed with ``where``)."""
    if profile not in PROFILES:
        raise Corri2pError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    base = {"family": family.name, "profile": profile,
            "model": OmegaConf.structured(family.model_conf),
            "loss": OmegaConf.structured(family.loss_conf)}
    preset = preset_path("train", profile)
    try:
        return build_conf(TrainConf, base, preset if preset.is_file() else None,
                          family.profiles.get(profile), *layers, overrides=list(overrides))
    except Corri2pError as e:
        msg = str(e).removeprefix("bad configuration: ")
        raise Corri2pError(f"{where}: {msg}" if where else msg) from None
