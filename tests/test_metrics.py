"""Property tests of corri2p.metrics (pose errors, aggregations, overlap, matching recall)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from corri2p.geometry import ground_plane_transform, se3_from_Rt, se3_inverse
from corri2p.metrics import (
    gt_pixel_overlap,
    gt_point_overlap,
    matching_recall,
    mean_overlap_scores,
    pixel_overlap_scores,
    point_overlap_scores,
    pose_errors,
    registration_recall,
    reprojection_errors,
    rre,
    rre_geodesic,
    rte,
    summarize_all_pairs,
    summarize_successful,
)


def _random_T(rng, n):
    R = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    return se3_from_Rt(R, rng.normal(0, 5, (n, 3)))


def test_identity_gives_zero_errors():
    T = _random_T(np.random.default_rng(0), 7)
    assert np.allclose(rte(T, T), 0, atol=1e-9)
    assert np.allclose(rre(T, T), 0, atol=1e-6)
    assert np.allclose(rre_geodesic(T, T), 0, atol=1e-5)
    assert rte(np.eye(4), np.eye(4)).shape == ()


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_known_rotation_gives_known_rre(axis):
    R = Rotation.from_euler(axis, 17.0, degrees=True).as_matrix()
    T_gt = se3_from_Rt(R, [0.0, 0.0, 0.0])
    assert rre(np.eye(4), T_gt) == pytest.approx(17.0, abs=1e-9)
    assert rre_geodesic(np.eye(4), T_gt) == pytest.approx(17.0, abs=1e-6)


def test_rre_is_sum_of_abs_xzy_euler_not_geodesic():
    R = Rotation.from_euler("xzy", [10.0, -20.0, 30.0], degrees=True).as_matrix()
    T_gt = se3_from_Rt(R, [0, 0, 0])
    assert rre(np.eye(4), T_gt) == pytest.approx(60.0, abs=1e-9)
    assert rre_geodesic(np.eye(4), T_gt) < 60.0 - 1.0


def test_rte_is_difference_of_T_cam_pc_translations():
    rng = np.random.default_rng(1)
    T_est, T_gt = _random_T(rng, 5), _random_T(rng, 5)
    assert np.allclose(rte(T_est, T_gt),
                       np.linalg.norm(T_gt[:, :3, 3] - T_est[:, :3, 3], axis=1))


def test_passing_the_inverse_by_mistake_is_caught():
    # gt camera: yaw 90 deg, pc origin 10 m ahead; estimate: right rotation, t off by 1 m in x.
    T_gt = ground_plane_transform(np.pi / 2, 0.0, 10.0)
    T_est = ground_plane_transform(np.pi / 2, 1.0, 10.0)
    assert rte(T_est, T_gt) == pytest.approx(1.0)
    # as T_pc_cam the same pair measures the camera-centre distance, also 1 m here ...
    assert rte(se3_inverse(T_est), se3_inverse(T_gt)) == pytest.approx(1.0)
    # ... but with a rotation error they differ: yaw error 10 deg, same t_cam_pc.
    T_est2 = ground_plane_transform(np.pi / 2 + np.radians(10), 0.0, 10.0)
    assert rte(T_est2, T_gt) == pytest.approx(0.0, abs=1e-12)
    centre_dist = rte(se3_inverse(T_est2), se3_inverse(T_gt))
    assert centre_dist == pytest.approx(2 * 10 * np.sin(np.radians(5)), rel=1e-9)


def test_swapping_est_and_gt_is_caught_by_rre_and_not_by_rte_or_geodesic():
    R = Rotation.from_euler("xzy", [20.0, 30.0, 40.0], degrees=True).as_matrix()
    A = se3_from_Rt(R, [1.0, 2.0, 3.0])
    B = np.eye(4)
    assert rre(A, B) != pytest.approx(rre(B, A), abs=1e-3)
    assert rre(B, A) == pytest.approx(90.0)  # T_diff = inv(I) A = A
    assert rte(A, B) == pytest.approx(rte(B, A))
    assert rre_geodesic(A, B) == pytest.approx(rre_geodesic(B, A))


def test_float32_and_float64_agree():
    rng = np.random.default_rng(2)
    T_est, T_gt = _random_T(rng, 20), _random_T(rng, 20)
    for f in (rte, rre, rre_geodesic):
        a = f(T_est, T_gt)
        b = f(T_est.astype(np.float32), T_gt.astype(np.float32))
        assert b.dtype == np.float64
        assert np.allclose(a, b, atol=1e-3)


def test_vectorised_over_leading_axes_and_broadcast():
    rng = np.random.default_rng(3)
    T = _random_T(rng, 6).reshape(2, 3, 4, 4)
    assert rte(T, np.eye(4)).shape == (2, 3)
    assert rre(T, np.eye(4)).shape == (2, 3)
    with pytest.raises(ValueError):
        rte(np.eye(3), np.eye(4))


def test_missing_estimates_count_as_failures():
    T_gt = np.stack([ground_plane_transform(0.3 * i, i, -i) for i in range(4)])
    T_est = T_gt.copy()
    T_est[1] = np.nan  # missing
    err = pose_errors(T_est, T_gt, valid=np.array([True, True, True, False]))
    assert err.n_missing == 2 and list(err.valid) == [True, False, True, False]
    s = summarize_successful(err)
    assert s["n_success"] == 2 and s["success_rate"] == pytest.approx(0.5)
    assert s["rte_mean"] == pytest.approx(0.0, abs=1e-9)
    a = summarize_all_pairs(err)
    assert a["accuracy"] == pytest.approx(0.5)
    # the missing ones enter the all-pairs mean as identity estimates
    assert a["rte_mean"] == pytest.approx(np.mean(err.rte)) and a["rte_mean"] > 0
    assert np.isnan(rte(T_est, T_gt)[1])


def test_two_schemes_use_their_thresholds():
    T_gt = np.stack([np.eye(4)] * 3)
    T_est = np.stack([ground_plane_transform(0, 0, d) for d in (1.0, 3.0, 6.0)])
    err = pose_errors(T_est, T_gt)
    assert summarize_successful(err)["n_success"] == 2  # < 5 m
    assert summarize_all_pairs(err)["n_success"] == 1  # < 2 m
    assert summarize_successful(err)["rte_mean"] == pytest.approx(2.0)
    assert summarize_all_pairs(err)["rte_mean"] == pytest.approx(10.0 / 3)


def test_registration_recall_is_monotone_and_counts_failures():
    rng = np.random.default_rng(4)
    T_gt = _random_T(rng, 50)
    noise = np.stack([ground_plane_transform(rng.normal(0, 0.1), *rng.normal(0, 2, 2))
                      for _ in range(50)])
    err = pose_errors(T_gt @ noise, T_gt, valid=np.arange(50) % 5 != 0)
    rec = registration_recall(err)
    assert np.all(np.diff(rec["recall_rte"]) >= 0) and np.all(np.diff(rec["recall_rre"]) >= 0)
    assert rec["recall_rte"][-1] <= 0.8 + 1e-12  # 10 of 50 are failures
    assert rec["recall_rte"][0] == 0.0


def test_overlap_scores_known_values():
    gt = np.array([1, 1, 1, 1, 0, 0, 0, 0], bool)
    pred = np.array([1, 1, 1, 0, 1, 0, 0, 0], bool)
    s = point_overlap_scores(pred, gt)
    assert s["recall"] == pytest.approx(0.75) and s["precision"] == pytest.approx(0.75)
    assert s["f2"] == pytest.approx(0.75)
    s = point_overlap_scores(np.array([1, 0, 0, 0, 0, 0, 0, 0], bool), gt)
    assert s["f2"] == pytest.approx(5 * 1.0 * 0.25 / (4 * 1.0 + 0.25))
    img = pixel_overlap_scores(np.ones((2, 3, 4), bool), np.zeros((2, 3, 4), bool))
    assert img["recall"].shape == (2,) and np.isnan(img["recall"]).all()
    assert np.isnan(mean_overlap_scores(img)["recall"])


def test_gt_overlap_point_and_pixel():
    K = np.array([[10.0, 0, 1.5], [0, 10.0, 1.0], [0, 0, 1]])
    pts = np.array([[0.0, 0, 10], [0, 0, -10], [100, 0, 10], [0.1, 0.1, 1.0]])
    m = gt_point_overlap(pts, np.eye(4), K, 4, 3)
    assert m.tolist() == [True, False, False, True]
    cells = gt_pixel_overlap(pts, np.eye(4), K, 4, 3)
    assert cells.sum() == 2 and cells[1, 2] and cells[2, 3]  # u = 2.5 rounds up


def test_matching_recall_pair_and_fragment():
    K = np.array([[100.0, 0, 64], [0, 100.0, 20], [0, 0, 1]])
    rng = np.random.default_rng(5)
    pts = np.c_[rng.uniform(-2, 2, (10, 2)), rng.uniform(5, 10, 10)]
    uv_true = (pts @ K.T)[:, :2] / pts[:, 2:]
    uv = uv_true.copy()
    uv[:3] += 5.0  # 3 of 10 wrong by 7.07 px
    e = reprojection_errors(uv, pts, np.eye(4), K)
    assert np.allclose(e[3:], 0, atol=1e-9) and np.allclose(e[:3], np.hypot(5, 5))
    r = matching_recall([e, np.array([])], tau1=[1.0, 10.0], tau2=[0.5, 0.8])
    assert r["r_pair"].tolist() == pytest.approx([0.35, 0.5])  # empty pair counts as 0
    assert r["r_frag"].tolist() == [[0.5, 0.0], [0.5, 0.5]]
    behind = reprojection_errors(uv[:1], -pts[:1], np.eye(4), K)
    assert np.isinf(behind[0])


def test_bootstrap_ci_of_a_rate():
    from corri2p.metrics.pose import bootstrap_ci

    hits = np.r_[np.ones(118), np.zeros(42)]  # 73.75 % of 160 pairs
    lo, hi = bootstrap_ci(hits)
    assert lo < hits.mean() < hi
    assert 0.10 < hi - lo < 0.18  # about +-7 points
    assert bootstrap_ci(hits) == (lo, hi)  # a pure function of the hits
    assert bootstrap_ci(np.ones(10)) == (1.0, 1.0)
    assert all(np.isnan(bootstrap_ci(np.zeros(0))))
    with pytest.raises(ValueError, match="0/1"):
        bootstrap_ci(np.array([0.5, 1.0]))
