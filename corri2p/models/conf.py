"""Structured configs of the networks (OmegaConf dataclasses). The defaults are the paper's
KITTI setting; each family (``corri2p/methods/<family>.py``) adds its per-profile layers (the
smaller ``cpu`` network)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["ImageEncoderConf", "PointEncoderConf", "FusionConf", "ModelConf"]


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
    name: str = "corri2p"
    image_hw: list[int] = field(default_factory=lambda: [160, 512])
    feature_dim: int = 64  # official code: 64; paper text: c = 128
    stride: int = 4  # output grid stride of the image features
    image_encoder: ImageEncoderConf = field(default_factory=ImageEncoderConf)
    point_encoder: PointEncoderConf = field(default_factory=PointEncoderConf)
    fusion: FusionConf = field(default_factory=FusionConf)
