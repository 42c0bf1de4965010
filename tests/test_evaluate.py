"""Pass two on hand-written predictions files: perfect, perturbed, missing, malformed."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from factories import N
from factories import ground_truth as _gt

from corri2p.data.pairs import PairFile
from corri2p.errors import InputError
from corri2p.eval.predictions import read_predictions, write_predictions
from corri2p.eval.score import score_file
from corri2p.geometry import (
    ground_plane_transform,
    in_image_mask,
    project,
    scale_intrinsics,
    transform_points,
)

REPO = Path(__file__).resolve().parent.parent


def test_perfect_predictions(test_file, tmp_path):
    ids, T = _gt(test_file)
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t} for i, t in
                                                 zip(ids, T)], {"method": "oracle"})
    s = score_file(path, test_file)
    assert s.summary["paper"]["success_rate"] == 1.0
    assert s.summary["all_pairs"]["accuracy"] == 1.0
    assert s.summary["paper"]["rte_mean"] == pytest.approx(0, abs=1e-9)
    assert s.summary["all_pairs"]["rre_mean"] == pytest.approx(0, abs=1e-6)
    assert s.summary["n_missing"] == 0
    assert np.all(s.curves["reg_recall_rte"][1:] == 1.0)


def test_missing_and_failed_pairs_count_as_failures(test_file, tmp_path):
    ids, T = _gt(test_file)
    rows = [{"pair_id": i, "T_est": t} for i, t in zip(ids, T)][:4]  # two pairs missing
    rows[0]["T_est"] = np.full((4, 4), np.nan)  # one failed
    rows[1]["T_est"] = T[1] @ ground_plane_transform(0.0, 3.0, 0.0)  # 3 m off
    s = score_file(write_predictions(tmp_path / "p.h5", rows, {}), test_file)
    assert s.summary["n_pairs"] == 6 and s.summary["n_predicted"] == 4
    assert s.summary["n_missing"] == 3
    assert s.summary["paper"]["success_rate"] == pytest.approx(3 / 6)
    assert s.summary["all_pairs"]["accuracy"] == pytest.approx(2 / 6)
    pp = s.per_pair.set_index("pair_id")
    assert pp.loc[ids[1], "rte_m"] == pytest.approx(3.0)
    assert not pp.loc[ids[5], "predicted"] and not pp.loc[ids[5], "valid"]


def test_overlap_and_matching_fields(test_file, tmp_path):
    ids, T = _gt(test_file)
    rows = []
    with PairFile(test_file) as f:
        H, W = f.field("image").shape[1:3]
        for i in range(len(f)):
            p = f[i]
            X = transform_points(p["T_cam_pc"], p["points"].astype(float))
            uv, z = project(p["K"], X)
            inside = in_image_mask(uv, z, W, H)
            K_grid = scale_intrinsics(p["K"], 1 / 4)
            uvg, _ = project(K_grid, X)
            idx = np.flatnonzero(inside)
            img = np.zeros((H // 4, W // 4), np.uint8)
            ij = np.floor(uvg[idx] + 0.5).astype(int)
            img[np.clip(ij[:, 1], 0, H // 4 - 1), np.clip(ij[:, 0], 0, W // 4 - 1)] = 1
            rows.append({"pair_id": ids[i], "T_est": T[i], "pc_overlap": inside.astype(np.uint8),
                         "img_overlap": img, "corr_point_index": idx,
                         "corr_uv": uvg[idx].astype(np.float32)})
    s = score_file(write_predictions(tmp_path / "p.h5", rows, {"grid_stride": 4}), test_file)
    assert s.summary["overlap_pc"]["recall"] == pytest.approx(1.0)
    assert s.summary["overlap_pc"]["precision"] == pytest.approx(1.0)
    assert s.summary["overlap_img"]["f2"] == pytest.approx(1.0)
    assert s.summary["matching"]["r_pair_at_tau1"] == pytest.approx(1.0)
    # flipping the point overlap gives zero recall
    for r in rows:
        r["pc_overlap"] = 1 - r["pc_overlap"]
    s = score_file(write_predictions(tmp_path / "q.h5", rows, {"grid_stride": 4}), test_file)
    assert s.summary["overlap_pc"]["recall"] == 0.0
    assert N == len(rows[0]["pc_overlap"])


def test_scoring_reuses_the_test_pairs_only_while_the_file_is_unchanged(test_file, tmp_path):
    """Pass two keeps the test pairs and their ground-truth overlaps between methods: scoring
    with them kept equals scoring from the file, and a rewritten test file is read afresh."""
    from factories import ATTRS, make_pair

    from corri2p.data.pairs import write_pairs
    from corri2p.eval import score

    ids, T = _gt(test_file)
    rows = []
    with PairFile(test_file) as f:
        for i in range(len(f)):
            p = f[i]
            uv, z = project(p["K"], transform_points(p["T_cam_pc"], p["points"].astype(float)))
            inside = in_image_mask(uv, z, *f.field("image").shape[2:0:-1])
            rows.append({"pair_id": ids[i], "T_est": T[i], "pc_overlap": inside.astype(np.uint8)})
    pred = write_predictions(tmp_path / "p.h5", rows, {})

    def scored(fresh):
        if fresh:
            score._MEMO["key"] = None
        s = score_file(pred, test_file)
        return s.summary["overlap_pc"], s.per_pair["overlap_pc_f2"].tolist()

    first = scored(fresh=True)
    assert first[0]["recall"] == pytest.approx(1.0)
    assert scored(fresh=False) == first  # served from the kept pairs
    # the same path, other ground truth: every camera turned 40 degrees
    pairs = [make_pair(i) for i in range(6)]
    for q in pairs:
        q["T_cam_pc"] = ground_plane_transform(np.radians(40.0), 0.0, 0.0) @ q["T_cam_pc"]
    write_pairs(test_file, pairs, ATTRS)
    moved = scored(fresh=False)
    assert moved == scored(fresh=True)
    assert moved[0]["precision"] < 0.9 and moved != first


def test_bad_predictions_files(test_file, tmp_path):
    bogus = tmp_path / "b.h5"
    bogus.write_text("nope")
    with pytest.raises(InputError, match="not an HDF5 file"):
        read_predictions(bogus)
    other = write_predictions(tmp_path / "o.h5", [{"pair_id": "elsewhere/1",
                                                    "T_est": np.eye(4)}], {})
    with pytest.raises(InputError, match="not test pairs"):
        score_file(other, test_file)


def test_evaluate_cli(test_file, tmp_path):
    ids, T = _gt(test_file)
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t} for i, t in
                                                 zip(ids, T)], {})
    proc = subprocess.run([sys.executable, str(REPO / "benchmark" / "evaluate.py"),
                           "--predictions", str(path), "--data", str(test_file.parent),
                           "--trust-unverified"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "accuracy (RTE<2 m, RRE<5 deg) 100.0%" in proc.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["all_pairs"]["accuracy"] == 1.0
    proc = subprocess.run([sys.executable, str(REPO / "benchmark" / "evaluate.py"),
                           "--predictions", str(tmp_path / "none.h5"), "--data",
                           str(test_file.parent), "--trust-unverified"], capture_output=True,
                          text=True)
    assert proc.returncode == 2 and "no such predictions file" in proc.stderr


def test_a_test_file_changed_after_the_prep_is_refused(test_file, tmp_path):
    """A test file whose recorded ``test_set`` disagrees with its pairs and poses (edited or
    stale) is refused by scoring, benchmark/evaluate.py and --submit, naming the file; one
    whose record agrees is scored."""
    import h5py

    from corri2p.eval.predictions import test_set_fingerprint as fingerprint
    from corri2p.eval.results import submit

    ids, T = _gt(test_file)
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t} for i, t in
                                                 zip(ids, T)], {"test_set": fingerprint(test_file)})
    with h5py.File(test_file, "a") as t:
        t.attrs["test_set"] = fingerprint(test_file)
    assert score_file(path, test_file).summary["all_pairs"]["accuracy"] == 1.0
    with h5py.File(test_file, "a") as t:
        t["T_cam_pc"][0, 0, 3] += 1.0  # a frozen pose changed after the prep
    with pytest.raises(InputError, match="recorded test_set") as err:
        score_file(path, test_file)
    assert str(test_file) in str(err.value)
    with pytest.raises(InputError, match="recorded test_set"):
        submit(tmp_path / "lb", path, test_file, "Mine")
    proc = subprocess.run([sys.executable, str(REPO / "benchmark" / "evaluate.py"),
                           "--predictions", str(path), "--data", str(test_file.parent),
                           "--trust-unverified"], capture_output=True, text=True)
    assert proc.returncode == 2 and str(test_file) in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_density_table_rows_state_the_point_count(test_file, tmp_path):
    """Table III's rows: the points each network saw (the predictions' ``num_points``), the
    paper's count and kNN k and the paper's numbers (from the reporting layer's paper.yaml)."""
    from corri2p.eval.results import Entry, protocol_of, save_entries, write_run
    from corri2p.report import write_leaderboards

    ids, T = _gt(test_file)
    scores = score_file(write_predictions(tmp_path / "p.h5", [
        {"pair_id": i, "T_est": t} for i, t in zip(ids, T)], {}), test_file)
    lb = tmp_path / "lb"
    entries = [Entry(f"corri2p_n{p}", "x", "method", ("table3",), "t", scores,
                     {"num_points": n}) for p, n in ((10240, 2048), (5120, 1024), (40960, 8192),
                                                     (20480, 4096))]
    save_entries(lb, entries)
    write_run(lb, {"protocol": protocol_of(test_file, "unit", "cpu"), "test_set": "t"})
    write_leaderboards(lb)
    import pandas as pd

    t3 = pd.read_csv(lb / "table3_density.csv")
    assert list(t3["# points"]) == [1024, 2048, 4096, 8192]
    assert list(t3["paper # points"]) == [5120, 10240, 20480, 40960]
    assert list(t3["kNN k"]) == [8, 8, 16, 32]
    assert list(t3["paper RTE mean (m)"]) == [1.19, 1.08, 0.93, 0.74]
    assert list(t3["paper RRE std (deg)"]) == [1.91, 1.91, 1.77, 1.64]
    md = (lb / "table3_density.md").read_text()
    assert "| 1024 (5120)" in md and "1.19 ± 0.87" in md
