"""Where a config value comes from: a config is an ordered list of named :class:`Layer` s,
merged lowest first (:func:`merge_layers`), and the same list explains any key
(:func:`explain_key`), so the explanation cannot drift from what is merged.

>>> layers = [Layer("defaults", "a.py", {"lr": 0.001, "model": {"dim": 8}}),
...           Layer("command line", "lr=0.01", {"lr": 0.01})]
>>> [(layer.name, value) for layer, value in explain_key(layers, "lr")]
[('defaults', 0.001), ('command line', 0.01)]
>>> print(format_explanation("lr", 0.01, explain_key(layers, "lr")))
lr = 0.01
  1. defaults      a.py     0.001
  2. command line  lr=0.01  0.01
"""

from __future__ import annotations

import inspect
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, is_dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from .conf import build_conf

__all__ = ["Layer", "merge_layers", "layer_dict", "plain", "explain_key", "leaf_keys",
           "format_explanation", "source_of", "relative_source"]

_ROOT = Path(__file__).resolve().parents[1]
_UNSET = object()


@dataclass(frozen=True)
class Layer:
    """One layer of a config: what it is (``name``), where it is written (``source``: a file
    relative to the suite's root, or words such as ``command line``) and the ``values`` it
    sets: a mapping (nested), a DictConfig, or for the lowest layer the dataclass of the
    defaults."""

    name: str
    source: str
    values: Any


def merge_layers(layers: Sequence[Layer], struct: bool = True) -> DictConfig:
    """The frozen config of ``layers``, the first (defaults) at the bottom
    (:func:`corri2p.conf.build_conf`)."""
    if not layers:
        raise ValueError("no layers")
    return build_conf(layers[0].values, *(layer.values for layer in layers[1:]), struct=struct)


def layer_dict(layer: Layer) -> dict[str, Any]:
    """A layer's values as plain nested data (a dataclass: its defaults)."""
    values = layer.values
    if values is None:
        return {}
    if isinstance(values, type) or is_dataclass(values):
        values = OmegaConf.structured(values)
    if isinstance(values, (DictConfig, ListConfig)):
        return OmegaConf.to_container(values, resolve=True)  # type: ignore[return-value]
    return plain(values)


def plain(x: Any) -> Any:
    """``x`` as plain JSON-able data (DictConfig nodes, mappings and sequences included)."""
    if isinstance(x, (DictConfig, ListConfig)):
        return OmegaConf.to_container(x, resolve=True)
    if isinstance(x, Mapping):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    return x


def _lookup(tree: Any, key: str) -> Any:
    for part in key.split("."):
        if not isinstance(tree, Mapping) or part not in tree:
            return _UNSET
        tree = tree[part]
    return tree


def explain_key(layers: Sequence[Layer], key: str) -> list[tuple[Layer, Any]]:
    """Every layer that sets the dotted ``key`` (``model.feature_dim``), lowest first, with the
    value it sets (for a section: the part of it the layer sets)."""
    out = []
    for layer in layers:
        value = _lookup(layer_dict(layer), key)
        if value is not _UNSET:
            out.append((layer, value))
    return out


def leaf_keys(conf: Any, prefix: str = "") -> list[str]:
    """The dotted keys of a config's leaves (values that are not sections), in order."""
    tree = conf if isinstance(conf, Mapping) and not isinstance(conf, DictConfig) else \
        OmegaConf.to_container(conf, resolve=True)
    out: list[str] = []
    for k, v in tree.items():
        if isinstance(v, Mapping) and v:
            out += leaf_keys(v, f"{prefix}{k}.")
        else:
            out.append(f"{prefix}{k}")
    return out


def _show(value: Any) -> str:
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value, resolve=True)
    if isinstance(value, str):
        return repr(value) if value == "" else value
    if isinstance(value, bool) or value is None:
        return str(value).lower() if value is not None else "null"
    return str(value)


def format_explanation(key: str, value: Any, hits: Sequence[tuple[Layer, Any]]) -> str:
    """``key = value``, then each layer that set it, lowest first: its name, source, value."""
    lines = [f"{key} = {_show(value)}"]
    name_w = max((len(layer.name) for layer, _ in hits), default=0)
    src_w = max((len(layer.source) for layer, _ in hits), default=0)
    for i, (layer, v) in enumerate(hits, 1):
        lines.append(f"  {i}. {layer.name:{name_w}}  {layer.source:{src_w}}  {_show(v)}".rstrip())
    if not hits:
        lines.append("  (set by no layer)")
    return "\n".join(lines)


def relative_source(path: str | Path) -> str:
    """``path`` relative to the suite's root when inside it, else as given."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(_ROOT))
    except ValueError:
        return str(path)


def source_of(obj: Any) -> str:
    """``<file> <name>`` of a class or function (the file relative to the suite's root)."""
    try:
        file = inspect.getsourcefile(obj) or ""
    except TypeError:
        file = getattr(sys.modules.get(getattr(obj, "__module__", ""), None), "__file__", "")
    name = getattr(obj, "__qualname__", type(obj).__name__)
    return f"{relative_source(file)} {name}" if file else name
