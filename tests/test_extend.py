"""The suite is open: a method of one's own (docs/ADDING_A_METHOD.md, one module and one config
outside the package) runs through benchmark/run.py into Table I; an outside predictions file
(docs/FORMAT.md's plain h5py script) joins the leaderboards with --submit, and one made on
another test set is refused."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from runcli import REPO, TINY, doc_files, run_cli


def test_own_method_reaches_table1(with_my_method):
    tmp, lb = with_my_method
    t1 = pd.read_csv(lb / "table1_registration.csv")
    assert list(t1["method"]) == ["CorrI2P", "Frustum MLP (mine)"]
    mine = t1[t1["method"] == "Frustum MLP (mine)"].iloc[0]
    assert mine["pairs"] == 6 and np.isnan(mine["paper RTE mean (m)"])  # no paper number
    assert "Frustum MLP (mine)" in (lb / "table1_registration.md").read_text()
    assert len(pd.read_csv(lb / "per_pair" / "frustum_mlp_2d.csv")) == 6
    results = json.loads((lb / "results.json").read_text())
    assert results["frustum_mlp_2d"]["source"] == "method"
    assert results["frustum_mlp_2d"]["groups"] == ["table1"]
    # its network was trained by the family's loss, validated by its validate
    log = next((tmp / "outputs").glob("*/cpu/networks/frustum_mlp-*/log.jsonl"))
    rec = json.loads(log.read_text().splitlines()[-1])
    assert rec["desc"] > 0 and "pc_f2" in rec  # NaN while the untrained net predicts none
    listing = run_cli("benchmark/run.py", "--method-dir", str(tmp / "mymethods"),
                   "--list-methods")
    assert listing.returncode == 0 and "frustum_mlp_2d" in listing.stdout
    assert "frustum_mlp / default pipeline" in listing.stdout


def test_own_method_typo_fails_before_training(with_my_method, tiny_data):
    tmp, _ = with_my_method
    bad = tmp / "bad"
    bad.mkdir()
    (bad / "frustum_mlp.py").write_text((tmp / "mymethods" / "frustum_mlp.py").read_text())
    (bad / "frustum_mlp_2d.yaml").write_text(
        "family: frustum_mlp\ngroups: [table1]\noptions: {treshold: 0.5}\n")
    proc = run_cli("benchmark/run.py", "--method-dir", str(bad), "--methods", "frustum_mlp_2d",
                "--data", str(tiny_data), "--outputs", str(tmp / "bad-out"))
    assert proc.returncode == 2 and "treshold" in proc.stderr and "threshold" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    (bad / "frustum_mlp_2d.yaml").write_text(
        "family: frustum_mlp\nnetwork: {train: {width: 32}}\n")
    proc = run_cli("benchmark/run.py", "--method-dir", str(bad), "--methods", "frustum_mlp_2d",
                "--data", str(tiny_data), "--outputs", str(tmp / "bad-out"))
    assert proc.returncode == 2 and "Key 'width' not in 'TrainConf'" in proc.stderr
    assert not (tmp / "bad-out").exists()  # nothing trained


def _plain_h5py_predictions(test_file: Path, out: Path) -> Path:
    """docs/FORMAT.md's script, run with torch, open3d and corri2p unimportable."""
    code = doc_files(REPO / "docs" / "FORMAT.md")["write_predictions.py"]
    code = re.sub(r'^TEST = .*$', f"TEST = {str(test_file)!r}", code, flags=re.M)
    code = re.sub(r'^OUT = .*$', f"OUT = {str(out)!r}", code, flags=re.M)
    guard = "import sys\nsys.modules.update(torch=None, open3d=None, corri2p=None)\n"
    proc = subprocess.run([sys.executable, "-c", guard + code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def test_submitted_predictions_join_the_leaderboard(with_my_method, tiny_data, tmp_path):
    _, lb = with_my_method
    mine = _plain_h5py_predictions(tiny_data / "test.h5", tmp_path / "mine.h5")
    submit = ["benchmark/evaluate.py", "--predictions", str(mine), "--data", str(tiny_data),
              "--submit", str(lb)]
    proc = run_cli(*submit, "--name", "Identity baseline")
    assert proc.returncode == 0, proc.stderr
    t1 = pd.read_csv(lb / "table1_registration.csv")
    assert "Identity baseline [submitted]" in list(t1["method"])
    assert len(t1) == 3  # beside the two methods of the run
    log = json.loads((lb / "submissions.json").read_text())
    assert [r["name"] for r in log] == ["identity_baseline"]
    from corri2p.eval.predictions import test_set_fingerprint
    from corri2p.filehash import sha256_file

    assert log[0]["predictions_sha256"] == sha256_file(mine)
    assert log[0]["test_set"] == test_set_fingerprint(tiny_data / "test.h5")
    assert log[0]["groups"] == ["table1"] and log[0]["date"]
    assert "Identity baseline [submitted]" in (lb / "README.md").read_text()
    t5 = pd.read_csv(lb / "table5_overlap.csv")
    assert not t5["method"].str.contains("Identity").any()  # no overlap fields, no Table V

    # the same name again needs --overwrite; a shipped method's name is taken
    again = run_cli(*submit, "--name", "Identity baseline")
    assert again.returncode == 2 and "--overwrite" in again.stderr
    assert run_cli(*submit, "--name", "Identity baseline", "--overwrite").returncode == 0
    taken = run_cli(*submit, "--name", "CorrI2P")
    assert taken.returncode == 2 and "shipped method" in taken.stderr

    # a file made on another test set: other frozen poses under the same pair ids
    other = tmp_path / "other.h5"
    with h5py.File(tiny_data / "test.h5") as t, h5py.File(tmp_path / "other-test.h5", "w") as o:
        for k in t:
            t.copy(k, o)
        o["T_cam_pc"][0, 0, 3] += 1.0
    _plain_h5py_predictions(tmp_path / "other-test.h5", other)
    refused = run_cli(*[a if a != str(mine) else str(other) for a in submit], "--name", "Other")
    assert refused.returncode == 2 and "another test set" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    with h5py.File(other, "a") as h:
        del h.attrs["test_set"]
    refused = run_cli(*[a if a != str(mine) else str(other) for a in submit], "--name", "Other")
    assert refused.returncode == 2 and "no test_set attribute" in refused.stderr
    assert len(pd.read_csv(lb / "table1_registration.csv")) == 3


@pytest.mark.slow  # a second harness run: make test-slow
def test_a_rerun_keeps_the_submissions(with_my_method, tiny_data, tmp_path):
    tmp, lb = with_my_method
    mine = _plain_h5py_predictions(tiny_data / "test.h5", tmp_path / "mine.h5")
    run_cli("benchmark/evaluate.py", "--predictions", str(mine), "--data", str(tiny_data),
         "--submit", str(lb), "--name", "Kept", "--overwrite")
    cached = {p: p.stat().st_mtime_ns for p in (tmp / "outputs").rglob("*")
              if p.name in ("model.pt", "predictions.h5")}
    proc = run_cli("benchmark/run.py", "--method-dir", str(tmp / "mymethods"), "--methods",
                "frustum_mlp_2d", "corri2p", "--data", str(tiny_data), "--outputs",
                str(tmp / "outputs"), "--leaderboards", str(lb), "jobs=1",
                "protocols=[corrected]",  # the outside method's only protocol (its default)
                *[f"net.frustum_mlp.{o}" for o in TINY], *[f"net.corri2p.{o}" for o in TINY])
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Kept [submitted]" in list(pd.read_csv(lb / "table1_registration.csv")["method"])
    # the rerun reused the trained networks and predictions, the outside family's included
    assert len(cached) == 4
    assert {p: p.stat().st_mtime_ns for p in cached} == cached
    assert np.isfinite(json.loads((lb / "results.json").read_text())["kept"]["summary"]
                       ["all_pairs"]["rre_mean"])


def test_submit_refuses_older_folders_and_other_profiles(with_my_method, tiny_data, tmp_path):
    _, lb = with_my_method
    mine = _plain_h5py_predictions(tiny_data / "test.h5", tmp_path / "mine.h5")
    old = tmp_path / "old"  # a folder of an older version: run.json without a test set
    (old / "per_pair").mkdir(parents=True)
    (old / "run.json").write_text(json.dumps({"methods": ["corri2p"], "profile": "cpu"}))
    (old / "table1_registration.csv").write_text("method\nCorrI2P\n")
    (old / "per_pair" / "corri2p.csv").write_text("pair_id\n")
    proc = run_cli("benchmark/evaluate.py", "--predictions", str(mine), "--data", str(tiny_data),
                "--submit", str(old), "--name", "X")
    assert proc.returncode == 2 and "older version" in proc.stderr
    assert (old / "per_pair" / "corri2p.csv").is_file() and not (old / "results.json").exists()
    other = tmp_path / "other-profile"  # the same pairs and poses at another image size
    other.mkdir()
    run = json.loads((lb / "run.json").read_text())
    run["protocol"]["image"] = "160x512"
    (other / "run.json").write_text(json.dumps(run))
    proc = run_cli("benchmark/evaluate.py", "--predictions", str(mine), "--data", str(tiny_data),
                "--submit", str(other), "--name", "X")
    assert proc.returncode == 2 and "image 80x256 differs from the 160x512" in proc.stderr


@pytest.mark.slow  # two more harness runs: make test-slow
def test_editing_an_outside_family_retrains_it(with_my_method, tiny_data):
    """A comment added to the family keeps its trained network (its probes reproduce; the
    method is predicted again); an edit of what the network computes retrains it."""
    tmp, lb = with_my_method
    module = tmp / "mymethods" / "frustum_mlp.py"
    original = module.read_text()
    nets = tmp / "outputs" / "synth-kitti" / "cpu" / "networks"

    def models() -> dict[str, bytes]:
        return {d.name: (d / "model.pt").read_bytes() for d in nets.glob("frustum_mlp-*")}

    def run(text: str, out: str):
        module.write_text(text)
        before = models()
        try:
            proc = run_cli("benchmark/run.py", "--method-dir", str(tmp / "mymethods"),
                           "--methods", "frustum_mlp_2d", "--data", str(tiny_data),
                           "--outputs", str(tmp / "outputs"), "--leaderboards",
                           str(tmp / out), "jobs=1", *[f"net.frustum_mlp.{o}" for o in TINY])
        finally:  # the session's run is shared: leave the family as the doc wrote it
            module.write_text(original)
        assert proc.returncode == 0, proc.stderr[-2000:]
        after = models()
        return [n for n in after if before.get(n) != after[n]], proc.stderr

    changed, err = run(original + "\n# edited: a comment\n", "lb-comment")
    assert changed == [] and "its probes reproduce it" in err
    assert "pts / 10.0" in original
    changed, err = run(original.replace("pts / 10.0", "pts / 20.0"), "lb-edited")
    assert len(changed) == 1, err[-2000:]  # the same run folder (key), trained again
    assert "does not reproduce it (forward probe" in err and "training it again" in err
