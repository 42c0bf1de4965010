"""CorrI2P network modules: shapes, point ops against brute force, fusion modes, registry."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from factories import TINY_MODEL

from corri2p.conf import build_conf
from corri2p.errors import Corri2pError
from corri2p.models import ModelConf, build_model, model_names
from corri2p.models.decoders import ImageDecoder, PointDecoder
from corri2p.models.fusion import AttentionFusion, CrossFusion
from corri2p.models.heads import ClassHead, FeatureHead, ScoreHead
from corri2p.models.pointnet import (
    SONetEncoder,
    farthest_point_sample,
    interpolate_features,
    knn,
    sample_nodes,
    segment_max,
    segment_mean,
)
from corri2p.models.pointnet.ops import farthest_point_sample_np
from corri2p.models.resnet import ResNetEncoder, encoder_grid

TINY = TINY_MODEL


def tiny_conf(**over):
    layers = [TINY] + ([over] if over else [])
    return build_conf(ModelConf, *layers)


def tiny_batch(B=2, N=300, hw=(64, 96), seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "image": torch.rand(B, 3, *hw, generator=g),
        "points": torch.randn(B, N, 3, generator=g) * 5,
        "intensity": torch.rand(B, N, generator=g),
        "normals": torch.nn.functional.normalize(torch.randn(B, N, 3, generator=g), dim=-1),
    }


def test_resnet_shapes_and_grid():
    enc = ResNetEncoder(layers=[1, 1, 1, 1], width=8)
    out = enc(torch.rand(2, 3, 80, 256))
    for name, s in (("s2", 2), ("s4", 4), ("s8", 8), ("s16", 16), ("s32", 32)):
        assert out[name].shape == (2, enc.channels[name], encoder_grid(80, s),
                                   encoder_grid(256, s))
    assert out["s32"].shape[-2:] == (3, 8)  # 80 -> 40, 20, 10, 5, 3
    assert out["global"].shape == (2, 64)
    with pytest.raises(ValueError):
        enc(torch.rand(2, 1, 32, 32))


def test_resnet34_parameter_count():
    enc = ResNetEncoder()  # torchvision's resnet34 without fc has 21,284,672 parameters
    assert sum(p.numel() for p in enc.parameters()) == 21_284_672


def test_fps_torch_matches_fpsample_and_spreads():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)).astype(np.float32)
    idx_t = farthest_point_sample(torch.from_numpy(pts)[None], 32)[0].numpy()
    idx_np = farthest_point_sample_np(pts, 32)
    assert len(set(idx_t.tolist())) == 32
    assert idx_t[0] == 0
    np.testing.assert_array_equal(np.sort(idx_t), np.sort(idx_np))
    # FPS nodes are farther apart than random ones
    d = torch.cdist(torch.from_numpy(pts[idx_t]), torch.from_numpy(pts[idx_t]))
    d_rand = torch.cdist(torch.from_numpy(pts[:32]), torch.from_numpy(pts[:32]))
    assert (d + torch.eye(32) * 1e9).min() > (d_rand + torch.eye(32) * 1e9).min()


def test_sample_nodes_are_points_and_reproducible():
    pts = torch.randn(2, 400, 3)
    a = sample_nodes(pts, 10, 8, torch.Generator().manual_seed(1))
    b = sample_nodes(pts, 10, 8, torch.Generator().manual_seed(1))
    assert a.shape == (2, 10, 3)
    torch.testing.assert_close(a, b)
    assert (torch.cdist(a, pts, compute_mode="donot_use_mm_for_euclid_dist").amin(dim=2)
            < 1e-6).all()


def test_knn_and_segment_ops_against_brute_force():
    g = torch.Generator().manual_seed(0)
    q, r = torch.randn(2, 7, 3, generator=g), torch.randn(2, 20, 3, generator=g)
    dist, idx = knn(q, r, 3)
    brute = ((q[:, :, None] - r[:, None]) ** 2).sum(-1).sqrt()
    torch.testing.assert_close(dist, brute.sort(dim=2).values[..., :3])
    seg = torch.tensor([[0, 0, 2, 2, 2], [1, 1, 1, 0, 0]])
    f = torch.randn(2, 4, 5, generator=g, requires_grad=True)
    mx = segment_max(f, seg, 3)
    assert mx.shape == (2, 4, 3)
    torch.testing.assert_close(mx[0, :, 0], f[0, :, :2].amax(dim=1))
    torch.testing.assert_close(mx[0, :, 1], torch.zeros(4))  # empty cluster
    torch.testing.assert_close(mx[1, :, 1], f[1, :, :3].amax(dim=1))
    mx.sum().backward()
    assert f.grad.sum() == pytest.approx(2 * 4 * 2)  # one arg-max per non-empty cluster
    mean, counts = segment_mean(torch.arange(10.0).reshape(2, 5, 1), seg, 3)
    assert counts[0].tolist() == [2, 0, 3] and mean[0, 2, 0] == pytest.approx(3.0)


def test_interpolation_official_weights():
    ref = torch.tensor([[[0.0, 0, 0], [2.0, 0, 0]]])
    feats = torch.tensor([[[1.0, 3.0]]])
    q = torch.tensor([[[0.5, 0, 0]]])
    out = interpolate_features(q, ref, feats, torch.tensor([[[0, 1]]]))
    # d = (0.5, 1.5): w = (1 - 0.25, 1 - 0.75)
    assert out.item() == pytest.approx(0.75 * 1 + 0.25 * 3)


def test_sonet_shapes():
    enc = SONetEncoder(channels=(8, 16, 32), k_ab=4)
    b = tiny_batch()
    na, nb = sample_nodes(b["points"], 16), sample_nodes(b["points"], 12)
    out = enc(b["points"], b["intensity"], b["normals"], na, nb)
    assert out["first"].shape == (2, 4, 300) and out["second"].shape == (2, 8, 300)
    assert out["node_a_feat"].shape == (2, 8, 16) and out["node_b_feat"].shape == (2, 16, 12)
    assert out["global"].shape == (2, 32) and out["point_knn_a"].shape == (2, 300, 3)
    with pytest.raises(ValueError):
        SONetEncoder(channels=(8, 16, 32), k_ab=20)(b["points"], b["intensity"],
                                                    b["normals"], na, nb)


@pytest.mark.parametrize("mode", ["softmax", "mean"])
def test_attention_fusion(mode):
    att = AttentionFusion(6, 5, [7], num_keys=4, spatial=True, mode=mode)
    q, g, v = torch.randn(2, 6, 3, 5), torch.randn(2, 5), torch.randn(2, 9, 4)
    out = att(q, g, v)
    assert out.shape == (2, 9, 3, 5)
    w = att.weights(q, g)
    if mode == "softmax":
        torch.testing.assert_close(w.sum(dim=1), torch.ones(2, 3, 5))
        assert (w >= 0).all()
    torch.testing.assert_close(out, torch.einsum("bl...,bcl->bc...", w, v))
    with pytest.raises(ValueError):
        att(q, g, torch.randn(2, 9, 5))


def test_cross_fusion_and_decoders_shapes():
    img_enc = ResNetEncoder(layers=[1, 1, 1, 1], width=8)
    pc_enc = SONetEncoder(channels=(8, 16, 32), k_ab=4)
    b = tiny_batch()
    img = img_enc(b["image"])
    pc = pc_enc(b["points"], b["intensity"], b["normals"], sample_nodes(b["points"], 16),
                sample_nodes(b["points"], 12))
    fus = CrossFusion(img_enc.channels, pc_enc.channels, (64, 96), 16, 12, hidden=16)
    to_pts, to_img = fus(img, pc)
    assert to_pts["node_b"].shape == (2, 64, 12) and to_pts["node_a"].shape == (2, 32, 16)
    assert to_img["s32"].shape == (2, 16, 2, 3) and to_img["s16"].shape == (2, 8, 4, 6)
    dec = ImageDecoder(img_enc.channels, pc_enc.channels)(img, to_img)
    assert dec.shape == (2, 8, 16, 24)
    pdec = PointDecoder(pc_enc.channels, img_enc.channels)(b["points"], pc, to_pts,
                                                           img["global"])
    assert pdec.shape == (2, 16, 300)
    none = CrossFusion(img_enc.channels, pc_enc.channels, (64, 96), 16, 12, mode="none")
    assert none(img, pc) == (None, None) and not list(none.parameters())
    with pytest.raises(ValueError):
        CrossFusion(img_enc.channels, pc_enc.channels, (64, 96), 16, 12, mode="max")


def test_heads():
    x = torch.randn(2, 8, 5, 6)
    f = FeatureHead(8, 4, spatial=True)(x)
    torch.testing.assert_close(f.norm(dim=1), torch.ones(2, 5, 6))
    s = ScoreHead(8, spatial=True)(x)
    assert s.shape == (2, 5, 6) and ((s > 0) & (s < 1)).all()
    assert ScoreHead(8, spatial=False)(torch.randn(2, 8, 11)).shape == (2, 11)
    assert ClassHead(8, 80)(torch.randn(2, 8, 11)).shape == (2, 80, 11)


@pytest.mark.parametrize("mode", ["softmax", "mean", "none"])
def test_corri2p_forward(mode):
    model = build_model(tiny_conf(fusion={"mode": mode}))
    out = model(tiny_batch(), generator=torch.Generator().manual_seed(0))
    assert out["img_feat"].shape == (2, 16, 16, 24) and out["img_score"].shape == (2, 16, 24)
    assert out["pc_feat"].shape == (2, 16, 300) and out["pc_score"].shape == (2, 300)
    torch.testing.assert_close(out["pc_feat"].norm(dim=1), torch.ones(2, 300))
    assert out["node_a"].shape == (2, 16, 3) and out["node_b"].shape == (2, 12, 3)


def test_corri2p_uses_given_nodes_and_checks_size():
    model = build_model(tiny_conf()).eval()
    b = tiny_batch()
    b["node_a"], b["node_b"] = sample_nodes(b["points"], 16), sample_nodes(b["points"], 12)
    with torch.no_grad():
        o1, o2 = model(b), model(b)
    torch.testing.assert_close(o1["pc_score"], o2["pc_score"])
    assert o1["node_a"] is b["node_a"]
    with pytest.raises(ValueError):
        model(tiny_batch(hw=(64, 128)))


def test_registry_and_paper_size():
    assert "corri2p" in model_names()
    with pytest.raises(Corri2pError):
        build_model(build_conf(ModelConf, {"name": "nope"}))
    n = sum(p.numel() for p in build_model(build_conf(ModelConf)).parameters())
    assert 130 < n * 4 / 1e6 < 160  # paper: 141.07 MB
