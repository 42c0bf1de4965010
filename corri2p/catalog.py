"""The method configs as files: their schema (:class:`MethodConf`), where they are found
(:func:`method_dirs`), the groups, and a listing read from the YAML alone
(:func:`read_configs`, :func:`describe_methods`) that imports no family and no torch, so
``benchmark/run.py --list-methods`` answers in a second or two. Loading a method (its family,
every option and training config checked) is :mod:`corri2p.methods.config`'s.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import DictConfig, OmegaConf

from .conf import build_conf
from .errors import Corri2pError

__all__ = ["PROTOCOLS", "DEFAULT_PROTOCOL", "PROFILES", "DATA_KINDS", "GROUPS", "SLOW_GROUP", "ENV",
           "NetworkConf", "ProtocolConf", "MethodConf", "Methods", "ListedConfig",
           "method_configs_dir", "method_dirs", "read_configs", "describe_methods",
           "config_networks"]

# the evaluation protocols (docs/METHODS.md "Two protocols"); corrected is the default
PROTOCOLS = ("corrected", "official")
DEFAULT_PROTOCOL = "corrected"
# the training profiles (corri2p.train.conf.PROFILES, which imports torch: checked in its tests)
PROFILES = ("paper", "cpu")
# the kinds of prepared data (a prep preset's `dataset`), which ProtocolLayer.datasets may name
DATA_KINDS = ("kitti", "nuscenes")

GROUPS = ("table1", "table2", "table3", "table4", "table5", "fig7", "ablations", "seeds",
          "reference", "all")
# groups whose members are the union of other groups (besides their explicit members)
_UNIONS = {"ablations": ("table2", "table3", "fig7")}
# a method of this group (hours on a CPU: the reference inverse projection) is selected by its
# name or by this group only, never by another group or by `all`
SLOW_GROUP = "reference"
ENV = "CORRI2P_METHOD_PATH"



@dataclass
class NetworkConf:
    name: str = ""  # default: the family's name
    train: dict[str, Any] = field(default_factory=dict)
    profiles: dict[str, Any] = field(default_factory=dict)


@dataclass
class ProtocolConf:
    options: dict[str, Any] = field(default_factory=dict)
    network: NetworkConf = field(default_factory=NetworkConf)  # its name is ignored


@dataclass
class MethodConf:
    family: str = ""
    pipeline: str = ""
    groups: list[str] = field(default_factory=list)
    label: str = ""
    description: str = ""
    options: dict[str, Any] = field(default_factory=dict)
    network: NetworkConf = field(default_factory=NetworkConf)
    score_network: Optional[NetworkConf] = None  # noqa: UP045 (OmegaConf needs Optional)
    protocols: list[str] = field(default_factory=lambda: [DEFAULT_PROTOCOL])
    by_protocol: dict[str, ProtocolConf] = field(default_factory=dict)
    # the method this one is at another training seed (its network's `train.seed`): its rows
    # join that method's in the seed spread (corri2p.report.seeds)
    seed_of: str = ""


def method_configs_dir() -> Path:
    """The shipped method configs: ``corri2p/configs/methods``."""
    return Path(__file__).resolve().parent / "configs" / "methods"


def method_dirs(extra: Iterable[str | Path] = ()) -> list[Path]:
    """The folders searched for method configs: the shipped ones' (:func:`method_configs_dir`),
    then ``extra``, then the folders of ``$CORRI2P_METHOD_PATH``."""
    env = [p for p in os.environ.get(ENV, "").split(os.pathsep) if p]
    dirs = [method_configs_dir(), *(Path(d) for d in extra), *(Path(d) for d in env)]
    out: list[Path] = []
    for d in dirs:
        if not d.is_dir():
            raise Corri2pError(f"{d}: no such method folder")
        if d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


class Methods(dict):
    """The loaded methods by name (a ``dict``), and in ``broken`` the error of each config that
    failed to load, by name: a broken config of a folder keeps only its own method out."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.broken: dict[str, str] = {}


@dataclass(frozen=True)
class ListedConfig:
    """A method config as :func:`read_configs` reads it for a listing: checked against
    :class:`MethodConf`, its family not imported (so its default pipeline is not known)."""

    conf: DictConfig
    path: Path

    @property
    def config_name(self) -> str:
        return self.path.stem

    @property
    def family_name(self) -> str:
        return self.conf.family

    @property
    def pipeline(self) -> str:
        return self.conf.pipeline or "default pipeline"

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self.conf.groups)

    def networks(self) -> dict[str, Any]:
        return config_networks(self.conf)

    def network_name(self, role: str = "network") -> str:
        return self.networks()[role].name or self.conf.family


def config_networks(conf: Any) -> dict[str, Any]:
    """A method config's networks by role: ``{"network": ..., "score_network": ...}`` (the
    second only when set)."""
    out = {"network": conf.network}
    if conf.score_network is not None:
        out["score_network"] = conf.score_network
    return out


def read_configs(extra_dirs: Iterable[str | Path] = ()) -> Methods:
    """Every method config of :func:`method_dirs`, by name, read for a listing (a
    :class:`ListedConfig` each; in seconds: no family is imported, no option or training
    config checked, which :func:`load_methods` does); a config that does not read is in
    ``.broken``."""
    out = Methods()
    for d in method_dirs(extra_dirs):
        for path in sorted(d.glob("*.yaml")):
            try:
                conf = build_conf(MethodConf, OmegaConf.load(path), struct=False)
                out.setdefault(path.stem, ListedConfig(conf, path))
            except Exception as e:  # yaml and omegaconf errors of several types
                out.broken[path.stem] = f"{path}: {(str(e).splitlines() or [type(e).__name__])[0]}"
    return out


def describe_methods(methods: Mapping[str, Any], width: int = 100,
                     labels: Mapping[str, str] | None = None) -> str:
    """Every method, one block each, at most ``width`` characters a line: its name and
    label (its config's, else ``labels``' for its name), then labelled lines: what it is
    (family / pipeline, networks, options), where it runs (groups, protocols) and its config
    when it is not a shipped one; the groups at the end."""
    import textwrap

    lines = []
    for m in methods.values():
        nets = m.network_name() + (f" + scores of {m.network_name('score_network')}"
                                   if "score_network" in m.networks() else "")
        opts = ", ".join(f"{k}={v}" for k, v in dict(m.conf.options).items()) or "defaults"
        label = m.conf.label or (labels or {}).get(m.config_name) or m.config_name
        lines.append(f"{m.config_name}: {label}")
        fields = [("method", f"{m.family_name} / {m.pipeline}; network {nets}"),
                  ("options", opts),
                  ("runs in", f"groups {' '.join(m.groups) or '-'}; protocols "
                              f"{' '.join(m.conf.protocols)}")]
        if Path(m.path).parent.resolve() != method_configs_dir().resolve():
            fields.append(("config", str(m.path)))
        for label, text in fields:
            lines += textwrap.wrap(text, width, initial_indent=f"    {label + ':':9}",
                                   subsequent_indent=" " * 13)
    broken = getattr(methods, "broken", {})
    for name, err in broken.items():
        lines += textwrap.wrap(f"{name}: left out: {err}", width, subsequent_indent=" " * 4)
    lines += ["", *textwrap.wrap("groups (--methods GROUP): " + ", ".join(GROUPS), width)]
    return "\n".join(lines)
