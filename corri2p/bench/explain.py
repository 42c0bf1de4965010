"""``benchmark/run.py --explain KEY``: the value a run would use for ``KEY`` and every layer
that set it, lowest first (:mod:`corri2p.provenance`), without running anything.

Three kinds of key:

- a bench key (``jobs``, ``dataset``, ``net``...): ``BenchConf`` defaults, the bench preset,
  the command line's flags (``--jobs 1``), its ``key=value`` overrides;
- ``net.<network>.<key>``: a training key of a network of the run, once per protocol the run
  trains it under (``<network>@<protocol>``): the layers of
  :func:`corri2p.methods.network_train_layers`, with the zoo's layer (``zoo/zoo.yaml``) and
  each bench layer's ``net.<network>`` on top;
- ``method.<name>.<option>`` (``<name>`` or ``<name>@<protocol>``): a pipeline option of a
  method of the run, once per protocol: :meth:`corri2p.methods.Method.option_layers`, with
  each bench layer's ``method.<name>`` then ``method.<name>@<protocol>`` on top.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ..conf import conf_to_dict
from ..errors import Corri2pError, did_you_mean
from ..provenance import (
    Layer,
    explain_key,
    format_explanation,
    layer_dict,
    leaf_keys,
    relative_source,
)
from .harness import (
    BenchConf,
    bench_conf_layers,
    build_bench_conf,
    plan_benchmark,
    prepared_folder,
)
from .netcache import zoo_train_layer
from .netzoo import zoo_root, zoo_spec

__all__ = ["explain"]

_UNSET = object()


def explain(key: str, preset: str = "", overrides: Sequence[str] = (), **values: Any) -> str:
    """The explanation of ``key`` under the run of ``preset``, ``overrides`` and ``values``
    (as :func:`corri2p.bench.harness.build_bench_conf` takes them); see the module doc."""
    conf = build_bench_conf(preset, overrides, **values)
    layers = bench_conf_layers(preset, overrides, **values)  # the very layers it merged
    head, _, rest = key.partition(".")
    if head == "net" and "." in rest:
        return _explain_net(conf, layers, *rest.split(".", 1))
    if head == "method" and "." in rest:
        return _explain_method(conf, layers, *rest.split(".", 1))
    value = OmegaConf.select(conf, key, default=_UNSET)
    if value is _UNSET:
        valid = leaf_keys(OmegaConf.structured(BenchConf))
        raise Corri2pError(f"--explain: unknown key {key!r}{did_you_mean(key, valid)}; valid: "
                           f"{', '.join(valid)}, net.<network>.<training key>, "
                           "method.<method>.<option>")
    return format_explanation(key, value, explain_key(layers, key))


def _sublayers(layers: Sequence[Layer], section: str, name: str) -> list[Layer]:
    """Each bench layer's ``<section>.<name>`` as a layer of its own (where it sets any)."""
    out = []
    for layer in layers:
        sub = layer_dict(layer).get(section) or {}
        value = sub.get(name) if isinstance(sub, Mapping) else None
        if value:
            source = layer.source
            if layer.name == "command line":  # the overrides of this section only
                source = " ".join(o for o in source.split(" ")
                                  if o.startswith((f"{section}.{name}.", f"{section}.{name}=")))
            out.append(Layer(f"{layer.name}: {section}.{name}", source, value))
    return out


def _run_data(conf: DictConfig) -> str:
    """The prepared folder the run would use (not made here)."""
    return str(conf.data) if conf.data else str(prepared_folder(conf))


def _explain_net(conf: DictConfig, layers: Sequence[Layer], network: str, key: str) -> str:
    from ..methods import network_train_conf, network_train_layers
    from ..methods.networks import data_image_hw
    from ..train.conf import merge_train_layers

    plan = plan_benchmark(conf)
    uses: dict[str, tuple[Any, str]] = {}  # protocol -> (method, role), first method each
    for m in plan.methods:
        for role in m.networks():
            if m.network_name(role) == network:
                uses.setdefault(m.protocol, (m, role))
    if not uses:
        nets = sorted({m.network_name(r) for m in plan.methods for r in m.networks()})
        raise Corri2pError(f"--explain: net.{network}: no method of this run trains network "
                           f"{network!r}{did_you_mean(network, nets)}; its networks: "
                           f"{', '.join(nets)}")
    data = _run_data(conf)
    spec = zoo_spec(zoo_root(conf.zoo)) if conf.networks == "zoo" else None
    net_layers = _sublayers(layers, "net", network)
    blocks = []
    for protocol, (m, role) in uses.items():
        top = list(net_layers)
        zlayer: dict[str, Any] = {}
        if spec is not None:
            zoo = zoo_train_layer(spec, conf, network, protocol)
            zlayer = zoo.values
            top.insert(0, zoo)
        tlayers = network_train_layers(m, conf.profile, data, top, role)
        tconf = merge_train_layers(tlayers)
        run_layer = conf_to_dict(OmegaConf.merge(zlayer, dict(conf.net).get(network) or {}))
        if conf_to_dict(tconf) != conf_to_dict(network_train_conf(m, conf.profile, data,
                                                                  run_layer, role)):
            raise Corri2pError("internal: the explained layers of "
                               f"{network}@{protocol} no longer merge to its training config")
        value = OmegaConf.select(tconf, key, default=_UNSET)
        if value is _UNSET:
            valid = leaf_keys(tconf)
            raise Corri2pError(f"--explain: net.{network}.{key}: unknown training key"
                               f"{did_you_mean(key, valid)}; valid: {', '.join(valid)}")
        hits = explain_key(tlayers, key)
        text = format_explanation(f"net.{network}.{key} ({network}@{protocol})", value, hits)
        if any(layer.name.startswith("zoo ") for layer, _ in hits):
            text += ("\n  (the zoo's layer applies where the zoo holds an entry of this config "
                     "for the run's data and code;\n  otherwise the run trains the network here "
                     "without it)")
        if key in ("model", "model.image_hw") and data_image_hw(data) is None:
            text += (f"\n  (the data folder {relative_source(data)} is not prepared yet: "
                     "once it is, its image size sets model.image_hw)")
        blocks.append(text)
    return "\n\n".join(blocks)


def _explain_method(conf: DictConfig, layers: Sequence[Layer], name: str, option: str) -> str:
    plan = plan_benchmark(conf)
    specs = [m for m in plan.methods if name in (m.name, m.config_name)]
    if not specs:
        names = sorted({m.config_name for m in plan.methods} | {m.name for m in plan.methods})
        raise Corri2pError(f"--explain: method.{name}: no method of this run is {name!r}"
                           f"{did_you_mean(name, names)}; its methods: {', '.join(names)}")
    blocks = []
    for m in specs:
        top = _sublayers(layers, "method", m.config_name)
        if m.name != m.config_name:
            top += _sublayers(layers, "method", m.name)
        olayers = m.option_layers(top)
        options = m.options(top)
        if options != plan.options[m.name]:
            raise Corri2pError(f"internal: the explained layers of {m.name} no longer merge "
                               "to its options")
        if option not in options:
            raise Corri2pError(f"--explain: method.{name}.{option}: unknown option of "
                               f"{m.name}{did_you_mean(option, options)}; valid: "
                               f"{', '.join(options)}")
        blocks.append(format_explanation(f"method.{m.name}.{option}", options[option],
                                         explain_key(olayers, option)))
    return "\n\n".join(blocks)
