"""The shipped methods: registry and groups, network configs, DeepI2P labels and loss, samplers on
structure, pipelines on perfect network outputs, and one smoke test per registered method
(train one step, predict two tiny synthetic test pairs, score)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import corri2p.methods as M
from corri2p.data.pairs import PairDataset, PairFile
from corri2p.errors import Corri2pError
from corri2p.eval.predictions import read_predictions
from corri2p.eval.score import score_file
from corri2p.geometry import project, transform_points
from corri2p.losses import overlap_ground_truth
from corri2p.methods.deepi2p import deepi2p_labels, focal_loss
from corri2p.methods.samplers import iss_keypoints, sift_cells, sift_keypoints
from corri2p.metrics import pose_errors

TINY = ["model.image_encoder.layers=[1,1,1,1]", "model.image_encoder.width=8",
        "model.point_encoder.num_node_a=32", "model.point_encoder.num_node_b=32",
        "model.point_encoder.channels=[8,32,64]", "model.fusion.hidden=32",
        "model.feature_dim=16", "loss.num_samples=64", "epochs=1", "max_steps_per_epoch=1",
        "batch_size=2", "val.every_epochs=0", "progress=false", "threads=1", "num_workers=0"]
SHIPPED = M.load_methods()
VARIANTS = [(n, p) for n, m in SHIPPED.items() for p in m.conf.protocols]  # (name, protocol)


@pytest.fixture(scope="module")
def data(tiny_data):
    """The tiny synthetic KITTI prepared at the cpu preset (conftest)."""
    return tiny_data


@pytest.fixture(scope="module")
def runs(data, tmp_path_factory):
    """Every network of the shipped methods (by name) trained for one step (tiny model, cpu
    profile)."""
    from corri2p.train import train

    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name, protocol in VARIANTS:
        m = SHIPPED[name].under(protocol)
        for role in m.networks():
            key = (m.network_name(role), protocol)
            if key not in out:
                conf = M.network_train_conf(m, "cpu", str(data),
                                            [*TINY, f"out={base / '-'.join(key)}"], role)
                out[key] = train(conf, m.family)
    return out


def _runs_of(m, runs):
    return {role: runs[m.network_name(role), m.protocol] for role in m.networks()}


# --- the shipped methods as configs -----------------------------------------------------------

def test_groups_resolve():
    names = lambda gs: [s.name for s in M.select(gs, SHIPPED)]  # noqa: E731
    assert names(["table1"]) == ["corri2p", "deepi2p_2d", "deepi2p_3d", "grid_cls_epnp"]
    assert names(["table4"]) == ["corri2p", "deepi2p_2d", "deepi2p_3d", "grid_cls_epnp"]
    assert set(names(["table5"])) == {"corri2p", "deepi2p_2d", "sampler_random_random",
                                      "sampler_sift_iss"}
    t2 = M.select(["table2"], SHIPPED)
    assert {(m.conf.options.img_sampler, m.conf.options.pc_sampler) for m in t2} == {
        ("random", "random"), ("random", "score"), ("score", "random"), ("score", "iss"),
        ("sift", "score"), ("sift", "iss"), ("score", "score")}
    assert all(m.network_name() == "corri2p_desc" for m in t2)
    assert all(("score_network" in m.networks()) == ("score" in m.conf.options.values())
               for m in t2)
    assert all(m.network_name("score_network") == "corri2p" for m in t2
               if "score_network" in m.networks())
    assert len(names(["table3"])) == 4 and "corri2p_noattn" in names(["fig7"])
    abl = set(names(["ablations"]))
    assert abl >= set(names(["table2", "table3", "fig7"])) and "grid_cls_epnp" not in abl
    assert len(SHIPPED) == 28
    seeds = names(["seeds"])
    assert len(seeds) == 8 and all(SHIPPED[n].conf.seed_of for n in seeds)
    assert not set(seeds) & set(names(["table1"]))  # their rows join Table I's as a spread
    assert names(["all"]) == [n for n in SHIPPED if "reference" not in n]  # hours: by name only
    assert names(["reference"]) == ["deepi2p_2d_reference@official",
                                    "deepi2p_3d_reference@official"]
    assert names(["corri2p,table1", "deepi2p_2d"]) == names(["table1"])  # each once
    with pytest.raises(Corri2pError, match="unknown method"):
        M.select(["nope"], SHIPPED)
    text = M.describe_methods(SHIPPED)
    assert all(name in text for name in SHIPPED)


def test_method_config_errors_name_the_key(tmp_path):
    """A typo anywhere in a method config fails at load, in one line naming the key."""
    cases = {
        "famly: corri2p\n": "famly",
        "family: nope\n": "nope",
        "family: corri2p\ngroups: [tabel1]\n": "tabel1",
        "family: corri2p\npipeline: grid_cls\n": "grid_cls",
        "family: corri2p\noptions: {img_smpler: score}\n": "img_smpler",
        "family: corri2p\noptions: {img_sampler: sfit}\n": "sfit",
        "family: corri2p\noptions: {solver: epnp_ransac_papr}\n": "epnp_ransac_papr",
        "family: corri2p\noptions: {solver_conf: {iteratons: 5}}\n": "iteratons",
        "family: deepi2p\npipeline: inverse_projection\noptions: {solver: pnp_default}\n":
            "pnp_default",
        "family: corri2p\nnetwork: {nme: x}\n": "nme",
        "family: corri2p\nnetwork: {profiles: {gpu: {}}}\n": "gpu",
        "family: corri2p\nnetwork: {profiles: {cpu: 5}}\n": "must be keys",
        "family: corri2p\nnetwork: {train: {loss: {det_wieght: 0}}}\n": "det_wieght",
        "family: corri2p\noptions: {sift_conf: {nfeature: 5}}\n": "nfeature",
    }
    for i, (text, key) in enumerate(cases.items()):
        path = tmp_path / f"m{i}.yaml"
        path.write_text(text)
        with pytest.raises(Corri2pError) as e:
            M.load_method(path)
        msg = str(e.value)
        assert key in msg and "\n" not in msg, msg
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "mine.py").write_text("import no_such_module\n")
    (broken / "m.yaml").write_text("family: mine\n")
    with pytest.raises(Corri2pError, match="mine.py: the family module fails to import: "
                                           "ModuleNotFoundError"):
        M.load_method(broken / "m.yaml")


def test_training_configs_are_checked_at_load_and_kept(tmp_path):
    """load_method finds a bad training key before anything trains; a prediction process may
    skip that check (its parent made it), and the key still fails there when a config is
    built. A training config is built once per process for the same inputs."""
    bad = tmp_path / "m.yaml"
    bad.write_text("family: corri2p\nnetwork: {train: {loss: {det_wieght: 0}}}\n")
    with pytest.raises(Corri2pError, match="det_wieght"):
        M.load_method(bad)
    m = M.load_method(bad, check_training=False)
    with pytest.raises(Corri2pError, match="det_wieght"):
        M.network_train_conf(m, "cpu")
    with pytest.raises(Corri2pError, match="solvr"):  # the options are still checked
        (tmp_path / "o.yaml").write_text("family: corri2p\noptions: {solvr: x}\n")
        M.load_method(tmp_path / "o.yaml", check_training=False)
    m = SHIPPED["corri2p"]
    a, b = M.network_train_conf(m, "cpu"), M.network_train_conf(m, "cpu")
    assert a is b and OmegaConf.is_readonly(a)
    c = M.network_train_conf(m, "cpu", overrides=["lr=0.5"])
    assert c.lr == 0.5 and a.lr != 0.5
    assert M.network_train_conf(m, "paper").epochs != a.epochs


def test_network_confs():
    c = M.network_train_conf(SHIPPED["sampler_sift_iss"], "cpu")
    assert c.loss.det_weight == 0 and c.model.fusion.mode == "softmax"
    c = M.network_train_conf(SHIPPED["corri2p_noattn"], "paper")
    assert c.loss.det_weight == 0 and c.model.fusion.mode == "none"
    for p, (cpu_n, k) in {5120: (1024, 8), 10240: (2048, 8), 40960: (8192, 32)}.items():
        c = M.network_train_conf(SHIPPED[f"corri2p_n{p}"], "cpu")
        assert (c.num_points, c.model.point_encoder.k_ab) == (cpu_n, k)
        c = M.network_train_conf(SHIPPED[f"corri2p_n{p}"], "paper")
        assert c.num_points == p and c.model.point_encoder.k_ab == k
    from corri2p.train import train_identity

    same = lambda a, b, prof: train_identity(M.network_train_conf(SHIPPED[a], prof)) == \
        train_identity(M.network_train_conf(SHIPPED[b], prof))  # noqa: E731
    assert same("corri2p_n20480", "corri2p", "cpu")  # one training run serves both
    assert same("corri2p_n40960", "corri2p", "paper")
    assert not same("corri2p_n40960", "corri2p", "cpu")
    d = M.network_train_conf(SHIPPED["grid_cls_epnp"], "paper")
    assert (d.family, d.model.name, d.model.fusion.mode, d.model.stride) == (
        "deepi2p", "deepi2p", "mean", 32)
    assert (d.lr, d.lr_gamma, d.lr_step_epochs) == (1e-3, 0.5, 20)
    c = M.network_train_conf(SHIPPED["deepi2p_2d"], "cpu")
    assert (c.model.stride, c.model.image_hw, c.lr_step_epochs) == (16, [80, 256], 8)
    assert M.network_train_conf(SHIPPED["deepi2p_3d"], "cpu", overrides=["epochs=3"]).epochs == 3
    assert M.network_train_conf(SHIPPED["deepi2p_3d"], "cpu", overrides={"epochs": 4}).epochs == 4
    # the cpu budget: 25 batches of 8 per epoch, one thread
    c = M.network_train_conf(SHIPPED["corri2p"], "cpu")
    assert (c.max_steps_per_epoch, c.batch_size, c.epochs, c.threads) == (25, 8, 10, 1)


# --- DeepI2P labels and loss ------------------------------------------------------------------

def test_frustum_and_grid_labels_match_projection(data):
    ds = PairDataset(data / "test.h5", num_points=4096)
    for i in range(2):
        it = ds[i]
        H, W = it["image"].shape[-2:]
        for s in (16, 32) if H % 32 == 0 else (16,):
            lab = deepi2p_labels(it["K"][None], it["T_cam_pc"][None], it["points"][None],
                                 (H, W), s)
            cam = transform_points(it["T_cam_pc"].double().numpy(), it["points"].double().numpy())
            uv, z = project(it["K"].double().numpy(), cam)
            with np.errstate(invalid="ignore"):
                inside = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < W - 0.5) & \
                    (uv[:, 1] >= -0.5) & (uv[:, 1] < H - 0.5)
            got_in = lab["in_image"][0].numpy()
            # float32 vs float64 projection may disagree for points within 1e-3 px of a border
            edge = np.abs(np.stack([uv[:, 0] + 0.5, W - 0.5 - uv[:, 0], uv[:, 1] + 0.5,
                                    H - 0.5 - uv[:, 1]])).min(0) < 1e-3
            assert inside.sum() > 100 and np.all((got_in == inside) | edge)
            both = inside & got_in & ~edge
            cell = (np.floor((uv[both, 1] + 0.5) / s) * (W // s)
                    + np.floor((uv[both, 0] + 0.5) / s)).astype(int)
            got_cell = lab["cell"][0].numpy()
            near = (np.abs(((uv[both] + 0.5) / s) - np.round((uv[both] + 0.5) / s)) < 1e-3).any(1)
            assert np.all((got_cell[both] == cell) | near)
            assert np.all(got_cell[~got_in] == -1)


def test_focal_loss():
    logits = torch.tensor([[[0.0, 2.0], [0.0, -1.0]]]).transpose(1, 2)  # (1, 2, 2)
    target = torch.tensor([[0, 1]])
    p = torch.softmax(logits, dim=1)
    pt = torch.stack([p[0, 0, 0], p[0, 1, 1]])
    want = (-0.5 * (1 - pt) ** 2 * pt.log()).mean()
    torch.testing.assert_close(focal_loss(logits, target, 0.5, 2.0), want)
    ce = torch.nn.functional.cross_entropy(logits, target)
    torch.testing.assert_close(focal_loss(logits, target, 0.5, 0.0), 0.5 * ce)


# --- samplers on structure --------------------------------------------------------------------

def test_sift_keypoints_lie_on_structure(data):
    rng = np.random.default_rng(0)
    img = np.full((80, 256, 3), 128, np.uint8)
    blocks = rng.integers(0, 256, (10, 16, 3), dtype=np.uint8)
    img[:, 128:] = np.kron(blocks, np.ones((8, 8, 1), np.uint8))  # textured right half
    uv = sift_keypoints(img)
    assert len(uv) > 10 and uv[:, 0].min() > 128 - 8  # none in the flat half
    cells = sift_cells(img, 4)
    assert len(cells) and (cells % 64).min() >= 30  # cells of the textured half

    import cv2
    with PairFile(data / "test.h5") as f:
        image = f[0]["image"]
    g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(float)
    grad = cv2.dilate(np.hypot(cv2.Sobel(g, cv2.CV_64F, 1, 0), cv2.Sobel(g, cv2.CV_64F, 0, 1)),
                      np.ones((5, 5)))  # largest gradient within 2 px
    uv = sift_keypoints(image)
    px = np.clip(np.round(uv).astype(int), 0, [image.shape[1] - 1, image.shape[0] - 1])
    at_kp = grad[px[:, 1], px[:, 0]]
    assert len(uv) > 20
    # random pixels would give 0.5 and the flat fraction of the image (about 0.14)
    assert np.mean(at_kp > np.median(grad)) > 0.7  # keypoints on high local gradient
    assert np.mean(at_kp < 10) < min(0.1, 0.5 * np.mean(grad < 10))  # few on flat pixels


def test_iss_keypoints_lie_on_structure(data):
    s = 0.1
    g = np.arange(-4, 4 + 1e-9, s)
    X, Y = np.meshgrid(g, g)
    plane = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    plane = plane[(np.abs(plane[:, 0]) > 1) | (np.abs(plane[:, 1]) > 1)]
    b, h = np.arange(-1, 1 + 1e-9, s), np.arange(s, 2 + 1e-9, s)
    B1, B2 = np.meshgrid(b, b)
    faces = [np.stack([B1.ravel(), B2.ravel(), np.full(B1.size, 2.0)], 1)]
    A, Hh = np.meshgrid(b, h)
    for c in (-1.0, 1.0):
        faces += [np.stack([np.full(A.size, c), A.ravel(), Hh.ravel()], 1),
                  np.stack([A.ravel(), np.full(A.size, c), Hh.ravel()], 1)]
    pts = np.unique(np.round(np.concatenate([plane, *faces]), 6), axis=0)  # a box on the ground
    kp = pts[iss_keypoints(pts)]
    dx, dy = np.abs(np.abs(kp[:, 0]) - 1), np.abs(np.abs(kp[:, 1]) - 1)
    dz = np.minimum(np.abs(kp[:, 2]), np.abs(kp[:, 2] - 2))
    to_edge = np.stack([np.hypot(dx, dy), np.hypot(dx, dz), np.hypot(dy, dz)]).min(0)
    assert len(kp) >= 4 and to_edge.max() <= 2.5 * s  # every keypoint on an edge of the box

    from scipy.spatial import cKDTree
    with PairFile(data / "test.h5") as f:
        p = f[0]["points"].astype(np.float64)
    idx = iss_keypoints(p)
    _, nn = cKDTree(p).query(p, k=16)
    nb = p[nn] - p[nn].mean(1, keepdims=True)
    ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", nb, nb))
    variation = ev[:, 0] / ev.sum(1)  # surface variation (curvature) of each point
    assert len(idx) > 20 and np.median(variation[idx]) > 1.5 * np.median(variation)


# --- pipelines on perfect network outputs -----------------------------------------------------

def _perfect_outputs(it: dict, stride: int) -> tuple[dict, dict]:
    H, W = it["image"].shape[-2:]
    gt = overlap_ground_truth(it["K"][None], it["T_cam_pc"][None], it["points"][None], (H, W),
                              stride)
    inside, cell = gt["in_image"][0].numpy(), gt["cell"][0].numpy()
    h, w = H // stride, W // stride
    img_feat = np.eye(h * w, dtype=np.float32).reshape(h * w, h, w)
    pc_feat = np.zeros((h * w, len(cell)), np.float32)
    pc_feat[cell[inside], np.flatnonzero(inside)] = 1.0
    ctx = {"pair_id": it["pair_id"], "K": it["K"].double().numpy(),
           "points": it["points"].double().numpy(),
           "image": (it["image"].permute(1, 2, 0).numpy() * 255).astype(np.uint8)}
    out = {"img_feat": img_feat, "img_score": gt["overlap"][0].numpy().astype(np.float32),
           "pc_feat": pc_feat, "pc_score": inside.astype(np.float32),
           "grid_logits": np.eye(h * w, dtype=np.float32)[:, cell.clip(0)]}
    return out, ctx


@pytest.mark.parametrize("pipeline,stride,options,max_rte,max_rre", [
    ("correspondence", 4, {}, 0.5, 2.0),
    ("grid_cls", 16, {}, 2.5, 8.0),
    ("inverse_projection", 16, {"solver": "inverse_projection_2d"}, None, None),
])
def test_pipelines_on_perfect_outputs(data, pipeline, stride, options, max_rte, max_rre):
    ds = PairDataset(data / "test.h5", num_points=4096)
    T_est, T_gt = [], []
    for i in range(2):
        it = ds[i]
        out, ctx = _perfect_outputs(it, stride)
        family = M.load_family("corri2p" if pipeline == "correspondence" else "deepi2p")
        row = family.run(pipeline, out, ctx, options, np.random.default_rng(0))
        assert row["pc_overlap"].shape == (4096,) and row["num_corr"] > 100
        t_gt = it["T_cam_pc"].double().numpy()
        if pipeline == "grid_cls" and np.linalg.norm(t_gt[:3, 3]) >= 14.14:
            assert not row["valid"]  # the protocol's rejection
            continue
        assert row["valid"] and np.isfinite(row["T_est"]).all()
        T_est.append(row["T_est"])
        T_gt.append(t_gt)
    if max_rte is not None and T_est:
        err = pose_errors(np.stack(T_est), np.stack(T_gt))
        assert err.rte.max() < max_rte and err.rre.max() < max_rre


def test_grid_cls_rejects_too_few_points(data):
    it = PairDataset(data / "test.h5", num_points=4096)[0]
    out, ctx = _perfect_outputs(it, 16)
    out["pc_score"] = np.zeros_like(out["pc_score"])
    out["pc_score"][:3] = 1.0
    row = M.load_family("deepi2p").run("grid_cls", out, ctx, {}, np.random.default_rng(0))
    assert not row["valid"] and np.isnan(row["T_est"]).all() and row["num_corr"] == 3


# --- every registered method: train one step, predict, score ----------------------------------

@pytest.mark.parametrize("name,protocol", VARIANTS)
def test_smoke_every_method(name, protocol, data, runs, tmp_path):
    m = SHIPPED[name].under(protocol)
    for run in _runs_of(m, runs).values():
        assert (run / "model.pt").is_file()
    # the reference inverse projection (minutes a pair here) with a token budget
    quick = ({"solver_conf": {"restarts": 2, "max_iterations": 5}}
             if "reference" in m.options()["solver"] else {})
    path = M.predict(m, _runs_of(m, runs), data / "test.h5", tmp_path / "pred.h5", max_pairs=2,
                     options=m.options(quick))
    pred = read_predictions(path)
    assert len(pred.pair_id) == 2 and pred.T_est.shape == (2, 4, 4)
    for T, ok in zip(pred.T_est, pred.valid):
        assert ok == np.isfinite(T).all()
    for f in ("time_net_s", "time_solver_s", "num_corr", "num_inliers", "pc_overlap"):
        assert f in pred.extra
    with PairFile(data / "test.h5") as f:
        n_stored = f.field("points").shape[1]
    assert all(len(x) == n_stored for x in pred.extra["pc_overlap"])
    has_corr = m.pipeline in ("correspondence", "grid_cls")
    assert ("corr_uv" in pred.extra) == has_corr
    assert ("img_overlap" in pred.extra) == (m.pipeline == "correspondence")
    a = pred.attrs
    assert a["method"] == m.name and a["protocol"] == protocol
    assert a["num_params"] > 0 and a["gflops"] > 0
    assert a["size_mb"] > 0 and a["peak_memory_mb"] > 0
    assert a.get("grid_stride") == ({"grid_cls": 16, "correspondence": 4}.get(m.pipeline))
    from corri2p.eval.predictions import test_set_fingerprint

    assert a["test_set"] == test_set_fingerprint(data / "test.h5")
    scores = score_file(path, data / "test.h5")
    assert scores.summary["n_predicted"] == 2
    if m.conf.options.get("img_sampler") == "gt":  # the oracle sampler: exact overlap
        assert scores.per_pair["overlap_img_precision"][:2].min() == 1.0


def _same_predictions(a, b):
    assert list(a.pair_id) == list(b.pair_id)
    np.testing.assert_array_equal(a.T_est, b.T_est)
    np.testing.assert_array_equal(a.valid, b.valid)
    assert set(a.extra) == set(b.extra)
    for key in set(a.extra) - {"time_net_s", "time_solver_s"}:
        for x, y in zip(a.extra[key], b.extra[key]):
            np.testing.assert_array_equal(x, y, err_msg=key)
    for key in ("num_params", "size_mb", "gflops", "peak_memory_mb", "num_points", "options",
                "method", "network", "family", "runs", "pipeline", "protocol", "test_set"):
        assert a.attrs[key] == b.attrs[key], key
    assert a.attrs.get("grid_stride") == b.attrs.get("grid_stride")


def test_methods_sharing_networks_predict_as_they_do_alone(data, runs, tmp_path, monkeypatch):
    """predict_group loads a network that several methods share once and runs it once a pair;
    every method's file is the one it gets alone (the Score rows share CorrI2P's network as
    their score network, Grid Cls. and DeepI2P share one network; corri2p_n5120 has its
    own)."""
    import importlib

    P = importlib.import_module("corri2p.methods.predict")  # the module, not the function

    names = ["corri2p", "sampler_random_score", "sampler_random_random", "corri2p_n5120",
             "grid_cls_epnp", "deepi2p_2d", "corri2p_fastpnp"]
    loaded, calls = [], {}
    real_load = P.load_network

    def counting_load(path, family, device="cpu"):
        model, conf = real_load(path, family, device)
        loaded.append(Path(path).name)
        forward = model.forward

        def counted(*a, **kw):
            calls[Path(path).name] = calls.get(Path(path).name, 0) + 1
            return forward(*a, **kw)

        model.forward = counted
        return model, conf

    monkeypatch.setattr(P, "load_network", counting_load)
    tasks = [M.PredictTask(SHIPPED[n], _runs_of(SHIPPED[n], runs), tmp_path / f"group-{n}.h5")
             for n in names]
    together = M.predict_group(tasks, data / "test.h5", max_pairs=2)
    assert together == [t.out_path for t in tasks]
    # corri2p, corri2p_desc, corri2p_n5120 and deepi2p, each loaded once; each forward: the
    # two model-statistics passes, then one a pair
    assert sorted(loaded) == sorted({r.name for n in names for r in _runs_of(SHIPPED[n], runs)
                                     .values()}) and len(loaded) == 4
    assert set(calls.values()) == {2 + 2}
    monkeypatch.undo()
    for n, path in zip(names, together):
        alone = M.predict(SHIPPED[n], _runs_of(SHIPPED[n], runs), data / "test.h5",
                          tmp_path / f"alone-{n}.h5", max_pairs=2)
        _same_predictions(read_predictions(path), read_predictions(alone))


# --- evaluation of a fixed checkpoint is reproducible -----------------------------------------

_PREDICT = """
import sys, corri2p.methods as M
m = M.load_methods()[sys.argv[1]]
nets = dict(zip(m.networks(), sys.argv[4:]))
path = M.predict(m, nets, sys.argv[2], sys.argv[3], max_pairs=3)
"""


@pytest.mark.slow
@pytest.mark.parametrize("name", ["corri2p", "grid_cls_epnp", "deepi2p_3d"])
def test_two_processes_give_identical_predictions(name, data, runs, tmp_path):
    """One checkpoint, evaluated twice in two fresh processes: every RANSAC, inverse-projection
    restart and sampler is seeded by (seed, pair, method), so the per-pair results agree to the
    bit (timings aside)."""
    import subprocess
    import sys

    nets = [str(r) for r in _runs_of(SHIPPED[name], runs).values()]
    preds = []
    for i in range(2):
        out = tmp_path / f"pred{i}.h5"
        subprocess.run([sys.executable, "-c", _PREDICT, name, str(data / "test.h5"), str(out),
                        *nets], check=True, capture_output=True, text=True)
        preds.append(read_predictions(out))
    a, b = preds
    assert list(a.pair_id) == list(b.pair_id)
    np.testing.assert_array_equal(a.T_est, b.T_est)
    np.testing.assert_array_equal(a.valid, b.valid)
    for key in set(a.extra) - {"time_net_s", "time_solver_s"}:
        for x, y in zip(a.extra[key], b.extra[key]):
            np.testing.assert_array_equal(x, y, err_msg=key)
    sa = score_file(tmp_path / "pred0.h5", data / "test.h5").per_pair
    sb = score_file(tmp_path / "pred1.h5", data / "test.h5").per_pair
    cols = [c for c in sa.columns if not c.startswith("time")]
    assert sa[cols].equals(sb[cols])
