"""Methods as configs: one YAML file per method, discovered by name.

A method is ``<name>.yaml`` in ``corri2p/configs/methods/`` (the shipped methods) or in a
folder of your own (``--method-dir DIR``, or the environment variable ``CORRI2P_METHOD_PATH``,
folders joined by ``:``). Its keys (:class:`MethodConf`)::

    family: corri2p            # the family module: corri2p/methods/<family>.py, or
                               #   <family>.py beside this config (a family of your own)
    pipeline: correspondence   # one of the family's pipelines (default: its first)
    groups: [table1, table4]   # what --methods table1 selects and which tables show it
    label: My method           # how tables print it (the shipped ones': corri2p/report/paper.yaml)
    options: {solver: pnp_default}       # pipeline options (checked against the pipeline)
    network:                   # the trained network: a layer over the family's training config
      name: corri2p_desc       #   run-folder name, and the NAME of net.NAME.key=value overrides
      train: {loss: {det_weight: 0}}     #   at every profile
      profiles: {cpu: {num_points: 1024}}  # per profile
    score_network: {name: corri2p}       # optional: a second network whose overlap scores
                                         #   replace the first one's (Table II's Score rows)
    protocols: [corrected, official]     # the protocols it runs under (default: corrected)
    by_protocol:               # optional: what this method changes under a protocol, over the
      official:                #   family's own layers for it (Family.protocols)
        options: {solver: inverse_projection_2d_reference}
        network: {train: {...}, profiles: {...}}

Under a protocol other than ``corrected`` a method is named ``<name>@<protocol>``
(:meth:`Method.under`). Layers, lowest first: options = the pipeline's defaults, the family's
layer of the protocol, the config's ``options``, its ``by_protocol.<p>.options``, overrides; a
training config = the family's defaults and profile, the family's layers of the protocol (all
profiles, then the profile), the config's ``network.train`` and ``network.profiles``, its
``by_protocol.<p>.network`` (role ``network`` only), the data's image size, overrides. So a
config's own key wins over the protocol's (a shipped config sets none that a protocol sets).
:meth:`Method.option_layers` and :func:`network_train_layers` give these lists as named layers
(:mod:`corri2p.provenance`), which ``options`` and ``network_train_conf`` merge and
``--explain KEY`` prints (docs/METHODS.md "Where a value comes from").

Methods whose networks resolve to the same training config share one training run. Every key
is checked when the config is loaded (the training layers too: ``network_train_conf`` is built
at every profile), and every option against its pipeline (and solver), so a typo fails in
seconds with one line naming the key and the valid ones. ``network_train_conf`` gives a
method's training config (``corri2p.methods.networks`` documents its layers).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ..catalog import (
    _UNIONS,
    DATA_KINDS,
    ENV,
    GROUPS,
    PROFILES,
    SLOW_GROUP,
    ListedConfig,
    MethodConf,
    Methods,
    NetworkConf,
    ProtocolConf,
    config_networks,
    describe_methods,
    method_configs_dir,
    method_dirs,
    read_configs,
)
from ..conf import above, at_least, between, build_conf, check_bounds
from ..errors import ConfigError, Corri2pError
from ..logs import get_logger
from ..provenance import Layer, plain, relative_source, source_of
from .family import DEFAULT_PROTOCOL, PROTOCOLS, Family

__all__ = ["GROUPS", "PROFILES", "SLOW_GROUP", "ENV", "ProtocolConf", "ListedConfig",
           "Methods", "BUILTIN_FAMILIES", "NetworkConf", "MethodConf", "Method",
           "method_configs_dir", "method_dirs", "load_family", "load_method", "load_methods",
           "select",
           "describe_methods", "read_configs", "network_train_conf", "network_train_layers",
           "explain_train_key", "data_image_hw", "data_kind", "train_seed"]

BUILTIN_FAMILIES = ("corri2p", "deepi2p")

log = get_logger(__name__)


@dataclass(frozen=True)
class Method:
    """A loaded method: its name (the file's stem), config, family and where both came from."""

    name: str
    conf: DictConfig
    family: Family
    path: Path
    family_path: str = ""  # the family module's file, for a family outside the package
    protocol: str = DEFAULT_PROTOCOL

    @property
    def config_name(self) -> str:
        """The config's name (the file's stem), whatever the protocol."""
        return self.path.stem

    @property
    def family_name(self) -> str:
        return self.family.name

    def under(self, protocol: str) -> Method:
        """This method under ``protocol``: named ``<name>@<protocol>`` unless ``corrected``."""
        from dataclasses import replace

        if protocol not in PROTOCOLS:
            raise Corri2pError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")
        if protocol not in self.conf.protocols:
            raise Corri2pError(f"method {self.config_name} ({self.path}) does not run under "
                               f"protocol {protocol!r}; its protocols: "
                               f"{', '.join(self.conf.protocols)}")
        name = self.config_name if protocol == DEFAULT_PROTOCOL else \
            f"{self.config_name}@{protocol}"
        return replace(self, name=name, protocol=protocol)

    def _protocol_conf(self) -> Any:
        return self.conf.by_protocol.get(self.protocol) if self.conf.by_protocol else None

    @property
    def pipeline(self) -> str:
        return self.conf.pipeline or self.family.default_pipeline

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self.conf.groups)

    @property
    def label(self) -> str:
        return self.conf.label or self.name

    def networks(self) -> dict[str, NetworkConf]:
        """``{"network": ..., "score_network": ...}`` (the second only when set)."""
        return config_networks(self.conf)

    def network_name(self, role: str = "network") -> str:
        return self.networks()[role].name or self.family.name

    def options(self, overrides: dict[str, Any] | Sequence[Layer] | None = None
                ) -> dict[str, Any]:
        """The pipeline's options: the layers of :meth:`option_layers` merged; every key and
        value checked (a typo raises naming the method and the key)."""
        layers = self.option_layers(overrides)
        try:  # the first layer is the pipeline's defaults, which Family.options starts from
            return self.family.options(self.pipeline, *(layer.values for layer in layers[1:]))
        except Corri2pError as e:
            raise Corri2pError(f"method {self.name} ({self.path}): {e}") from None

    def option_layers(self, overrides: dict[str, Any] | Sequence[Layer] | None = None
                      ) -> list[Layer]:
        """The layers of the pipeline's options, lowest first: its defaults, the family's
        layer of the protocol, the config's ``options``, its ``by_protocol.<p>.options``, then
        ``overrides`` (a dict, or named layers as given)."""
        pconf = self._protocol_conf()
        fam, here = _family_file(self), relative_source(self.path)
        layers = [Layer("pipeline defaults", source_of(self.family.pipeline(self.pipeline)
                                                       .options),
                        self.family.pipeline(self.pipeline).options),
                  Layer(f"Family.protocols.{self.protocol}.options", fam,
                        dict(self.family.protocol(self.protocol).options.get(self.pipeline,
                                                                             {}))),
                  Layer("options", here, dict(self.conf.options))]
        if pconf is not None:
            layers.append(Layer(f"by_protocol.{self.protocol}.options", here,
                                dict(pconf.options)))
        if isinstance(overrides, Mapping) or overrides is None:
            layers.append(Layer("overrides", "", dict(overrides or {})))
        else:
            layers += list(overrides)
        return layers

    def ref(self) -> tuple[str, str]:
        """What a worker process needs to load the family again (name, module file)."""
        return self.family.name, self.family_path


def load_family(name: str, module_path: str | Path = "") -> Family:
    """The family ``name``: ``corri2p.methods.<name>`` for a built-in family, else the module
    file ``module_path`` (imported once per process and content); its ``FAMILY`` attribute."""
    if not module_path:
        if name not in BUILTIN_FAMILIES:
            raise Corri2pError(f"unknown family {name!r}; built in: {', '.join(BUILTIN_FAMILIES)}"
                               f" (a family of your own is <family>.py beside its config)")
        module = importlib.import_module(f"{__package__}.{name}")
    else:
        path = Path(module_path).resolve()
        try:  # keyed by content too: an edited module is imported again in the same process
            digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        except OSError as e:
            raise Corri2pError(f"{path}: cannot be read as a family module ({e})") from None
        mod_name = f"corri2p_family_{name}_{abs(hash(str(path))):x}_{digest}"
        module = sys.modules.get(mod_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(mod_name, path)
            if spec is None or spec.loader is None:
                raise Corri2pError(f"{path}: cannot be imported as a family module")
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module
            try:
                spec.loader.exec_module(module)
            except Exception as e:  # the contributor's code: one line naming the file
                del sys.modules[mod_name]
                raise Corri2pError(f"{path}: the family module fails to import: "
                                   f"{type(e).__name__}: {e}".splitlines()[0]) from e
    family = getattr(module, "FAMILY", None)
    if not isinstance(family, Family):
        raise Corri2pError(f"{getattr(module, '__file__', name)}: defines no FAMILY "
                           "(a corri2p.methods.family.Family)")
    if family.name != name:
        raise Corri2pError(f"{module.__file__}: FAMILY.name is {family.name!r}, not {name!r}")
    return family


def load_method(path: str | Path, check_training: bool = True) -> Method:
    """Load and check one method config (see module doc); the method under the first of its
    protocols (``corrected`` unless it runs under ``official`` only).

    ``check_training=False`` skips building every training config of every protocol, role and
    profile (the check that finds a bad training key before anything trains): for a process
    that runs a method another process has already loaded (the harness's prediction jobs)."""
    path = Path(path)
    try:
        raw = OmegaConf.load(path)
    except Exception as e:  # yaml errors of several types
        raise Corri2pError(f"{path}: not a YAML method config ({str(e).splitlines()[0]})") from e
    try:
        conf = build_conf(MethodConf, raw, struct=False)
    except ConfigError as e:
        raise Corri2pError(f"{path}: {e.detail}; valid keys: "
                           f"{', '.join(OmegaConf.structured(MethodConf))}") from None
    if not conf.family:
        raise Corri2pError(f"{path}: no family (e.g. family: corri2p)")
    bad = [g for g in conf.groups if g not in GROUPS or g == "all"]
    if bad:
        raise Corri2pError(f"{path}: groups: unknown group {bad[0]!r}; valid: "
                           f"{', '.join(g for g in GROUPS if g != 'all')}")
    for where, names in (("protocols", list(conf.protocols)),
                         ("by_protocol", list(conf.by_protocol))):
        bad = [p for p in names if p not in PROTOCOLS]
        if bad:
            raise Corri2pError(f"{path}: {where}: unknown protocol {bad[0]!r}; valid: "
                               f"{', '.join(PROTOCOLS)}")
    if not conf.protocols:
        raise Corri2pError(f"{path}: protocols: empty (e.g. protocols: [corrected])")
    unused = [p for p in conf.by_protocol if p not in conf.protocols]
    if unused:
        raise Corri2pError(f"{path}: by_protocol.{unused[0]}: the method does not run under "
                           f"it (protocols: {', '.join(conf.protocols)})")
    family_path = ""
    if conf.family not in BUILTIN_FAMILIES:
        local = path.parent / f"{conf.family}.py"
        if not local.is_file():
            raise Corri2pError(f"{path}: family {conf.family!r} is neither built in "
                               f"({', '.join(BUILTIN_FAMILIES)}) nor a module {local}")
        family_path = str(local.resolve())
    family = load_family(conf.family, family_path)
    method = Method(path.stem, conf, family, path, family_path)
    family.pipeline(method.pipeline)  # an unknown pipeline raises
    nets = [(role, net) for role, net in method.networks().items()] + [
        (f"by_protocol.{p}.network", pc.network) for p, pc in conf.by_protocol.items()]
    for role, net in nets:
        bad = sorted(set(net.profiles) - set(PROFILES))
        if bad:
            raise Corri2pError(f"{path}: {role}.profiles: unknown profile {bad[0]!r}; valid: "
                               f"{', '.join(PROFILES)}")
        for where, layer in [(f"{role}.train", net.train)] + [
                (f"{role}.profiles.{k}", v) for k, v in net.profiles.items()]:
            if layer is not None and not isinstance(layer, Mapping):
                raise Corri2pError(f"{path}: {where}: must be keys (a mapping), got {layer!r}")
    for protocol in conf.protocols:
        variant = method.under(protocol)
        variant.options()  # every option checked now, not after training
        if not check_training:
            continue
        for role in method.networks():
            for profile in PROFILES:  # every training key checked now, at every profile
                base = network_train_conf(variant, profile, role=role)
                _check_dataset_layers(variant, profile, base)
    return method.under(conf.protocols[0])  # (a method of the official protocol only: @official)


def _check_dataset_layers(method: Method, profile: str, base: DictConfig) -> None:
    """The family's per-data-kind layers of ``method``'s protocol (``ProtocolLayer.datasets``):
    known kinds and profiles, and keys of the training config (checked without data, so that a
    typo fails before anything trains, not when data of that kind comes)."""
    datasets = method.family.protocol(method.protocol).datasets
    where = f"{_family_file(method)}: Family.protocols.{method.protocol}.datasets"
    for kind, by_profile in datasets.items():
        if kind not in DATA_KINDS:
            raise Corri2pError(f"{where}: unknown data kind {kind!r}; known: "
                               f"{', '.join(DATA_KINDS)}")
        bad = sorted(set(by_profile or {}) - set(PROFILES))
        if bad:
            raise Corri2pError(f"{where}.{kind}: unknown profile(s) {', '.join(bad)}; known: "
                               f"{', '.join(PROFILES)}")
        layer = (by_profile or {}).get(profile)
        if layer:
            try:
                OmegaConf.merge(base, layer)
            except Exception as e:  # omegaconf's key and type errors
                raise Corri2pError(f"{where}.{kind}.{profile}: {str(e).splitlines()[0]}"
                                   ) from None


def load_methods(extra_dirs: Iterable[str | Path] = (), check_training: bool = True,
                 strict: bool = False) -> Methods:
    """Every shipped method and every one of ``extra_dirs`` (and ``$CORRI2P_METHOD_PATH``), by
    name; the shipped ones first, each folder's in name order. Two configs of one name raise.
    A config of ``extra_dirs`` that fails to load is left out, its error kept in ``.broken``
    (:func:`select` raises it when the method is asked for by name, and warns of it
    otherwise); with ``strict``, or for a shipped config, it raises.
    ``check_training``: as :func:`load_method` (False: listing only)."""
    out = Methods()
    shipped = method_configs_dir().resolve()
    for d in method_dirs(extra_dirs):
        for path in sorted(d.glob("*.yaml")):
            if path.stem in GROUPS:
                raise Corri2pError(f"{path}: a method cannot be named like the group "
                                   f"{path.stem!r}")
            if path.stem in out or path.stem in out.broken:
                first = out[path.stem].path if path.stem in out else "another folder"
                raise Corri2pError(f"{path}: method {path.stem!r} is also defined by {first}")
            try:
                out[path.stem] = load_method(path, check_training=check_training)
            except Corri2pError as e:
                if strict or d.resolve() == shipped:
                    raise
                out.broken[path.stem] = str(e)
    _check_seed_of(out)
    return out


def _check_seed_of(methods: Methods) -> None:
    """A ``seed_of`` names a loaded method of the same family and pipeline that is itself no
    other's seed, and a network trained at another seed (``network.train.seed``)."""
    for m in methods.values():
        base = str(m.conf.get("seed_of") or "")
        if not base:
            continue
        where = f"{m.path}: seed_of"
        b = methods.get(base)
        if b is None:
            raise Corri2pError(f"{where}: no method {base!r}")
        if b.conf.get("seed_of"):
            raise Corri2pError(f"{where}: {base!r} is itself a seed of {b.conf.seed_of!r}")
        if (b.family.name, b.conf.pipeline) != (m.family.name, m.conf.pipeline):
            raise Corri2pError(f"{where}: {base!r} is another family or pipeline")
        if train_seed(m) == train_seed(b):
            raise Corri2pError(f"{where}: its network trains at {base!r}'s seed "
                               f"{train_seed(b)} (set network.train.seed)")


def train_seed(m: Method, role: str = "network") -> int:
    """The training seed a method's config gives its network ``role`` (0 by default)."""
    return int((m.networks()[role].train or {}).get("seed", 0))


def _in_group(m: Method, group: str) -> bool:
    if SLOW_GROUP in m.groups and group != SLOW_GROUP:
        return False
    if group == "all" or group in m.groups:
        return True
    return any(g in m.groups for g in _UNIONS.get(group, ()))


def select(names_or_groups: Iterable[str], methods: dict[str, Method]) -> list[Method]:
    """Resolve method names and group names (comma-separated entries allowed) into the
    methods, each once, in the order first asked for; an unknown token raises."""
    out: dict[str, Method] = {}
    for entry in names_or_groups:
        for token in (t.strip() for t in str(entry).split(",")):
            if not token:
                continue
            if token in GROUPS:
                found = [m for m in methods.values() if _in_group(m, token)]
            elif token in methods:
                found = [methods[token]]
            elif token.partition("@")[0] in methods:
                raise Corri2pError(f"{token!r}: select the method {token.partition('@')[0]!r} "
                                   f"and its protocols with protocols=[...] (e.g. "
                                   f"protocols=[{token.partition('@')[2] or 'official'}])")
            elif token in getattr(methods, "broken", {}):
                raise Corri2pError(methods.broken[token])
            else:
                from ..errors import did_you_mean

                raise Corri2pError(f"unknown method or group {token!r}"
                                   f"{did_you_mean(token, [*GROUPS, *methods])}; groups: "
                                   f"{', '.join(GROUPS)}; methods: {', '.join(methods)} "
                                   "(benchmark/run.py --list-methods)")
            for m in found:
                out.setdefault(m.name, m)
    if not out:
        raise Corri2pError("no method selected")
    for name, err in getattr(methods, "broken", {}).items():  # not asked for by name
        log.warning("method %s left out: %s", name, err)
    return list(out.values())


TrainOverrides = Iterable[str | Layer] | Mapping[str, Any]


def network_train_conf(method: Method, profile: str, data_dir: str = "",
                       overrides: TrainOverrides = (), role: str = "network") -> DictConfig:
    """The frozen training config of ``method``'s network ``role`` (``network`` or
    ``score_network``) at ``profile`` on ``data_dir``: the layers of
    :func:`network_train_layers` merged (see module doc); ``overrides``: ``key=value``
    strings, a nested dict, or named :class:`Layer` s (a bench's zoo and ``net.<name>``)."""
    layers, strings = _method_train_layers(method, profile, data_dir, overrides, role)
    key = json.dumps([method.family.name, method.family_path, profile,
                      [plain(layer.values) for layer in layers], strings], sort_keys=True,
                     default=str)
    if key not in _TRAIN_CONFS:
        where = _train_where(method, role)
        from ..train.conf import merge_train_layers, train_conf_layers

        tconf = merge_train_layers(train_conf_layers(method.family, profile, *layers,
                                                     overrides=strings, where=where), where)
        check_bounds(tconf, TRAIN_BOUNDS, f"{where}: ")
        _TRAIN_CONFS[key] = tconf
    return _TRAIN_CONFS[key]


def network_train_layers(method: Method, profile: str, data_dir: str = "",
                         overrides: TrainOverrides = (), role: str = "network") -> list[Layer]:
    """The layers :func:`network_train_conf` merges, lowest first, each named with where it
    is written (``--explain KEY`` prints them): the trainer's and the family's defaults, the
    profile preset, ``Family.profiles``, the family's layers of the protocol (all profiles,
    the profile, the data folder's kind at the profile), the config's ``network`` layers and
    its ``by_protocol`` ones, the data folder, the overrides."""
    from ..train.conf import train_conf_layers

    layers, strings = _method_train_layers(method, profile, data_dir, overrides, role)
    return train_conf_layers(method.family, profile, *layers, overrides=strings,
                             where=_train_where(method, role))


def explain_train_key(method: Method, profile: str, key: str, data_dir: str = "",
                      overrides: TrainOverrides = (), role: str = "network") -> str:
    """``key``'s value in the training config of :func:`network_train_conf` and every layer
    of :func:`network_train_layers` that set it (``benchmark/train.py --explain KEY``)."""
    from ..errors import did_you_mean
    from ..provenance import explain_key, format_explanation, leaf_keys

    layers = network_train_layers(method, profile, data_dir, overrides, role)
    conf = network_train_conf(method, profile, data_dir, overrides, role)
    value = OmegaConf.select(conf, key, default=_MISSING)
    if value is _MISSING:
        valid = leaf_keys(conf)
        raise Corri2pError(f"--explain: unknown training key {key!r}{did_you_mean(key, valid)}; "
                           f"valid: {', '.join(valid)}")
    label = f"{key} ({method.network_name(role)}@{method.protocol}, {profile})"
    return format_explanation(label, value, explain_key(layers, key))


_MISSING = object()


def _train_where(method: Method, role: str) -> str:
    return f"method {method.name} ({method.path}): {role} {method.network_name(role)}"


def _family_file(method: Method) -> str:
    """The file of the method's family module, relative to the suite's root."""
    if method.family_path:
        return relative_source(method.family_path)
    return relative_source(Path(__file__).resolve().parent / f"{method.family.name}.py")


def _method_train_layers(method: Method, profile: str, data_dir: str, overrides: TrainOverrides,
                         role: str) -> tuple[list[Layer], list[str]]:
    """The layers of ``method``'s training config above the family's (which
    :func:`corri2p.train.conf.train_conf_layers` adds below them), and the ``key=value``
    overrides."""
    net = method.networks()[role]
    proto = method.family.protocol(method.protocol)
    fam, here, p = _family_file(method), relative_source(method.path), method.protocol
    layers = [Layer(f"Family.protocols.{p}.train", fam, dict(proto.train)),
              Layer(f"Family.protocols.{p}.profiles.{profile}", fam,
                    dict(proto.profiles.get(profile) or {}))]
    kind = data_kind(data_dir) if data_dir and proto.datasets else None
    if kind is not None:
        layers.append(Layer(f"Family.protocols.{p}.datasets.{kind}.{profile}", fam,
                            dict((proto.datasets.get(kind) or {}).get(profile) or {})))
    elif data_dir and proto.datasets:  # a folder not prepared yet, or made elsewhere
        log.info("%s@%s: the kind of the data in %s is unknown, so the protocol's layers for "
                 "%s are not applied", method.name, p, data_dir, " / ".join(proto.datasets))
    layers += [Layer(f"{role}.train", here, dict(net.train or {})),
               Layer(f"{role}.profiles.{profile}", here, dict(net.profiles.get(profile) or {}))]
    pconf = method._protocol_conf()
    if pconf is not None and role == "network":
        layers += [Layer(f"by_protocol.{p}.network.train", here,
                         dict(pconf.network.train or {})),
                   Layer(f"by_protocol.{p}.network.profiles.{profile}", here,
                         dict(pconf.network.profiles.get(profile) or {}))]
    if data_dir:
        values: dict[str, Any] = {"data": str(data_dir)}
        hw = data_image_hw(data_dir)
        if hw is not None:  # the network is built for the data's images (nuScenes: 80x160)
            values["model"] = {"image_hw": list(hw)}
        layers.append(Layer("data folder", str(data_dir), values))
    if isinstance(overrides, Mapping):
        layers.append(Layer("overrides", "", dict(overrides)))
        return layers, []
    strings = []
    for o in overrides:
        if isinstance(o, Layer):
            layers.append(o)
        else:
            strings.append(o)
    return layers, strings


# the numeric keys of a training config (corri2p.train.conf.TrainConf) and their values
TRAIN_BOUNDS = {
    "num_points": at_least(0), "epochs": at_least(1), "batch_size": at_least(1),
    "lr": above(0), "lr_gamma": between(0, 1, open_lo=True), "lr_step_epochs": at_least(1),
    "lr_min": at_least(0), "num_workers": at_least(0), "seed": at_least(0),
    "max_steps_per_epoch": at_least(0), "stop_after_epochs": at_least(0),
    "threads": at_least(0), "jitter.brightness": between(0, 1), "jitter.contrast": between(0, 1),
    "jitter.saturation": between(0, 1), "jitter.hue": between(0, 0.5),
    "val.every_epochs": at_least(0), "val.max_pairs": at_least(0),
    "val.batch_size": at_least(1), "val.score_threshold": between(0, 1)}


# network_train_conf's results in this process, by their inputs: OmegaConf's merges cost a
# quarter of a second a config, and a run asks for the same config many times (every method
# that shares a network, the zoo's lookup, the checks of load_method). The configs are
# read-only, so sharing one is safe.
_TRAIN_CONFS: dict[str, DictConfig] = {}


def data_kind(data_dir: str | Path) -> str | None:
    """The kind of a prepared folder's data, ``kitti`` or ``nuscenes`` (the prep preset's
    ``dataset`` recorded in its files), None where its files do not say."""
    from ..data.pairs import PairFile

    for name in ("train.h5", "test.h5"):
        path = Path(data_dir) / name
        if path.is_file():
            with PairFile(path) as f:
                params = f.attrs.get("preset_params")
            kind = params.get("dataset") if isinstance(params, dict) else None
            return str(kind) if kind else None
    return None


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
