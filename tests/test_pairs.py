import h5py
import numpy as np
import pytest
from factories import ATTRS, K_FULL, H, N, W, make_pair

from corri2p.data.pairs import FORMAT_VERSION, PairDataset, PairFile, PairWriter, write_pairs
from corri2p.errors import InputError
from corri2p.geometry import (
    in_image_mask,
    project,
    transform_points,
)


@pytest.fixture()
def pair_file(tmp_path):
    pairs = [make_pair(i) for i in range(5)]
    path = write_pairs(tmp_path / "test.h5", pairs, ATTRS)
    return path, pairs


def test_round_trip(pair_file):
    path, pairs = pair_file
    with PairFile(path) as f:
        assert len(f) == 5
        assert f.pair_ids == [p["pair_id"] for p in pairs]
        for key in ("dataset", "split", "preset", "seed", "source_root"):
            assert f.attrs[key] == ATTRS[key]
        assert f.attrs["preset_params"] == {"num_points": N}
        assert f.attrs["format_version"] == FORMAT_VERSION
        assert f.attrs["num_pairs"] == 5
        assert list(f.attrs["crop_hw"]) == [16, 32]
        assert f.attrs["tool_version"].startswith("corri2p ")
        for i, p in enumerate(pairs):
            got = f[i]
            for name in ("image", "K", "points", "intensity", "normals", "T_cam_pc"):
                np.testing.assert_array_equal(got[name], p[name])
                assert got[name].dtype == np.asarray(p[name]).dtype
            assert got["pair_id"] == p["pair_id"]
            assert got["source"] == '{"frame": ' + str(i) + "}"
        assert f.field("image").chunks == (1, H, W, 3)


def test_stored_pairs_project_onto_their_pixels(pair_file):
    path, pairs = pair_file
    with PairFile(path) as f:
        for i in range(len(f)):
            p = f[i]
            uv, z = project(p["K"], transform_points(p["T_cam_pc"], p["points"].astype(float)))
            np.testing.assert_allclose(transform_points(p["T_cam_pc"], p["points"].astype(float)),
                                       pairs[i]["_X_cam"], atol=1e-4)
            inside = in_image_mask(uv, z, W, H)
            px = np.round(uv[inside]).astype(int)
            assert np.all(p["image"][px[:, 1], px[:, 0]] == 255)


def test_format_version_check(pair_file, tmp_path):
    path, _ = pair_file
    with h5py.File(path, "a") as h:
        h.attrs["format_version"] = 99
    with pytest.raises(InputError, match="format_version 99"):
        PairFile(path)


def test_not_a_pair_file(tmp_path):
    bogus = tmp_path / "x.h5"
    bogus.write_bytes(b"this is not hdf5")
    with pytest.raises(InputError, match=r"x\.h5: not an HDF5 file"):
        PairFile(bogus)
    other = tmp_path / "y.h5"
    with h5py.File(other, "w") as h:
        h["a"] = 1
    with pytest.raises(InputError, match="not a corri2p pair file"):
        PairFile(other)
    with pytest.raises(InputError, match="no such pair file"):
        PairFile(tmp_path / "missing.h5")


def test_interrupted_writer_leaves_no_final_file(tmp_path):
    path = tmp_path / "train.h5"
    with pytest.raises(RuntimeError):
        with PairWriter(path, (H, W), N, ATTRS) as w:
            w.append(make_pair(0))
            raise RuntimeError("killed")
    assert not path.exists()
    assert not (tmp_path / "train.h5.partial").exists()


def test_writer_checks_shapes(tmp_path):
    w = PairWriter(tmp_path / "a.h5", (H, W), N, ATTRS)
    bad = make_pair(0)
    bad["points"] = bad["points"][:10]
    with pytest.raises(ValueError, match="points"):
        w.append(bad)
    w.abort()


def test_dataset_test_mode_uses_stored_transform_and_centre_crop(pair_file):
    path, pairs = pair_file
    ds = PairDataset(path, train=False)
    item = ds[1]
    assert item["image"].shape == (3, 16, 32)
    assert item["points"].shape == (N, 3)
    np.testing.assert_allclose(item["T_cam_pc"].numpy(), pairs[1]["T_cam_pc"], atol=1e-6)
    # the crop is centred: offset (4, 4); K moves with it
    np.testing.assert_allclose(item["K"].numpy()[:2, 2], K_FULL[:2, 2] - 4, atol=1e-6)
    # repeated access is identical
    np.testing.assert_array_equal(ds[1]["points"].numpy(), item["points"].numpy())


def _check_consistent(item, X_cam_full, image_full, K_full):
    """Points of an item project with its K and T_cam_pc onto the same scene pixels."""
    T = item["T_cam_pc"].numpy().astype(float)
    X_cam = transform_points(T, item["points"].numpy().astype(float))
    np.testing.assert_allclose(X_cam, X_cam_full, atol=1e-3)
    uv, z = project(item["K"].numpy().astype(float), X_cam)
    h, w = item["image"].shape[1:]
    inside = in_image_mask(uv, z, w, h)
    px = np.round(uv[inside]).astype(int)
    img = item["image"].numpy()
    assert inside.sum() > 0
    assert np.all(img[0, px[:, 1], px[:, 0]] == 1.0)


def test_dataset_train_mode_redraws_and_stays_consistent(pair_file):
    path, pairs = pair_file
    ds = PairDataset(path, train=True, seed=3)
    a = ds[2]
    _check_consistent(a, pairs[2]["_X_cam"], pairs[2]["image"], K_FULL)
    assert not np.allclose(a["T_cam_pc"].numpy(), pairs[2]["T_cam_pc"], atol=1e-3)
    T_pc_cam = np.linalg.inv(a["T_cam_pc"].numpy().astype(float))
    assert abs(T_pc_cam[1, 3]) < 1e-5 and np.all(np.abs(T_pc_cam[[0, 2], 3]) <= 10)
    # deterministic per (seed, epoch), different across epochs
    np.testing.assert_array_equal(ds[2]["T_cam_pc"].numpy(), a["T_cam_pc"].numpy())
    ds.set_epoch(1)
    b = ds[2]
    assert not np.allclose(b["T_cam_pc"].numpy(), a["T_cam_pc"].numpy())
    _check_consistent(b, pairs[2]["_X_cam"], pairs[2]["image"], K_FULL)


def test_dataset_subsamples_points(pair_file):
    path, _ = pair_file
    ds = PairDataset(path, train=False, num_points=20)
    assert ds[0]["points"].shape == (20, 3)
    np.testing.assert_array_equal(ds[0]["points"].numpy(), ds[0]["points"].numpy())
    with pytest.raises(InputError, match="asked for"):
        PairDataset(path, num_points=10_000)


def test_dataset_in_dataloader_workers(pair_file):
    import torch

    path, _ = pair_file
    ds = PairDataset(path, train=True, seed=1)
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2)
    batches = list(loader)
    assert batches[0]["image"].shape == (2, 3, 16, 32)
    single = [ds[i]["T_cam_pc"] for i in range(len(ds))]
    np.testing.assert_array_equal(torch.cat([b["T_cam_pc"] for b in batches]).numpy(),
                                  torch.stack(single).numpy())


def test_distinct_points_are_the_first_occurrences_np_unique_finds():
    """The first occurrence of each distinct point, sorted, exactly as
    ``np.unique(axis=0, return_index=True)`` gives them: tiled clouds, repeats of 0.0 and
    -0.0 (equal), NaN coordinates (never equal), no repeats at all, 0 and 1 points."""
    from corri2p.data.pairs import distinct_points

    rng = np.random.default_rng(3)
    for k in range(120):
        n = int(rng.integers(0, 2500))
        base = rng.normal(0.0, 10.0, (max(1, n // 2), 3)).astype(np.float32)
        pts = (base[rng.integers(0, len(base), n)] if k % 3
               else rng.normal(0.0, 10.0, (n, 3)).astype(np.float32))
        if n and k % 5 == 0:
            pts[rng.integers(0, n, 5)] = 0.0
            pts[rng.integers(0, n, 5)] = -0.0
        if n and k % 7 == 0:
            pts[rng.integers(0, n, 3), 1] = np.nan
        want = np.sort(np.unique(pts, axis=0, return_index=True)[1]) if n else np.arange(0)
        got = distinct_points(pts)
        assert np.array_equal(got, want), k
    tiled = np.r_[base, base[:7]]
    assert np.array_equal(distinct_points(tiled), np.arange(len(base)))
    assert np.array_equal(distinct_points(base[:1]), [0])
