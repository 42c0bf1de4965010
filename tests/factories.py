"""Small hand-made pair files for tests that need prepared pairs without the full prep."""

import numpy as np

from corri2p.geometry import (
    in_image_mask,
    project,
    random_ground_plane_transform,
    rng_for,
    se3_inverse,
    transform_points,
)

H, W, N = 24, 40, 64
K_FULL = np.array([[30.0, 0, W / 2 - 0.5], [0, 30.0, H / 2 - 0.5], [0, 0, 1]])
# a tiny CorrI2P / DeepI2P model config (the model tests)
TINY_MODEL = {
    "image_hw": [64, 96],
    "image_encoder": {"layers": [1, 1, 1, 1], "width": 8},
    "point_encoder": {"num_node_a": 16, "num_node_b": 12, "k_ab": 4, "channels": [8, 16, 32]},
    "fusion": {"hidden": 16},
    "feature_dim": 16,
}
ATTRS = {"dataset": "unit", "split": "test", "preset": "unit-n64", "seed": 7,
         "preset_params": {"num_points": N}, "source_root": "/nowhere", "crop_hw": [16, 32]}


def make_pair(i: int) -> dict:
    """Points in front of the camera, each painted with a colour that encodes its pixel."""
    rng = np.random.default_rng(i)
    X_cam = np.stack([rng.uniform(-3, 3, N), rng.uniform(-1.5, 1.5, N), rng.uniform(4, 8, N)], 1)
    image = np.zeros((H, W, 3), np.uint8)
    uv, z = project(K_FULL, X_cam)
    inside = in_image_mask(uv, z, W, H)
    px = np.round(uv[inside]).astype(int)
    image[px[:, 1], px[:, 0]] = 255
    T_pc_cam = random_ground_plane_transform(rng_for(7, f"p{i}"))
    return {
        "pair_id": f"unit/{i:03d}",
        "image": image,
        "K": K_FULL,
        "points": transform_points(T_pc_cam, X_cam).astype(np.float32),
        "intensity": rng.uniform(0, 1, N).astype(np.float32),
        "normals": np.tile(np.float32([0, 0, -1]), (N, 1)) @ T_pc_cam[:3, :3].T.astype(np.float32),
        "T_cam_pc": se3_inverse(T_pc_cam),
        "source": {"frame": i},
        "_X_cam": X_cam,
    }


def ground_truth(test_file) -> tuple[list[str], np.ndarray]:
    """Pair ids and ground-truth ``T_cam_pc`` of a pair file."""
    from corri2p.data.pairs import PairFile

    with PairFile(test_file) as f:
        return f.pair_ids, f.field("T_cam_pc")[:]
