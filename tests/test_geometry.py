import numpy as np
import pytest

from corri2p.geometry import (
    crop_intrinsics,
    ground_plane_transform,
    in_image_mask,
    pair_seed,
    project,
    random_ground_plane_transform,
    rng_for,
    rotation_about_y,
    scale_intrinsics,
    se3_from_Rt,
    se3_inverse,
    transform_points,
)

K = np.array([[700.0, 0.0, 600.0], [0.0, 700.0, 180.0], [0.0, 0.0, 1.0]])


def test_inverse_and_compose():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    R = Rotation.random(5, random_state=1).as_matrix()
    T = se3_from_Rt(R, rng.normal(size=(5, 3)))
    np.testing.assert_allclose(se3_inverse(T) @ T, np.broadcast_to(np.eye(4), (5, 4, 4)),
                               atol=1e-12)
    pts = rng.normal(size=(7, 3))
    back = transform_points(se3_inverse(T[0]), transform_points(T[0], pts))
    np.testing.assert_allclose(back, pts, atol=1e-12)


def test_transform_points_direction():
    # T_a_b maps b into a: a pure translation of +1 in x moves a point at the origin to x=1.
    T = se3_from_Rt(np.eye(3), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(transform_points(T, np.zeros((1, 3))), [[1.0, 0.0, 0.0]])


def test_projection_known_pixel():
    uv, z = project(K, np.array([[1.0, -0.5, 10.0]]))
    np.testing.assert_allclose(uv, [[600 + 70, 180 - 35]])
    assert z[0] == 10.0


def test_projection_after_resize_and_crop():
    # A point that lands on the centre of pixel (670, 145) at full resolution lands, after
    # resize by 0.5, on the continuous position of that pixel centre in the half-res grid, and
    # after a crop at (dx, dy) on that minus the offset.
    X = np.array([[1.0, -0.5, 10.0]])
    u, v = project(K, X)[0][0]
    K_half = scale_intrinsics(K, 0.5)
    uh, vh = project(K_half, X)[0][0]
    assert uh == pytest.approx(0.5 * (u + 0.5) - 0.5)
    assert vh == pytest.approx(0.5 * (v + 0.5) - 0.5)
    K_crop = crop_intrinsics(K_half, 44, 8)
    uc, vc = project(K_crop, X)[0][0]
    assert (uc, vc) == pytest.approx((uh - 44, vh - 8))


def test_resize_matches_cv2_resize():
    # A single bright pixel block: its centroid moves exactly as scale_intrinsics predicts.
    import cv2

    img = np.zeros((64, 96), np.float32)
    img[20:24, 40:44] = 1.0  # centre at (41.5, 21.5)
    small = cv2.resize(img, (48, 32), interpolation=cv2.INTER_AREA)
    vv, uu = np.mgrid[:32, :48]
    cu = (small * uu).sum() / small.sum()
    cv = (small * vv).sum() / small.sum()
    K0 = np.array([[1.0, 0, 41.5], [0, 1.0, 21.5], [0, 0, 1]])
    K1 = scale_intrinsics(K0, 0.5)
    assert (cu, cv) == pytest.approx((K1[0, 2], K1[1, 2]), abs=1e-6)


def test_in_image_mask_borders_and_depth():
    uv = np.array([[-0.5, 0], [-0.51, 0], [9.49, 0], [9.5, 0], [3, 3]])
    z = np.array([1, 1, 1, 1, -1.0])
    assert in_image_mask(uv, z, 10, 5).tolist() == [True, False, True, False, False]


def test_ground_plane_transform_is_yaw_about_y():
    T = ground_plane_transform(0.3, 2.0, -4.0)
    assert T[1, 3] == 0.0
    np.testing.assert_allclose(T[:3, 1], [0, 1, 0])
    np.testing.assert_allclose(rotation_about_y(np.pi / 2) @ [1, 0, 0], [0, 0, -1], atol=1e-12)


def test_random_transform_ranges():
    rng = np.random.default_rng(3)
    Ts = np.stack([random_ground_plane_transform(rng, 10.0) for _ in range(500)])
    assert np.all(np.abs(Ts[:, [0, 2], 3]) <= 10.0)
    assert np.all(Ts[:, 1, 3] == 0.0)
    np.testing.assert_allclose(Ts[:, :3, 1], np.broadcast_to([0, 1, 0], (500, 3)))
    yaw = np.arctan2(Ts[:, 0, 2], Ts[:, 0, 0])
    assert yaw.min() < -2.5 and yaw.max() > 2.5  # full circle


def test_pair_seed_deterministic_and_distinct():
    assert pair_seed(0, "kitti/09/000001/image_2") == pair_seed(0, "kitti/09/000001/image_2")
    assert pair_seed(0, "kitti/09/000001/image_2") != pair_seed(0, "kitti/09/000001/image_3")
    assert pair_seed(0, "a") != pair_seed(1, "a")
    a = random_ground_plane_transform(rng_for(0, "x"))
    b = random_ground_plane_transform(rng_for(0, "x"))
    c = random_ground_plane_transform(rng_for(0, "y"))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
