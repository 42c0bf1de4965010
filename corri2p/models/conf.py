"""Structured configs of the networks (OmegaConf dataclasses). The defaults are the paper's
KITTI setting; each family (``corri2p/methods/<family>.py``) adds its per-profile layers (the
smaller ``cpu`` network)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["ImageEncoderConf", "PointEncoderConf", "FusionConf", "ModelConf", "POINT_INITS",
           "SKIP_MODES", "CLUSTER_MEANS", "NetworkOptions", "network_options", "check_choice",
           "NEUTRAL_KEYS"]

POINT_INITS = ("default", "he_normal")
SKIP_MODES = ("bilinear", "nearest")
CLUSTER_MEANS = ("clamped", "official")

# Switches added after networks were trained, each at the value that keeps the earlier network
# (same parameters, same outputs): a training identity leaves a key out while it has this value
# (corri2p.train.trainer.train_identity), so adding a switch keeps every trained network's key
# (the zoo's entries, the harness's run folders); a network built from a config without the key
# gets this value (network_options).
NEUTRAL_KEYS: dict[str, Any] = {
    "model.attention_bias": True,
    "model.cluster_mean": "clamped",
    "model.interp_eps": 1e-8,
}


@dataclass
class ImageEncoderConf:
    name: str = "resnet"
    layers: list[int] = field(default_factory=lambda: [3, 4, 6, 3])  # ResNet34
    width: int = 64  # channels of the stem; stages have width x (1, 2, 4, 8)


@dataclass
class PointEncoderConf:
    name: str = "sonet"
    num_node_a: int = 256
    num_node_b: int = 256
    node_pool_factor: int = 8  # FPS over pool_factor x num_nodes random points
    k_ab: int = 32  # kNN of node_b among node_a clusters (official options.py: 16 with 128 nodes)
    k_interp: int = 3
    channels: list[int] = field(default_factory=lambda: [64, 256, 512])  # (Ca, Cb, Cg)


@dataclass
class FusionConf:
    mode: str = "softmax"  # softmax | mean | none
    hidden: int = 256  # hidden width of the I2PAF logit MLP


@dataclass
class ModelConf:
    """The network. Switches towards the official code (each default keeps today's network:
    same parameters after a seeded construction, same state_dict keys, same outputs):

    - ``point_init``: ``default`` (PyTorch's initialisation) or ``he_normal`` (official
      CorrI2P / DeepI2P ``layers_pc.py``: every convolution of the point layers gets
      ``w ~ N(0, sqrt(2 / fan_in))``, ``fan_in = in_channels x kernel elements``, and a zero
      bias; BatchNorm weight 1, bias 0), applied after construction, see
      :func:`corri2p.models.init.apply_point_init`;
    - ``head_bias`` (CorrI2P): False drops the bias of the last convolution of the four score
      and descriptor heads (official ``network.py``: ``bias=False`` there);
    - ``skip_mode`` (CorrI2P): how the /2 image map is resized to the /4 grid before the last
      decoder block, ``bilinear`` or ``nearest`` (official: ``F.interpolate(s2,
      scale_factor=0.5)``, nearest-neighbour, the pixel ``(2i, 2j)``);
    - ``attention_bias`` (CorrI2P): False drops the bias of the last convolution of the
      point-to-image attention logits (P2IAF, ``fusion.p2i.att_32/att_16``; official
      ``network.py``: ``img_32/16_attention_conv`` end in ``bias=False``). A per-node bias
      before the softmax over the nodes changes the function;
    - ``cluster_mean`` (SO-Net encoder): ``clamped`` (a node_a cluster's mean is
      ``sum / max(count, 1)``, an empty cluster keeps its node's position) or ``official``
      (``sum / (count + 1e-5)``, the count in float32, so an empty cluster's mean is 0:
      official ``pointnet2.py`` / DeepI2P ``networks_pc.py``);
    - ``interp_eps``: what the kNN interpolation adds to the sum of distances,
      ``w_j = 1 - d_j / (sum_l d_l + eps)`` (official ``upsample_by_interpolation``: 0);
    - ``head_hidden`` / ``head_dropout`` (DeepI2P): empty = two separate heads (frustum and grid)
      after the point decoder; non-empty = DeepI2P's own per-point classifier (official
      ``networks_united.py``): one shared PointNet ``[interp_a, interp_b, first, second] ->
      head_hidden -> 2 + h*w`` in place of the decoder's last per-point PointNet, each hidden
      layer conv + BN + ReLU + Dropout(``head_dropout``), its output split into frustum and
      grid logits (paper: 736 -> 256 -> 256 -> 2 + 80, dropout 0.5).
    """

    name: str = "corri2p"
    image_hw: list[int] = field(default_factory=lambda: [160, 512])
    feature_dim: int = 64  # official code: 64; paper text: c = 128
    stride: int = 4  # output grid stride of the image features
    image_encoder: ImageEncoderConf = field(default_factory=ImageEncoderConf)
    point_encoder: PointEncoderConf = field(default_factory=PointEncoderConf)
    fusion: FusionConf = field(default_factory=FusionConf)
    point_init: str = "default"  # default | he_normal (official)
    head_bias: bool = True  # False: no bias on the heads' last convolution (official)
    skip_mode: str = "bilinear"  # bilinear | nearest (official): the /2 -> /4 image skip
    attention_bias: bool = True  # False: no bias on the P2IAF logits' last conv (official)
    cluster_mean: str = "clamped"  # clamped | official: sum / (count + 1e-5), empty -> 0
    interp_eps: float = 1e-8  # added to the interpolation's distance sum (official: 0)
    head_hidden: list[int] = field(default_factory=list)  # DeepI2P: [] two heads; [256, 256]
    head_dropout: float = 0.0  # DeepI2P: dropout after each hidden layer of head_hidden


@dataclass(frozen=True)
class NetworkOptions:
    """The validated switches of :class:`ModelConf` (see there)."""

    point_init: str = "default"
    head_bias: bool = True
    skip_mode: str = "bilinear"
    attention_bias: bool = True
    cluster_mean: str = "clamped"
    interp_eps: float = 1e-8
    head_hidden: tuple[int, ...] = ()
    head_dropout: float = 0.0


def _get(conf: Any, key: str, default: Any) -> Any:
    """``conf.key``, or ``default`` where the config has no such key (a model config saved
    before the key existed)."""
    if isinstance(conf, dict):
        return conf.get(key, default)
    try:
        value = getattr(conf, key)
    except (AttributeError, KeyError):
        return default
    return default if value is None else value


def check_choice(key: str, value: str, valid: tuple[str, ...]) -> str:
    """``value`` if it is one of ``valid``, else a ValueError naming ``key`` and them."""
    if value not in valid:
        raise ValueError(f"{key} must be one of {', '.join(valid)}; got {value!r}")
    return value


def network_options(conf: Any) -> NetworkOptions:
    """Read and check the switches of a model config; a bad value raises a ValueError naming
    the valid ones."""
    point_init = check_choice("point_init", str(_get(conf, "point_init", "default")),
                              POINT_INITS)
    skip_mode = check_choice("skip_mode", str(_get(conf, "skip_mode", "bilinear")), SKIP_MODES)
    cluster_mean = check_choice("cluster_mean", str(_get(conf, "cluster_mean", "clamped")),
                                CLUSTER_MEANS)
    head_bias = _get(conf, "head_bias", True)
    if not isinstance(head_bias, bool):
        raise ValueError(f"head_bias must be true or false; got {head_bias!r}")
    attention_bias = _get(conf, "attention_bias", True)
    if not isinstance(attention_bias, bool):
        raise ValueError(f"attention_bias must be true or false; got {attention_bias!r}")
    eps = _get(conf, "interp_eps", 1e-8)
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0.0 <= float(eps) < 1.0:
        raise ValueError(f"interp_eps must be a number in [0, 1); got {eps!r}")
    hidden = list(_get(conf, "head_hidden", []))
    if any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise ValueError(f"head_hidden must be a list of positive widths; got {hidden!r}")
    dropout = _get(conf, "head_dropout", 0.0)
    if isinstance(dropout, bool) or not isinstance(dropout, (int, float)) or \
            not 0.0 <= float(dropout) < 1.0:
        raise ValueError(f"head_dropout must be a probability in [0, 1); got {dropout!r}")
    return NetworkOptions(point_init=point_init, head_bias=head_bias, skip_mode=skip_mode,
                          attention_bias=attention_bias, cluster_mean=cluster_mean,
                          interp_eps=float(eps), head_hidden=tuple(int(h) for h in hidden),
                          head_dropout=float(dropout))
