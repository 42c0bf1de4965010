"""One config mechanism: OmegaConf structured configs, YAML presets and CLI dotlist overrides.

A step declares its defaults once as a dataclass; presets are YAML files (or dicts) merged on
top, then ``key=value`` overrides from the command line. The result is read-only and in struct
mode, so a mistyped key fails loudly instead of being ignored.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from .errors import ConfigError, Corri2pError

__all__ = ["build_conf", "conf_to_dict", "conf_hash", "save_conf", "Range", "at_least",
           "above", "between", "check_bounds"]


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
        key = getattr(e, "full_key", None)
        msg = (str(getattr(e, "msg", "") or e).splitlines() or [type(e).__name__])[0]
        where = f"{key}: " if key and not msg.startswith(f"Key '{key}'") else ""
        raise ConfigError(f"{where}{msg}") from e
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


@dataclass(frozen=True)
class Range:
    """The values a numeric config key may take: ``lo`` / ``hi`` (None: unbounded), ``lo``
    excluded when ``open_lo``."""

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False

    def __str__(self) -> str:
        if self.hi is None:
            return f"{'>' if self.open_lo else '>='} {self.lo:g}"
        if self.lo is None:
            return f"<= {self.hi:g}"
        return f"in {'(' if self.open_lo else '['}{self.lo:g}, {self.hi:g}]"

    def holds(self, x: float) -> bool:
        if not math.isfinite(x):
            return False
        if self.lo is not None and (x < self.lo or (self.open_lo and x == self.lo)):
            return False
        return self.hi is None or x <= self.hi


def at_least(lo: float) -> Range:
    return Range(lo)


def above(lo: float) -> Range:
    return Range(lo, open_lo=True)


def between(lo: float, hi: float, open_lo: bool = False) -> Range:
    return Range(lo, hi, open_lo)


def check_bounds(conf: Any, bounds: Mapping[str, Range], where: str = "") -> None:
    """Raise one line naming the first key of ``bounds`` (dotted, e.g. ``val.batch_size``)
    whose value in ``conf`` lies outside its :class:`Range` (a missing key is not checked)."""
    for key, rng in bounds.items():
        value = OmegaConf.select(conf, key, default=None) if isinstance(conf, DictConfig) \
            else conf.get(key)
        if value is None or isinstance(value, bool):
            continue
        if not isinstance(value, (int, float)) or not rng.holds(float(value)):
            raise Corri2pError(f"{where}{key}: {value!r} is out of range (must be {rng})")
