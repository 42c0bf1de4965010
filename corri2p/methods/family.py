"""A method family: everything a kind of method needs, in one module.

A family module (``corri2p/methods/corri2p.py``, ``corri2p/methods/deepi2p.py``, or a module
of your own beside your config, docs/ADDING_A_METHOD.md) defines one :class:`Family` named
``FAMILY``:

- the network: ``model_conf`` (a dataclass: the ``model`` section of the training config),
  ``build(model_conf) -> nn.Module`` and ``profiles`` (per profile, a layer over the training
  config, e.g. a smaller network at ``cpu``);
- training: ``loss(out, batch, loss_conf, generator) -> (loss, parts)`` with ``loss_conf``
  (the ``loss`` section) and ``validate(model, loader, device, train_conf) -> dict``;
- inference: ``pipelines``, name -> :class:`Pipeline` (the first is the default): a function
  ``run(out, ctx, options, rng) -> row`` (see :mod:`corri2p.methods.predict` for ``out``,
  ``ctx`` and ``row``) with its options dataclass, an optional ``check(options)`` that
  raises on a bad option value before any work starts, and optionally the ``fields`` its rows
  hold (checked on the first test pair with untrained networks before anything trains:
  ``corri2p.methods.predict.check_contract``);
- ``version``: bumped with a change meant to move what its networks compute or how they
  train (their trained networks then stop applying); a change that moves nothing needs no
  bump (:mod:`corri2p.bench.netprobe` checks that);
- protocols (:data:`PROTOCOLS`): ``corrected`` is the family's defaults; every other protocol
  is a :class:`ProtocolLayer` in ``protocols``, layers over the training config (all
  profiles, then per profile) and over each pipeline's options (``official``: what the
  official code does, docs/METHODS.md "Two protocols").

A method is then a YAML config that names its family (:mod:`corri2p.methods.config`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from ..catalog import DEFAULT_PROTOCOL, PROTOCOLS

__all__ = ["PROTOCOLS", "DEFAULT_PROTOCOL", "Pipeline", "ProtocolLayer", "Family"]


@dataclass(frozen=True)
class Pipeline:
    """An inference pipeline: ``run(out, ctx, options, rng) -> row`` and its options."""

    run: Callable[..., dict]
    options: type  # dataclass: every option and its default
    check: Callable[[Any], None] | None = None  # raises Corri2pError on a bad value
    doc: str = ""
    # the optional predictions fields its rows hold besides T_est (corri2p.methods.predict
    # .ROW_FIELDS), checked on the first pair before training; None: whatever the first row
    # holds (then every row holds the same)
    fields: tuple[str, ...] | None = None


@dataclass(frozen=True)
class ProtocolLayer:
    """What a protocol changes in a family: ``train`` (a layer over the training config at
    every profile), ``profiles`` (per profile), ``datasets`` (per kind of prepared data,
    ``kitti`` or ``nuscenes``, then per profile: where the official code's settings differ
    between its datasets) and ``options`` (pipeline name -> a layer over its options)."""

    train: Mapping[str, Any] = field(default_factory=dict)
    profiles: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    doc: str = ""
    datasets: Mapping[str, Mapping[str, Mapping[str, Any]]] = field(default_factory=dict)


@dataclass(frozen=True)
class Family:
    """See the module doc."""

    name: str
    description: str
    model_conf: type
    build: Callable[[Any], Any]
    loss: Callable[..., tuple[Any, dict]]
    loss_conf: type
    validate: Callable[..., dict]
    pipelines: Mapping[str, Pipeline]
    profiles: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    protocols: Mapping[str, ProtocolLayer] = field(default_factory=dict)
    # the version of what the family's networks compute: bump it with a change meant to move
    # their outputs or training (the shipped networks then stop applying until retrained);
    # a change that moves nothing needs no bump (corri2p.bench.netprobe checks that)
    version: int = 1

    def protocol(self, name: str) -> ProtocolLayer:
        """The layers of protocol ``name`` (none for ``corrected``, the family's defaults)."""
        from ..errors import Corri2pError

        if name not in PROTOCOLS:
            raise Corri2pError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}")
        return self.protocols.get(name, ProtocolLayer())

    @property
    def default_pipeline(self) -> str:
        return next(iter(self.pipelines))

    def options(self, pipeline: str = "", *layers: Any) -> dict[str, Any]:
        """The options of ``pipeline``: its defaults with ``layers`` (dicts) merged on top; a
        key the options do not have, or a bad value, raises (one line)."""
        from ..conf import build_conf, conf_to_dict
        from ..errors import ConfigError, Corri2pError

        pipe = self.pipeline(pipeline)
        try:
            conf = build_conf(pipe.options, *layers, struct=False)
        except ConfigError as e:
            raise Corri2pError(f"options: {e.detail}; valid: "
                               f"{', '.join(f.name for f in fields(pipe.options))}") from None
        if pipe.check is not None:
            pipe.check(conf)
        return conf_to_dict(conf)

    def run(self, pipeline: str, out: dict, ctx: dict, options: dict[str, Any] | None,
            rng: Any) -> dict:
        """Run ``pipeline`` on one pair's outputs with ``options`` over its defaults."""
        return self.pipeline(pipeline).run(out, ctx, self.options(pipeline, options or {}), rng)

    def pipeline(self, name: str = "") -> Pipeline:
        from ..errors import Corri2pError

        name = name or self.default_pipeline
        if name not in self.pipelines:
            raise Corri2pError(f"family {self.name}: unknown pipeline {name!r}; known: "
                               f"{', '.join(self.pipelines)}")
        return self.pipelines[name]
