"""A benchmark that cannot be fooled: bugs stop the prep, damaged caches are detected, non-rigid
poses and lying predictions files are refused or counted, checkpoints never run code."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from factories import ground_truth as _gt

from corri2p import jsonio
from corri2p.data import kitti
from corri2p.data.engine import Task, _safe_id, run_prep
from corri2p.data.pairs import PairFile
from corri2p.errors import Corri2pError, InputError
from corri2p.eval.predictions import read_predictions, write_predictions
from corri2p.eval.score import score_file

REPO = Path(__file__).resolve().parent.parent
PRESET, FAST = "kitti-cpu", ["num_points=1024"]


# --- prep: bugs stop it, bad input is skipped, listed and retried -----------------------------

def _buggy(task, params):
    if task.task_id != "t0":
        raise TypeError("injected bug")
    return []


def _bad_input(task, params):
    raise InputError(f"raw/{task.task_id}.bin", "truncated")


def test_a_bug_stops_the_prep(tmp_path):
    tasks = [Task(f"t{i}", "test") for i in range(3)]
    with pytest.raises(TypeError, match="injected bug"):
        run_prep(_buggy, tasks, tmp_path / "out", {}, {}, {"test": [8, 8]}, {}, workers=0)


def test_bad_input_is_skipped_and_listed(tmp_path):
    tasks = [Task(f"t{i}", "test") for i in range(2)]
    with pytest.raises(Corri2pError, match="no pair was kept"):
        run_prep(_bad_input, tasks, tmp_path / "out", {}, {}, {"test": [8, 8]}, {}, workers=0)
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert [s["file"] for s in manifest["skipped"]] == ["raw/t0.bin", "raw/t1.bin"]


@pytest.fixture(scope="module")
def prepared(synth_kitti_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("untrusted") / "out"
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST)
    return out


def _copy(prepared, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(prepared, out)
    return out


def _reuse(synth_kitti_root, out, **kw):
    return kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST, **kw)


def test_a_skipped_frame_is_retried_once_fixed(synth_kitti_root, tmp_path):
    raw = tmp_path / "raw"
    shutil.copytree(synth_kitti_root, raw)
    scan = raw / "sequences" / "09" / "velodyne" / "000001.bin"
    good = scan.read_bytes()
    scan.write_bytes(good[:-3])
    out = tmp_path / "out"
    r = kitti.prepare(raw, out, preset=PRESET, workers=0, overrides=FAST, allow_skips=True)
    assert len(r.skipped) == 1 and "truncated" in r.skipped[0]["reason"]
    same = kitti.prepare(raw, out, preset=PRESET, workers=0, overrides=FAST, allow_skips=True,
                         retry_skips=True)
    assert same.processed == 0 and len(same.skipped) == 1  # the bad input is unchanged
    scan.write_bytes(good)
    again = kitti.prepare(raw, out, preset=PRESET, workers=0, overrides=FAST, allow_skips=True)
    assert len(again.skipped) == 1  # plain reuse keeps the finished folder
    fixed = kitti.prepare(raw, out, preset=PRESET, workers=0, overrides=FAST, allow_skips=True,
                          retry_skips=True)
    assert fixed.skipped == [] and fixed.counts["test"] == r.counts["test"] + 2


@pytest.mark.parametrize("damage", ["delete", "truncate", "edit", "edit_train"])
def test_a_damaged_prepared_folder_is_detected(damage, prepared, synth_kitti_root, tmp_path):
    out = _copy(prepared, tmp_path)
    target = out / ("train.h5" if damage == "edit_train" else "test.h5")
    if damage == "delete":
        target.unlink()
    elif damage == "truncate":
        target.write_bytes(target.read_bytes()[:-100])
    else:
        data = bytearray(target.read_bytes())
        data[-200] ^= 0xFF  # inside the last MiB: the quick hash of train.h5 sees it too
        target.write_bytes(bytes(data))
    with pytest.raises(Corri2pError, match=target.name):
        _reuse(synth_kitti_root, out)
    r = _reuse(synth_kitti_root, out, overwrite=True)
    assert r.processed > 0
    sums = json.loads((prepared / "manifest.json").read_text())["checksums"]
    assert json.loads((out / "manifest.json").read_text())["checksums"] == sums


def test_full_verification_sees_an_edit_in_the_middle(prepared, synth_kitti_root, tmp_path,
                                                       monkeypatch):
    from corri2p.data import engine

    monkeypatch.setattr(engine, "QUICK_BYTES", 4096)  # the quick hash reads 2 x 4 KiB here
    out = tmp_path / "small-quick"
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST)
    target = out / "train.h5"
    data = bytearray(target.read_bytes())
    assert len(data) > 4 * 4096
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    _reuse(synth_kitti_root, out)  # the quick check does not read the middle
    with pytest.raises(Corri2pError, match="train.h5"):
        _reuse(synth_kitti_root, out, verify="full")


def test_other_sequences_are_other_work(prepared, synth_kitti_root, tmp_path):
    out = _copy(prepared, tmp_path)
    with pytest.raises(Corri2pError, match="different parameters"):
        kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST,
                      sequences=["09"])


def test_a_folder_of_an_older_fingerprint_says_so(prepared, synth_kitti_root, tmp_path):
    out = _copy(prepared, tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["tasks_digest"]
    manifest["fingerprint"] = "an older scheme's"
    (out / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(Corri2pError, match="prepared by an older corri2p"):
        _reuse(synth_kitti_root, out)


def test_a_folder_of_an_older_prep_version_says_so(prepared, synth_kitti_root, tmp_path):
    """A folder of the same work prepared before the test_set fingerprint was recorded
    (PREP_VERSION 1: another fingerprint, no ``prep_version``) is prepared again with
    --overwrite, and gets the attribute."""
    out = _copy(prepared, tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    del manifest["prep_version"]
    manifest["fingerprint"] = "the fingerprint of PREP_VERSION 1"
    (out / "manifest.json").write_text(json.dumps(manifest))
    with h5py.File(out / "test.h5", "a") as t:
        del t.attrs["test_set"]
    with pytest.raises(Corri2pError, match="prepared by an older corri2p"):
        _reuse(synth_kitti_root, out)
    again = kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST,
                          overwrite=True)
    assert again.finished and again.processed > 0
    with h5py.File(out / "test.h5", "r") as t:
        assert "test_set" in t.attrs


def test_an_edited_staging_array_is_redone(synth_kitti_root, tmp_path, capsys):
    out = tmp_path / "out"
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST,
                  num_shards=2, shard_index=0)
    staged = sorted((out / ".staging").glob("*.npz"))[0]
    data = bytearray(staged.read_bytes())
    data[len(data) // 2] ^= 0xFF  # the zip directory is intact: only reading the array fails
    staged.write_bytes(bytes(data))
    merged = kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST)
    assert merged.finished and "does not read back" in capsys.readouterr().err


def test_a_corrupt_staging_file_is_redone(synth_kitti_root, tmp_path, capsys):
    out = tmp_path / "out"
    kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST,
                  num_shards=2, shard_index=0)
    staged = sorted((out / ".staging").glob("*.npz"))
    staged[0].write_bytes(staged[0].read_bytes()[:50])
    merged = kitti.prepare(synth_kitti_root, out, preset=PRESET, workers=0, overrides=FAST)
    assert merged.finished and "does not read back" in capsys.readouterr().err


def test_staging_names_never_collide():
    assert _safe_id("a/b") != _safe_id("a_b")
    assert "/" not in _safe_id("a/b")


def test_out_must_be_a_writable_folder_outside_the_root(synth_kitti_root, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(Corri2pError, match="is a file"):
        _reuse(synth_kitti_root, f)
    with pytest.raises(Corri2pError, match="inside the raw data root"):
        _reuse(synth_kitti_root, synth_kitti_root / "prepared")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root ignores permission bits: emulate another user's folder
            pytest.skip("this user can write any folder")
        with pytest.raises(Corri2pError, match="cannot write"):
            _reuse(synth_kitti_root, ro / "out")
    finally:
        ro.chmod(0o700)


def test_cli_errors_are_one_line(synth_kitti_root, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    proc = subprocess.run([sys.executable, str(REPO / "prep" / "kitti.py"), "--root",
                           str(synth_kitti_root), "--out", str(f), "--workers", "0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: {f}: --out is a file, not a folder"]


def _read(path: str) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError:  # the process is gone
        return b""


def _children(pid: int) -> list[int]:
    kids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(d.name))
    return kids


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="uses /proc and PDEATHSIG")
def test_killing_the_prep_leaves_no_worker(synth_kitti_root, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, str(REPO / "prep" / "kitti.py"), "--root",
                             str(synth_kitti_root), "--out", str(out), "--preset", PRESET,
                             "--workers", "2", "num_points=1024"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    workers: list[int] = []
    while time.time() < deadline and len(workers) < 2:
        workers = [p for p in _children(proc.pid) if b"spawn_main" in _read(f"/proc/{p}/cmdline")]
        time.sleep(0.05)
    assert len(workers) == 2, "the prep started no workers"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 30
    while time.time() < deadline and any(Path(f"/proc/{p}").exists() for p in workers):
        time.sleep(0.2)
    alive = [p for p in workers if b"Z" not in _read(f"/proc/{p}/stat").rsplit(b")", 1)[-1][:3]
             and Path(f"/proc/{p}").exists()]
    assert not alive, f"workers {alive} outlived their killed parent"


def test_nuscenes_files_outside_the_root_are_refused(synth_nuscenes_root, tmp_path):
    from corri2p.data import nuscenes

    root = tmp_path / "nus"
    shutil.copytree(synth_nuscenes_root, root)
    table = root / "v1.0-mini" / "sample_data.json"
    rows = json.loads(table.read_text())
    rows[0]["filename"] = "../../etc/passwd"
    table.write_text(json.dumps(rows))
    with pytest.raises(InputError, match="outside the dataset root"):
        nuscenes.prepare(root, tmp_path / "out", preset="nuscenes-cpu", workers=0)


# --- scoring: non-rigid poses, lying grid strides, malformed fields ---------------------------

def _malformed(T):
    R = T[:3, :3]
    shear = np.eye(4)
    shear[0, 1] = 0.3
    cases = {}
    for name, s in (("scaled x2", 2.0), ("scaled x0.5", 0.5)):
        M = T.copy()
        M[:3, :3] = s * R
        cases[name] = (M, "rotation not orthonormal")
    M = T.copy()
    M[3] = [1, 2, 3, 4]
    cases["bottom row 1 2 3 4"] = (M, "bottom row not [0, 0, 0, 1]")
    cases["sheared"] = (T @ shear, "rotation not orthonormal")
    M = T.copy()
    M[:3, 0] *= -1
    cases["reflection"] = (M, "reflection (det R = -1)")
    M = T.copy()
    M[:3, :3] = 0
    cases["zero rotation"] = (M, "rotation not orthonormal")
    return cases


def test_non_rigid_poses_are_counted_failures(test_file, tmp_path):
    ids, T = _gt(test_file)
    cases = _malformed(T[0])
    for name, (M, reason) in cases.items():
        rows = [{"pair_id": ids[0], "T_est": M}] + [{"pair_id": i, "T_est": t}
                                                    for i, t in zip(ids[1:], T[1:])]
        s = score_file(write_predictions(tmp_path / f"{name}.h5", rows, {}), test_file)
        assert s.summary["paper"]["success_rate"] == pytest.approx(5 / 6), name
        assert s.summary["malformed_poses"] == {reason: 1}, name
        assert s.per_pair["pose_defect"][0] == reason and not s.per_pair["valid"][0]


def test_a_file_of_malformed_poses_is_refused(test_file, tmp_path):
    ids, T = _gt(test_file)
    rows = [{"pair_id": i, "T_est": 2 * t} for i, t in zip(ids, T)]
    with pytest.raises(InputError, match="every estimate is malformed"):
        score_file(write_predictions(tmp_path / "p.h5", rows, {}), test_file)


def test_huge_translations_give_strict_json(test_file, tmp_path):
    ids, T = _gt(test_file)
    M = T[0].copy()
    M[:3, 3] = 1e300
    rows = [{"pair_id": ids[0], "T_est": M}] + [{"pair_id": i, "T_est": t}
                                                for i, t in zip(ids[1:], T[1:])]
    s = score_file(write_predictions(tmp_path / "p.h5", rows, {}), test_file)
    text = jsonio.dumps(s.summary)
    assert "Infinity" not in text and "NaN" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))


def _grid_rows(test_file, stride=4):
    ids, T = _gt(test_file)
    rows = []
    with PairFile(test_file) as f:
        for i, pid in enumerate(ids):
            pair = f[i]
            h, w = pair["image"].shape[0] // stride, pair["image"].shape[1] // stride
            rows.append({"pair_id": pid, "T_est": T[i],
                         "corr_point_index": np.arange(3, dtype=np.int32),
                         "corr_uv": np.array([[0, 0], [w - 1, h - 1], [1, 1]], np.float32),
                         "img_overlap": np.zeros((h, w), np.uint8)})
    return rows


def test_grid_stride_claims_are_checked(test_file, tmp_path):
    rows = _grid_rows(test_file)
    score_file(write_predictions(tmp_path / "ok.h5", rows, {"grid_stride": 4}), test_file)
    with pytest.raises(InputError, match="img_overlap is on a"):
        score_file(write_predictions(tmp_path / "s8.h5", rows, {"grid_stride": 8}), test_file)
    no_img = [{k: v for k, v in r.items() if k != "img_overlap"} for r in rows]
    with pytest.raises(InputError, match="lies outside the .* grid of grid_stride=8"):
        score_file(write_predictions(tmp_path / "c8.h5", no_img, {"grid_stride": 8}), test_file)
    for bad, match in ((None, "need the grid_stride"), (-4, "positive"), (3, "does not tile"),
                       ("abc", "not an integer")):
        attrs = {} if bad is None else {"grid_stride": bad}
        path = write_predictions(tmp_path / f"b{bad}.h5", no_img, attrs)
        with pytest.raises(InputError, match=match):
            score_file(path, test_file)


def test_match_indices_are_checked(test_file, tmp_path):
    rows = _grid_rows(test_file)
    rows[0]["corr_point_index"] = np.array([0, -1, 2], np.int32)
    with pytest.raises(InputError, match="negative"):
        read_predictions(write_predictions(tmp_path / "neg.h5", rows, {"grid_stride": 4}))
    rows[0]["corr_point_index"] = np.array([0, 1, 10**6], np.int32)
    path = write_predictions(tmp_path / "big.h5", rows, {"grid_stride": 4})
    with pytest.raises(InputError, match="reaches 1000000"):
        score_file(path, test_file)


@pytest.mark.parametrize("field,value,match", [
    ("valid", np.array(["yes"] * 6, dtype="S3"), r"valid: dtype \|S3 is not numeric"),
    ("valid", np.array([2, 0, 0, 0, 0, 0]), "valid: malformed"),
    ("time_net_s", np.zeros(5), r"time_net_s: malformed \(shape \(5,\)"),
    ("num_corr", np.array([-1, 0, 0, 0, 0, 0]), "num_corr: malformed"),
    ("corr_uv", None, "corr_uv and corr_point_index come together"),
])
def test_malformed_fields_name_the_field(field, value, match, test_file, tmp_path):
    ids, T = _gt(test_file)
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t}
                                                 for i, t in zip(ids, T)], {})
    with h5py.File(path, "a") as h:
        if value is None:
            ds = h.create_dataset(field, (6,), dtype=h5py.vlen_dtype(np.float32))
            for i in range(6):
                ds[i] = np.zeros(2, np.float32)
        else:
            h.create_dataset(field, data=value)
    with pytest.raises(InputError, match=match):
        read_predictions(path)


def test_bad_version_and_cli(test_file, tmp_path):
    ids, T = _gt(test_file)
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t}
                                                 for i, t in zip(ids, T)], {})
    with h5py.File(path, "a") as h:
        h.attrs["predictions_version"] = "abc"
    proc = subprocess.run([sys.executable, str(REPO / "benchmark" / "evaluate.py"),
                           "--predictions", str(path), "--data", str(test_file),
                           "--trust-unverified"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {path}: attribute predictions_version='abc' is not an integer"]


# --- checkpoints never run code ----------------------------------------------------------------

class _Payload:
    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_malicious_checkpoint_is_refused_without_running(tmp_path):
    import torch

    from corri2p.methods import load_family
    from corri2p.methods.predict import load_network
    from corri2p.train.checkpoint import load_checkpoint

    marker = tmp_path / "pwned"
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"model": {}, "model_conf": {}, "x": _Payload(str(marker))}, run / "model.pt")
    with pytest.raises(InputError, match="not a safe corri2p checkpoint"):
        load_checkpoint(run / "model.pt")
    with pytest.raises(InputError, match="not a safe corri2p checkpoint"):
        load_network(run, load_family("corri2p"))
    assert not marker.exists()


def test_checkpoints_round_trip_weights_only(tmp_path):
    import random

    from corri2p.train.checkpoint import atomic_save, load_checkpoint, rng_state, set_rng_state

    np.random.seed(5)
    random.seed(5)
    atomic_save({"rng": [rng_state()]}, tmp_path / "c.pt")
    a = (np.random.random(3), random.random())
    set_rng_state(load_checkpoint(tmp_path / "c.pt")["rng"][0])
    b = (np.random.random(3), random.random())
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_honest_variants_are_accepted(test_file, tmp_path):
    """What honest outside files do: zero matrices for "no estimate", float 0/1 flags and
    counts, a fixed-size (M, N) pc_overlap array."""
    ids, T = _gt(test_file)
    path = write_predictions(tmp_path / "zeros.h5", [{"pair_id": i, "T_est": np.zeros((4, 4))}
                                                     for i in ids], {})
    s = score_file(path, test_file)
    assert s.summary["paper"]["success_rate"] == 0 and s.summary["malformed_poses"] == {}
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t}
                                                 for i, t in zip(ids, T)], {})
    with PairFile(test_file) as f:
        n = f.field("points").shape[1]
    with h5py.File(path, "a") as h:
        h.create_dataset("valid", data=np.ones(6, np.float32))
        h.create_dataset("num_corr", data=np.full(6, 7.0))
        h.create_dataset("pc_overlap", data=np.ones((6, n), np.uint8))
    pred = read_predictions(path)
    assert pred.valid.all() and pred.extra["num_corr"].dtype.kind == "i"
    s = score_file(path, test_file)
    assert s.summary["paper"]["success_rate"] == 1.0 and "overlap_pc" in s.summary
