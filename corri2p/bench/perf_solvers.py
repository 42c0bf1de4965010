"""``python benchmark/perf.py solvers``: every pose solver on synthetic problems with known ground
truth, through the same timed wrapper, on one core; writes ``leaderboards/perf/solvers.{csv,md}``.

Correspondence problems: n correspondences on the 1/4 grid of KITTI (128x40), pixel noise
0.3 px, a fraction of outliers (random pixels). Classification problems: a 360-degree street
scan with 3% flipped in/out labels on the 160x512 image. Success: RTE < 2 m and RRE < 5 deg
(all-pairs scheme) and RTE < 5 m and RRE < 10 deg (paper scheme). ``speedup`` is the median time
of ``epnp_ransac_paper`` (correspondences) or of the reference inverse projection
(classification at the reference's size, same problems) or of the fast solver's earlier numpy
backend (at full size, same problems) over the solver's median time.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

CORR_SETTINGS = [(500, 0.5), (2000, 0.8), (2000, 0.95), (5000, 0.5), (5000, 0.8), (5000, 0.9),
                 (20000, 0.9)]
CORR_SOLVERS = ["epnp_ransac_paper", "pnp_default", "opencv_usac_msac", "opencv_usac_fast",
                "opencv_usac_magsac", "opencv_usac_accurate", "poselib_lo_ransac"]
CLS_SETTINGS = [20480, 40960]
CLS_SOLVERS = ["inverse_projection_2d", "inverse_projection_3d"]


_LIMITS = []  # keeps the threadpoolctl limit alive for the run


def _one_core() -> str:
    """Pin the process to one cpu: OpenCV, torch and the BLAS pool (threadpoolctl, if
    installed) to one thread, then the affinity of this thread (the others would keep theirs,
    so the pools are shrunk first)."""
    import cv2

    cv2.setNumThreads(1)
    try:
        from threadpoolctl import threadpool_limits

        _LIMITS.append(threadpool_limits(1))
    except ImportError:  # pragma: no cover
        pass
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    if hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"cpu {cpu}"
    return "unpinned"


def _rows(solver_name: str, kind: str, setting: dict, cases, results, base_ms=None) -> dict:
    from corri2p.metrics import pose_errors, success_mask

    T = np.stack([r.T_cam_pc for r in results])
    gt = np.stack([c.T_cam_pc for c in cases])
    err = pose_errors(T, gt, valid=np.array([r.success for r in results]))
    t_ms = np.array([r.time_s for r in results]) * 1e3
    row = {"kind": kind, "solver": solver_name, **setting, "pairs": len(cases),
           "time_ms_median": float(np.median(t_ms)), "time_ms_mean": float(np.mean(t_ms)),
           "success_2m_5deg": float(success_mask(err, 2.0, 5.0).mean()),
           "success_5m_10deg": float(success_mask(err, 5.0, 10.0).mean()),
           "rte_median_m": float(np.median(err.rte)), "rre_median_deg": float(np.median(err.rre))}
    if kind == "classification":
        row["cost_mean"] = float(np.mean([r.cost for r in results]))
    row["speedup"] = (base_ms / row["time_ms_median"]) if base_ms else float("nan")
    return row


def run_correspondences(pairs: int, settings=CORR_SETTINGS, solvers=CORR_SOLVERS,
                        seed: int = 0, repeats: int = 3) -> list[dict]:
    """Time every correspondence solver on ``pairs`` problems of every (n, outlier) setting;
    each problem is solved ``repeats`` times (seeded solvers: the same answer) and its time
    is the median of those, which damps the noise of sub-millisecond timings on a shared
    machine for every solver alike."""
    from corri2p.solvers import get_solver
    from corri2p.solvers.synthetic import make_correspondence_problem

    rows = []
    for n, out in settings:
        cases = [make_correspondence_problem(np.random.default_rng([seed, n, int(out * 100), k]),
                                             n, out) for k in range(pairs)]
        base = None
        for name in solvers:
            try:
                solver = get_solver(name)
                solver(cases[0].problem)  # warm-up, untimed
                results = []
                for c in cases:
                    runs = [solver(c.problem) for _ in range(max(1, repeats))]
                    runs[0].time_s = float(np.median([r.time_s for r in runs]))
                    results.append(runs[0])
            except ImportError as e:  # optional dependency missing
                print(f"skip {name}: {e}")
                continue
            row = _rows(name, "correspondence", {"n": n, "outliers": out}, cases, results,
                        None if name == "epnp_ransac_paper" else base)
            if name == "epnp_ransac_paper":
                base = row["time_ms_median"]
                row["speedup"] = 1.0
            rows.append(row)
            print(f"n={n:6d} outliers={out:.2f} {name:22s} {row['time_ms_median']:9.2f} ms "
                  f"success {row['success_2m_5deg']:.2f} speedup {row['speedup']:.1f}",
                  flush=True)
    return rows


def run_classifications(pairs: int, settings=CLS_SETTINGS, solvers=CLS_SOLVERS,
                        ref_points: int = 4096, ref_pairs: int = 2, seed: int = 0) -> list[dict]:
    """Fast inverse projection at full size, with both backends on the same problems (the
    fused numba pass, the default, against the earlier numpy one: ``speedup`` is numpy's
    median time over numba's, ``cost_vs_numpy`` the mean relative cost difference); fast vs
    reference side by side at ``ref_points``."""
    from corri2p.solvers import get_solver
    from corri2p.solvers.synthetic import make_classification_problem

    rows = []
    plan = [(n, pairs, [v for s in solvers for v in (f"{s}:numpy", s)]) for n in settings]
    if ref_pairs > 0:
        plan.append((ref_points, ref_pairs,
                     [f"{s}_reference" for s in solvers] + list(solvers)))
    for n, k, names in plan:
        cases = [make_classification_problem(np.random.default_rng([seed, n, j]), n)
                 for j in range(k)]
        base, costs = {}, {}
        for label in names:
            name, _, backend = label.partition(":")
            solver = get_solver(name, **({"backend": backend} if backend else {}))
            if not name.endswith("_reference"):
                solver(cases[0].problem)  # warm-up (and the numba pass's compile), untimed
            results = [solver(c.problem) for c in cases]
            mode = name.split("_")[2]
            ref = name.endswith("_reference") or backend == "numpy"
            row = _rows(label.replace(":numpy", " (numpy backend)"), "classification",
                        {"n": n, "outliers": 0.03}, cases, results, base.get(mode))
            c = np.array([r.cost for r in results])
            if ref:
                base[mode], costs[mode] = row["time_ms_median"], c
                row["speedup"] = 1.0
            else:
                row["cost_vs_numpy" if n in settings else "cost_vs_reference"] = float(
                    np.mean(c / costs[mode] - 1.0))
            rows.append(row)
            print(f"n={n:6d} {row['solver']:40s} {row['time_ms_median']:9.1f} ms cost "
                  f"{row['cost_mean']:.2f} success {row['success_2m_5deg']:.2f}", flush=True)
    return rows


def write_tables(rows: list[dict], out: Path, note: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    df.to_csv(out / "solvers.csv", index=False)
    md = ["# Pose solvers: time and success on synthetic problems", "", note, ""]
    for kind, part in df.groupby("kind", sort=False):
        part = part.dropna(axis=1, how="all").drop(columns=["kind"])
        md += [f"## {kind}", "", part.to_markdown(index=False, floatfmt=".3g"), ""]
    (out / "solvers.md").write_text("\n".join(md))
    return out / "solvers.csv"


def main(argv: list[str] | None = None) -> Path:
    from corri2p.settings import leaderboards_dir

    p = argparse.ArgumentParser(prog="perf.py solvers", description=__doc__)
    p.add_argument("--pairs", type=int, default=5, help="problems per correspondence setting")
    p.add_argument("--repeats", type=int, default=3,
                   help="solves per correspondence problem (its time: the median)")
    p.add_argument("--cls-pairs", type=int, default=4, help="problems per classification size")
    p.add_argument("--ref-points", type=int, default=4096,
                   help="points of the problems where the reference inverse projection runs")
    p.add_argument("--ref-pairs", type=int, default=2, help="0 skips the reference solvers")
    p.add_argument("--all-cores", action="store_true", help="do not pin to one core")
    p.add_argument("--quick", action="store_true", help="tiny run (smoke test)")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    out = args.out or (leaderboards_dir() / "perf")
    pinned = "all cores" if args.all_cores else _one_core()
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    t0 = time.perf_counter()
    if args.quick:
        rows = run_correspondences(1, [(500, 0.5)], ["epnp_ransac_paper", "pnp_default"])
        rows += run_classifications(1, [2048], ["inverse_projection_2d"], ref_points=1024,
                                    ref_pairs=1)
    else:
        rows = run_correspondences(args.pairs, repeats=args.repeats)
        rows += run_classifications(args.cls_pairs, ref_points=args.ref_points,
                                    ref_pairs=args.ref_pairs)
    from corri2p.solvers import solver_class

    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    note = (f"One run, {pinned}, {platform.processor() or platform.machine()}, "
            f"{time.perf_counter() - t0:.0f} s in all, 1-minute load average {load0:.2f} at "
            f"the start and {load1:.2f} at the end ({os.cpu_count()} cpus). Times are wall "
            f"clock (correspondences: median over the pairs of the median of {args.repeats} "
            "solves of each). Success columns: fraction of pairs with "
            "RTE < 2 m and RRE < 5 deg, and RTE < 5 m and RRE < 10 deg (failures count). "
            f"`pnp_default` = `{solver_class('pnp_default').name}`.")
    path = write_tables(rows, out, note)
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return path


if __name__ == "__main__":
    main()
