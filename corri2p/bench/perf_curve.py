"""``python benchmark/perf.py curve``: how CorrI2P's registration grows with training steps at
the ``cpu`` profile, on the embedded synthetic KITTI (or ``--data``); writes
``leaderboards/perf/curve.{csv,md,png}``.

The network trains with the cpu profile (batch 8, at most 25 batches an epoch, one thread) at a
constant learning rate, in chunks of ``--chunk`` epochs; after each chunk the method
``corri2p`` predicts the first ``--pairs`` test pairs and the second pass scores them. Columns: the
mean training losses of the chunk's last epoch, feature-matching recall ``R_pair`` at
``tau1`` = 1, 3 and 5 cells (with the level of matches drawn uniformly over the grid),
overlap F2, and the share of pairs within 5 m / 10 deg and 2 m / 5 deg. ``make bench`` trains
each network for 250 steps (the first row).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ..data.pairs import PairFile
from ..errors import Corri2pError
from ..eval.score import score_file
from ..methods import load_methods, network_train_conf, predict
from ..plotting import finish_figure
from ..settings import leaderboards_dir, outputs_dir
from ..train import read_log, train
from .harness import build_bench_conf, prepare_dataset

# training keys the curve sets itself, and the files that mark a training run folder
CURVE_KEYS = ("out", "epochs", "stop_after_epochs", "lr_step_epochs", "resume")
RUN_FILES = ("conf.yaml", "log.jsonl", "checkpoint.pt", "model.pt")


def uniform_r_pair(tau: float, grid_hw: tuple[int, int]) -> float:
    """R_pair of matches drawn uniformly over the grid, a reference level: the share of cells
    within ``tau`` cells of a cell, ``~ pi tau^2 / (h w)`` (border effects ignored)."""
    return float(np.pi * tau * tau / (grid_hw[0] * grid_hw[1]))


def score_chunk(pred: Path, test: Path, log: list[dict], steps: int,
                grid_hw: tuple[int, int]) -> dict:
    """One row of the curve: the last logged epoch's losses and the scores of ``pred``, over
    the test pairs it holds (R_pair rescaled from pass two's mean over every test pair, where a
    pair without a prediction counts 0)."""
    s = score_file(pred, test)
    pp = s.per_pair[s.per_pair["predicted"]]
    share = len(s.per_pair) / max(len(pp), 1)
    taus = s.curves["match_tau1"]

    def r_pair(tau: float) -> float:
        return float(s.curves["match_r_pair"][int(np.argmin(np.abs(taus - tau)))]) * share

    return {
        "steps": steps, "desc_loss": round(log[-1]["desc"], 3),
        "det_loss": round(log[-1]["det"], 3),
        **{f"r_pair_{t}cell": round(r_pair(t), 4) for t in (1, 3, 5)},
        **{f"uniform_{t}cell": round(uniform_r_pair(t, grid_hw), 4) for t in (1, 3, 5)},
        "pc_f2": round(s.summary["overlap_pc"]["f2"], 3),
        "img_f2": round(s.summary["overlap_img"]["f2"], 3),
        "success_5m_10deg": round(float(pp.success_5m_10deg.mean()), 3),
        "accuracy_2m_5deg": round(float(pp.success_2m_5deg.mean()), 3),
        "pairs": len(pp),
    }


def check_args(chunk: int, epochs: int, pairs: int, overrides: list[str]) -> None:
    """The curve's arguments, checked before any data is prepared or trained."""
    if chunk <= 0 or epochs <= 0 or epochs % chunk:
        raise Corri2pError(f"--epochs ({epochs}) must be a positive multiple of --chunk "
                           f"({chunk})")
    if pairs <= 0:
        raise Corri2pError(f"--pairs must be positive, got {pairs}")
    owned = [o for o in overrides if o.split("=", 1)[0] in CURVE_KEYS]
    if owned:
        raise Corri2pError(f"{', '.join(owned)}: set by the curve itself (use --epochs / "
                           "--chunk / --run)")


def run_curve(data: Path, run_dir: Path, chunk: int, epochs: int, pairs: int,
              overrides: list[str], overwrite: bool = False) -> pd.DataFrame:
    """Train CorrI2P (cpu profile, constant lr) in ``run_dir`` for ``epochs`` epochs, scoring
    the first ``pairs`` test pairs of ``data`` after every ``chunk`` epochs."""
    check_args(chunk, epochs, pairs, overrides)
    if run_dir.exists() and any(run_dir.iterdir()):
        if not overwrite:
            raise Corri2pError(f"{run_dir} already holds a run; pass --overwrite to start over "
                               "(the curve needs a fresh run) or --run elsewhere")
        if not any((run_dir / n).exists() for n in RUN_FILES):
            raise Corri2pError(f"{run_dir}: not a training run (none of {', '.join(RUN_FILES)}"
                               "); --overwrite only clears a training run folder")
        shutil.rmtree(run_dir)
    test = data / "test.h5"
    base = [f"out={run_dir}", "progress=false", "val.every_epochs=0", f"epochs={epochs}",
            f"lr_step_epochs={epochs}", "resume=true", *overrides]
    rows, train_s = [], 0.0
    method = load_methods()["corri2p"]
    for done in range(chunk, epochs + 1, chunk):
        conf = network_train_conf(method, "cpu", str(data),
                                  [*base, f"stop_after_epochs={chunk}"])
        with PairFile(data / conf.train_file) as f:
            n_train = len(f)
        per_epoch = n_train // int(conf.batch_size)
        if conf.max_steps_per_epoch:
            per_epoch = min(per_epoch, int(conf.max_steps_per_epoch))
        t0 = time.perf_counter()
        run = train(conf, method.family)
        train_s += time.perf_counter() - t0
        log = read_log(run)
        pred = run / f"pred-{done:04d}.h5"
        pred.unlink(missing_ok=True)
        predict(method, run, test, pred, max_pairs=pairs)
        hw = conf.model.image_hw
        row = score_chunk(pred, test, log, int(log[-1]["epoch"]) * per_epoch,
                          (int(hw[0]) // 4, int(hw[1]) // 4))
        rows.append({**row, "train_s": round(train_s)})
        print(rows[-1], flush=True)
    return pd.DataFrame(rows)


def write(df: pd.DataFrame, out: Path, note: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "curve.csv", index=False)
    (out / "curve.md").write_text(
        "# CorrI2P learning curve (cpu profile, synthetic KITTI)\n\n" + note + "\n\n"
        + df.to_markdown(index=False) + "\n")
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(14, 3.6))
    a.plot(df.steps, df.desc_loss, "o-", label="descriptor loss")
    a.plot(df.steps, df.det_loss, "s-", label="detector loss")
    a.set_xlabel("training steps (batch 8)")
    a.set_ylabel("loss")
    for t, m in ((1, "o"), (3, "s"), (5, "^")):
        line, = b.plot(df.steps, df[f"r_pair_{t}cell"], m + "-", label=f"R_pair, tau1 = {t}")
        b.plot(df.steps, df[f"uniform_{t}cell"], ":", color=line.get_color())
    b.set_xlabel("training steps (batch 8)")
    b.set_ylabel("R_pair (dotted: uniform matches)")
    c.plot(df.steps, df.success_5m_10deg, "o-", label="RTE < 5 m, RRE < 10 deg")
    c.plot(df.steps, df.accuracy_2m_5deg, "s-", label="RTE < 2 m, RRE < 5 deg")
    c.set_xlabel("training steps (batch 8)")
    c.set_ylabel("share of test pairs registered")
    finish_figure(fig, (a, b, c), "CorrI2P at the cpu profile: loss, matching recall and "
                  "registration vs training steps", out / "curve.png", legend=True)


def main(argv: list[str] | None = None) -> Path:
    p = argparse.ArgumentParser(prog="perf.py curve", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None,
                   help="prepared folder (default: the embedded synthetic KITTI, cpu preset)")
    p.add_argument("--chunk", type=int, default=10, help="epochs between evaluations")
    p.add_argument("--epochs", type=int, default=80, help="epochs in all (25 steps each)")
    p.add_argument("--pairs", type=int, default=60, help="test pairs evaluated")
    p.add_argument("--run", type=Path, default=None, help="training folder (default: outputs/)")
    p.add_argument("--out", type=Path, default=leaderboards_dir() / "perf")
    p.add_argument("--overwrite", action="store_true", help="clear an existing --run folder")
    p.add_argument("overrides", nargs="*", help="training key=value overrides")
    args = p.parse_args(argv)
    check_args(args.chunk, args.epochs, args.pairs, args.overrides)
    data = args.data or prepare_dataset(build_bench_conf())
    run = args.run or outputs_dir() / "perf-curve"
    df = run_curve(data, run, args.chunk, args.epochs, args.pairs, args.overrides,
                   args.overwrite)
    write(df, args.out, curve_note(len(df), args.pairs, data.name, argv))
    return args.out / "curve.csv"


def curve_note(rows: int, pairs: int, data_name: str, argv: list[str] | None) -> str:
    cmd = " ".join(["python benchmark/perf.py curve", *(argv if argv is not None
                                                          else sys.argv[2:])])
    return (f"`{cmd}`: {rows} evaluations on the first {pairs} test pairs of `{data_name}` "
            "(scores over those pairs); one training thread, lr 1e-3 constant. `make bench` "
            "trains every network for 250 steps. `uniform_*`: R_pair of matches drawn "
            "uniformly over the image grid, for reference. `train_s` is wall time on a shared "
            "2-core machine. Success / accuracy: share of the pairs within 5 m and 10 deg / "
            "2 m and 5 deg.")
