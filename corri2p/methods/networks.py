"""The training config of a method's network.

``network_train_conf(method, profile, data_dir, overrides, role)`` is, in order: the trainer's
defaults (:class:`corri2p.train.conf.TrainConf`, the paper profile) with the family's model and
loss configs, the profile preset (``corri2p/configs/train/<profile>.yaml``: ``cpu`` trains at
most 25 batches of 8 per epoch, 250 steps, on one torch thread), the family's layer for the
profile (e.g. its smaller network at ``cpu``), the method's ``network.train`` and
``network.profiles.<profile>`` layers, the data folder with its image size, and last the
``key=value`` overrides (a bench's ``net.<name>.<key>=value``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from ..train.conf import build_train_conf
from .config import Method

__all__ = ["network_train_conf", "data_image_hw"]


def network_train_conf(method: Method, profile: str, data_dir: str = "",
                       overrides: Iterable[str] | Mapping[str, Any] = (),
                       role: str = "network") -> DictConfig:
    """The frozen training config of ``method``'s network ``role`` (``network`` or
    ``score_network``) at ``profile`` on ``data_dir`` (see module doc); ``overrides``:
    ``key=value`` strings or a nested dict."""
    net = method.networks()[role]
    layers: list = [dict(net.train), dict(net.profiles.get(profile, {}))]
    if data_dir:
        layers.append({"data": str(data_dir)})
        hw = data_image_hw(data_dir)
        if hw is not None:  # the network is built for the data's images (nuScenes: 80x160)
            layers.append({"model": {"image_hw": list(hw)}})
    if isinstance(overrides, Mapping):
        layers.append(dict(overrides))
        overrides = ()
    where = f"method {method.name} ({method.path}): {role} {method.network_name(role)}"
    return build_train_conf(method.family, profile, *layers, overrides=list(overrides),
                            where=where)


def data_image_hw(data_dir: str | Path) -> tuple[int, int] | None:
    """The image size a prepared folder's pairs are cropped to (``crop_hw`` of its files)."""
    from ..data.pairs import PairFile

    for name in ("train.h5", "test.h5"):
        path = Path(data_dir) / name
        if path.is_file():
            with PairFile(path) as f:
                hw = f.attrs.get("crop_hw", f.attrs.get("image_hw"))
            return int(hw[0]), int(hw[1])
    return None
