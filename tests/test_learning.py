"""Learning check of the CorrI2P chain (data, model, losses, trainer, matcher, metrics).

The cpu model memorises the 6 test pairs of the tiny synthetic KITTI (poses fixed: no redraw,
no jitter; batch 6, 200 steps, about two minutes on one core). Its descriptors then match far
above chance. A bug anywhere in the chain (a frame or intrinsics error in the ground truth, a
loss that does not train the descriptors, a matcher that drops the correspondences) leaves
R_pair at chance. Measured here: descriptor loss 3.96 -> 3.26, detector loss 2.00 -> 0.41,
R_pair at 1 cell 0.095 against 0.003 untrained. Too few for PnP: its poses stay 10-20 m off.
"""

from __future__ import annotations

import json

import pytest

import corri2p.methods as M
from corri2p.data import kitti
from corri2p.eval.score import score_file
from corri2p.train import train

pytestmark = pytest.mark.slow  # make test-slow

OVERFIT = ["max_steps_per_epoch=1", "batch_size=6", "lr_step_epochs=1000",
           "val.every_epochs=0", "redraw_transform=false", "jitter.enabled=false",
           "progress=false", "train_file=test.h5"]


@pytest.fixture(scope="module")
def data(synth_kitti_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("learning") / "prepared"
    kitti.prepare(synth_kitti_root, out, preset="kitti-cpu", workers=0)
    return out


def _train_and_score(data, tmp, epochs: int):
    methods = M.load_methods()
    conf = M.network_train_conf(methods["corri2p"], "cpu", str(data),
                                [*OVERFIT, f"epochs={epochs}", f"out={tmp / f'run{epochs}'}"])
    run = train(conf, methods["corri2p"].family)
    with open(run / "log.jsonl") as f:
        log = [json.loads(line) for line in f]
    pred = M.predict(methods["corri2p_gtsel"], run, data / "test.h5", tmp / f"pred{epochs}.h5")
    return log, score_file(pred, data / "test.h5")


def test_corri2p_memorises_pairs(data, tmp_path):
    test_pairs = 6
    _, untrained = _train_and_score(data, tmp_path, 1)
    log, trained = _train_and_score(data, tmp_path, 200)
    assert int(trained.per_pair.predicted.sum()) == test_pairs
    assert log[-1]["desc"] < log[0]["desc"] - 0.4
    assert log[-1]["det"] < 0.6 * log[0]["det"]
    r_chance = untrained.summary["matching"]["r_pair_at_tau1"]
    r_trained = trained.summary["matching"]["r_pair_at_tau1"]
    assert r_trained > 0.04 and r_trained > 5 * r_chance, (r_trained, r_chance)
