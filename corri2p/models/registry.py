"""Model registry: ``@register_model("name")`` on a class whose ``__init__`` takes a model
config; ``build_model(conf)`` builds ``conf.name``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from torch import nn

from ..errors import Corri2pError

__all__ = ["register_model", "build_model", "model_names", "MODELS"]

MODELS: dict[str, Callable[[Any], nn.Module]] = {}


def register_model(name: str) -> Callable:
    """Class decorator adding a model under ``name`` (a second registration of a name fails)."""

    def deco(cls):
        if name in MODELS and MODELS[name] is not cls:
            raise ValueError(f"model {name!r} is already registered")
        MODELS[name] = cls
        return cls

    return deco


def model_names() -> list[str]:
    return sorted(MODELS)


def build_model(conf: Any) -> nn.Module:
    """Build the registered model ``conf.name`` from its config."""
    name = conf["name"] if isinstance(conf, dict) else conf.name
    if name not in MODELS:
        raise Corri2pError(f"unknown model {name!r}; known: {', '.join(model_names())}")
    return MODELS[name](conf)
