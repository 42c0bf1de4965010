"""Switches towards the official CorrI2P / DeepI2P networks (``ModelConf.point_init``,
``head_bias``, ``skip_mode``, ``attention_bias``, ``cluster_mean``, ``interp_eps``,
``head_hidden``, ``head_dropout``) and the official lr rule
(``TrainConf.lr_schedule``); every default keeps today's network."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from factories import TINY_MODEL
from omegaconf import OmegaConf
from torch import nn
from torch.nn import functional as F

from corri2p.conf import build_conf
from corri2p.errors import Corri2pError
from corri2p.models import ModelConf, build_model
from corri2p.models.conf import network_options
from corri2p.models.decoders import ImageDecoder, PointDecoder, resize_skip
from corri2p.models.init import fan_in, he_normal_
from corri2p.models.pointnet import SONetEncoder, interpolate_features
from corri2p.train.conf import TrainConf
from corri2p.train.trainer import _lr_factor_of, check_lr_schedule, lr_factor, train

TINY = TINY_MODEL
DEEPI2P = {"name": "deepi2p", "stride": 32, "fusion": {"mode": "mean"}}  # 2 x 3 grid cells
DEFAULTS = {"point_init": "default", "head_bias": True, "skip_mode": "bilinear",
            "attention_bias": True, "cluster_mean": "clamped", "interp_eps": 1e-8,
            "head_hidden": [], "head_dropout": 0.0}
NEW_KEYS = tuple(DEFAULTS)
CONVS = (nn.Conv1d, nn.Conv2d)


def conf_of(*layers):
    return build_conf(ModelConf, TINY, *layers)


def seeded(conf, seed=0) -> nn.Module:
    torch.manual_seed(seed)
    return build_model(conf)


def batch(B=2, N=300, hw=(64, 96), seed=0) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {
        "image": torch.rand(B, 3, *hw, generator=g),
        "points": torch.randn(B, N, 3, generator=g) * 5,
        "intensity": torch.rand(B, N, generator=g),
        "normals": F.normalize(torch.randn(B, N, 3, generator=g), dim=-1),
    }


def run(model: nn.Module, b: dict, train_mode: bool, seed: int = 0) -> dict:
    model.train(train_mode)
    torch.manual_seed(seed)
    with torch.no_grad():
        return model(b, generator=torch.Generator().manual_seed(1))


def assert_same_state(a: nn.Module, b: nn.Module) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert list(sa) == list(sb)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


def assert_same_out(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        assert torch.equal(a[k], b[k]), k


def without_new_keys(conf) -> object:
    """The model config as a plain (non-structured) DictConfig without the new keys, as a
    model config saved before they existed."""
    d = OmegaConf.to_container(conf)
    for k in NEW_KEYS:
        del d[k]
    return OmegaConf.create(d)


# --- defaults ---------------------------------------------------------------------------------

@pytest.mark.parametrize("family", [{}, DEEPI2P], ids=["corri2p", "deepi2p"])
def test_defaults_build_the_network_of_a_config_without_the_keys(family):
    explicit = conf_of(family, DEFAULTS)
    absent = without_new_keys(explicit)
    assert all(k not in absent for k in NEW_KEYS)
    assert network_options(absent) == network_options(explicit)
    a, b = seeded(explicit), seeded(absent)
    state_after = torch.random.get_rng_state()
    seeded(absent)
    assert torch.equal(state_after, torch.random.get_rng_state())  # same RNG consumption
    assert_same_state(a, b)
    x = batch()
    for mode in (False, True):
        assert_same_out(run(a, x, mode), run(b, x, mode))


def test_options_off_leave_every_switch_at_todays_layout():
    m = seeded(conf_of())
    for layer in m.point_layers():  # PyTorch's init: |w| <= 1 / sqrt(fan_in), uniform
        for c in _weight_layers(layer):
            assert c.weight.abs().max() <= 1 / math.sqrt(fan_in(c)), c
    assert m.img_decoder.skip_mode == "bilinear"
    for head in (m.img_feat_head, m.img_score_head, m.pc_feat_head, m.pc_score_head):
        assert head.mlp[-1].bias is not None
    d = seeded(conf_of(DEEPI2P))
    assert {"frustum_head", "grid_head"} <= {n for n, _ in d.named_children()}
    assert d.pc_decoder.point_pn is not None
    assert not any(isinstance(x, nn.Dropout) for x in d.modules())


@pytest.mark.parametrize("key,value", [("point_init", "xavier"), ("skip_mode", "bicubic"),
                                       ("head_dropout", 1.0), ("head_hidden", [0]),
                                       ("cluster_mean", "mean"), ("interp_eps", -1.0)])
def test_bad_values_are_refused_naming_the_valid_ones(key, value):
    conf = conf_of(DEEPI2P, {key: value})
    with pytest.raises(ValueError, match=key):
        build_model(conf)
    if key == "point_init":
        with pytest.raises(ValueError, match="default, he_normal"):
            build_model(conf)
    if key == "skip_mode":
        with pytest.raises(ValueError, match="bilinear, nearest"):
            build_model(conf_of({key: value}))


@pytest.mark.parametrize("key", ["attention_bias", "head_bias"])
def test_a_switch_that_is_not_a_bool_is_refused(key):
    with pytest.raises(ValueError, match=f"{key} must be true or false"):
        network_options({key: "yes"})


def test_dropout_without_the_shared_classifier_is_refused():
    with pytest.raises(ValueError, match="head_hidden"):
        build_model(conf_of(DEEPI2P, {"head_dropout": 0.5}))


# --- point_init -------------------------------------------------------------------------------

def _weight_layers(module: nn.Module) -> list[nn.Module]:
    return [m for m in module.modules() if isinstance(m, (*CONVS, nn.Linear))]


def _std_ok(w: torch.Tensor, std: float) -> bool:
    """The sample std of ``w`` within 6 standard errors (``std / sqrt(2 n)``) of ``std``."""
    n = w.numel()
    return abs(w.std().item() - std) < 6 * std / math.sqrt(2 * n) and \
        abs(w.mean().item()) < 6 * std / math.sqrt(n)


def test_he_normal_statistics_on_a_paper_size_encoder():
    enc = SONetEncoder(channels=(64, 256, 512), k_ab=32)
    torch.manual_seed(0)
    he_normal_(enc)
    layers = _weight_layers(enc)
    assert len(layers) == 11
    for m in layers:
        assert _std_ok(m.weight, math.sqrt(2.0 / fan_in(m))), m
        assert m.bias is None or not m.bias.any()
    for m in enc.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            assert torch.equal(m.weight, torch.ones_like(m.weight)) and not m.bias.any()
    # PyTorch's own (Kaiming-uniform, a = sqrt(5)): std sqrt(1 / (3 fan_in)), 2.4x smaller
    default = SONetEncoder(channels=(64, 256, 512), k_ab=32)
    assert not any(_std_ok(m.weight, math.sqrt(2.0 / fan_in(m)))
                   for m in _weight_layers(default))


def test_fan_in_is_input_channels_times_kernel():
    assert fan_in(nn.Conv1d(7, 5, 1)) == 7
    assert fan_in(nn.Conv2d(6, 4, 3)) == 54
    assert fan_in(nn.Linear(10, 3)) == 10


@pytest.mark.parametrize("family", [{}, DEEPI2P], ids=["corri2p", "deepi2p"])
def test_he_normal_point_init_in_the_model(family):
    base, he = seeded(conf_of(family)), seeded(conf_of(family, {"point_init": "he_normal"}))
    i2p = he.i2p if family else he.fusion.i2p
    assert [he.pc_encoder, i2p, he.pc_decoder] == he.point_layers()[:3]
    point = {id(p) for layer in he.point_layers() for p in layer.parameters()}
    sb = dict(base.named_parameters())
    changed = []
    for name, p in he.named_parameters():
        if id(p) in point:
            changed.append(not torch.equal(p, sb[name]))
        else:  # drawn before the re-initialisation: identical to the default model
            assert torch.equal(p, sb[name]), name
    assert changed and any(changed)
    layers = [m for layer in he.point_layers() for m in _weight_layers(layer)]
    weights = torch.cat([m.weight.flatten() / math.sqrt(2.0 / fan_in(m)) for m in layers])
    assert _std_ok(weights, 1.0)  # all point layers together: N(0, 1) after scaling
    for m in layers:
        assert m.bias is None or not m.bias.any()
    assert any(m.bias is not None for m in layers)  # the linear last layers have one: zeroed
    assert any(m.bias is not None and m.bias.any() for m in _weight_layers(base.pc_decoder))
    if not family:  # CorrI2P's heads keep PyTorch's init (plain nn.Conv1d in network.py)
        assert_same_state(he.pc_feat_head, base.pc_feat_head)
        assert_same_state(he.img_score_head, base.img_score_head)


# --- head_bias --------------------------------------------------------------------------------

def test_head_bias_false_drops_only_the_last_biases_of_the_four_heads():
    with_b, without = seeded(conf_of()), seeded(conf_of({"head_bias": False}))
    heads = ("img_feat_head", "img_score_head", "pc_feat_head", "pc_score_head")
    for h in heads:
        assert getattr(with_b, h).mlp[-1].bias is not None
        assert getattr(without, h).mlp[-1].bias is None
        assert all(m.bias is None for m in _weight_layers(getattr(without, h)))
    keys_b, keys = list(with_b.state_dict()), list(without.state_dict())
    last = {f"{h}.mlp.{len(getattr(with_b, h).mlp) - 1}.bias" for h in heads}
    assert last <= set(keys_b)
    assert keys == [k for k in keys_b if k not in last]
    assert_same_state(with_b, seeded(without_new_keys(conf_of())))  # True: as today
    out = run(without, batch(), False)
    assert out["img_feat"].shape[1] == 16 and out["pc_score"].shape == (2, 300)


# --- skip_mode --------------------------------------------------------------------------------

def test_resize_skip_nearest_and_bilinear_on_a_known_map():
    x = torch.arange(2 * 3 * 8 * 12, dtype=torch.float32).reshape(2, 3, 8, 12) ** 1.5
    near = resize_skip(x, (4, 6), "nearest")
    assert torch.equal(near, x[..., ::2, ::2])  # official: pixel (2i, 2j)
    assert torch.equal(near, F.interpolate(x, scale_factor=0.5))  # the official call
    bil = resize_skip(x, (4, 6), "bilinear")
    torch.testing.assert_close(bil, F.avg_pool2d(x, 2), rtol=1e-6, atol=1e-3)
    assert not torch.allclose(near, bil)
    # odd /2 size (the /4 map has ceil(h / 2) rows): nearest takes rows floor(i h2 / h4)
    odd = torch.arange(5.0).reshape(1, 1, 5, 1)
    assert resize_skip(odd, (3, 1), "nearest").flatten().tolist() == [0.0, 1.0, 3.0]
    with pytest.raises(ValueError, match="bilinear, nearest"):
        resize_skip(x, (4, 6), "area")


def _decoder_inputs(seed=0, blocky=False):
    g = torch.Generator().manual_seed(seed)
    ch = {"s2": 4, "s4": 4, "s8": 8, "s16": 8, "s32": 8, "global": 8}
    img = {f"s{s}": torch.randn(1, ch[f"s{s}"], 32 // s, 48 // s, generator=g)
           for s in (2, 4, 8, 16, 32)}
    if blocky:  # constant on 2x2 blocks: both resizes give the block value
        img["s2"] = img["s2"][..., ::2, ::2].repeat_interleave(2, 2).repeat_interleave(2, 3)
    return ch, img


def test_image_decoder_skip_mode():
    ch, img = _decoder_inputs()
    torch.manual_seed(0)
    bil = ImageDecoder(ch, {}, fused=False).eval()
    near = ImageDecoder(ch, {}, fused=False, skip_mode="nearest").eval()
    near.load_state_dict(bil.state_dict())
    with torch.no_grad():
        assert not torch.allclose(bil(img, None), near(img, None))
        # nearest on s2 = bilinear on the map made of the (2i, 2j) pixels of s2
        blocky = dict(img, s2=img["s2"][..., ::2, ::2].repeat_interleave(2, 2)
                      .repeat_interleave(2, 3))
        torch.testing.assert_close(near(img, None), bil(blocky, None), rtol=1e-5, atol=1e-6)
        _, img2 = _decoder_inputs(1, blocky=True)
        torch.testing.assert_close(near(img2, None), bil(img2, None), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="skip_mode"):
        ImageDecoder(ch, {}, skip_mode="cubic")


def test_skip_mode_in_the_model_changes_no_parameter():
    bil, near = seeded(conf_of()), seeded(conf_of({"skip_mode": "nearest"}))
    assert near.img_decoder.skip_mode == "nearest"
    assert_same_state(bil, near)
    x = batch()
    a, b = run(bil, x, False), run(near, x, False)
    assert torch.equal(a["pc_feat"], b["pc_feat"])  # the point branch does not use the skip
    assert not torch.allclose(a["img_feat"], b["img_feat"])


# --- DeepI2P heads ----------------------------------------------------------------------------

def test_deepi2p_shared_classifier_layout_at_the_paper_size():
    pc_ch = SONetEncoder(channels=(64, 256, 512)).channels
    dec = PointDecoder(pc_ch, {"s32": 512, "s16": 256, "global": 512}, point_pn=False)
    assert dec.out_ch == 736 and dec.point_pn is None
    from corri2p.models.heads import SplitClassHead

    head = SplitClassHead(dec.out_ch, [256, 256], [2, 80], dropout=0.5)
    kinds = [type(m) for m in head.mlp]
    assert kinds == [nn.Conv1d, nn.BatchNorm1d, nn.ReLU, nn.Dropout] * 2 + [nn.Conv1d]
    convs = [m for m in head.mlp if isinstance(m, nn.Conv1d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [(736, 256), (256, 256),
                                                                (256, 82)]
    assert all(m.p == 0.5 for m in head.mlp if isinstance(m, nn.Dropout))
    frustum, grid = head(torch.randn(2, 736, 10))
    assert frustum.shape == (2, 2, 10) and grid.shape == (2, 80, 10)


def test_deepi2p_head_hidden_and_dropout():
    conf = conf_of(DEEPI2P, {"head_hidden": [256, 256], "head_dropout": 0.5})
    m = seeded(conf)
    keys = list(m.state_dict())
    assert not any(k.startswith(("frustum_head.", "grid_head.", "pc_decoder.point_pn."))
                   for k in keys)
    assert any(k.startswith("classifier.") for k in keys)
    x = batch()
    out = run(m, x, False)
    assert out["frustum_logits"].shape == (2, 2, 300)
    assert out["grid_logits"].shape == (2, 6, 300)
    assert out["pc_score"].shape == (2, 300)
    torch.testing.assert_close(out["pc_score"], out["frustum_logits"].softmax(1)[:, 1])
    assert_same_out(out, run(m, x, False, seed=5))  # eval: dropout off
    t1, t2 = run(m, x, True, seed=1), run(m, x, True, seed=2)
    assert not torch.equal(t1["grid_logits"], t2["grid_logits"])  # train: dropout on
    assert not torch.equal(t1["frustum_logits"], t2["frustum_logits"])
    no_drop = seeded(conf_of(DEEPI2P, {"head_hidden": [256, 256]}))
    assert_same_out(run(no_drop, x, True, seed=1), run(no_drop, x, True, seed=2))


# --- lr_schedule ------------------------------------------------------------------------------

def test_official_lr_schedule_values():
    lrs = [1e-3 * lr_factor(e, 0.25, 5, 1e-3, 1e-5, schedule="official") for e in range(17)]
    want = [1e-3] * 6 + [2.5e-4] * 5 + [6.25e-5] * 5 + [1.5625e-5]
    assert lrs == pytest.approx(want, rel=1e-12)
    # the floor: 1e-3 x 0.25^4 < 1e-5 from epoch 21 on
    assert 1e-3 * lr_factor(21, 0.25, 5, 1e-3, 1e-5, schedule="official") == pytest.approx(1e-5)
    assert lr_factor(1, 0.5, 1, 1e-3, 0.0, schedule="official") == 1.0  # step 1: e0, e1 at lr
    assert lr_factor(2, 0.5, 1, 1e-3, 0.0, schedule="official") == 0.5


def test_step_lr_schedule_unchanged():
    for e in range(30):
        want = max(0.25 ** (e // 5), 1e-5 / 1e-3)
        assert lr_factor(e, 0.25, 5, 1e-3, 1e-5) == want
        assert lr_factor(e, 0.25, 5, 1e-3, 1e-5, schedule="step") == want
    assert TrainConf().lr_schedule == "step"


def test_lr_schedule_wired_into_lambda_lr():
    for schedule in ("step", "official"):
        conf = OmegaConf.create({"lr": 1e-3, "lr_gamma": 0.25, "lr_step_epochs": 5,
                                 "lr_min": 1e-5, "lr_schedule": schedule})
        opt = torch.optim.SGD([nn.Parameter(torch.zeros(1))], lr=conf.lr)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda e, c=conf: _lr_factor_of(c, e))
        seen = []
        for e in range(17):
            seen.append(opt.param_groups[0]["lr"])
            assert seen[-1] == pytest.approx(conf.lr * _lr_factor_of(conf, e))  # the logged lr
            opt.step()
            sched.step()
        assert seen.count(1e-3) == (6 if schedule == "official" else 5)


def test_unknown_lr_schedule_fails_at_the_start():
    with pytest.raises(ValueError, match="step, official"):
        lr_factor(0, 0.25, 5, 1e-3, 1e-5, schedule="cosine")
    with pytest.raises(Corri2pError, match="step, official"):
        check_lr_schedule("cosine")
    conf = OmegaConf.create({"family": "x", "lr_schedule": "cosine"})
    with pytest.raises(Corri2pError, match="lr_schedule"):
        train(conf, SimpleNamespace(name="x"))


# --- attention_bias, cluster_mean, interp_eps (the official network arithmetic) --------------

def test_attention_bias_false_drops_only_the_point_to_image_logit_biases():
    with_b, without = seeded(conf_of()), seeded(conf_of({"attention_bias": False}))
    dropped = {f"fusion.p2i.{a}.logits.{len(getattr(with_b.fusion.p2i, a).logits) - 1}.bias"
               for a in ("att_32", "att_16")}
    keys_b, keys = list(with_b.state_dict()), list(without.state_dict())
    assert dropped <= set(keys_b)
    assert keys == [k for k in keys_b if k not in dropped]
    for a in ("att_b", "att_a"):  # the point-side attention keeps its bias (official too)
        assert getattr(without.fusion.i2p, a).logits[-1].bias is not None
    d, d_off = seeded(conf_of(DEEPI2P)), seeded(conf_of(DEEPI2P, {"attention_bias": False}))
    assert_same_state(d, d_off)  # DeepI2P has no point-to-image attention: ignored


def _encoder(cluster_mean: str) -> SONetEncoder:
    torch.manual_seed(0)
    return SONetEncoder(channels=(8, 16, 32), k_ab=2, k_interp=3, cluster_mean=cluster_mean)


def test_cluster_mean_official_divides_by_count_plus_1e5_and_puts_an_empty_cluster_at_0():
    pts = torch.tensor([[[0.0, 0, 0], [2, 0, 0], [10, 0, 0], [10, 2, 0], [10, 4, 0]]])
    node_a = torch.tensor([[[1.0, 0, 0], [10, 2, 0], [50, 50, 50]]])  # the last: no points
    node_b = node_a[:, :2].clone()
    inputs = (pts, torch.zeros(1, 5), torch.zeros(1, 5, 3), node_a, node_b)
    for dtype in (torch.float32, torch.float64):
        args = [x.to(dtype) for x in inputs]
        off = _encoder("official").to(dtype).eval()(*args)["cluster_mean"][0]
        # the official arithmetic: the count is a float32 mask sum whatever the dtype
        den = torch.tensor([2.0, 3.0, 0.0], dtype=torch.float32) + 1e-5
        expect = torch.stack([torch.tensor([2.0, 0, 0], dtype=dtype) / den[0],
                              torch.tensor([30.0, 6, 0], dtype=dtype) / den[1],
                              torch.zeros(3, dtype=dtype)])
        assert torch.equal(off, expect), (dtype, off)
        clamped = _encoder("clamped").to(dtype).eval()(*args)["cluster_mean"][0]
        assert torch.equal(clamped, torch.stack([torch.tensor([1.0, 0, 0], dtype=dtype),
                                                 torch.tensor([10.0, 2, 0], dtype=dtype),
                                                 node_a[0, 2].to(dtype)]))
    with pytest.raises(ValueError, match="clamped or official"):
        SONetEncoder(cluster_mean="zero")


def test_cluster_mean_in_the_model_changes_no_parameter_only_the_outputs():
    a, b = seeded(conf_of()), seeded(conf_of({"cluster_mean": "official"}))
    assert_same_state(a, b)
    x = batch()
    x["node_a"] = x["points"][:, :16].clone()
    x["node_b"] = x["points"][:, 16:28].clone()
    x["node_a"][:, -1] = 1000.0  # an empty cluster: at its node here, at 0 there
    assert not torch.equal(run(a, x, False)["pc_feat"], run(b, x, False)["pc_feat"])


def test_interp_eps_is_what_the_interpolation_adds_to_the_distance_sum():
    q = torch.tensor([[[0.0, 0, 0]]])
    ref = torch.tensor([[[1.0, 0, 0], [3, 0, 0]]])
    feats = torch.tensor([[[10.0, 20.0]]])
    idx = torch.tensor([[[0, 1]]])
    w = lambda eps: (1 - 1 / (4 + eps), 1 - 3 / (4 + eps))  # noqa: E731
    for eps in (0.0, 1e-8, 0.5):
        out = interpolate_features(q, ref, feats, idx, eps)
        w0, w1 = w(eps)
        assert out.item() == pytest.approx(10 * w0 + 20 * w1, rel=1e-6)
    assert torch.equal(interpolate_features(q, ref, feats, idx),
                       interpolate_features(q, ref, feats, idx, 1e-8))
    on_nodes = interpolate_features(ref[:, :1], ref[:, :1], feats[..., :1], idx[..., :1], 0.0)
    assert torch.isnan(on_nodes).all()  # the official weights: 0 / 0 on a node (no epsilon)
    a, b = seeded(conf_of()), seeded(conf_of({"interp_eps": 0.0}))
    assert_same_state(a, b)
    assert b.pc_decoder.interp_eps == 0.0 and a.pc_decoder.interp_eps == 1e-8


def test_neutral_keys_keep_the_training_identity_of_networks_trained_before_them():
    """A switch at the value that keeps the earlier network is left out of the training
    identity (so the zoo's keys stay); any other value is in it."""
    from corri2p.catalog import method_configs_dir
    from corri2p.methods import load_method
    from corri2p.methods.networks import network_train_conf
    from corri2p.models.conf import NEUTRAL_KEYS
    from corri2p.train.trainer import train_identity

    base = network_train_conf(load_method(method_configs_dir() / "corri2p.yaml"), "cpu")
    ident = train_identity(base)
    for dotted in NEUTRAL_KEYS:
        leaf = dotted.split(".")[1]
        assert leaf in base.model and base.model[leaf] == NEUTRAL_KEYS[dotted]
        assert leaf not in ident["model"], dotted
    assert "head_bias" in ident["model"]  # a switch of before stays
    for key, value in (("attention_bias", False), ("cluster_mean", "official"),
                       ("interp_eps", 0.0)):
        moved = train_identity(OmegaConf.merge(base, {"model": {key: value}}))
        assert moved["model"][key] == value
        assert {k: v for k, v in moved["model"].items() if k != key} == ident["model"]
