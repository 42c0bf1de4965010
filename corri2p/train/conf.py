"""Training configuration (OmegaConf dataclasses) and the profile presets.

``build_train_conf(family, profile, *layers, overrides)`` merges, in order: the
:class:`TrainConf` defaults (the paper profile) with the family's model and loss configs as
``model`` and ``loss``, ``corri2p/configs/train/<profile>.yaml`` (profiles other than
``paper``), the family's layer for the profile, ``layers`` and ``key=value`` overrides. The
family is anything with ``name``, ``model_conf``, ``loss_conf`` and ``profiles``
(:class:`corri2p.methods.family.Family`). ``train_conf_layers`` gives that list as named
:class:`corri2p.provenance.Layer` s and ``merge_train_layers`` merges it, so ``--explain KEY``
(``benchmark/train.py``, ``benchmark/run.py``) shows the very layers that were merged.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ..errors import ConfigError, Corri2pError
from ..provenance import Layer, merge_layers, relative_source, source_of

__all__ = ["JitterConf", "ValConf", "TrainConf", "PROFILES", "preset_path", "build_train_conf",
           "train_conf_layers", "merge_train_layers"]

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
    return merge_train_layers(train_conf_layers(family, profile, *layers, overrides=overrides,
                                                where=where), where)


def train_conf_layers(family: Any, profile: str = "paper",
                      *layers: Layer | Mapping[str, Any] | None, overrides: Iterable[str] = (),
                      where: str = "") -> list[Layer]:
    """The layers of :func:`build_train_conf`, lowest first: ``TrainConf`` defaults, the
    family's model and loss defaults, the profile preset (when the profile has one), the
    family's ``profiles.<profile>``, ``layers`` (a :class:`Layer` as given, a mapping as an
    unnamed layer) and the ``key=value`` overrides."""
    if profile not in PROFILES:
        raise Corri2pError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    fam = _family_source(family)
    out = [Layer("TrainConf defaults", source_of(TrainConf), TrainConf),
           Layer(f"family {family.name} defaults", f"{source_of(family.model_conf)}, "
                 f"{source_of(family.loss_conf)}",
                 {"family": family.name, "profile": profile,
                  "model": OmegaConf.structured(family.model_conf),
                  "loss": OmegaConf.structured(family.loss_conf)})]
    preset = preset_path("train", profile)
    if preset.is_file():
        out.append(Layer(f"profile preset {profile}", relative_source(preset),
                         OmegaConf.load(preset)))
    if family.profiles.get(profile) is not None:
        out.append(Layer(f"Family.profiles.{profile}", fam, family.profiles[profile]))
    out += [layer if isinstance(layer, Layer) else Layer("layer", "", layer)
            for layer in layers if layer is not None]
    overrides = list(overrides)
    if overrides:
        try:
            dotlist = OmegaConf.from_dotlist(overrides)
        except Exception as e:  # omegaconf raises several error types for a bad dotlist
            msg = (str(e).splitlines() or [type(e).__name__])[0]
            raise Corri2pError(f"{where}: {msg}" if where else msg) from None
        out.append(Layer("overrides", " ".join(overrides), dotlist))
    return out


def merge_train_layers(layers: Sequence[Layer], where: str = "") -> DictConfig:
    """The frozen training config of :func:`train_conf_layers`' ``layers``; a bad key or value
    raises one line naming it (prefixed with ``where``)."""
    try:
        return merge_layers(layers)
    except ConfigError as e:
        raise Corri2pError(f"{where}: {e.detail}" if where else e.detail) from None


def _family_source(family: Any) -> str:
    """The file of the module that defines ``family`` as its ``FAMILY``."""
    for module in list(sys.modules.values()):
        if getattr(module, "FAMILY", None) is family and getattr(module, "__file__", None):
            return relative_source(module.__file__)
    return f"family {family.name}"
