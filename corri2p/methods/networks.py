"""The trainable networks of the zoo, by key, as training configs.

``network_train_conf(key, profile, data_dir, overrides)`` is ``build_train_conf`` of the key's
trainer method with the key's overrides, then the caller's. Keys:

========================= ========= ===========================================================
key                       trainer   what
========================= ========= ===========================================================
``corri2p``               corri2p   CorrI2P (descriptor + 0.5 detector loss)
``corri2p_desc``          corri2p   descriptor loss only (``loss.det_weight=0``): Table II
``corri2p_noattn``        corri2p   no cross-attention fusion, no detector loss: Fig. 7a
``corri2p_n<P>``          corri2p   P points (paper counts 5120 / 10240 / 20480 / 40960; at
                                    the cpu profile 1024 / 2048 / 4096 / 8192), kNN k
                                    (``point_encoder.k_ab``) 8 / 8 / 16 / 32: Table III
``deepi2p``               deepi2p   DeepI2P frustum + grid classifier, Adam 1e-3 halved every
                                    20 of the 25 paper epochs (every 8 of 10 at cpu)
========================= ========= ===========================================================

A density variant equal to the profile's CorrI2P (40960 points, k 32 at paper; 4096, k 16 at
cpu) resolves to the same config, hence the same run folder and training run:
:func:`canonical_network` names it.

At the ``cpu`` profile every network also gets :data:`CPU_BUDGET`: at most 25 batches of 8 per
epoch, 250 steps in all (CorrI2P trains in about 2.7 minutes on one core whatever the dataset
size) and one torch thread (two OpenMP threads on 2 shared cores were 5x slower).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from omegaconf import DictConfig

from ..errors import Corri2pError
from ..train.conf import PROFILES, build_train_conf
from ..train.trainer import run_folder

__all__ = ["NetworkDef", "NETWORKS", "DENSITY", "CPU_BUDGET", "network_names",
           "network_train_conf", "canonical_network", "density_key"]

# paper point count -> (points at cpu, kNN k)
DENSITY: dict[int, tuple[int, int]] = {5120: (1024, 8), 10240: (2048, 8), 20480: (4096, 16),
                                       40960: (8192, 32)}
PAPER_FULL_POINTS = 40960  # num_points=0 (every stored point) at the paper profile
CPU_BUDGET: tuple[str, ...] = ("max_steps_per_epoch=25", "threads=1", "val.every_epochs=5",
                               "val.max_pairs=8")


@dataclass(frozen=True)
class NetworkDef:
    """A network key: its trainer method and its overrides (common and per profile)."""

    key: str
    method: str
    description: str
    overrides: tuple[str, ...] = ()
    profile_overrides: dict[str, tuple[str, ...]] = field(default_factory=dict)


def density_key(paper_points: int) -> str:
    return f"corri2p_n{paper_points}"


def _density_def(paper_points: int) -> NetworkDef:
    cpu_points, k = DENSITY[paper_points]
    paper_n = 0 if paper_points == PAPER_FULL_POINTS else paper_points
    return NetworkDef(
        density_key(paper_points), "corri2p",
        f"CorrI2P on {paper_points} points (cpu: {cpu_points}), kNN k = {k}",
        (f"model.point_encoder.k_ab={k}",),
        {"paper": (f"num_points={paper_n}",), "cpu": (f"num_points={cpu_points}",)})


NETWORKS: dict[str, NetworkDef] = {
    d.key: d for d in [
        NetworkDef("corri2p", "corri2p", "CorrI2P: descriptor + detector loss"),
        NetworkDef("corri2p_desc", "corri2p", "CorrI2P trained with the descriptor loss only",
                   ("loss.det_weight=0",)),
        NetworkDef("corri2p_noattn", "corri2p",
                   "CorrI2P without cross-attention fusion and detector loss",
                   ("model.fusion.mode=none", "loss.det_weight=0")),
        *[_density_def(p) for p in DENSITY],
        NetworkDef("deepi2p", "deepi2p", "DeepI2P frustum and grid classifier (mean attention)",
                   ("lr=1e-3", "lr_gamma=0.5"),
                   {"paper": ("lr_step_epochs=20",), "cpu": ("lr_step_epochs=8",)}),
    ]
}


def network_names() -> list[str]:
    return list(NETWORKS)


def network_train_conf(key: str, profile: str, data_dir: str = "",
                       overrides: Iterable[str] = ()) -> DictConfig:
    """The frozen training config of network ``key`` at ``profile`` on ``data_dir`` (a folder
    with train.h5 / test.h5); ``overrides`` (``key=value``) come last."""
    if key not in NETWORKS:
        raise Corri2pError(f"unknown network {key!r}; known: {', '.join(NETWORKS)}")
    if profile not in PROFILES:
        raise Corri2pError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    from . import deepi2p_loss

    deepi2p_loss.register()
    d = NETWORKS[key]
    layers = [*(CPU_BUDGET if profile == "cpu" else ()), *d.overrides,
              *d.profile_overrides.get(profile, ())]
    if data_dir:
        layers.append(f"data={data_dir}")
        hw = _data_crop_hw(data_dir)
        if hw is not None:  # the network is built for the data's images (nuScenes: 80x160)
            layers.append(f"model.image_hw=[{hw[0]},{hw[1]}]")
    return build_train_conf(d.method, profile, [*layers, *overrides])


def _data_crop_hw(data_dir: str) -> tuple[int, int] | None:
    """The image size a prepared folder's pairs are cropped to (``crop_hw`` of its files)."""
    from pathlib import Path

    from ..data.pairs import PairFile

    for name in ("train.h5", "test.h5"):
        path = Path(data_dir) / name
        if path.is_file():
            with PairFile(path) as f:
                hw = f.attrs.get("crop_hw", f.attrs.get("image_hw"))
            return int(hw[0]), int(hw[1])
    return None


def canonical_network(key: str, profile: str) -> str:
    """The first network key (in :data:`NETWORKS` order) whose training config at ``profile``
    equals that of ``key``: e.g. ``corri2p`` for ``corri2p_n40960`` at the paper profile."""
    folder = run_folder(network_train_conf(key, profile))  # named by the training identity
    for other in NETWORKS:
        if run_folder(network_train_conf(other, profile)) == folder:
            return other
    return key
