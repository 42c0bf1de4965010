"""The two protocols (docs/METHODS.md "Two protocols"): `official` reproduces the official
code where it changes numbers, `corrected` is the suite's. Pixel convention, point subsets,
failure behaviour, the method configs and the tables."""

import numpy as np
import pytest
from factories import ATTRS, make_pair

from corri2p.data.pairs import PairDataset, write_pairs
from corri2p.errors import Corri2pError
from corri2p.geometry import grid_intrinsics, scale_intrinsics
from corri2p.methods import load_method, load_methods, network_train_conf
from corri2p.metrics import pose_errors
from corri2p.solvers.synthetic import K_IMAGE, make_grid_problem

# --- pixel convention ---------------------------------------------------------------------------


def test_grid_intrinsics_centre_and_corner():
    K = np.array([[100.0, 0, 255.5], [0, 100.0, 79.5], [0, 0, 1]])
    np.testing.assert_allclose(grid_intrinsics(K, 4, "centre"), scale_intrinsics(K, 0.25))
    corner = grid_intrinsics(K, 4, "corner")
    np.testing.assert_allclose(corner[:2], K[:2] / 4)
    # the centre (13.5, 9.5) of cell (3, 2) lands on (3, 2) with centres; with corners on
    # (3.375, 2.375): index 3 stands for pixel 12, the corner of the cell [12, 16) that
    # floor(u / 4) assigns, half a cell before its points' centre 14
    u, v = 3 * 4 + 1.5, 2 * 4 + 1.5
    for Kc, want in ((grid_intrinsics(K, 4, "centre"), (3.0, 2.0)), (corner, (3.375, 2.375))):
        X = np.linalg.inv(K) @ np.array([u, v, 1.0]) * 10
        p = Kc @ X
        np.testing.assert_allclose(p[:2] / p[2], want, atol=1e-9)
    with pytest.raises(ValueError, match="centre, corner"):
        grid_intrinsics(K, 4, "middle")


def test_corner_bias_on_perfect_grid_labels():
    """The official cell-corner pixels give a clearly larger rotation error than cell centres,
    for Grid Cls. + EPnP (32-px cells, 0.6-cell threshold) and CorrI2P's pose (1/4 grid)."""
    from corri2p.bench.perf_protocol import convention_bias

    df = convention_bias(pairs=8, wrong_ratios=(0.0,), seed=0)
    rre = df.set_index(["setting", "convention"])["RRE mean (deg)"]
    assert rre["grid_cls_epnp", "corner"] > 2.5 * rre["grid_cls_epnp", "centre"]
    assert rre["grid_cls_epnp", "corner"] > rre["grid_cls_epnp", "centre"] + 2.0
    assert rre["corri2p", "corner"] > 5 * rre["corri2p", "centre"]
    acc = df.set_index(["setting", "convention"])["acc. (2 m, 5°)"]
    assert acc["grid_cls_epnp", "centre"] == 1.0 and acc["grid_cls_epnp", "corner"] < 1.0


def _grid_ctx(rng, stride):
    cells, xyz, T = make_grid_problem(rng, stride, 0.0, 1500)
    W, H = 512, 160
    w = W // stride
    flat = (cells[:, 1] * w + cells[:, 0]).astype(int)
    return cells, xyz, T, flat, {"pair_id": "p", "image": np.zeros((H, W, 3), np.uint8),
                                 "K": K_IMAGE, "points": xyz}


def _mean_rre(family: str, pipeline: str, stride: int, seeds: range, outputs) -> dict:
    """Mean RRE of ``pipeline`` on perfect network ``outputs(xyz, flat)`` of grid problems,
    per cell convention."""
    from corri2p.methods import load_family

    fam = load_family(family)
    errs = {}
    for conv in ("centre", "corner"):
        e = []
        for seed in seeds:
            _, xyz, T, flat, ctx = _grid_ctx(np.random.default_rng(seed), stride)
            row = fam.run(pipeline, outputs(xyz, flat), ctx, {"cell_convention": conv},
                          np.random.default_rng(seed))
            e.append(pose_errors(row["T_est"], T).rre[0])
        errs[conv] = np.mean(e)
    return errs


def test_grid_cls_pipeline_follows_the_cell_convention():
    """The pipelines pass the convention to the solver: perfect network outputs give the
    corrected pose under `centre` and the biased one under `corner`."""
    def outputs(xyz, flat):
        logits = np.full((80, len(xyz)), -10.0)
        logits[flat, np.arange(len(xyz))] = 10.0
        return {"pc_score": np.ones(len(xyz)), "grid_logits": logits}

    errs = _mean_rre("deepi2p", "grid_cls", 32, range(4), outputs)
    assert errs["corner"] > 2 * errs["centre"]


def test_correspondence_pipeline_follows_the_cell_convention():
    feat = np.random.default_rng(5).normal(size=(32, 40 * 128))
    feat /= np.linalg.norm(feat, axis=0)

    def outputs(xyz, flat):
        return {"img_feat": feat.reshape(32, 40, 128), "img_score": np.ones((40, 128)),
                "pc_feat": feat[:, flat], "pc_score": np.ones(len(xyz))}

    errs = _mean_rre("corri2p", "correspondence", 4, range(3), outputs)
    assert errs["corner"] > 5 * errs["centre"]


# --- failures ---------------------------------------------------------------------------------


def test_grid_cls_rejection_official_is_identity():
    from corri2p.methods import load_family

    fam = load_family("deepi2p")
    _, xyz, _, flat, ctx = _grid_ctx(np.random.default_rng(0), 32)
    few = np.zeros(len(xyz))
    few[:3] = 1.0  # 3 in-frustum points: rejected
    out = {"pc_score": few, "grid_logits": np.zeros((80, len(xyz)))}
    corrected = fam.run("grid_cls", out, ctx, {}, np.random.default_rng(0))
    official = fam.run("grid_cls", out, ctx, {"failure": "official"}, np.random.default_rng(0))
    assert np.isnan(corrected["T_est"]).all() and not corrected["valid"]
    np.testing.assert_array_equal(official["T_est"], np.eye(4))
    assert official["valid"]


def test_official_failure_is_an_identity_estimate():
    """A RANSAC that reports failure: no pose under `reject`; under `official` the identity,
    counted as an estimate (the official CorrI2P code ignores the flag and uses OpenCV's
    unwritten output arrays)."""
    from corri2p.methods.pipelines import solve
    from corri2p.solvers import CorrespondenceProblem, get_solver

    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(30, 3)) + [0, 0, 10]
    uv = rng.uniform(0, 50, size=(30, 2))  # no consistent pose: RANSAC fails
    K = np.array([[20.0, 0, 25], [0, 20.0, 10], [0, 0, 1]])
    solver = get_solver("epnp_ransac_paper", threshold=0.01)
    problem = CorrespondenceProblem(uv, xyz, K)
    assert not solver(problem).success
    T, ok, _, _ = solve(solver, problem)
    assert np.isnan(T).all() and not ok
    T2, ok2, _, _ = solve(solver, problem, "official")
    assert ok2
    np.testing.assert_array_equal(T2, np.eye(4))


# --- point subsets ----------------------------------------------------------------------------


@pytest.fixture()
def pairs_file(tmp_path):
    return write_pairs(tmp_path / "train.h5", [make_pair(i) for i in range(3)],
                       {**ATTRS, "split": "train"})


def _subset(ds, i=1):
    return frozenset(np.round(ds[i]["intensity"].numpy(), 6).tolist())


def test_official_loader_draws_a_fresh_subset_on_each_epochs_read(pairs_file):
    ds = PairDataset(pairs_file, train=True, num_points=32, seed=4, point_subset="per_read")
    first = _subset(ds)
    assert _subset(ds) == first  # same seed and epoch: same subset
    again = PairDataset(pairs_file, train=True, num_points=32, seed=4, point_subset="per_read")
    assert _subset(again) == first
    ds.set_epoch(1)
    assert _subset(ds) != first  # the next read (epoch) of the pair: another subset


def test_corrected_loader_keeps_one_subset(pairs_file):
    ds = PairDataset(pairs_file, train=True, num_points=32, seed=4)
    first = _subset(ds)
    for epoch in (1, 2, 5):
        ds.set_epoch(epoch)
        assert _subset(ds) == first
    # the same subset the test loader gives the pair
    assert _subset(PairDataset(pairs_file, train=False, num_points=32, seed=4)) == first
    with pytest.raises(ValueError, match="fixed, per_read"):
        PairDataset(pairs_file, train=True, num_points=32, point_subset="sometimes")


# --- configs ----------------------------------------------------------------------------------


def test_methods_under_both_protocols():
    every = load_methods()
    m = every["corri2p"]
    assert m.name == "corri2p" and m.protocol == "corrected"
    off = m.under("official")
    assert off.name == "corri2p@official" and off.config_name == "corri2p"
    assert off.options()["cell_convention"] == "corner" and off.options()["failure"] == "official"
    assert m.options()["cell_convention"] == "centre" and m.options()["failure"] == "reject"
    c, o = network_train_conf(m, "paper"), network_train_conf(off, "paper")
    assert (c.point_subset, o.point_subset) == ("fixed", "per_read")
    assert (c.loss.cell_convention, o.loss.cell_convention) == ("centre", "corner")
    assert (c.batch_size, o.batch_size) == (24, 20)
    assert o.lr_schedule == "official" and c.lr_schedule == "step"
    assert (o.model.point_init, o.model.head_bias, o.model.skip_mode) == (
        "he_normal", False, "nearest")
    # DeepI2P's own setting under official
    d = network_train_conf(every["grid_cls_epnp"].under("official"), "paper")
    assert d.num_points == 20480 and d.batch_size == 8
    assert (d.model.point_encoder.num_node_a, d.model.point_encoder.k_ab) == (128, 16)
    assert list(d.model.head_hidden) == [256, 256] and d.model.head_dropout == 0.5
    # the fast solver under both protocols; the faithful one as its own (official) rows
    assert every["deepi2p_2d"].under("official").options()["solver"] == "inverse_projection_2d"
    ref = every["deepi2p_2d_reference"]
    assert ref.conf.protocols == ["official"]
    assert ref.under("official").options()["solver"] == "inverse_projection_2d_reference"
    assert network_train_conf(ref.under("official"), "cpu") == network_train_conf(
        every["deepi2p_2d"].under("official"), "cpu")  # the same official network
    with pytest.raises(Corri2pError, match="does not run under protocol 'corrected'"):
        ref.under("corrected")
    # the ablations run under the corrected protocol only
    assert every["sampler_sift_iss"].conf.protocols == ["corrected"]


def test_protocol_keys_are_checked(tmp_path):
    bad = tmp_path / "m.yaml"
    bad.write_text("family: corri2p\nprotocols: [corrected, offical]\n")
    with pytest.raises(Corri2pError, match="protocols: unknown protocol 'offical'"):
        load_method(bad)
    bad.write_text("family: corri2p\nby_protocol: {official: {options: {sovler: x}}}\n")
    with pytest.raises(Corri2pError, match="by_protocol.official: the method does not run"):
        load_method(bad)
    bad.write_text("family: corri2p\nprotocols: [official]\n"
                   "by_protocol: {official: {options: {sovler: x}}}\n")
    with pytest.raises(Corri2pError, match="sovler"):
        load_method(bad)


def test_bench_plan_runs_each_method_under_its_protocols():
    from corri2p.bench.harness import build_bench_conf, plan_benchmark

    plan = plan_benchmark(build_bench_conf("", ["methods=[table1]"]))
    names = [m.name for m in plan.methods]
    assert "corri2p" in names and "corri2p@official" in names
    # the reference-solver rows (hours on a CPU) only when asked for by name or group
    assert not any("reference" in n for n in names)
    plan = plan_benchmark(build_bench_conf("reference"))
    assert [m.name for m in plan.methods] == [
        "deepi2p_2d@official", "deepi2p_3d@official", "deepi2p_2d_reference@official",
        "deepi2p_3d_reference@official"]
    plan = plan_benchmark(build_bench_conf("", ["methods=[table1]", "protocols=[corrected]"]))
    assert all("@" not in m.name for m in plan.methods)
    plan = plan_benchmark(build_bench_conf("", ["methods=[corri2p]", "protocols=[official]",
                                                "method.corri2p@official.threshold=0.5"]))
    assert [m.name for m in plan.methods] == ["corri2p@official"]
    assert plan.options["corri2p@official"]["threshold"] == 0.5
    with pytest.raises(Corri2pError, match="unknown protocol 'offical'"):
        plan_benchmark(build_bench_conf("", ["protocols=[offical]"]))
    with pytest.raises(Corri2pError, match="no selected method runs under"):
        plan_benchmark(build_bench_conf("", ["methods=[table2]", "protocols=[official]"]))


def test_grid_cls_official_rejects_far_and_failed_poses_to_the_identity():
    """The other rejections of Grid Cls. (a solver failure, |t| >= 14.14 m): no pose when
    corrected, the identity (an estimate) when official."""
    from corri2p.methods import load_family

    fam = load_family("deepi2p")
    _, xyz, _, flat, ctx = _grid_ctx(np.random.default_rng(0), 32)
    logits = np.full((80, len(xyz)), -10.0)
    logits[flat, np.arange(len(xyz))] = 10.0
    out = {"pc_score": np.ones(len(xyz)), "grid_logits": logits}
    for opts in ({"max_translation": 0.0},  # every estimate is "too far"
                 {"solver_conf": {"iterations": 500, "threshold": 1e-9}}):  # RANSAC fails
        corrected = fam.run("grid_cls", out, ctx, opts, np.random.default_rng(0))
        official = fam.run("grid_cls", out, ctx, {**opts, "failure": "official"},
                           np.random.default_rng(0))
        assert np.isnan(corrected["T_est"]).all() and not corrected["valid"], opts
        np.testing.assert_array_equal(official["T_est"], np.eye(4))
        assert official["valid"]


def test_deepi2p_loss_takes_the_cell_convention_of_its_config():
    """The DeepI2P labels follow ``loss.cell_convention``: a point a little left of a cell
    border changes cell between centre (floor((u + 0.5) / s)) and corner (floor(u / s))."""
    import torch

    from corri2p.methods.deepi2p import deepi2p_labels

    K = torch.tensor([[[100.0, 0, 31.5], [0, 100.0, 15.5], [0, 0, 1]]])
    u = 15.75  # floor((15.75 + 0.5) / 16) = 1, floor(15.75 / 16) = 0
    X = torch.tensor([[[(u - 31.5) / 100.0 * 5, (4.0 - 15.5) / 100.0 * 5, 5.0]]])  # v = 4
    T = torch.eye(4)[None]
    centre = deepi2p_labels(K, T, X, (32, 64), 16, "centre")["cell"][0, 0]
    corner = deepi2p_labels(K, T, X, (32, 64), 16, "corner")["cell"][0, 0]
    assert int(centre) == 1 and int(corner) == 0
    from corri2p.methods import load_methods, network_train_conf

    conf = network_train_conf(load_methods()["grid_cls_epnp"].under("official"), "cpu")
    assert conf.loss.cell_convention == "corner"


@pytest.mark.parametrize("kind", ["kitti", "nuscenes", None])
def test_official_nodes_and_k_follow_the_data_kind(tmp_path, kind):
    """Official CorrI2P runs 256 + 256 nodes with its KITTI options' k 16 (its nuScenes
    options: 32); at cpu, where corrected halves the paper's k 32 to 16, KITTI's official k is
    8. The kind comes from the prep preset recorded in the data files; corrected and DeepI2P
    do not depend on it."""
    params = {"num_points": 64, **({"dataset": kind} if kind else {})}
    write_pairs(tmp_path / "train.h5", [make_pair(0), make_pair(1)],
                {**ATTRS, "preset_params": params})
    from corri2p.methods.config import data_kind

    assert data_kind(tmp_path) == kind
    shipped = load_methods()
    expect = {"kitti": (8, 16), "nuscenes": (16, 32), None: (16, 32)}[kind]
    for profile, k in zip(("cpu", "paper"), expect):
        def k_ab(name, protocol, profile=profile):
            m = shipped[name].under(protocol)
            return network_train_conf(m, profile, str(tmp_path)).model.point_encoder.k_ab

        assert k_ab("corri2p", "official") == k
        assert k_ab("corri2p", "corrected") == (16 if profile == "cpu" else 32)
        assert k_ab("grid_cls_epnp", "official") == (8 if profile == "cpu" else 16)
        m = shipped["corri2p"].under("official")
        pe = network_train_conf(m, profile, str(tmp_path)).model.point_encoder
        assert (pe.num_node_a, pe.num_node_b) == ((64, 64) if profile == "cpu" else (256, 256))
    if kind == "kitti":
        from corri2p.methods.config import explain_train_key

        text = explain_train_key(shipped["corri2p"].under("official"), "cpu",
                                 "model.point_encoder.k_ab", str(tmp_path))
        assert "Family.protocols.official.datasets.kitti.cpu" in text
        assert text.splitlines()[0].rstrip().endswith("= 8"), text


@pytest.mark.parametrize("datasets,match", [
    ({"kiti": {"cpu": {}}}, "unknown data kind 'kiti'"),
    ({"kitti": {"gpu": {}}}, "unknown profile\\(s\\) gpu"),
    ({"kitti": {"cpu": {"model": {"point_encoder": {"k_abb": 8}}}}}, "datasets.kitti.cpu"),
])
def test_dataset_layers_are_checked_without_data(datasets, match):
    """A family's per-data-kind layer is checked when a method loads (its kinds, profiles and
    keys), not when data of that kind first comes."""
    import dataclasses
    from types import SimpleNamespace

    from corri2p.methods.config import _check_dataset_layers

    m = load_methods()["corri2p"].under("official")
    proto = dataclasses.replace(m.family.protocol("official"), datasets=datasets)
    family = dataclasses.replace(m.family, protocols={"official": proto})
    fake = SimpleNamespace(family=family, protocol="official", family_path=None)
    base = network_train_conf(m, "cpu")
    with pytest.raises(Corri2pError, match=match):
        _check_dataset_layers(fake, "cpu", base)
    _check_dataset_layers(m, "cpu", base)  # the shipped layers pass
