"""``python benchmark/perf.py protocol``: what the official code's cell-corner pixels cost a
PnP pose, on generated problems with perfect grid labels; writes
``leaderboards/perf/protocol.{csv,md}`` (the numbers of docs/METHODS.md "Two protocols").

Problems (:func:`corri2p.solvers.synthetic.make_grid_problem`): 3000 points seen at uniform
pixels of the 160x512 KITTI image at depths U(3, 60) m under a random ground-plane pose, each
labelled with the ``stride``-pixel cell it falls in, a fraction of labels replaced by random
cells. Each problem
is solved by the paper's EPnP + RANSAC with the cell index as pixel and
``grid_intrinsics(K, stride, convention)``: ``centre`` (corrected: the index is the cell's
centre) or ``corner`` (official: ``K / stride``, the index is the cell's top-left corner, half a
cell off). Settings: Grid Cls. + EPnP (32-pixel cells, 0.6-cell threshold) and CorrI2P's pose
(4-pixel cells, 1-cell threshold), both 500 iterations.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["SETTINGS", "convention_bias", "main"]

# name -> (cell stride in pixels, RANSAC threshold in cells)
SETTINGS = {"grid_cls_epnp": (32, 0.6), "corri2p": (4, 1.0)}


def convention_bias(pairs: int = 50, wrong_ratios: tuple[float, ...] = (0.0, 0.3),
                    settings: dict[str, tuple[int, float]] | None = None, seed: int = 0,
                    n_points: int = 3000) -> pd.DataFrame:
    """One row per (setting, wrong-label ratio, convention): RRE / RTE mean and median over
    ``pairs`` problems, the rates at (2 m, 5 deg) and (5 m, 10 deg). The same problems (seed)
    for both conventions. A failed solve counts with the errors of the identity."""
    from corri2p.geometry import CELL_CONVENTIONS, grid_intrinsics
    from corri2p.metrics import pose_errors, success_mask
    from corri2p.solvers import CorrespondenceProblem, get_solver
    from corri2p.solvers.synthetic import K_IMAGE, make_grid_problem

    rows = []
    for name, (stride, threshold) in (settings or SETTINGS).items():
        for wrong in wrong_ratios:
            rng = np.random.default_rng(seed)
            cases = [make_grid_problem(rng, stride, wrong, n_points) for _ in range(pairs)]
            for conv in CELL_CONVENTIONS:
                K_cell = grid_intrinsics(K_IMAGE, stride, conv)
                T_est, ok = [], []
                for i, (cells, xyz, _) in enumerate(cases):
                    solver = get_solver("epnp_ransac_paper", iterations=500,
                                        threshold=threshold, seed=seed + i)
                    res = solver(CorrespondenceProblem(cells, xyz, K_cell))
                    T_est.append(res.T_cam_pc)
                    ok.append(res.success)
                err = pose_errors(np.stack(T_est), np.stack([c[2] for c in cases]),
                                  valid=np.array(ok))
                rows.append({"setting": name, "cell px": stride, "threshold (cells)": threshold,
                             "wrong labels": wrong, "convention": conv,
                             "protocol": "corrected" if conv == "centre" else "official",
                             "pairs": pairs, "RRE mean (deg)": float(np.mean(err.rre)),
                             "RRE median (deg)": float(np.median(err.rre)),
                             "RTE mean (m)": float(np.mean(err.rte)),
                             "RTE median (m)": float(np.median(err.rte)),
                             "acc. (2 m, 5°)": float(success_mask(err, 2.0, 5.0).mean()),
                             "succ. (5 m, 10°)": float(success_mask(err, 5.0, 10.0).mean()),
                             "failed solves": int(len(ok) - sum(ok))})
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> Path:
    from corri2p.settings import leaderboards_dir

    p = argparse.ArgumentParser(prog="perf.py protocol", description=__doc__)
    p.add_argument("--pairs", type=int, default=50, help="problems per setting")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    out = args.out or (leaderboards_dir() / "perf")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    df = convention_bias(args.pairs, seed=args.seed)
    df.to_csv(out / "protocol.csv", index=False, float_format="%.6g")
    md = df.drop(columns=["pairs"]).to_markdown(index=False, floatfmt=".3f")
    (out / "protocol.md").write_text(
        "# Pixel convention: cell centres (corrected) against cell corners (official)\n\n"
        f"{args.pairs} generated problems per row (seed {args.seed}), perfect grid labels "
        "(or a fraction replaced by random cells), the paper's EPnP + RANSAC (500 iterations); "
        f"{time.perf_counter() - t0:.0f} s. `python benchmark/perf.py protocol` "
        "(corri2p/bench/perf_protocol.py).\n\n" + md + "\n")
    print(md)
    return out / "protocol.md"
