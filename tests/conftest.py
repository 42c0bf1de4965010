"""Shared fixtures: tiny synthetic KITTI-odometry and nuScenes datasets (corri2p.synth).

Generated once per test session into a temporary folder, seed 0, ``size="tiny"``:

- ``synth_kitti_root``: sequences 00 (1241x376 calibration) and 09 (1226x370), 3 frames each;
- ``synth_nuscenes_root``: v1.0-mini with scene-0061 (day, mini_train), scene-0103 (day,
  mini_val) and scene-1077 (night, mini_train), 40 LiDAR sweeps (4 key frames) each, CAM_FRONT
  at the key frames only.

``synth_kitti_ids`` / ``synth_nuscenes_ids`` hold the generator's object-id renders of the
same files (outside the dataset roots, which stay in the exact real layout).
"""

from __future__ import annotations

import os

# torch's and oneDNN's AVX2 code paths for the whole test session (and the CLIs it starts),
# set before anything imports torch: the zoo's probes are recorded on them
# (corri2p.bench.netprobe.PROBE_ISA_ENV), so the tests' own probes, in-process, compare with
# them on an AVX-512 machine too; tests/test_zoo.py checks the child a plain process starts
from corri2p.isa import TORCH_AVX2_ENV  # noqa: E402 (imports neither torch nor numpy)

os.environ.update(TORCH_AVX2_ENV)

import pytest  # noqa: E402
from runcli import REPO, TINY, doc_files, run_cli  # noqa: E402

from corri2p.data import kitti  # noqa: E402


@pytest.fixture(scope="session")
def _synth_kitti(tmp_path_factory):
    from corri2p.synth import generate_kitti

    base = tmp_path_factory.mktemp("synth")
    root, ids = base / "kitti", base / "kitti-ids"
    generate_kitti(root, size="tiny", seed=0, ids_out=ids)
    return root, ids


@pytest.fixture(scope="session")
def synth_kitti_root(_synth_kitti):
    return _synth_kitti[0]


@pytest.fixture(scope="session")
def synth_kitti_ids(_synth_kitti):
    return _synth_kitti[1]


@pytest.fixture(scope="session")
def _synth_nuscenes(tmp_path_factory):
    from corri2p.synth import generate_nuscenes

    base = tmp_path_factory.mktemp("synth")
    root, ids = base / "nuscenes", base / "nuscenes-ids"
    generate_nuscenes(root, version="v1.0-mini", size="tiny", seed=0, ids_out=ids)
    return root, ids


@pytest.fixture(scope="session")
def synth_nuscenes_root(_synth_nuscenes):
    return _synth_nuscenes[0]


@pytest.fixture(scope="session")
def synth_nuscenes_ids(_synth_nuscenes):
    return _synth_nuscenes[1]


@pytest.fixture()
def test_file(tmp_path):
    """Six hand-made test pairs (factories.make_pair) in ``tmp_path/test.h5``."""
    from factories import ATTRS, make_pair

    from corri2p.data.pairs import write_pairs

    return write_pairs(tmp_path / "test.h5", [make_pair(i) for i in range(6)], ATTRS)


# --- a method of one's own (docs/ADDING_A_METHOD.md) run through the harness on tiny data,
# once per session; each test module (test_extend, test_first_hour) gets its own copy of the
# leaderboard, which its tests change


@pytest.fixture(scope="session")
def tiny_data(synth_kitti_root, tmp_path_factory):
    """The tiny synthetic KITTI prepared at the cpu preset (read only)."""
    out = tmp_path_factory.mktemp("extend-data") / "prep"
    kitti.prepare(synth_kitti_root, out, preset="kitti-cpu", workers=0)
    return out


@pytest.fixture(scope="session")
def _my_method_run(tiny_data, tmp_path_factory):
    """The doc's two files written as a contributor would, run with one shipped method."""
    tmp = tmp_path_factory.mktemp("extend")
    files = doc_files(REPO / "docs" / "ADDING_A_METHOD.md")
    assert sorted(files) == ["mymethods/frustum_mlp.py", "mymethods/frustum_mlp_2d.yaml"]
    for rel, text in files.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp / rel).write_text(text)
    assert sorted(p.name for p in (tmp / "mymethods").iterdir()) == [
        "frustum_mlp.py", "frustum_mlp_2d.yaml"]  # what the contributor wrote: two files
    lb = tmp / "lb"
    proc = run_cli("benchmark/run.py", "--method-dir", str(tmp / "mymethods"), "--methods",
                   "frustum_mlp_2d", "corri2p", "--data", str(tiny_data), "--outputs",
                   str(tmp / "outputs"), "--leaderboards", str(lb), "jobs=1",
                   "protocols=[corrected]",  # the outside method's only protocol (its default)
                   *[f"net.frustum_mlp.{o}" for o in TINY], *[f"net.corri2p.{o}" for o in TINY])
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp, lb


@pytest.fixture(scope="module")
def with_my_method(_my_method_run, tmp_path_factory):
    """(the run's folder, this module's copy of its leaderboard as the run wrote it)."""
    import shutil

    tmp, lb = _my_method_run
    copy = tmp_path_factory.mktemp("lb") / "lb"
    shutil.copytree(lb, copy)
    return tmp, copy
