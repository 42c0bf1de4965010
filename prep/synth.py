#!/usr/bin/env python
"""Generate synthetic raw data in the real KITTI-odometry or nuScenes layout.

    python prep/synth.py --format kitti --out data/raw/synth-kitti [--sequences 00 01 09 10]
        [--frames N] [--seed S] [--size tiny|bench] [--az-step DEG] [--workers N]
    python prep/synth.py --format nuscenes --out data/raw/synth-nuscenes [--version v1.0-mini]
        [--scenes N] [--sweeps N] [--cam-hz HZ] [--cam-scale S] [--seed S] [--size tiny|bench]

Defaults come from the named size (docs/SYNTH.md); explicit options override them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# run as a script, this folder is sys.path[0] and its nuscenes.py would shadow nuscenes-devkit's
# `nuscenes` package (the synthetic nuScenes reads its split lists): drop the folder (corri2p
# itself comes from the install, `pip install -e .`)
if sys.path and Path(sys.path[0] or ".").resolve() == Path(__file__).resolve().parent:
    del sys.path[0]

from corri2p.errors import cli_errors  # noqa: E402


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--format", required=True, choices=["kitti", "nuscenes"])
    p.add_argument("--out", required=True, type=Path, help="dataset root to write")
    p.add_argument("--size", default="bench", choices=["tiny", "bench"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="processes (one sequence / scene each)")
    p.add_argument("--overwrite", action="store_true", help="replace existing output")
    k = p.add_argument_group("kitti")
    k.add_argument("--sequences", nargs="+", help="two-digit sequence names")
    k.add_argument("--frames", type=int, help="frames per sequence")
    k.add_argument("--az-step", type=float, help="LiDAR azimuth step in degrees")
    n = p.add_argument_group("nuscenes")
    n.add_argument("--version", default="v1.0-mini")
    n.add_argument("--scenes", type=int, help="number of scenes")
    n.add_argument("--sweeps", type=int, help="LiDAR sweeps per scene (20 Hz)")
    n.add_argument("--cam-hz", type=float, help="CAM_FRONT rate in Hz")
    n.add_argument("--cam-scale", type=float, help="camera render scale (1.0: full resolution)")
    return p


@cli_errors
def main(argv: list[str] | None = None) -> Path:
    a = parser().parse_args(argv)
    from corri2p.synth import generate_kitti, generate_nuscenes

    if a.format == "kitti":
        out = generate_kitti(a.out, sequences=a.sequences, frames=a.frames, seed=a.seed,
                             size=a.size, az_step_deg=a.az_step, workers=a.workers,
                             overwrite=a.overwrite)
    else:
        kw = {} if a.az_step is None else {"az_step_deg": a.az_step}
        out = generate_nuscenes(a.out, version=a.version, scenes=a.scenes, seed=a.seed,
                                size=a.size, sweeps=a.sweeps, cam_hz=a.cam_hz,
                                cam_scale=a.cam_scale, workers=a.workers,
                                overwrite=a.overwrite, **kw)
    print(out)
    return out


if __name__ == "__main__":
    from corri2p.isa import exec_with_isa

    exec_with_isa()  # CORRI2P_ISA=avx2: again, on fixed code paths (docs/REPRODUCIBILITY.md)
    main()
