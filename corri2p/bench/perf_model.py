"""``python benchmark/perf.py model``: CorrI2P network size, FLOPs, CPU inference time and
training samples/s at the ``paper`` and ``cpu`` profiles, on random inputs of each profile's
sizes; writes ``leaderboards/perf/model.{csv,md}`` (paper Table IV: 141.07 MB, 30.84 GFLOPs).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import pandas as pd
import torch
from torch.utils.flop_counter import FlopCounterMode

from ..methods import load_family
from ..settings import leaderboards_dir
from ..train import build_train_conf

PAPER = {"size_mb": 141.07, "gflops": 30.84, "inference_ms": 13.75}


def random_batch(conf, batch_size: int, seed: int = 0) -> dict:
    """A batch of the profile's sizes: points in front of and around a camera."""
    g = torch.Generator().manual_seed(seed)
    H, W = conf.model.image_hw
    N = conf.num_points or 40960
    pts = torch.randn(batch_size, N, 3, generator=g) * 10
    f = W / 2 / 0.71
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]).expand(
        batch_size, 3, 3)
    return {"image": torch.rand(batch_size, 3, H, W, generator=g), "points": pts,
            "intensity": torch.rand(batch_size, N, generator=g),
            "normals": torch.nn.functional.normalize(torch.randn(batch_size, N, 3,
                                                                 generator=g), dim=-1),
            "K": K.contiguous(), "T_cam_pc": torch.eye(4).expand(batch_size, 4, 4).contiguous()}


def measure(profile: str, repeats: int, train_batch: int, train_steps: int) -> dict:
    family = load_family("corri2p")
    conf = build_train_conf(family, profile)
    model = family.build(conf.model)
    n_params = sum(p.numel() for p in model.parameters())
    gen = torch.Generator().manual_seed(0)
    model.eval()
    b1 = random_batch(conf, 1)
    with torch.no_grad():
        with FlopCounterMode(display=False) as fc:
            model(b1, generator=gen)
        flops = fc.get_total_flops()
        times = []
        for _ in range(repeats + 1):
            t0 = time.perf_counter()
            model(b1, generator=gen)
            times.append(time.perf_counter() - t0)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=conf.lr)
    batch = random_batch(conf, train_batch, seed=1)
    step_times = []
    for _ in range(train_steps + 1):
        t0 = time.perf_counter()
        out = model(batch, generator=gen)
        loss, _ = family.loss(out, batch, conf.loss, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step_times.append(time.perf_counter() - t0)
    H, W = conf.model.image_hw
    return {
        "profile": profile,
        "image": f"{H}x{W}",
        "points": conf.num_points or 40960,
        "params": n_params,
        "size_mb": n_params * 4 / 1e6,
        "size_mib": n_params * 4 / 2**20,
        "gflops": flops / 1e9,
        "cpu_inference_ms": 1e3 * statistics.median(times[1:]),
        "train_batch": train_batch,
        "train_samples_per_s": train_batch / statistics.median(step_times[1:]),
        "threads": torch.get_num_threads(),
    }


def main(argv: list[str] | None = None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profiles", nargs="+", default=["paper", "cpu"])
    p.add_argument("--repeats", type=int, default=3, help="timed inference runs (+1 warm-up)")
    p.add_argument("--train-batch", type=int, nargs="+", default=None,
                   help="training batch per profile (default: paper 2, cpu 8)")
    p.add_argument("--train-steps", type=int, default=2, help="timed steps (+1 warm-up)")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="default leaderboards/perf")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    batches = args.train_batch or [2 if pr == "paper" else 8 for pr in args.profiles]
    rows = [measure(pr, args.repeats, b, args.train_steps)
            for pr, b in zip(args.profiles, batches, strict=True)]
    df = pd.DataFrame(rows)
    out = args.out or leaderboards_dir() / "perf"
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "model.csv", index=False)
    note = (f"Paper (Table IV, GPU): {PAPER['size_mb']} MB, {PAPER['gflops']} GFLOPs, "
            f"{PAPER['inference_ms']} ms inference. FLOPs by torch.utils.flop_counter at "
            "batch 1 (matmul/conv only; a multiply-add counts 2). CPU times: "
            f"{torch.get_num_threads()} threads.")
    (out / "model.md").write_text("# CorrI2P network cost\n\n" + df.to_markdown(
        index=False, floatfmt=".4g") + "\n\n" + note + "\n")
    print(df.to_string(index=False))
    return out / "model.md"


if __name__ == "__main__":
    main()
