"""Hostile and concurrent use: two runs at once, a full disk, a crafted submission - nothing
lost, nothing wrong. One test (or a few) per row of the probe of issue 30; the concurrency
tests start two real processes at once, several times, so that a race would be hit."""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from factories import ground_truth as _gt

from corri2p.data.engine import verify_outputs
from corri2p.errors import Corri2pError, InputError
from corri2p.eval.predictions import read_predictions, write_predictions
from corri2p.eval.predictions import test_set_fingerprint as fingerprint
from corri2p.eval.results import load_entries, submit
from corri2p.eval.score import score_file
from corri2p.report import write_leaderboards

REPO = Path(__file__).resolve().parent.parent
PREP = [sys.executable, str(REPO / "prep" / "kitti.py"), "--preset", "kitti-cpu",
        "--workers", "0"]


def _env(**extra: str) -> dict[str, str]:
    return {**os.environ, "PYTHONWARNINGS": "ignore", **extra}


def _one_line(stderr: str) -> str:
    """The one ``error:`` line of a CLI's stderr (its log lines aside), with no traceback."""
    lines = [ln for ln in stderr.strip().splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, stderr[-3000:]
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr[-3000:]
    return lines[0]


@pytest.fixture(scope="module")
def reference(synth_kitti_root, tmp_path_factory):
    """The tiny synthetic KITTI prepared once, alone: the bytes every other run must give."""
    out = tmp_path_factory.mktemp("hostile") / "ref"
    proc = subprocess.run([*PREP, "--root", str(synth_kitti_root), "--out", str(out)],
                          capture_output=True, text=True, env=_env())
    assert proc.returncode == 0, proc.stderr
    return out


def _same_bytes(a: Path, b: Path) -> None:
    for name in ("train.h5", "test.h5", "test_poses.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def _leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.rglob("*") if p.name.endswith(".partial")
                  or ".tmp" in p.name)


# --- 1: two identical preps into one folder ---------------------------------------------------

def test_two_preps_into_one_folder_both_finish_and_agree(synth_kitti_root, reference, tmp_path):
    for trial in range(4):
        out = tmp_path / f"out{trial}"
        cmd = [*PREP, "--root", str(synth_kitti_root), "--out", str(out)]
        procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=_env()) for _ in range(2)]
        results = [p.communicate(timeout=300) for p in procs]
        for p, (_, err) in zip(procs, results):
            assert p.returncode == 0, err[-3000:]
            assert "Traceback" not in err
        verify_outputs(out, json.loads((out / "manifest.json").read_text()), full=True)
        _same_bytes(out, reference)
        assert not (out / ".staging").exists() and not _leftovers(out)


def test_a_second_writer_waits_saying_so(tmp_path, capsys):
    """A process that finds the folder's lock held waits, saying so in one line; with
    ``wait=False`` it refuses in one line."""
    from corri2p.locks import LOCK_FILE, folder_lock

    folder = tmp_path / "f"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from corri2p.locks import folder_lock\n"
         f"with folder_lock({str(folder)!r}, 'holding'):\n"
         "    print('held', flush=True); time.sleep(3)"],
        stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(Corri2pError, match="another process is writing it"):
        with folder_lock(folder, "testing", wait=False):
            pass
    t0 = time.perf_counter()
    with folder_lock(folder, "testing"):
        waited = time.perf_counter() - t0
    holder.wait(timeout=30)
    assert waited > 0.5 and (folder / LOCK_FILE).is_file()
    said = [ln for ln in capsys.readouterr().err.splitlines() if "waiting" in ln]
    assert said == [f"warning: {folder}: another process is writing it; waiting for it to "
                    "finish before testing"]


def test_locks_are_reentrant_and_released_by_a_killed_holder(tmp_path):
    from corri2p.locks import folder_lock, held

    folder = tmp_path / "f"
    with folder_lock(folder, "outer"):
        with folder_lock(folder, "inner"):
            assert held(folder)
        assert held(folder)
    assert not held(folder)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import time; from corri2p.locks import folder_lock\n"
         f"with folder_lock({str(folder)!r}, 'holding'):\n"
         "    print('held', flush=True); time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    holder.kill()  # kill -9: the kernel drops the lock with the process
    holder.wait()
    with folder_lock(folder, "after the kill", wait=False):
        pass


def test_shards_run_side_by_side_and_merge_with_the_same_bytes(synth_kitti_root, reference,
                                                               tmp_path):
    """Two identical shard commands and the other shard at once, then a whole-job run beside
    a late shard: every process exits 0 and the folder is the prep run alone, byte for
    byte."""
    for trial in range(2):
        out = tmp_path / f"out{trial}"
        base = [*PREP, "--root", str(synth_kitti_root), "--out", str(out)]
        shard = [*base, "--num-shards", "2", "--shard-index"]
        cmds = [[*shard, "0"], [*shard, "0"], [*shard, "1"]] if trial == 0 else \
            [[*shard, "1"], base]
        procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=_env()) for c in cmds]
        for p in procs:
            _, err = p.communicate(timeout=300)
            assert p.returncode == 0, err[-3000:]
        verify_outputs(out, json.loads((out / "manifest.json").read_text()), full=True)
        _same_bytes(out, reference)
        assert not (out / ".staging").exists() and not _leftovers(out)


def test_a_closed_pipe_is_not_an_error():
    proc = subprocess.run(f"{sys.executable} {REPO / 'benchmark' / 'run.py'} --list-methods "
                          "| head -1", shell=True, capture_output=True, text=True)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stdout.splitlines()) == 1


# --- 2: two submissions into one folder --------------------------------------------------------

def _predictions(test_file: Path, out: Path, **attrs) -> Path:
    ids, T = _gt(test_file)
    return write_predictions(out, [{"pair_id": i, "T_est": t} for i, t in zip(ids, T)],
                             {"test_set": fingerprint(test_file), **attrs})


def test_two_submissions_at_once_both_land(tiny_data, tmp_path):
    mine = _predictions(tiny_data / "test.h5", tmp_path / "mine.h5")
    for trial in range(3):
        lb = tmp_path / f"lb{trial}"
        procs = []
        for name in ("First one", "Second one"):
            procs.append(subprocess.Popen(
                [sys.executable, str(REPO / "benchmark" / "evaluate.py"), "--predictions",
                 str(mine), "--data", str(tiny_data), "--name", name, "--submit", str(lb)],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                cwd=tmp_path))
            time.sleep(0.2)
        for p in procs:
            _, err = p.communicate(timeout=300)
            assert p.returncode == 0, err[-3000:]
        names = sorted(e.name for e in load_entries(lb))
        assert names == ["first_one", "second_one"]
        log = json.loads((lb / "submissions.json").read_text())
        assert sorted(r["name"] for r in log) == names
        table = (lb / "table1_registration.csv").read_text()
        assert "First one [submitted]" in table and "Second one [submitted]" in table
        assert not _leftovers(lb)


# --- 3: write errors --------------------------------------------------------------------------

def _limited(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


@pytest.mark.parametrize("where", ["staging", "pair file, mid-write", "pair file, at close"])
def test_a_refused_write_is_one_line_and_a_rerun_completes(where, synth_kitti_root, reference,
                                                          tmp_path):
    size = (reference / "test.h5").stat().st_size
    limit = {"staging": 64 * 1024, "pair file, mid-write": size // 2,
             "pair file, at close": size - 2048}[where]
    out = tmp_path / "out"
    cmd = [*PREP, "--root", str(synth_kitti_root), "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(),
                          preexec_fn=_limited(limit))
    assert proc.returncode == 2, proc.stderr[-3000:]
    line = _one_line(proc.stderr)
    assert line.startswith(f"error: {out}") and line.endswith("cannot write (File too large)")
    if where == "staging":
        assert ".staging" in line
    else:
        assert line.startswith(f"error: {out / 'test.h5'}")
    assert not (out / "manifest.json").exists() and not (out / "test.h5").exists()
    assert not _leftovers(out)
    rerun = subprocess.run(cmd, capture_output=True, text=True, env=_env())
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    _same_bytes(out, reference)


def test_a_refused_predictions_write_leaves_no_file(tmp_path):
    out = tmp_path / "p.h5"
    script = ("import numpy as np\nfrom corri2p.errors import WriteError\n"
              "from corri2p.eval.predictions import write_predictions\n"
              "rows = [{'pair_id': str(i), 'T_est': np.eye(4), 'pc_overlap': "
              "np.ones(100000, np.uint8)} for i in range(50)]\n"
              f"try:\n    write_predictions({str(out)!r}, rows, {{}})\n"
              "except WriteError as e:\n    print('refused:', e)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          preexec_fn=_limited(200_000))
    assert proc.returncode == 0, proc.stderr[-3000:]  # no crash at exit either
    assert proc.stdout.strip() == f"refused: {out}: cannot write (File too large)"
    assert "Exception ignored" not in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


# --- 4: a text attribute where a number belongs -------------------------------------------------

def test_a_text_where_a_number_belongs_is_refused_and_breaks_nothing(tiny_data, tmp_path,
                                                                     monkeypatch):
    monkeypatch.setenv("CORRI2P_HOME", str(tmp_path))
    root = tmp_path / "leaderboards"
    test = tiny_data / "test.h5"
    bad = _predictions(test, tmp_path / "bad.h5", size_mb="abc")
    with pytest.raises(InputError, match=r"attribute size_mb='abc' is not a number"):
        submit(root / "a", bad, test, "Bad")
    assert not (root / "a" / "results.json").exists()
    good = _predictions(test, tmp_path / "good.h5", size_mb=12.5)
    submit(root / "a", good, test, "Good")
    write_leaderboards(root / "a")
    # a folder recorded by an older suite with such an attribute breaks no other folder
    results = json.loads((root / "a" / "results.json").read_text())
    results["good"]["attrs"]["size_mb"] = "abc"
    (root / "a" / "results.json").write_text(json.dumps(results))
    write_leaderboards(root / "a")  # its own tables still build (the attribute is left out)
    submit(root / "b", good, test, "Good")
    write_leaderboards(root / "b")
    page = (root / "index.html").read_text()  # the page of every folder, rewritten for b
    assert "Good [submitted]" in page and "could not be read" not in page
    submit(root / "a", good, test, "Good", overwrite=True)  # and a later submit into it
    assert load_entries(root / "a")[0].attrs["size_mb"] == 12.5
    (root / "c").mkdir()  # a folder that does not read back at all
    (root / "c" / "README.md").write_text("# c\n")
    (root / "c" / "results.json").write_text("{not json")
    write_leaderboards(root / "b")
    page = (root / "index.html").read_text()
    assert "Its results could not be read" in page and "Good [submitted]" in page


# --- 5: links out of the file -----------------------------------------------------------------

@pytest.mark.parametrize("kind", ["external", "passwd", "soft", "virtual"])
def test_links_and_virtual_datasets_are_refused(kind, test_file, tmp_path):
    ids, T = _gt(test_file)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h:
        h["T"] = T
    path = tmp_path / "p.h5"
    with h5py.File(path, "w") as h:
        h.create_dataset("pair_id", data=np.array(ids, dtype=object), dtype=h5py.string_dtype())
        h.attrs["predictions_version"] = 1
        if kind == "external":
            h["T_est"] = h5py.ExternalLink(str(other), "/T")
        elif kind == "passwd":
            h["T_est"] = h5py.ExternalLink("/etc/passwd", "/x")
        elif kind == "soft":
            h["T_real"] = T
            h["T_est"] = h5py.SoftLink("/T_real")
        else:
            layout = h5py.VirtualLayout(shape=T.shape, dtype=T.dtype)
            layout[:] = h5py.VirtualSource(str(other), "T", shape=T.shape)
            h.create_virtual_dataset("T_est", layout)
    want = "virtual dataset" if kind == "virtual" else "Link"
    with pytest.raises(InputError, match=want) as err:
        score_file(path, test_file)
    assert str(path) in str(err.value)
    proc = subprocess.run([sys.executable, str(REPO / "benchmark" / "evaluate.py"),
                           "--predictions", str(path), "--data", str(test_file),
                           "--trust-unverified"], capture_output=True, text=True)
    assert proc.returncode == 2 and want in _one_line(proc.stderr)


# --- 6: huge declared shapes ------------------------------------------------------------------

def test_huge_declared_shapes_are_refused_from_the_metadata(test_file, tmp_path):
    ids, T = _gt(test_file)
    path = tmp_path / "huge.h5"
    with h5py.File(path, "w") as h:
        h.create_dataset("pair_id", shape=(50_000_000,), dtype="S8", chunks=(1 << 20,),
                         compression="gzip")
        h.create_dataset("T_est", shape=(50_000_000, 4, 4), dtype="f8",
                         chunks=(1 << 16, 4, 4), compression="gzip")
    assert path.stat().st_size < 64 * 1024
    with pytest.raises(InputError, match="declares 50000000 pairs; the test set has 6"):
        score_file(path, test_file)
    path2 = tmp_path / "huge_T.h5"
    with h5py.File(path2, "w") as h:
        h.create_dataset("pair_id", data=np.array(ids, dtype=object), dtype=h5py.string_dtype())
        h.create_dataset("T_est", shape=(10**9, 4, 4), dtype="f8", chunks=(1 << 16, 4, 4),
                         compression="gzip")
    with pytest.raises(InputError, match=r"T_est has shape \(1000000000, 4, 4\), expected "
                                         r"\(6, 4, 4\)"):
        score_file(path2, test_file)
    path3 = tmp_path / "huge_overlap.h5"
    _predictions(test_file, path3)
    with h5py.File(path3, "a") as h:
        h.create_dataset("pc_overlap", shape=(6, 10**8), dtype="u1", chunks=(1, 1 << 20),
                         compression="gzip")
    with pytest.raises(InputError, match="pc_overlap: 100000000 values per pair"):
        score_file(path3, test_file)


# --- 7: names are text ------------------------------------------------------------------------

@pytest.mark.parametrize("name,why", [("x" * 252, "at most 100"),
                                      ("two\nlines", "line break or control character"),
                                      ("tab\there", "line break or control character"),
                                      ("***", "at least one letter or digit")])
def test_names_that_cannot_be_a_row_are_refused(name, why, test_file, tmp_path):
    path = _predictions(test_file, tmp_path / "p.h5")
    with pytest.raises(Corri2pError, match=why):
        submit(tmp_path / "lb", path, test_file, name)
    assert not (tmp_path / "lb").exists() or not (tmp_path / "lb" / "results.json").exists()


def test_names_are_escaped_for_every_output(test_file, tmp_path):
    from corri2p.report.readme import results_block

    path = _predictions(test_file, tmp_path / "p.h5")
    root = tmp_path / "root"
    lb = root / "lb"
    names = ["<script>alert(1)</script> | x", "=HYPERLINK(\"http://x\")", "方法 — 测试",
             "y" * 90 + " $a$"]
    for n in names:
        submit(lb, path, test_file, n)
    write_leaderboards(lb)
    entries = {e.label: e.name for e in load_entries(lb)}
    assert entries[names[2]].startswith("submission_") and len(entries[names[3]]) <= 64
    assert all(p.name.isascii() and len(p.name) < 80 for p in (lb / "per_pair").iterdir())
    md = (lb / "table1_registration.md").read_text()
    assert "<script>" not in md and "\\<script\\>alert(1)\\</script\\> \\| x" in md
    rows = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len({ln.count("|") - ln.count("\\|") for ln in rows}) == 1  # no row split
    import pandas as pd

    cells = pd.read_csv(lb / "table1_registration.csv")["method"].tolist()
    assert "'=HYPERLINK(\"http://x\") [submitted]" in cells
    assert not any(str(c).startswith("=") for c in cells)
    page = (lb / "index.html").read_text()
    assert "<script>alert" not in page and "&lt;script&gt;alert(1)" in page
    block = results_block(root)
    assert "<script>" not in block and "方法 — 测试" in block


# --- 8: the test set is verified --------------------------------------------------------------

def test_evaluate_verifies_the_prepared_folder(tiny_data, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    mine = _predictions(data / "test.h5", tmp_path / "mine.h5")
    evaluate = [sys.executable, str(REPO / "benchmark" / "evaluate.py"), "--predictions",
                str(mine), "--data", str(data)]
    assert subprocess.run(evaluate, capture_output=True, text=True).returncode == 0
    with h5py.File(data / "test.h5", "r") as h:  # one byte of the first frozen pose
        info = h["T_cam_pc"].id.get_chunk_info(0)
    raw = bytearray((data / "test.h5").read_bytes())
    raw[info.byte_offset + 3] ^= 0x01
    (data / "test.h5").write_bytes(bytes(raw))
    proc = subprocess.run(evaluate, capture_output=True, text=True)
    assert proc.returncode == 2
    line = _one_line(proc.stderr)
    assert str(data / "test.h5") in line and "checksum" in line
    (data / "manifest.json").unlink()
    proc = subprocess.run(evaluate, capture_output=True, text=True)
    assert proc.returncode == 2 and "--trust-unverified" in _one_line(proc.stderr)


def test_run_refuses_a_folder_without_its_manifest(tiny_data, tmp_path):
    from corri2p.bench.harness import BenchConf, run_benchmark

    data = tmp_path / "data"
    shutil.copytree(tiny_data, data)
    (data / "manifest.json").unlink()
    conf = BenchConf(methods=["corri2p"], data=str(data), outputs=str(tmp_path / "o"),
                     leaderboards=str(tmp_path / "lb"))
    with pytest.raises(Corri2pError, match="no manifest.json .* --trust-unverified"):
        run_benchmark(conf)
    assert not (tmp_path / "lb" / "results.json").exists()


# --- 9: numbers are numbers -------------------------------------------------------------------

def test_numbers_stored_as_text_are_refused(test_file, tmp_path):
    ids, T = _gt(test_file)
    path = tmp_path / "p.h5"
    with h5py.File(path, "w") as h:
        h.create_dataset("pair_id", data=np.array(ids, dtype=object), dtype=h5py.string_dtype())
        h.create_dataset("T_est", data=np.char.mod("%.17g", T).astype("S32"))
        h.attrs["predictions_version"] = 1
    with pytest.raises(InputError, match=r"T_est: dtype \|S32 is not numeric"):
        read_predictions(path)


def test_a_non_finite_pose_is_a_counted_malformed_pose(test_file, tmp_path):
    ids, T = _gt(test_file)
    T = T.copy()
    T[0, 0, 3] = np.inf  # one entry: malformed ("not finite")
    T[1] = np.nan  # every entry NaN: no estimate
    path = write_predictions(tmp_path / "p.h5", [{"pair_id": i, "T_est": t}
                                                 for i, t in zip(ids, T)], {})
    scores = score_file(path, test_file)
    assert scores.summary["malformed_poses"] == {"not finite": 1}
    assert list(scores.per_pair["pose_defect"][:2]) == ["not finite", ""]
    assert list(scores.per_pair["valid"][:3]) == [False, False, True]
    assert scores.summary["all_pairs"]["accuracy"] == pytest.approx(4 / 6)


def test_format_md_names_every_malformed_pose_reason():
    """docs/FORMAT.md and the scorer agree on why a pose is malformed: each reason the code
    gives is listed there (in backticks), and every listed one is a reason the code gives."""
    import re

    from corri2p.metrics import pose_defects

    bad = np.tile(np.eye(4), (4, 1, 1))
    bad[0, 0, 0] = np.inf
    bad[1, 3, 0] = 0.5
    bad[2, :3, :3] *= 2.0
    bad[3, 0, 0] = -1.0
    reasons = set(pose_defects(bad))
    assert len(reasons) == 4 and "" not in reasons
    text = (REPO / "docs" / "FORMAT.md").read_text()
    listed = text[text.index("The reasons, first failing first"):].split(";")[0]
    named = {x for x in re.findall(r"`([^`]+)`", listed)
             if x != "inf" and not re.search(r"[|>]", x)}  # (the formulas aside)
    assert named == reasons
