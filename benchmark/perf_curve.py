"""``python benchmark/perf.py curve``: how CorrI2P's registration grows with training steps at
the ``cpu`` profile, on the embedded synthetic KITTI (or ``--data``); writes
``leaderboards/perf/curve.{csv,md,png}``.

The network trains with the cpu profile (batch 8, at most 25 batches an epoch, one thread) at a
constant learning rate, in chunks of ``--chunk`` epochs; after each chunk the method
``corri2p`` predicts the first ``--pairs`` test pairs and pass two scores them. Columns: the
mean training losses of the chunk's last epoch, feature-matching recall ``R_pair`` at
``tau1`` = 1, 3 and 5 cells (with the level of matches drawn uniformly over the grid),
overlap F2, and the share of pairs within 5 m / 10 deg and 2 m / 5 deg. ``make bench`` trains
each network for 250 steps (the first row).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from corri2p.bench.harness import BenchConf, prepare_dataset  # noqa: E402
from corri2p.eval.figures import finish_figure  # noqa: E402
from corri2p.eval.score import score_file  # noqa: E402
from corri2p.methods import get_method, network_train_conf, predict  # noqa: E402
from corri2p.settings import leaderboards_dir, outputs_dir  # noqa: E402
from corri2p.train import train  # noqa: E402


def _r_pair(curves: dict, tau: float) -> float:
    i = int(np.argmin(np.abs(curves["match_tau1"] - tau)))
    return float(curves["match_r_pair"][i])


def uniform_r_pair(tau: float, grid_hw: tuple[int, int]) -> float:
    """R_pair of matches drawn uniformly over the grid, a reference level: the share of cells
    within ``tau`` cells of a cell, ``~ pi tau^2 / (h w)`` (border effects ignored)."""
    return float(np.pi * tau * tau / (grid_hw[0] * grid_hw[1]))


def run_curve(data: Path, out_dir: Path, chunk: int, epochs: int, pairs: int,
              overrides: list[str]) -> pd.DataFrame:
    test = data / "test.h5"
    base = [f"out={out_dir}", "progress=false", "val.every_epochs=0", f"epochs={epochs}",
            f"lr_step_epochs={epochs}", "resume=true", *overrides]
    rows, train_s = [], 0.0
    for done in range(chunk, epochs + 1, chunk):
        conf = network_train_conf("corri2p", "cpu", str(data),
                                  [*base, f"stop_after_epochs={chunk}"])
        t0 = time.perf_counter()
        run = train(conf)
        train_s += time.perf_counter() - t0
        log = [json.loads(line) for line in open(run / "log.jsonl")]
        pred = run / f"pred-{done:04d}.h5"
        pred.unlink(missing_ok=True)
        predict(get_method("corri2p"), run, test, pred, max_pairs=pairs)
        s = score_file(pred, test)
        pp = s.per_pair[s.per_pair["predicted"]]
        steps_per_epoch = int(conf.max_steps_per_epoch)
        hw = conf.model.image_hw
        grid = (int(hw[0]) // 4, int(hw[1]) // 4)
        rows.append({
            "steps": done * steps_per_epoch, "train_s": round(train_s),
            "desc_loss": round(log[-1]["desc"], 3), "det_loss": round(log[-1]["det"], 3),
            **{f"r_pair_{t}cell": round(_r_pair(s.curves, t), 4) for t in (1, 3, 5)},
            **{f"uniform_{t}cell": round(uniform_r_pair(t, grid), 4) for t in (1, 3, 5)},
            "pc_f2": round(s.summary["overlap_pc"]["f2"], 3),
            "img_f2": round(s.summary["overlap_img"]["f2"], 3),
            "success_5m_10deg": round(float(((pp.rte_m < 5) & (pp.rre_deg < 10)).mean()), 3),
            "accuracy_2m_5deg": round(float(((pp.rte_m < 2) & (pp.rre_deg < 5)).mean()), 3),
            "pairs": len(pp),
        })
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
    p.add_argument("--epochs", type=int, default=60, help="epochs in all (25 steps each)")
    p.add_argument("--pairs", type=int, default=60, help="test pairs evaluated")
    p.add_argument("--run", type=Path, default=None, help="training folder (default: outputs/)")
    p.add_argument("--out", type=Path, default=leaderboards_dir() / "perf")
    p.add_argument("overrides", nargs="*", help="training key=value overrides")
    args = p.parse_args(argv)
    data = args.data or prepare_dataset(BenchConf())
    run = args.run or outputs_dir() / "perf-curve"
    df = run_curve(data, run, args.chunk, args.epochs, args.pairs, args.overrides)
    note = (f"`{len(df)}` evaluations on the first {args.pairs} test pairs of `{data.name}`; "
            "one training thread, lr 1e-3 constant. `make bench` trains every network for "
            "250 steps (the first row). `uniform_*`: R_pair of matches drawn uniformly over "
            "the image grid, for reference. `train_s` is wall time on a shared 2-core "
            "machine. Success / accuracy: share of the pairs within 5 m and 10 deg / "
            "2 m and 5 deg.")
    write(df, args.out, note)
    return args.out / "curve.csv"
