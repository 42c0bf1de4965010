"""Networks: encoders, fusion, decoders and heads as slots, and the registered models."""

from . import corri2p as _corri2p  # noqa: F401  (registers "corri2p")
from . import deepi2p as _deepi2p  # noqa: F401  (registers "deepi2p")
from .conf import FusionConf, ImageEncoderConf, ModelConf, PointEncoderConf
from .registry import build_model, model_names, register_model

__all__ = [
    "ModelConf",
    "ImageEncoderConf",
    "PointEncoderConf",
    "FusionConf",
    "build_model",
    "model_names",
    "register_model",
]
