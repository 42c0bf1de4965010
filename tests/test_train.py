"""Trainer: overfitting, checkpoint / kill / resume, torchrun with gloo, schedule, jitter."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from corri2p.errors import Corri2pError
from corri2p.losses import overlap_ground_truth
from corri2p.methods import load_family
from corri2p.train import build_train_conf
from corri2p.train import train as _train
from corri2p.train.augment import color_jitter
from corri2p.train.synthetic import write_synthetic_pairs
from corri2p.train.trainer import lr_factor

REPO = Path(__file__).resolve().parents[1]
TINY_MODEL = [
    "model.image_hw=[64,96]", "model.image_encoder.layers=[1,1,1,1]",
    "model.image_encoder.width=8", "model.point_encoder.num_node_a=16",
    "model.point_encoder.num_node_b=16", "model.point_encoder.k_ab=8",
    "model.point_encoder.channels=[8,32,64]", "model.fusion.hidden=32", "model.feature_dim=16",
    "loss.num_samples=64", "num_points=0", "progress=false", "threads=1", "num_workers=0",
]


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pairs")
    write_synthetic_pairs(d / "train.h5", 6, (72, 104), 2048, seed=0, crop_hw=(64, 96))
    write_synthetic_pairs(d / "test.h5", 2, (72, 104), 2048, seed=1, split="test",
                          crop_hw=(64, 96))
    write_synthetic_pairs(d / "few.h5", 4, (64, 96), 2048, seed=2)
    return d


FAMILY = load_family("corri2p")


def _conf(pair_dir: Path, out: Path, *extra: str):
    return build_train_conf(FAMILY, "cpu", overrides=[f"data={pair_dir}", f"out={out}",
                                                      *TINY_MODEL, *extra])


def train(conf):
    return _train(conf, FAMILY)


def test_lr_schedule():
    f = [lr_factor(e, 0.25, 5, 1e-3, 1e-5) for e in range(25)]
    assert f[:5] == [1.0] * 5 and f[5] == 0.25 and f[10] == 0.0625
    assert f[24] == pytest.approx(0.01)  # floor 1e-5 / 1e-3


def test_color_jitter():
    img = torch.rand(3, 3, 8, 8)
    torch.testing.assert_close(color_jitter(img, None, 0, 0, 0, 0), img)
    out = color_jitter(img, torch.Generator().manual_seed(0))
    assert out.shape == img.shape and out.min() >= 0 and out.max() <= 1
    assert not torch.allclose(out, img)
    again = color_jitter(img, torch.Generator().manual_seed(0))
    torch.testing.assert_close(out, again)


@pytest.mark.slow  # a learning check (90 epochs): make test-slow
def test_overfit_handful_of_pairs_drives_f2_high(pair_dir, tmp_path):
    conf = _conf(pair_dir, tmp_path / "run", "train_file=few.h5", "test_file=few.h5",
                 "epochs=90", "batch_size=4", "lr=1e-2", "lr_step_epochs=1000",
                 "redraw_transform=false", "jitter.enabled=false", "val.every_epochs=90",
                 "val.max_pairs=0", "val.solver=none")
    run = train(conf)
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert len(log) == 90 and log[-1]["loss"] < log[0]["loss"] - 0.5
    from corri2p.data.pairs import PairDataset
    ds = PairDataset(pair_dir / "few.h5")
    base_pc, base_img = [], []
    for i in range(len(ds)):
        it = ds[i]
        gt = overlap_ground_truth(it["K"][None], it["T_cam_pc"][None], it["points"][None],
                                  (64, 96))
        base_pc.append(gt["in_image"].float().mean().item())
        base_img.append(gt["overlap"].float().mean().item())
    last = log[-1]
    for name, base in (("pc", np.mean(base_pc)), ("img", np.mean(base_img))):
        # far above chance: precision well over the base rate, F2 high
        assert last[f"{name}_f2"] > 0.6, (name, last)
        assert last[f"{name}_precision"] > base + 0.2, (name, last, base)
    base = np.mean(base_pc)
    assert last["pc_f2"] > 5 * base / (4 * base + 1) + 0.2  # F2 of "every point is in"


def _state(run: Path) -> dict:
    return torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=False)


def test_kill_and_resume_gives_same_weights(pair_dir, tmp_path):
    common = ("epochs=3", "batch_size=2", "max_steps_per_epoch=2", "val.every_epochs=0")
    full = train(_conf(pair_dir, tmp_path / "full", *common))
    part = tmp_path / "part"
    train(_conf(pair_dir, part, *common, "stop_after_epochs=1"))  # killed after epoch 1
    ck = _state(part)
    assert ck["epoch"] == 0 and not (part / "model.pt").exists()
    assert {"model", "optimizer", "scheduler", "rng", "history"} <= set(ck)
    assert {"torch", "numpy", "python"} <= set(ck["rng"][0])
    assert not list(part.glob("*.tmp"))
    with pytest.raises(Corri2pError, match="resume"):
        train(_conf(pair_dir, part, *common))
    with pytest.raises(Corri2pError, match="another config"):
        train(_conf(pair_dir, part, *common, "lr=0.5", "resume=true"))
    train(_conf(pair_dir, part, *common, "resume=true"))
    a, b = _state(full), _state(part)
    assert a["epoch"] == b["epoch"] == 2
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert [h["loss"] for h in a["history"]] == [h["loss"] for h in b["history"]]
    assert json.loads((full / "rank0.json").read_text()) == \
        json.loads((part / "rank0.json").read_text())


def test_cli_and_validation_with_solver(pair_dir, tmp_path):
    out = tmp_path / "cli"
    cmd = [sys.executable, str(REPO / "benchmark" / "train.py"), "--method", "corri2p",
           "--data", str(pair_dir), "--profile", "cpu", "--out", str(out), *TINY_MODEL,
           "epochs=1", "batch_size=2", "max_steps_per_epoch=1", "val.max_pairs=2"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith(str(out))
    rec = json.loads((out / "log.jsonl").read_text().splitlines()[-1])
    assert rec["val_pairs"] == 2 and "all_rte_mean" in rec and "pc_f2" in rec
    bad = subprocess.run(cmd[:-4] + ["nope=1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "error:" in bad.stderr


def test_torchrun_two_processes_gloo_identical_weights(pair_dir, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_port", str(29500 + os.getpid() % 1000),
           str(REPO / "benchmark" / "train.py"), "--data", str(pair_dir), "--profile", "cpu",
           "--out", str(out), *TINY_MODEL, "epochs=2", "batch_size=2", "device=cpu",
           "val.every_epochs=0"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    r0 = json.loads((out / "rank0.json").read_text())
    r1 = json.loads((out / "rank1.json").read_text())
    assert r0["params"] == r1["params"] and r0["state"] == r1["state"]
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(log) == 2  # 6 pairs / (2 ranks x batch 2) = 1 step per epoch
    assert (out / "model.pt").is_file()
