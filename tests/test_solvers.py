"""Tests of corri2p.solvers: registry, PnP solvers and DeepI2P inverse projection."""

import importlib.util

import numpy as np
import pytest

from corri2p.metrics import pose_errors, rre, rte
from corri2p.solvers import (
    ClassificationProblem,
    CorrespondenceProblem,
    get_solver,
    list_solvers,
    solver_class,
)
from corri2p.solvers.invproj import build_cost
from corri2p.solvers.invproj_model import params_to_T
from corri2p.solvers.synthetic import make_classification_problem, make_correspondence_problem

PNP = list_solvers("correspondence")


def test_registry():
    assert "epnp_ransac_paper" in PNP and "inverse_projection_2d" not in PNP
    assert {"inverse_projection_2d", "inverse_projection_3d", "inverse_projection_2d_reference",
            "inverse_projection_3d_reference"} <= set(list_solvers("classification"))
    assert "pnp_default" in list_solvers(aliases=True)
    assert solver_class("pnp_default") is solver_class("lo_ransac_subsampled")
    with pytest.raises(KeyError):
        get_solver("no_such_solver")
    with pytest.raises(ValueError, match="unknown conf"):
        get_solver("epnp_ransac_paper", iteratons=5)
    assert get_solver("epnp_ransac_paper").conf["iterations"] == 500
    with pytest.raises(TypeError):
        get_solver("pnp_default")(ClassificationProblem(np.zeros((3, 3)), np.ones(3), np.eye(3),
                                                        4, 4))


def test_problem_shapes_are_checked():
    with pytest.raises(ValueError):
        CorrespondenceProblem(np.zeros((5, 3)), np.zeros((5, 3)), np.eye(3))
    with pytest.raises(ValueError):
        CorrespondenceProblem(np.zeros((5, 2)), np.zeros((4, 3)), np.eye(3))


@pytest.mark.parametrize("name", PNP)
def test_pnp_recovers_ground_truth_noise_free(name):
    if name == "poselib_lo_ransac":
        pytest.importorskip("poselib")
    case = make_correspondence_problem(np.random.default_rng(0), 500, 0.0, noise_px=0.0)
    res = get_solver(name)(case.problem)
    assert res.success and res.time_s > 0
    assert rte(res.T_cam_pc, case.T_cam_pc) < 1e-3
    assert rre(res.T_cam_pc, case.T_cam_pc) < 1e-2
    assert res.num_inliers >= 495 and res.inliers.shape == (500,)


@pytest.mark.parametrize("name", PNP)
def test_pnp_degrades_gracefully_with_noise_and_outliers(name):
    if name == "poselib_lo_ransac":
        pytest.importorskip("poselib")
    clean = make_correspondence_problem(np.random.default_rng(1), 2000, 0.0, noise_px=0.0)
    noisy = make_correspondence_problem(np.random.default_rng(1), 2000, 0.5, noise_px=0.3)
    r0, r1 = get_solver(name)(clean.problem), get_solver(name)(noisy.problem)
    e0 = rte(r0.T_cam_pc, clean.T_cam_pc)
    e1 = rte(r1.T_cam_pc, noisy.T_cam_pc)
    assert r1.success and e0 < e1 < 1.0 and rre(r1.T_cam_pc, noisy.T_cam_pc) < 2.0
    # the inliers found are mostly the true inliers
    assert (r1.inliers & noisy.truth).sum() > 0.8 * noisy.truth.sum()


def test_pnp_failure_is_reported_and_counted():
    p = CorrespondenceProblem(np.zeros((3, 2)), np.ones((3, 3)), np.eye(3))
    res = get_solver("pnp_default")(p)
    assert not res.success and np.isnan(res.T_cam_pc).all()
    err = pose_errors(res.T_cam_pc[None], np.eye(4)[None])
    assert err.n_missing == 1


def test_frustum_cost_zero_at_ground_truth_with_true_labels():
    case = make_classification_problem(np.random.default_rng(2), 3000, flip_ratio=0.0)
    cost, _ = build_cost(case.problem, "2d", None)
    yaw = np.arctan2(case.T_cam_pc[0, 2], case.T_cam_pc[0, 0])
    x_gt = np.r_[yaw, case.T_cam_pc[:3, 3]]
    assert np.allclose(params_to_T(x_gt, "2d"), case.T_cam_pc)
    assert cost.cost(x_gt[None])[0] == pytest.approx(0.0, abs=1e-9)
    assert cost.cost((x_gt + [0.2, 1.0, 0, 0])[None])[0] > 1.0


@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_inverse_projection_recovers_ground_truth_noise_free(mode):
    case = make_classification_problem(np.random.default_rng(3), 3000, flip_ratio=0.0)
    res = get_solver(f"inverse_projection_{mode}")(case.problem)
    assert res.success and res.cost < 5.0
    assert rte(res.T_cam_pc, case.T_cam_pc) < 0.5 and rre(res.T_cam_pc, case.T_cam_pc) < 2.0


def test_default_pnp_hybrid_stages():
    """Stage 1 (subsampled LO-RANSAC) alone at 50% outliers; the fallback at 95%, where the
    2,000-correspondence problem still succeeds (the paper's EPnP RANSAC fails there)."""
    easy = make_correspondence_problem(np.random.default_rng(5), 2000, 0.5)
    hard = make_correspondence_problem(np.random.default_rng(6), 2000, 0.95)
    r0, r1 = get_solver("pnp_default")(easy.problem), get_solver("pnp_default")(hard.problem)
    has_poselib = importlib.util.find_spec("poselib") is not None
    assert r0.info["stage"] == ("poselib" if has_poselib else "usac_fallback")
    assert r1.info["stage"] == "usac_fallback"
    for r, case in ((r0, easy), (r1, hard)):
        assert r.success and rte(r.T_cam_pc, case.T_cam_pc) < 0.5
        assert rre(r.T_cam_pc, case.T_cam_pc) < 1.0
        assert (r.inliers & case.truth).sum() > 0.9 * case.truth.sum()


SEEDS = list(range(100, 108))


@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_batched_matches_reference_on_fixed_seeds(mode):
    """Same restarts for both, 8 fixed seeds. Both are local optimisers of a multi-modal cost,
    so "lower or equal on every seed" is not a property of either (docs/SOLVERS.md); the fast
    solver must be lower or equal on most seeds, lower in the median, and never more than 2%
    above the reference."""
    conf = {"restarts": 12, "seed": 7}
    rel = []
    for seed in SEEDS:
        case = make_classification_problem(np.random.default_rng(seed), 1500, flip_ratio=0.03)
        ref = get_solver(f"inverse_projection_{mode}_reference", **conf)(case.problem)
        fast = get_solver(f"inverse_projection_{mode}", **conf)(case.problem)
        assert fast.success and rte(fast.T_cam_pc, case.T_cam_pc) < 2.0
        rel.append(fast.cost / ref.cost - 1.0)
    rel = np.array(rel)
    assert np.sum(rel <= 1e-9) >= len(SEEDS) // 2, rel
    assert np.median(rel) < 0.0, rel
    assert rel.max() < 0.02, rel


def test_batched_is_deterministic():
    case = make_classification_problem(np.random.default_rng(100), 1500, flip_ratio=0.03)
    a = get_solver("inverse_projection_2d", restarts=12, seed=7)(case.problem)
    b = get_solver("inverse_projection_2d", restarts=12, seed=7)(case.problem)
    assert a.cost == b.cost and np.array_equal(a.T_cam_pc, b.T_cam_pc)


def test_inverse_projection_without_in_points_fails():
    p = ClassificationProblem(np.random.default_rng(0).normal(size=(50, 3)), np.zeros(50),
                              np.eye(3), 10, 10)
    assert not get_solver("inverse_projection_2d")(p).success
    assert not get_solver("inverse_projection_2d_reference")(p).success


def test_bounds_are_respected():
    case = make_classification_problem(np.random.default_rng(4), 2000, t_range=(0, 0, 0))
    res = get_solver("inverse_projection_2d", t_lower=(-1, -0.1, -1), t_upper=(1, 0.1, 1))(
        case.problem)
    t = res.T_cam_pc[:3, 3]
    assert np.all(t >= [-1, -0.1, -1]) and np.all(t <= [1, 0.1, 1])


def _normal_numpy(cost, X):
    """The IRLS normal equations from FrustumCost's residuals and Jacobian blocks, one block at
    a time (the definition the fused pass must match)."""
    P = X.shape[1]
    s_in, s_out, cache = cost.residuals(X)
    c = 0.5 * (np.log1p(s_in).sum(axis=1) + np.log1p(s_out).sum(axis=1))
    H, g = np.zeros((len(X), P, P)), np.zeros((len(X), P))
    for _, b, _, r, J in cost.jacobian_blocks(cache):
        w = 1.0 / (1.0 + (r * r).sum(axis=1))
        for a in range(len(b)):
            H[b[a]] += w[a] * J[a].T @ J[a]
            g[b[a]] += w[a] * J[a].T @ r[a]
    return c, H, g


@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_the_fused_pass_is_the_frustum_cost(mode):
    """The numba pass (costs, and costs with normal equations) against FrustumCost's numpy
    residuals and Jacobians, at parameters near and far from the truth (points behind the
    camera, points far outside the image)."""
    from corri2p.solvers.invproj import restart_params
    from corri2p.solvers.invproj_kernel import frustum_pass

    case = make_classification_problem(np.random.default_rng(11), 2000, flip_ratio=0.05)
    cost, yaw0 = build_cost(case.problem, mode, 10.0)
    X = restart_params(yaw0, mode, {"seed": 3, "restarts": 16, "yaw_sigma_deg": 40.0,
                                    "tz_init": 10.0, "t_lower": (-5, -0.1, -10),
                                    "t_upper": (5, 0.1, 10)})
    X[:, -3:] += np.random.default_rng(1).normal(0.0, 3.0, (16, 3))
    if mode == "3d":
        X[:8, :3] += np.random.default_rng(2).normal(0.0, 1.0, (8, 3))
    c0, H0, g0 = _normal_numpy(cost, X)
    c1, H1, g1 = frustum_pass(cost, X)
    c2 = frustum_pass(cost, X, want_normal=False)[0]
    assert np.allclose(c1, c0, rtol=1e-12) and np.allclose(c2, c0, rtol=1e-12)
    assert np.abs(H1 - H0).max() <= 1e-10 * np.abs(H0).max()
    assert np.abs(g1 - g0).max() <= 1e-10 * np.abs(g0).max()
    # an in-point with a NaN coordinate: an infinite cost, as numpy's
    from corri2p.solvers.invproj_model import FrustumCost

    pts = cost.points_in.copy()
    pts[1] = np.nan
    bad = FrustumCost(pts, cost.points_out, cost.K, cost.width, cost.height, mode)
    assert np.isinf(bad.cost(X[:1])[0])
    assert np.isinf(frustum_pass(bad, X[:1], want_normal=False)[0][0])
    assert np.isinf(frustum_pass(bad, X[:1])[0][0])


def test_the_kernel_log1p():
    from numba import njit

    from corri2p.solvers.invproj_kernel import log1p

    @njit
    def apply(s):
        out = np.empty_like(s)
        for i in range(len(s)):
            out[i] = log1p(s[i])
        return out

    s = np.r_[0.0, np.logspace(-15, 12, 4000), np.random.default_rng(0).exponential(50, 4000)]
    ref = np.log1p(s)
    got = apply(s)
    assert got[0] == 0.0
    assert np.max(np.abs(got[1:] - ref[1:]) / ref[1:]) < 2e-13


def test_the_lane_sum_is_the_block_by_block_sum_to_the_bit():
    """The cost's sum (non-zero norms gathered, their halved logs in lanes, then summed in
    order) gives the bits of adding ``0.5 * log1p(s)`` block by block, skipping zeros, over
    values below and above the series' 1e-3, at the frexp boundaries and up to 1e300; a
    negative, infinite or NaN norm anywhere makes it infinite."""
    from numba import njit

    from corri2p.solvers.invproj_kernel import _sum_log1p, log1p

    @njit
    def lanes(buf):
        return _sum_log1p(buf, np.empty((3, buf.shape[0])))

    @njit
    def blockwise(buf):
        cost = 0.0
        for s in buf:
            if s > 0.0:
                cost += 0.5 * log1p(s)
        return cost

    rng = np.random.default_rng(5)
    edges = np.r_[1e-3, np.nextafter(1e-3, 0.0), np.nextafter(1e-3, 1.0), 5e-324,
                  np.sqrt(2.0) - 1.0, 2.0 * np.sqrt(2.0) - 1.0, 1.0, 3.0, 1e300]
    for k in range(40):
        n = int(rng.integers(1, 5000))
        buf = np.where(rng.random(n) < rng.random(), 0.0,
                       10.0 ** rng.uniform(-16, 8 if k % 2 else 300, n))
        buf[rng.integers(0, n, min(n, len(edges)))] = edges[:min(n, len(edges))]
        got, want = lanes(buf), blockwise(buf)
        assert np.float64(got).view(np.int64) == np.float64(want).view(np.int64), (k, got, want)
        for bad in (-1.0, np.inf, np.nan):
            worse = buf.copy()
            worse[int(rng.integers(0, n))] = bad
            assert lanes(worse) == np.inf
    assert lanes(np.zeros(7)) == 0.0 and lanes(np.zeros(0)) == 0.0


@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_the_numba_backend_finds_costs_as_low_as_the_numpy_one(mode):
    """The fused float64 pass (backend numba, the default) and the earlier numpy one (float32
    residuals) run the same search; on fixed seeds the numba one ends at least as low in the
    median and never more than 2 % above."""
    rel = []
    for seed in SEEDS:
        case = make_classification_problem(np.random.default_rng(seed), 1500, flip_ratio=0.03)
        a = get_solver(f"inverse_projection_{mode}", restarts=12, seed=7, backend="numpy")(
            case.problem)
        b = get_solver(f"inverse_projection_{mode}", restarts=12, seed=7)(case.problem)
        assert b.success and rte(b.T_cam_pc, case.T_cam_pc) < 2.0
        rel.append(b.cost / a.cost - 1.0)
    rel = np.array(rel)
    assert np.median(rel) <= 1e-6 and rel.max() < 0.02, rel
    with pytest.raises(ValueError, match="backend 'cuda'"):
        get_solver(f"inverse_projection_{mode}", backend="cuda")(case.problem)
