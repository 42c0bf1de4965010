"""The trainer: ``train(conf, family) -> run folder``.

``family`` gives the network and how to train it: ``build(conf.model)``,
``loss(out, batch, conf.loss, generator) -> (loss, parts)`` and
``validate(model, loader, device, conf) -> dict`` (a
:class:`corri2p.methods.family.Family`; this module does not import the methods). The model
config needs ``image_hw`` (the crop the data loader makes); the loss's ``parts`` may hold
``desc`` and ``det`` (logged per epoch).

Adam with a step schedule ``lr_e = max(lr gamma^floor(e / step), lr_min)`` (``lr_schedule``
``step``) or the official code's (``official``: x gamma after every epoch ``e % step == 0, e >
0``, so ``step + 1`` epochs at lr first; :func:`lr_factor`); colour jitter;
one checkpoint per epoch (``checkpoint.pt``: model, optimizer, scheduler, RNG states, history),
written atomically; ``resume`` continues a killed run from its last checkpoint and reaches the
same weights as an uninterrupted run (all randomness of an epoch derives from
``(seed, rank, epoch)``). Under ``torchrun`` it trains with DistributedDataParallel and a
DistributedSampler; BatchNorm buffers are broadcast from rank 0 after every epoch, so every
rank ends with identical weights.

Run folder: ``conf.yaml``, ``checkpoint.pt``, ``model.pt`` (final weights and model conf),
``log.jsonl`` (one line per epoch), ``rank<r>.json`` (weight digests of each rank).
"""

from __future__ import annotations

import copy
import json
import os
import time
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from omegaconf import DictConfig
from torch.utils.data import DataLoader, DistributedSampler, Subset
from tqdm import tqdm

from ..conf import conf_hash, conf_to_dict, save_conf
from ..errors import Corri2pError
from ..filehash import record_checksum
from ..geometry import pair_seed
from ..logs import get_logger
from ..models.conf import NEUTRAL_KEYS, check_choice
from ..settings import outputs_dir
from .augment import color_jitter
from .checkpoint import atomic_save, load_checkpoint, rng_state, set_rng_state, state_digest
from .dist import cleanup_distributed, pick_device, setup_distributed

__all__ = ["train", "train_identity", "run_folder", "lr_factor", "LR_SCHEDULES",
           "check_lr_schedule", "read_log"]

# keys that do not change what is trained (left out of the run hash and the resume check)
_RUN_KEYS = ("out", "resume", "progress", "stop_after_epochs", "num_workers", "threads", "data",
             "device")

log = get_logger(__name__)


def train_identity(conf: DictConfig) -> dict:
    """What a training run is: its config without where it runs and writes (device, folder,
    progress, workers, threads; a run resumed on another device continues the same run) and
    the data folder's path (the data's content is keyed separately by whoever caches runs).
    A switch added after networks were trained is left out while it has the value that keeps
    the earlier network (:data:`corri2p.models.conf.NEUTRAL_KEYS`), so that adding it keeps
    their keys."""
    d = copy.deepcopy(conf_to_dict(conf))  # a plain mapping's nested dicts are not the caller's
    for k in _RUN_KEYS:
        d.pop(k, None)
    for dotted, neutral in NEUTRAL_KEYS.items():
        *parents, leaf = dotted.split(".")
        node: Any = d
        for part in parents:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and leaf in node and _same_value(node[leaf], neutral):
            del node[leaf]
    return d


def _same_value(value: Any, neutral: Any) -> bool:
    """``value`` is ``neutral`` (a bool only equals a bool; 1e-8 equals 1e-8 as a float)."""
    if isinstance(neutral, bool) or isinstance(value, bool):
        return type(value) is type(neutral) and value == neutral
    return value == neutral


def run_folder(conf: DictConfig) -> Path:
    """``conf.out``, or ``outputs/train/<family>-<profile>-<hash of the training identity>``."""
    if conf.out:
        return Path(conf.out)
    return outputs_dir() / "train" / (f"{conf.family}-{conf.profile}-"
                                      f"{conf_hash(train_identity(conf))}")


LR_SCHEDULES = ("step", "official")


def check_lr_schedule(schedule: str) -> str:
    """``schedule`` if it is one of :data:`LR_SCHEDULES`, else a :class:`Corri2pError` naming
    them."""
    try:
        return check_choice("lr_schedule", schedule, LR_SCHEDULES)
    except ValueError as e:
        raise Corri2pError(str(e)) from None


def lr_factor(epoch: int, gamma: float, step: int, lr: float, lr_min: float,
              schedule: str = "step") -> float:
    """The lr of (0-based) ``epoch`` over ``lr``, floored at ``lr_min / lr``:

    - ``step``: ``max(gamma^floor(epoch / step), lr_min / lr)``;
    - ``official`` (official CorrI2P ``train.py``: ``lr *= gamma`` at the end of every epoch
      with ``epoch % step == 0 and epoch > 0``, floored at ``min_lr``):
      ``max(gamma^n, lr_min / lr)``, ``n = floor((epoch - 1) / step)`` for ``epoch >= 1``, 0
      for epoch 0; with step 5 epochs 0..5 run at lr, 6..10 at lr gamma, 11..15 at lr gamma^2.
    """
    step = max(int(step), 1)
    if check_choice("lr_schedule", schedule, LR_SCHEDULES) == "step":
        n = epoch // step
    else:
        n = (epoch - 1) // step if epoch > 0 else 0
    return max(gamma ** n, lr_min / lr)


def _lr_factor_of(conf: DictConfig, epoch: int) -> float:
    """:func:`lr_factor` of ``epoch`` under the training config ``conf``."""
    return lr_factor(epoch, conf.lr_gamma, conf.lr_step_epochs, conf.lr, conf.lr_min,
                     schedule=conf.get("lr_schedule", "step"))


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v
            for k, v in batch.items()}


def _datasets(conf: DictConfig):
    from ..data.pairs import PairDataset

    if not conf.data:
        raise Corri2pError("no training data: pass --data (a folder with train.h5 / test.h5)")
    data = Path(conf.data)
    hw = tuple(conf.model.image_hw)
    n = conf.num_points or None
    train_ds = PairDataset(data / conf.train_file, train=True, crop_hw=hw, num_points=n,
                           redraw_transform=conf.redraw_transform, seed=conf.seed,
                           point_subset=conf.point_subset)
    test_path = data / conf.test_file
    test_ds = None
    if conf.val.every_epochs and test_path.is_file():
        test_ds = PairDataset(test_path, train=False, crop_hw=hw, num_points=n, seed=conf.seed)
    return train_ds, test_ds


def read_log(run_dir: str | Path) -> list[dict]:
    """The epoch records of a run's ``log.jsonl``, in order ([] when it has none yet)."""
    path = Path(run_dir) / "log.jsonl"
    if not path.is_file():
        return []
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def train(conf: DictConfig, family: Any) -> Path:
    """Train the network of ``conf`` with ``family`` (see module doc); return the run
    folder."""
    if getattr(family, "name", None) != conf.family:
        raise Corri2pError(f"the config is for family {conf.family!r}, not "
                           f"{getattr(family, 'name', family)!r}")
    check_lr_schedule(conf.get("lr_schedule", "step"))
    if conf.threads:
        torch.set_num_threads(int(conf.threads))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(conf.device, local_rank)
    info = setup_distributed(device)
    try:
        return _train(conf, family, device, info)
    finally:
        cleanup_distributed()


def _train(conf: DictConfig, family: Any, device: torch.device, info) -> Path:
    loss_fn, validate_fn = family.loss, family.validate
    run_dir = run_folder(conf)
    ckpt_path = run_dir / "checkpoint.pt"
    ident = conf_hash(train_identity(conf))

    ckpt = None
    if ckpt_path.is_file():
        if not conf.resume:
            raise Corri2pError(f"{run_dir} already holds a run; pass --resume to continue it or "
                               "--out to start another")
        ckpt = load_checkpoint(ckpt_path)
        if ckpt["identity"] != ident:
            raise Corri2pError(f"{run_dir}: the checkpoint was trained with another config "
                               f"(hash {ckpt['identity']} != {ident}); use another --out")
    if info.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        save_conf(conf, run_dir / "conf.yaml")

    torch.manual_seed(conf.seed)
    model = family.build(conf.model).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=conf.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda e: _lr_factor_of(conf, e))
    start_epoch, history = 0, []
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        set_rng_state(ckpt["rng"][info.rank] if info.rank < len(ckpt["rng"]) else ckpt["rng"][0])
        start_epoch, history = int(ckpt["epoch"]) + 1, list(ckpt["history"])
    net: torch.nn.Module = model
    if info.distributed:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None)

    train_ds, test_ds = _datasets(conf)
    sampler = DistributedSampler(train_ds, num_replicas=info.world_size, rank=info.rank,
                                 shuffle=True, seed=conf.seed, drop_last=True)
    loader = DataLoader(train_ds, batch_size=conf.batch_size, sampler=sampler,
                        num_workers=conf.num_workers, drop_last=True,
                        pin_memory=device.type == "cuda")
    steps = len(loader) if not conf.max_steps_per_epoch else min(len(loader),
                                                                 conf.max_steps_per_epoch)
    if steps == 0:
        raise Corri2pError(f"{len(train_ds)} training pairs give no batch of "
                           f"{conf.batch_size} x {info.world_size} processes")
    test_loader = None
    if test_ds is not None and info.main:
        sub = test_ds if not conf.val.max_pairs else Subset(
            test_ds, range(min(conf.val.max_pairs, len(test_ds))))
        test_loader = DataLoader(sub, batch_size=conf.val.batch_size, shuffle=False,
                                 num_workers=conf.num_workers)

    j = conf.jitter
    ran = 0
    for epoch in range(start_epoch, conf.epochs):
        train_ds.set_epoch(epoch)
        sampler.set_epoch(epoch)
        gen = torch.Generator().manual_seed(
            pair_seed(conf.seed, f"rank{info.rank}", f"epoch{epoch}") % (2**63))
        net.train()
        sums = torch.zeros(3, dtype=torch.float64)
        seen, t0 = 0, time.perf_counter()
        bar = tqdm(total=steps, desc=f"{conf.family} epoch {epoch + 1}/{conf.epochs}",
                   disable=not (info.main and conf.progress), dynamic_ncols=True, leave=False)
        for step, batch in enumerate(loader):
            if step >= steps:
                break
            batch = _to_device(batch, device)
            if j.enabled:
                batch["image"] = color_jitter(batch["image"], gen, j.brightness, j.contrast,
                                              j.saturation, j.hue)
            out = net(batch, generator=gen)
            loss, parts = loss_fn(out, batch, conf.loss, gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sums += torch.tensor([loss.item(), float(parts.get("desc", 0.0)),
                                  float(parts.get("det", 0.0))], dtype=torch.float64)
            seen += batch["image"].shape[0] * info.world_size
            rate = seen / max(time.perf_counter() - t0, 1e-9)
            bar.set_postfix(loss=f"{loss.item():.4f}", sps=f"{rate:.1f}")
            bar.update(1)
        bar.close()
        sched.step()
        elapsed = time.perf_counter() - t0
        if info.distributed:
            dist.all_reduce(sums)
            sums /= info.world_size
            for b in model.buffers():  # BatchNorm running stats: rank 0's everywhere
                dist.broadcast(b, 0)
        rec: dict[str, Any] = {
            "epoch": epoch + 1,
            "lr": conf.lr * _lr_factor_of(conf, epoch),
            "loss": sums[0].item() / steps, "desc": sums[1].item() / steps,
            "det": sums[2].item() / steps, "samples_per_s": seen / max(elapsed, 1e-9),
            "epoch_s": elapsed,
        }
        last = epoch + 1 == conf.epochs
        if test_loader is not None and conf.val.every_epochs and (
                (epoch + 1) % conf.val.every_epochs == 0 or last):
            rec.update(validate_fn(model, test_loader, device, conf))
        history.append(rec)
        rngs = [rng_state()]
        if info.distributed:
            rngs = [None] * info.world_size
            dist.all_gather_object(rngs, rng_state())
        if info.main:
            atomic_save({"epoch": epoch, "model": model.state_dict(),
                         "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                         "rng": rngs, "history": history, "identity": ident,
                         "conf": conf_to_dict(conf), "model_conf": conf_to_dict(conf.model)},
                        ckpt_path)
            with open(run_dir / "log.jsonl", "a") as f:
                f.write(json.dumps(rec) + "\n")
            msg = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in rec.items())
            log.info("[%s] %s", conf.family, msg)
        if info.distributed:
            dist.barrier()
        ran += 1
        if conf.stop_after_epochs and ran >= conf.stop_after_epochs and not last:
            break  # as if killed after this checkpoint
    else:
        if info.main:
            atomic_save({"model": model.state_dict(), "model_conf": conf_to_dict(conf.model),
                         "family": conf.family, "history": history, "identity": ident},
                        run_dir / "model.pt")
            record_checksum(run_dir / "model.pt")
    digest = {"rank": info.rank, "params": state_digest(model, params_only=True),
              "state": state_digest(model)}
    if info.distributed:
        dist.barrier()
    (run_dir / f"rank{info.rank}.json").write_text(json.dumps(digest))
    return run_dir
