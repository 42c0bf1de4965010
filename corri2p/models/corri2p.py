"""The CorrI2P network assembled from slots: image encoder, point encoder, cross-attention
fusion, image and point decoders, descriptor and score heads."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from .conf import network_options
from .decoders import ImageDecoder, PointDecoder
from .fusion import CrossFusion
from .heads import FeatureHead, ScoreHead
from .init import apply_point_init
from .pointnet import SONetEncoder, sample_nodes
from .registry import register_model
from .resnet import ResNetEncoder

__all__ = ["CorrI2P", "build_encoders", "prepare_nodes", "encode_pair"]


def build_encoders(conf: Any) -> tuple[ResNetEncoder, SONetEncoder]:
    """The image and point encoders of a model config (shared with the DeepI2P baselines)."""
    ie, pe = conf.image_encoder, conf.point_encoder
    if ie.name != "resnet" or pe.name != "sonet":
        raise ValueError(f"unknown encoders {ie.name!r} / {pe.name!r}")
    img = ResNetEncoder(layers=list(ie.layers), width=ie.width)
    pc = SONetEncoder(channels=tuple(pe.channels), k_ab=pe.k_ab, k_interp=pe.k_interp,
                      cluster_mean=network_options(conf).cluster_mean)
    return img, pc


def prepare_nodes(batch: dict, conf: Any, generator: torch.Generator | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """``node_a``, ``node_b`` (B, M, 3) from the batch, or sampled by FPS from the points."""
    pe = conf.point_encoder
    if "node_a" in batch and "node_b" in batch:
        return batch["node_a"], batch["node_b"]
    pts = batch["points"]
    node_a = sample_nodes(pts, pe.num_node_a, pe.node_pool_factor, generator)
    node_b = sample_nodes(pts, pe.num_node_b, pe.node_pool_factor, generator)
    return node_a, node_b


def encode_pair(model: nn.Module, batch: dict, generator: torch.Generator | None = None
                ) -> tuple[dict, Any, torch.Tensor, torch.Tensor]:
    """Check the image size, draw the point nodes and run both encoders of ``model`` (which has
    ``image_hw``, ``conf``, ``img_encoder`` and ``pc_encoder``): returns (image features, point
    features, node_a, node_b), shared by every network built on these slots."""
    image = batch["image"]
    if tuple(image.shape[-2:]) != model.image_hw:
        raise ValueError(f"model built for images {model.image_hw}, got "
                         f"{tuple(image.shape[-2:])}")
    node_a, node_b = prepare_nodes(batch, model.conf, generator)
    img = model.img_encoder(image)
    pc = model.pc_encoder(batch["points"], batch["intensity"], batch["normals"], node_a, node_b)
    return img, pc, node_a, node_b


@register_model("corri2p")
class CorrI2P(nn.Module):
    """CorrI2P (Ren et al. 2022), official-code layout.

    Forward: a batch dict with ``image`` (B, 3, H, W) in [0, 1], ``points`` (B, N, 3),
    ``intensity`` (B, N), ``normals`` (B, N, 3), optionally ``node_a`` / ``node_b`` (B, M, 3)
    (else sampled by FPS; pass ``generator`` for a reproducible draw) -> dict:

    - ``img_feat`` (B, c, H/4, W/4) unit descriptors, ``img_score`` (B, H/4, W/4) in (0, 1);
    - ``pc_feat`` (B, c, N) unit descriptors, ``pc_score`` (B, N) in (0, 1);
    - ``node_a``, ``node_b`` the nodes used.

    Switches of the config (:class:`~corri2p.models.conf.ModelConf`): ``point_init`` (the point
    encoder, the point-side attention I2PAF and the point decoder), ``head_bias`` (the last
    convolution of the four heads), ``skip_mode`` (the /2 image skip), ``attention_bias`` (the
    point-to-image attention logits), ``cluster_mean`` and ``interp_eps`` (the point
    encoder's cluster means, the decoder's interpolation); ``head_hidden`` and
    ``head_dropout`` are DeepI2P's and ignored here.
    """

    def __init__(self, conf: Any):
        super().__init__()
        self.conf = conf
        self.options = opts = network_options(conf)
        self.image_hw = (int(conf.image_hw[0]), int(conf.image_hw[1]))
        if conf.stride != 4:
            raise ValueError("CorrI2P decodes to stride 4 only")
        if self.image_hw[0] % 4 or self.image_hw[1] % 4:
            raise ValueError(f"image size must be a multiple of 4, got {self.image_hw}")
        self.img_encoder, self.pc_encoder = build_encoders(conf)
        img_ch, pc_ch = self.img_encoder.channels, self.pc_encoder.channels
        pe = conf.point_encoder
        self.fusion = CrossFusion(img_ch, pc_ch, self.image_hw, pe.num_node_a, pe.num_node_b,
                                  mode=conf.fusion.mode, hidden=conf.fusion.hidden,
                                  p2i_bias=opts.attention_bias)
        fused = conf.fusion.mode != "none"
        self.img_decoder = ImageDecoder(img_ch, pc_ch, fused=fused, skip_mode=opts.skip_mode)
        self.pc_decoder = PointDecoder(pc_ch, img_ch, fused=fused, k_interp=pe.k_interp,
                                       interp_eps=opts.interp_eps)
        c_img, c_pc = self.img_decoder.out_ch, self.pc_decoder.out_ch
        hb = opts.head_bias
        self.img_feat_head = FeatureHead(c_img, conf.feature_dim, spatial=True, bias=hb)
        self.img_score_head = ScoreHead(c_img, spatial=True, bias=hb)
        self.pc_feat_head = FeatureHead(c_pc, conf.feature_dim, spatial=False, bias=hb)
        self.pc_score_head = ScoreHead(c_pc, spatial=False, bias=hb)
        apply_point_init(self.point_layers(), opts.point_init)

    def point_layers(self) -> list[nn.Module]:
        """The layers the official code builds from ``layers_pc.py`` (He-normal there): the
        SO-Net encoder, the point-side attention (I2PAF logits) and the point decoder; not the
        heads (plain ``nn.Conv1d`` there)."""
        return [m for m in (self.pc_encoder, self.fusion.i2p, self.pc_decoder) if m is not None]

    def forward(self, batch: dict, generator: torch.Generator | None = None
                ) -> dict[str, torch.Tensor]:
        points = batch["points"]
        img, pc, node_a, node_b = encode_pair(self, batch, generator)
        to_points, to_image = self.fusion(img, pc)
        img_map = self.img_decoder(img, to_image)
        pc_map = self.pc_decoder(points, pc, to_points,
                                 img["global"] if to_points is not None else None)
        return {
            "img_feat": self.img_feat_head(img_map),
            "img_score": self.img_score_head(img_map),
            "pc_feat": self.pc_feat_head(pc_map),
            "pc_score": self.pc_score_head(pc_map),
            "node_a": node_a,
            "node_b": node_b,
        }
