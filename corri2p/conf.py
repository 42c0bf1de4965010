"""One config mechanism: OmegaConf structured configs, YAML presets and CLI dotlist overrides.

A step declares its defaults once as a dataclass; presets are YAML files (or dicts) merged on
top, then ``key=value`` overrides from the command line. The result is read-only and in struct
mode, so a mistyped key fails loudly instead of being ignored.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from .errors import Corri2pError

__all__ = ["build_conf", "conf_to_dict", "conf_hash", "save_conf"]


def build_conf(
    default: Any,
    *layers: Mapping[str, Any] | DictConfig | str | Path | None,
    overrides: Iterable[str] = (),
    struct: bool = True,
) -> DictConfig:
    """Merge ``default`` (a dataclass type/instance or a dict) with preset layers (dicts,
    DictConfigs or YAML paths) and ``key=value`` overrides; return a frozen config.

    With ``struct`` (the default) no layer may add a key anywhere. Without it, the dataclass
    sections still refuse unknown keys but fields typed ``dict[str, Any]`` take any key (a
    method's ``options``, a bench's per-network overrides), to be checked by their reader."""
    conf = OmegaConf.structured(default) if not isinstance(default, Mapping) else OmegaConf.create(
        dict(default))
    if struct:  # otherwise a dataclass's own flags: its sections closed, its dicts open
        OmegaConf.set_struct(conf, True)
    try:
        for layer in layers:
            if layer is None:
                continue
            if isinstance(layer, (str, Path)):
                layer = OmegaConf.load(layer)
            conf = OmegaConf.merge(conf, layer)
        overrides = list(overrides)
        if overrides:
            conf = OmegaConf.merge(conf, OmegaConf.from_dotlist(overrides))
    except Exception as e:  # omegaconf raises several error types for bad keys and values
        raise Corri2pError(f"bad configuration: {e}".splitlines()[0]) from e
    OmegaConf.set_readonly(conf, True)
    return conf


def conf_to_dict(conf: DictConfig | Mapping[str, Any]) -> dict[str, Any]:
    """A plain, JSON-serialisable dict of a config."""
    if isinstance(conf, DictConfig):
        return OmegaConf.to_container(conf, resolve=True)  # type: ignore[return-value]
    return dict(conf)


def conf_hash(conf: DictConfig | Mapping[str, Any], length: int = 10) -> str:
    """A short stable hash of a config's resolved content (key order does not matter)."""
    text = json.dumps(conf_to_dict(conf), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:length]


def save_conf(conf: DictConfig | Mapping[str, Any], path: str | Path) -> Path:
    """Write the resolved config as YAML."""
    path = Path(path)
    OmegaConf.save(OmegaConf.create(conf_to_dict(conf)), path)
    return path
