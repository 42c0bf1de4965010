"""CorrI2P losses: ground truth at the 1/4 grid, sampling, descriptor/detector losses,
gradient flow and one optimisation step."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from factories import TINY_MODEL
from torch.nn import functional as F

from corri2p.conf import build_conf
from corri2p.geometry import scale_intrinsics
from corri2p.losses import (
    LossConf,
    cell_intrinsics,
    circle_loss_floor,
    corri2p_loss,
    descriptor_loss,
    detector_loss,
    overlap_ground_truth,
    sample_from_mask,
    sample_pairs,
)
from corri2p.models import ModelConf, build_model
from corri2p.train.synthetic import synthetic_pair

K_IMG = torch.tensor([[50.0, 0, 47.5], [0, 50.0, 31.5], [0, 0, 1]])  # 64 x 96 image


def _points_at_pixels(uv_px, z, K=K_IMG):
    uv_px = torch.as_tensor(uv_px, dtype=torch.float32)
    x = (uv_px[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (uv_px[:, 1] - K[1, 2]) / K[1, 1] * z
    return torch.stack((x, y, torch.full_like(x, z)), dim=-1)


def test_cell_intrinsics_match_geometry():
    Kc = cell_intrinsics(K_IMG[None], 4)[0].double().numpy()
    np.testing.assert_allclose(Kc, scale_intrinsics(K_IMG.double().numpy(), 0.25), atol=1e-6)
    Kcorner = cell_intrinsics(K_IMG, 4, "corner")
    assert Kcorner[0, 2] == pytest.approx(47.5 / 4)
    with pytest.raises(ValueError):
        cell_intrinsics(K_IMG, 4, "middle")


def test_ground_truth_cells_and_masks():
    # pixel 4i + 1.5 is the centre of cell i (cell i covers pixels 4i - 0.5 .. 4i + 3.5)
    uv = [[4 * 3 + 1.5, 4 * 2 + 1.5], [0.0, 0.0], [95.4, 63.4], [-0.6, 10.0], [10.0, 64.0]]
    pts = _points_at_pixels(uv, 5.0)
    behind = -_points_at_pixels([[40.0, 30.0]], 5.0)  # z < 0, would project inside
    pts = torch.cat((pts, behind))[None]
    gt = overlap_ground_truth(K_IMG[None], torch.eye(4)[None], pts, (64, 96))
    torch.testing.assert_close(gt["uv"][0, 0], torch.tensor([3.0, 2.0]), atol=1e-4, rtol=0)
    assert gt["in_image"][0].tolist() == [True, True, True, False, False, False]
    assert gt["cell"][0, 0] == 2 * 24 + 3 and gt["cell"][0, 1] == 0
    assert gt["cell"][0, 2] == 15 * 24 + 23 and gt["cell"][0, 3] == -1
    assert gt["overlap"].shape == (1, 16, 24) and gt["overlap"].sum() == 3
    assert gt["overlap"][0, 2, 3] and gt["overlap"][0, 15, 23]


def test_ground_truth_uses_T_cam_pc():
    pts_cam = _points_at_pixels([[20.0, 20.0]], 4.0)
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([1.0, 2.0, 3.0])  # X_cam = X_pc + t
    gt = overlap_ground_truth(K_IMG[None], T[None], (pts_cam - T[:3, 3])[None], (64, 96))
    ref = overlap_ground_truth(K_IMG[None], torch.eye(4)[None], pts_cam[None], (64, 96))
    torch.testing.assert_close(gt["uv"], ref["uv"])


def test_sample_from_mask():
    mask = torch.tensor([[True, False, True, True], [False, True, False, False],
                         [False] * 4])
    idx, ok = sample_from_mask(mask, 3, torch.Generator().manual_seed(0))
    assert sorted(idx[0].tolist()) == [0, 2, 3]  # without replacement
    assert idx[1].tolist() == [1, 1, 1]  # repeated when too few
    assert ok.tolist() == [True, True, False]


def test_sample_pairs_cells_belong_to_points():
    p = synthetic_pair(np.random.default_rng(0), (64, 96), 3000)
    batch = {k: torch.as_tensor(np.asarray(p[k]), dtype=torch.float32)[None]
             for k in ("K", "T_cam_pc", "points")}
    gt = overlap_ground_truth(batch["K"], batch["T_cam_pc"], batch["points"], (64, 96))
    s = sample_pairs(gt, 64, torch.Generator().manual_seed(0))
    assert gt["in_image"][0, s["pc_in"][0]].all() and not gt["in_image"][0, s["pc_out"][0]].any()
    assert (gt["cell"][0, s["pc_in"][0]] == s["img_in"][0]).all()
    assert not gt["overlap"].flatten(1)[0, s["img_out"][0]].any()
    assert s["has_in"].all() and s["has_out"].all() and s["has_empty"].all()


def _features(n, C=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    return F.normalize(torch.randn(1, C, n, generator=g), dim=1)


def test_descriptor_loss_circle_floor_and_violation():
    n = 6
    f = _features(n).requires_grad_(True)
    pos = torch.eye(n, dtype=torch.bool)[None]
    basis = torch.eye(n)[None]  # orthogonal: d = 1 between different samples
    loss_orth = descriptor_loss(basis, basis, pos, 0.2, 0.8)  # neg margin 0.8 < d = 1: holds
    assert loss_orth.item() == pytest.approx(circle_loss_floor(n), abs=1e-5)
    loss_bad = descriptor_loss(basis, basis, pos)  # neg margin 1.8 > 1: violated
    assert loss_bad.item() > circle_loss_floor(n) + 0.1
    # a satisfied loss has zero gradient; a violated one does not
    x = basis.clone().requires_grad_(True)
    descriptor_loss(x, basis, pos, 0.2, 0.8).sum().backward()
    assert x.grad.abs().max() == 0
    descriptor_loss(f, f.detach().flip(2), pos).sum().backward()
    assert f.grad.abs().max() > 0


def test_descriptor_loss_hardest_form_zero_when_margins_hold():
    v = torch.tensor([[[1.0, -1.0]]])  # two 1-d unit features, opposite: d = 2 off-diagonal
    pos = torch.eye(2, dtype=torch.bool)[None]
    assert descriptor_loss(v, v, pos, form="hardest").item() == 0.0
    assert descriptor_loss(v, -v, pos, form="hardest").item() > 0
    with pytest.raises(ValueError):
        descriptor_loss(v, v, pos, form="triplet")


def test_detector_loss_bounds():
    one, zero = torch.ones(2, 5), torch.zeros(2, 5)
    torch.testing.assert_close(detector_loss(one, zero, one, zero), torch.zeros(2))
    torch.testing.assert_close(detector_loss(zero, one, zero, one), torch.full((2,), 4.0))


TINY = {**TINY_MODEL, "point_encoder": {**TINY_MODEL["point_encoder"], "num_node_b": 16}}


def _synthetic_batch(B=2, N=2000, seed=0):
    rng = np.random.default_rng(seed)
    pairs = [synthetic_pair(rng, (64, 96), N) for _ in range(B)]
    batch = {k: torch.stack([torch.as_tensor(np.asarray(p[k]), dtype=torch.float32)
                             for p in pairs]) for k in ("K", "T_cam_pc", "points", "intensity",
                                                        "normals")}
    batch["image"] = torch.stack([torch.from_numpy(p["image"]).permute(2, 0, 1).float() / 255
                                  for p in pairs])
    return batch


def test_total_loss_gradient_reaches_both_encoders():
    torch.manual_seed(0)
    model = build_model(build_conf(ModelConf, TINY))
    batch = _synthetic_batch()
    out = model(batch, generator=torch.Generator().manual_seed(0))
    loss, parts = corri2p_loss(out, batch, LossConf(num_samples=32))
    assert torch.isfinite(loss) and loss > 0
    assert loss.item() == pytest.approx(float(parts["desc"]) + 0.5 * float(parts["det"]),
                                        rel=1e-5)
    loss.backward()
    for enc in (model.img_encoder, model.pc_encoder):
        grads = [p.grad.abs().sum() for p in enc.parameters() if p.grad is not None]
        assert grads and sum(grads) > 0
    assert model.pc_encoder.first_pn[0].weight.grad.abs().sum() > 0
    assert model.img_encoder.stem[0].weight.grad.abs().sum() > 0


def test_one_step_lowers_loss_on_fixed_batch():
    torch.manual_seed(0)
    model = build_model(build_conf(ModelConf, TINY))
    batch = _synthetic_batch(seed=1)
    g = torch.Generator().manual_seed(0)
    from corri2p.models.corri2p import prepare_nodes
    batch["node_a"], batch["node_b"] = prepare_nodes(batch, model.conf, g)
    conf = LossConf(num_samples=32)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)

    def loss_now():
        return corri2p_loss(model(batch), batch, conf, torch.Generator().manual_seed(5))[0]

    before = loss_now()
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = loss_now()
    assert after < before
