"""Parity of our ``official`` networks with the official code (``pytest -m official``).

Set ``CORRI2P_OFFICIAL_CORRI2P`` / ``CORRI2P_OFFICIAL_DEEPI2P`` to checkouts of
rsy6318/CorrI2P and lijx10/DeepI2P (``make test-official`` passes them on); without them these
tests skip, saying why. Each builds our network at the paper profile under ``official``, gives
it random BatchNorm statistics and biases, maps its weights one-to-one into the official module
(:mod:`official_parity`), runs both in eval mode on the same batch of 2 (160x512 images, the
nodes given to both, one node_a far from every point so that its cluster is empty) and compares
every output, in float32 (max abs difference <= 1e-4; DeepI2P's logits, unbounded, by their
class probabilities and relative to their scale) and float64 (<= 1e-10, where the same
function gives about 1e-14). Each switch of ``official`` set back to ``corrected`` breaks it:
the attention bias cannot be mapped, the cluster means and the interpolation move the float64
outputs far past rounding.
"""

from __future__ import annotations

import pytest
import torch
from official_parity import (
    MappingError,
    calibrate_batchnorm,
    checkout,
    map_weights,
    official_modules,
    randomise,
    skip_reason,
)
from omegaconf import OmegaConf
from torch import nn
from torch.nn import functional as F

from corri2p.catalog import method_configs_dir
from corri2p.methods import load_method
from corri2p.methods.networks import network_train_conf
from corri2p.models import build_model

pytestmark = pytest.mark.official

TOL = {torch.float32: 1e-4, torch.float64: 1e-10}

# ours -> official module prefixes (within a prefix, tensors pair up in registration order)
CORRI2P_PREFIXES = [
    ("img_encoder", "img_encoder.backbone"),
    ("pc_encoder.first_pn", "pc_encoder.first_pointnet"),
    ("pc_encoder.second_pn", "pc_encoder.second_pointnet"),
    ("pc_encoder.knn_before", "pc_encoder.knnlayer.layers_before"),
    ("pc_encoder.knn_after", "pc_encoder.knnlayer.layers_after"),
    ("pc_encoder.final_pn", "pc_encoder.final_pointnet"),
    ("fusion.i2p.att_b", "node_b_attention_pn"),
    ("fusion.i2p.att_a", "node_a_attention_pn"),
    ("fusion.p2i.att_32", "img_32_attention_conv"),
    ("fusion.p2i.att_16", "img_16_attention_conv"),
    ("img_decoder.up16", "up_conv1"),
    ("img_decoder.up8", "up_conv2"),
    ("img_decoder.up4", "up_conv3"),
    ("pc_decoder.node_b_pn", "node_b_pn"),
    ("pc_decoder.node_a_pn", "node_a_pn"),
    ("pc_decoder.point_pn", "per_point_pn"),
    ("img_feat_head", "img_feature_layer"),
    ("img_score_head", "img_score_layer"),
    ("pc_feat_head", "pc_feature_layer"),
    ("pc_score_head", "pc_score_layer"),
]


def our_official_conf(method: str, dataset: str = "kitti", **changes):
    """The model config of ``method``'s network under ``official`` at the paper profile on
    ``dataset`` (the protocol's dataset layer applied), with ``changes`` on top."""
    m = load_method(method_configs_dir() / f"{method}.yaml").under("official")
    conf = network_train_conf(m, "paper").model
    layer = (m.family.protocol("official").datasets.get(dataset) or {}).get("paper") or {}
    return OmegaConf.merge(conf, layer.get("model") or {}, changes)


def pair_batch(num_points: int, num_nodes: int, seed: int = 0) -> dict:
    """A batch of 2: 160x512 images, a scan-like cloud (x, z over +-40 m, y over +-3 m),
    intensities, unit normals, and node_a / node_b drawn from the points, the last node_a moved
    100 m away from every point (its cluster is empty)."""
    g = torch.Generator().manual_seed(seed)
    B, N = 2, num_points
    pts = torch.rand(B, N, 3, generator=g) * torch.tensor([80.0, 6.0, 80.0]) - torch.tensor(
        [40.0, 3.0, 40.0])
    pick = torch.stack([torch.randperm(N, generator=g)[:2 * num_nodes] for _ in range(B)])
    nodes = torch.gather(pts, 1, pick[..., None].expand(B, 2 * num_nodes, 3))
    node_a, node_b = nodes[:, :num_nodes].clone(), nodes[:, num_nodes:].clone()
    node_a[:, -1] = torch.tensor([100.0, 100.0, 100.0])
    return {"image": torch.rand(B, 3, 160, 512, generator=g), "points": pts,
            "intensity": torch.rand(B, N, generator=g),
            "normals": F.normalize(torch.randn(B, N, 3, generator=g), dim=-1),
            "node_a": node_a, "node_b": node_b}


def official_inputs(batch: dict) -> tuple[torch.Tensor, ...]:
    """The batch in the official forward's layout: pc (B, 3, N), intensity (B, 1, N), sn
    (B, 3, N), img, node_a (B, 3, Ma), node_b (B, 3, Mb)."""
    t = lambda x: x.transpose(1, 2).contiguous()  # noqa: E731
    return (t(batch["points"]), batch["intensity"][:, None].contiguous(), t(batch["normals"]),
            batch["image"], t(batch["node_a"]), t(batch["node_b"]))


def cast(batch: dict, dtype: torch.dtype) -> dict:
    return {k: v.to(dtype) for k, v in batch.items()}


def max_differences(ours: dict, theirs: dict) -> dict[str, float]:
    """The max abs difference of each output (inf where either side is not finite: a NaN
    never agrees)."""
    out = {}
    for k in ours:
        a, b = ours[k], theirs[k]
        finite = bool(torch.isfinite(a).all() and torch.isfinite(b).all())
        out[k] = float((a - b).abs().max()) if finite else float("inf")
    return out


def within(diff: dict[str, float], tol: float) -> bool:
    return all(v <= tol for v in diff.values())


# --- CorrI2P --------------------------------------------------------------------------------

def corri2p_pair(root, model_conf, seed: int = 0) -> tuple[nn.Module, nn.Module]:
    """Our CorrI2P of ``model_conf`` (random BN statistics and biases) and the official one
    with our weights mapped in (its options: 256 + 256 nodes as its loader, the KITTI k 16)."""
    torch.manual_seed(seed)
    ours = build_model(model_conf)
    randomise(ours, seed + 1)
    pe = model_conf.point_encoder
    calibrate_batchnorm(ours, pair_batch(40960, pe.num_node_a, seed=seed + 2))
    with official_modules(root) as il:
        network, options = il.import_module("network"), il.import_module("options")
        opt = options.Options()
        # its k is what options.py says (16): ours must be it; the node count is its loader's
        assert pe.k_ab == opt.k_ab, (pe.k_ab, opt.k_ab)
        opt.node_a_num = opt.node_b_num = 256  # kitti_pc_img_dataloader.py hard-codes 256
        assert (pe.num_node_a, pe.num_node_b) == (256, 256)
        official = network.CorrI2P(opt)  # its modules keep the stand-ins they imported
    map_weights(ours, official, CORRI2P_PREFIXES, ignore=("img_encoder.backbone.fc.",))
    return ours.eval(), official.eval()


def run_corri2p(root, ours: nn.Module, official: nn.Module, batch: dict) -> tuple[dict, dict]:
    with torch.no_grad():
        mine = ours(batch)
        img_feat, pc_feat, img_score, pc_score = official(*official_inputs(batch))
    return ({"img_feat": mine["img_feat"], "img_score": mine["img_score"],
             "pc_feat": mine["pc_feat"], "pc_score": mine["pc_score"]},
            {"img_feat": img_feat, "img_score": img_score[:, 0], "pc_feat": pc_feat,
             "pc_score": pc_score[:, 0]})


@pytest.fixture(scope="module")
def corri2p_root():
    why = skip_reason("corri2p")
    if why:
        pytest.skip(why)
    return checkout("corri2p")


@pytest.fixture(scope="module")
def corri2p_nets(corri2p_root):
    return corri2p_pair(corri2p_root, our_official_conf("corri2p"))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_corri2p_official_is_the_official_network(corri2p_root, corri2p_nets, dtype):
    ours, official = corri2p_nets
    batch = cast(pair_batch(40960, 256), dtype)
    a, b = run_corri2p(corri2p_root, ours.to(dtype), official.to(dtype), batch)
    diff = max_differences(a, b)
    print(f"corri2p@official vs official CorrI2P ({dtype}):", diff)
    assert within(diff, TOL[dtype]), diff


def test_corri2p_attention_bias_cannot_be_mapped(corri2p_root):
    """With the point-to-image attention bias of ``corrected``, our network has two tensors
    the official one lacks: the mapping refuses it."""
    conf = our_official_conf("corri2p", attention_bias=True)
    with pytest.raises(MappingError, match="p2i"):
        corri2p_pair(corri2p_root, conf)


# --- DeepI2P's classifier (Grid Cls. + EPnP, DeepI2P 2D / 3D) -------------------------------

DEEPI2P_PREFIXES = [
    ("img_encoder", "img_encoder.backbone"),
    ("pc_encoder.first_pn", "pc_encoder.first_pointnet"),
    ("pc_encoder.second_pn", "pc_encoder.second_pointnet"),
    ("pc_encoder.knn_before", "pc_encoder.knnlayer.layers_before"),
    ("pc_encoder.knn_after", "pc_encoder.knnlayer.layers_after"),
    ("pc_encoder.final_pn", "pc_encoder.final_pointnet"),
    ("i2p.att_b", "node_b_attention_pn"),
    ("i2p.att_a", "node_a_attention_pn"),
    ("pc_decoder.node_b_pn", "node_b_pn"),
    ("pc_decoder.node_a_pn", "node_a_pn"),
    ("classifier", "per_point_pn"),
]


def deepi2p_pair(root, model_conf, num_points: int, seed: int = 0
                 ) -> tuple[nn.Module, nn.Module]:
    """Our DeepI2P classifier of ``model_conf`` (random BN statistics and biases) and the
    official ``KeypointDetector`` (KITTI options, on the CPU) with our weights mapped in. Its
    ImageNet weights are not reachable: the URL loader returns a freshly built ResNet34's
    weights, which the mapping overwrites."""
    torch.manual_seed(seed)
    ours = build_model(model_conf)
    randomise(ours, seed + 1)
    pe = model_conf.point_encoder
    calibrate_batchnorm(ours, pair_batch(num_points, pe.num_node_a, seed=seed + 2))
    with official_modules(root) as il:
        resnet = il.import_module("models.resnet")
        resnet.load_state_dict_from_url = lambda url, progress=True: resnet.ResNet(
            3, resnet.BasicBlock, [3, 4, 6, 3]).state_dict()
        united, options = il.import_module("models.networks_united"), il.import_module(
            "kitti.options")
        opt = options.Options()
        opt.device = torch.device("cpu")
        # DeepI2P's own setting is its KITTI options.py's: ours must be it
        assert (pe.num_node_a, pe.num_node_b, pe.k_ab, num_points) == (
            opt.node_a_num, opt.node_b_num, opt.k_ab, opt.input_pt_num)
        official = united.KeypointDetector(opt)
    map_weights(ours, official, DEEPI2P_PREFIXES, ignore=("img_encoder.backbone.fc.",))
    return ours.eval(), official.eval()


def run_deepi2p(ours: nn.Module, official: nn.Module, batch: dict) -> tuple[dict, dict]:
    pc, intensity, sn, img, node_a, node_b = official_inputs(batch)
    with torch.no_grad():
        mine = ours(batch)
        coarse, fine = official(pc, intensity, sn, node_a, node_b, img)
    return ({"frustum_logits": mine["frustum_logits"], "grid_logits": mine["grid_logits"]},
            {"frustum_logits": coarse, "grid_logits": fine})


@pytest.fixture(scope="module")
def deepi2p_root():
    why = skip_reason("deepi2p")
    if why:
        pytest.skip(why)
    return checkout("deepi2p")


@pytest.fixture(scope="module")
def deepi2p_nets(deepi2p_root):
    conf = our_official_conf("grid_cls_epnp")
    return deepi2p_pair(deepi2p_root, conf, 20480)


def probabilities(out: dict) -> dict:
    """The class probabilities DeepI2P's methods read: the frustum softmax and the grid
    softmax."""
    return {k: v.softmax(dim=1) for k, v in out.items()}


def test_deepi2p_official_is_the_official_classifier_float32(deepi2p_nets):
    """float32: the class probabilities within 1e-4, the logits within 1e-4 of their largest
    magnitude (reordered float32 sums of cluster means over coordinates of tens of metres
    differ by about 1e-5 of the output's scale)."""
    ours, official = deepi2p_nets
    a, b = run_deepi2p(ours.float(), official.float(), pair_batch(20480, 128))
    diff, prob = max_differences(a, b), max_differences(probabilities(a), probabilities(b))
    scale = {k: float(v.abs().max()) for k, v in a.items()}
    print("deepi2p@official vs official DeepI2P (float32): logits", diff, "of", scale,
          "probabilities", prob)
    assert within(prob, TOL[torch.float32]), prob
    assert all(diff[k] <= TOL[torch.float32] * scale[k] for k in diff), (diff, scale)


def test_deepi2p_official_is_the_official_classifier_float64(deepi2p_nets):
    ours, official = deepi2p_nets
    a, b = run_deepi2p(ours.double(), official.double(), cast(pair_batch(20480, 128),
                                                               torch.float64))
    diff = max_differences(a, b)
    print("deepi2p@official vs official DeepI2P (float64): logits", diff)
    assert within(diff, TOL[torch.float64]), diff


@pytest.mark.parametrize("switch", [{"cluster_mean": "clamped"}, {"interp_eps": 1e-8}])
def test_deepi2p_each_switch_back_to_corrected_breaks_parity(deepi2p_root, switch):
    """Each official arithmetic switch set back to ``corrected`` moves the outputs far past
    float64 rounding (the empty cluster's mean; 1e-8 in the interpolation weights)."""
    conf = our_official_conf("grid_cls_epnp", **switch)
    ours, official = deepi2p_pair(deepi2p_root, conf, 20480)
    a, b = run_deepi2p(ours.double(), official.double(), cast(pair_batch(20480, 128),
                                                               torch.float64))
    diff = max_differences(a, b)
    print(f"deepi2p@official with {switch} (float64):", diff)
    assert max(diff.values()) > 10 * TOL[torch.float64], diff
