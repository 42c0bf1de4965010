"""A trained network's recorded behaviour: what makes a zoo entry (or a cached run) valid.

A network stays valid while the code reproduces what it computes, not while its source bytes
stay the same, so a refactor, a fixed typo or a moved function keeps every trained network.
Two probes, each on data generated here from a fixed seed (:func:`write_probe_data`: random
images and clouds made with arithmetic only, so every CPU makes the same bytes):

- **forward**: the network's outputs with its trained weights on a fixed batch of
  :data:`PROBE_PAIRS` test-mode pairs (the suite's own data feeding:
  :class:`corri2p.data.pairs.PairDataset`), each output summarised
  (:func:`summarise`) by its size, mean, mean absolute value, root mean square and
  :data:`PROJECTIONS` seeded random projections (a change of one element of an output of
  ``n`` elements by more than about ``1e-4 sqrt(n)`` of its rms moves them);
- **training**: the per-epoch losses (and their ``desc`` / ``det`` parts) of
  :data:`TRAIN_EPOCHS` epochs of 2 optimiser steps of the suite's trainer from the network's
  seed on :data:`TRAIN_PAIRS` training pairs in batches of 2 (shuffling, random crop, redrawn
  transform, colour jitter, the family's loss, Adam), and the learning-rate factor of every
  epoch of the network's schedule: a changed initialisation, loss, augmentation, shuffling,
  optimiser step, schedule or data feeding moves them (resuming is not probed).

:func:`compare` says which probe moved and by how much; a value agrees when
``|now - then| <= rtol (|then| + s)`` (``s``: the output's root mean square for the forward
probe, 1e-3 of the largest value for the training one; a non-finite value agrees only with
the same), with :data:`FORWARD_RTOL` and :data:`TRAIN_RTOL`, well above the float rounding
of one set of code paths and far below any change of what a network computes (not above the
training probe's spread across code paths, hence :data:`PROBE_ISA_ENV`). A
change that is meant to move the outputs bumps the family's ``version`` (or
:data:`corri2p.bench.netzoo.CORE_VERSION`), which is part of the network's key.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import math
import os
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from ..errors import Corri2pError
from ..isa import TORCH_AVX2_ENV
from ..logs import get_logger

if TYPE_CHECKING:
    from ..methods.family import Family

__all__ = ["PROBE_FORMAT", "PROBE_PAIRS", "TRAIN_STEPS", "FORWARD_RTOL", "TRAIN_RTOL",
           "PROBE_ISA_ENV", "write_probe_data", "summarise", "forward_probe", "training_probe",
           "probe_network", "compare"]

log = get_logger(__name__)

PROBE_FORMAT = 1
PROBE_PAIRS = 2  # test pairs of the forward probe
TRAIN_PAIRS = 4  # training pairs of the training probe, in batches of 2
TRAIN_EPOCHS = 3  # of 2 steps each
TRAIN_STEPS = TRAIN_EPOCHS * 2
PROJECTIONS = 4
PROBE_SEED = 20261218
FORWARD_RTOL = 1e-4
TRAIN_RTOL = 1e-3
# The code paths the probes run on every CPU: torch's own kernels and oneDNN's (convolutions)
# at AVX2, MKL's too (Intel CPUs). On an AVX-512 CPU (AMD Zen 5) the training probe's losses
# moved by up to 0.6 % from an AVX2 machine's after 2 Adam steps (the first step's sign(g) of
# near-zero gradients), above TRAIN_RTOL; under these the same as the AVX2 machine's digits.
PROBE_ISA_ENV = TORCH_AVX2_ENV
PROBE_TIMEOUT_S = 3600  # a paper-profile network takes about a minute
# the stored probe images are this much larger than the network's crop, so that the training
# probe's random crop moves
_MARGIN = (8, 16)


def _probe_pair(rng: np.random.Generator, hw: tuple[int, int], n: int, pair_id: str
                ) -> dict[str, Any]:
    """One pair of the pair-file contract from ``rng`` with arithmetic only (no
    transcendental functions, whose last bits differ between CPUs): a noise image, a cloud of
    which about two thirds lie in the camera's view, unit normals and a fixed pose."""
    H, W = hw
    f = 0.5 * W
    K = np.array([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
    image = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
    z = rng.uniform(2.0, 40.0, n)
    u = rng.uniform(-0.25 * W, 1.25 * W, n)
    v = rng.uniform(-0.25 * H, 1.25 * H, n)
    behind = rng.uniform(0.0, 1.0, n) < 0.2
    z = np.where(behind, -z, z)
    cam = np.stack(((u - K[0, 2]) * np.abs(z) / f, (v - K[1, 2]) * np.abs(z) / f, z), 1)
    normals = rng.normal(size=(n, 3))
    normals /= np.sqrt((normals**2).sum(1, keepdims=True))
    # T_cam_pc: KITTI-like axes (x forward, y left, z up in pc) and a translation
    R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    t = np.array([0.25, -1.5, 0.75])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    points = (cam - t) @ R  # R^T (X_cam - t), exact: R is a permutation with signs
    return {"pair_id": pair_id, "image": image, "K": K, "points": points.astype(np.float32),
            "intensity": rng.uniform(0.0, 1.0, n).astype(np.float32),
            "normals": (normals @ R).astype(np.float32), "T_cam_pc": T, "source": "probe"}


def write_probe_data(folder: Path, crop_hw: tuple[int, int], num_points: int) -> Path:
    """``train.h5`` (:data:`TRAIN_PAIRS` probe pairs) and ``test.h5`` (:data:`PROBE_PAIRS`),
    for networks of crop ``crop_hw`` seeing ``num_points`` points, into ``folder``."""
    from ..data.pairs import write_pairs

    folder.mkdir(parents=True, exist_ok=True)
    hw = (crop_hw[0] + _MARGIN[0], crop_hw[1] + _MARGIN[1])
    for split, offset, n in (("train", 0, TRAIN_PAIRS), ("test", 1, PROBE_PAIRS)):
        rng = np.random.default_rng([PROBE_SEED, offset])
        pairs = [_probe_pair(rng, hw, num_points, f"probe/{split}/{i}") for i in range(n)]
        write_pairs(folder / f"{split}.h5", pairs,
                    {"dataset": "probe", "split": split, "preset": "probe",
                     "seed": PROBE_SEED, "crop_hw": list(crop_hw)})
    return folder


def _flatten(out: Any, prefix: str = "") -> dict[str, torch.Tensor]:
    if torch.is_tensor(out):
        return {prefix or "out": out}
    items: dict[str, torch.Tensor] = {}
    if isinstance(out, Mapping):
        for k in sorted(out, key=str):
            items.update(_flatten(out[k], f"{prefix}{k}."))
    elif isinstance(out, (list, tuple)):
        for i, v in enumerate(out):
            items.update(_flatten(v, f"{prefix}{i}."))
    return {k.rstrip("."): v for k, v in items.items()}


def summarise(out: Any) -> dict[str, list[float]]:
    """Per tensor of a network's outputs (nested keys joined by ``.``): ``[size, mean,
    mean |x|, rms, p_1 .. p_k]`` with ``p_j = x . r_j / sqrt(size)``, ``r_j`` standard normal
    draws seeded by the key's name and ``j`` (so any moved element moves them)."""
    summary = {}
    for key, t in _flatten(out).items():
        x = t.detach().to("cpu", torch.float64).reshape(-1).numpy()
        n = x.size
        seed = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
        r = np.random.default_rng(seed).standard_normal((PROJECTIONS, n)) if n else np.zeros(
            (PROJECTIONS, 0))
        scale = 1 / math.sqrt(n) if n else 0.0
        summary[key] = [float(n), float(x.mean()) if n else 0.0,
                        float(np.abs(x).mean()) if n else 0.0,
                        float(np.sqrt((x * x).mean())) if n else 0.0,
                        *(float(v) * scale for v in r @ x)]
    return summary


def _batch(path: Path, tconf: DictConfig, train: bool) -> dict[str, Any]:
    from torch.utils.data import default_collate

    from ..data.pairs import PairDataset

    ds = PairDataset(path, train=train, crop_hw=tuple(tconf.model.image_hw),
                     num_points=tconf.num_points or None, seed=int(tconf.seed))
    return default_collate([ds[i] for i in range(len(ds))])


def forward_probe(model: torch.nn.Module, tconf: DictConfig, data: Path
                  ) -> dict[str, list[float]]:
    """:func:`summarise` of ``model``'s outputs (eval mode) on the probe test pairs of
    ``data`` (:func:`write_probe_data`)."""
    batch = _batch(data / "test.h5", tconf, train=False)
    model.eval()
    with torch.no_grad():
        out = model(batch, generator=torch.Generator().manual_seed(PROBE_SEED))
    return summarise(out)


def training_probe(tconf: DictConfig, family: Family, data: Path) -> dict[str, list[float]]:
    """The per-epoch ``loss``, ``desc`` and ``det`` of :data:`TRAIN_EPOCHS` epochs of 2 steps
    of the trainer with ``tconf`` (its seed, model, loss, jitter, optimiser, shuffling) on the
    :data:`TRAIN_PAIRS` probe training pairs of ``data``, batches of 2, no validation; and
    ``lr``, the learning-rate factor of every epoch of ``tconf``'s own schedule."""
    from ..train import read_log, train
    from ..train.trainer import lr_factor

    run = data / "run"
    conf = OmegaConf.merge(tconf, {
        "data": str(data), "train_file": "train.h5", "test_file": "test.h5", "out": str(run),
        "epochs": TRAIN_EPOCHS, "max_steps_per_epoch": 2, "batch_size": 2,
        "resume": False, "progress": False, "device": "cpu", "num_workers": 0, "threads": 1,
        "stop_after_epochs": 0, "val": {"every_epochs": 0}})
    trainer = logging.getLogger("corri2p.train")
    level = trainer.level
    trainer.setLevel(logging.WARNING)  # its epoch lines are the probe's, not news
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            train(conf, family)
    finally:
        trainer.setLevel(level)
    recs = read_log(run)
    out = {k: [float(r.get(k, 0.0)) for r in recs] for k in ("loss", "desc", "det")}
    out["lr"] = [lr_factor(e, tconf.lr_gamma, tconf.lr_step_epochs, tconf.lr, tconf.lr_min,
                           schedule=tconf.get("lr_schedule", "step"))
                 for e in range(int(tconf.epochs))]
    return out


def _in_probe_isa() -> bool:
    """Whether this process runs the probe's code paths (:data:`PROBE_ISA_ENV` set before
    torch chose its kernels)."""
    return (all(os.environ.get(k) == v for k, v in PROBE_ISA_ENV.items())
            and torch.backends.cpu.get_cpu_capability() in ("AVX2", "DEFAULT", "NO AVX"))


def _family_source(family: Family) -> tuple[str, str] | None:
    """``(name, module file)`` that :func:`corri2p.methods.load_family` loads ``family`` from
    (file ``""`` for a built-in family), or None when it is not a module's ``FAMILY`` as
    :func:`~corri2p.methods.load_family` imported it (built in or a contributor's file)."""
    builtin = f"corri2p.methods.{family.name}"
    for name, mod in list(sys.modules.items()):
        ours = name == builtin or name.startswith(f"corri2p_family_{family.name}_")
        if not ours or getattr(mod, "FAMILY", None) is not family:
            continue
        if name == builtin:
            return family.name, ""
        if getattr(mod, "__file__", None):
            return family.name, str(mod.__file__)
    return None


def probe_network(model_path: Path, tconf: DictConfig, family: Family) -> dict[str, Any]:
    """Both probes of the trained network ``model_path`` (a ``model.pt``) trained with
    ``tconf``: ``{"format", "forward", "training", "torch"}``, on the CPU with one thread and
    torch's and oneDNN's AVX2 code paths (:data:`PROBE_ISA_ENV`; a child process unless this
    one runs them), so that an AVX-512 machine records and checks what an AVX2 one does (a
    paper-profile network is probed at its full size: a minute or so)."""
    if _in_probe_isa():
        return _probe_here(Path(model_path), tconf, family)
    source = _family_source(family)
    if source is None:
        log.warning("family %s: no imported module defines it; probing it on this CPU's own "
                    "code paths (its probes may not reproduce on another CPU class)",
                    family.name)
        return _probe_here(Path(model_path), tconf, family)
    with tempfile.TemporaryDirectory(prefix="corri2p-probe-") as tmp:
        job, out = Path(tmp) / "job.json", Path(tmp) / "probes.json"
        try:
            job.write_text(json.dumps({
                "model": str(Path(model_path).resolve()),
                "tconf": OmegaConf.to_container(tconf, resolve=True, enum_to_str=True),
                "family": list(source), "out": str(out)}))
        except (TypeError, ValueError) as e:
            raise Corri2pError(f"{model_path}: its training config cannot be handed to the "
                               f"probe's process ({e})") from None
        # the child imports this very package, wherever the caller's path puts it first
        package_root = str(Path(__file__).resolve().parents[2])
        path = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH", "")) if p)
        env = {**os.environ, **PROBE_ISA_ENV, "OMP_NUM_THREADS": "1", "PYTHONPATH": path}
        try:
            done = subprocess.run([sys.executable, "-m", "corri2p.bench.netprobe", str(job)],
                                  env=env, capture_output=True, text=True,
                                  timeout=PROBE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise Corri2pError(f"{model_path}: probing it took over {PROBE_TIMEOUT_S} s; "
                               "stopped") from None
        if done.returncode != 0 or not out.is_file():
            tail = " | ".join(done.stderr.strip().splitlines()[-3:]) or "(no output)"
            raise Corri2pError(f"{model_path}: probing it failed (exit {done.returncode}): "
                               f"{tail}")
        return json.loads(out.read_text())


def _probe_here(model_path: Path, tconf: DictConfig, family: Family) -> dict[str, Any]:
    """:func:`probe_network` in this process, on its own code paths."""
    from ..methods.predict import load_network

    threads, rng = torch.get_num_threads(), torch.get_rng_state()
    torch.set_num_threads(1)  # one summation order, wherever it is recorded or checked
    with tempfile.TemporaryDirectory(prefix="corri2p-probe-") as tmp:
        data = write_probe_data(Path(tmp), tuple(tconf.model.image_hw),
                                int(tconf.num_points or 1024))
        model, _ = load_network(model_path, family)
        try:
            forward = forward_probe(model, tconf, data)
            training = training_probe(tconf, family, data)
        finally:  # the trainer seeds torch: the caller's threads and random state stay
            torch.set_num_threads(threads)
            torch.set_rng_state(rng)
    return {"format": PROBE_FORMAT, "forward": forward, "training": training,
            "torch": torch.__version__}


def _moved(then: list[float], now: list[float], rtol: float, scale: float) -> float:
    """The largest ``|now - then| / (|then| + scale)`` (inf for another length, or where one
    value is not finite and the other not the same)."""
    if len(then) != len(now):
        return math.inf
    worst = 0.0
    for a, b in zip(then, now, strict=True):
        if not (math.isfinite(a) and math.isfinite(b)):
            if not (a == b or (math.isnan(a) and math.isnan(b))):
                return math.inf
            continue
        worst = max(worst, abs(b - a) / (abs(a) + scale + 1e-30))
    return worst


def compare(then: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """Why the probes ``now`` do not reproduce the recorded ``then`` (``[]``: they do): each
    output or training quantity that moved, is new or is gone, the worst first."""
    if then.get("format") != now.get("format"):
        return [f"probes of format {then.get('format')} recorded, {now.get('format')} here"]
    why: list[tuple[float, str]] = []
    for probe, rtol in (("forward", FORWARD_RTOL), ("training", TRAIN_RTOL)):
        a, b = dict(then.get(probe) or {}), dict(now.get(probe) or {})
        for key in sorted(set(a) | set(b)):
            if key not in b:
                why.append((math.inf, f"{probe} probe: output {key!r} is gone"))
            elif key not in a:
                why.append((math.inf, f"{probe} probe: output {key!r} is new"))
            else:
                va, vb = list(a[key]), list(b[key])
                if probe == "forward":
                    scale = abs(va[3]) if len(va) > 3 else 0.0
                else:
                    scale = max((abs(v) for v in va), default=0.0) * 1e-3
                d = _moved(va, vb, rtol, scale)
                if d > rtol:
                    what = f"{probe} probe: {key!r} moved by {d:.2g} (tolerance {rtol:g})"
                    why.append((d, what))
    return [w for _, w in sorted(why, key=lambda t: -t[0])]


def main(argv: list[str] | None = None) -> int:
    """The probe child: ``python -m corri2p.bench.netprobe JOB.json`` (written by
    :func:`probe_network`) probes one network and writes its probes to the job's ``out``."""
    from ..methods import load_family

    job = json.loads(Path((argv or sys.argv[1:])[0]).read_text())
    probes = _probe_here(Path(job["model"]), OmegaConf.create(job["tconf"]),
                         load_family(*job["family"]))
    out = Path(job["out"])
    out.write_text(json.dumps(probes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
