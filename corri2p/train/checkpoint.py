"""Checkpoints: model, optimizer, scheduler and RNG states (torch, numpy, python), written
atomically (a temporary file, then ``os.replace``), so a kill never leaves a torn file, and
read by :func:`load_checkpoint` with ``torch.load(weights_only=True)``: a checkpoint holds only
tensors and plain Python values (the numpy RNG state as a tensor), so loading one never runs
code from the file."""

from __future__ import annotations

import hashlib
import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import InputError

__all__ = ["rng_state", "set_rng_state", "atomic_save", "state_digest", "load_checkpoint"]


def rng_state() -> dict[str, Any]:
    """The global RNG states, in plain types (weights-only loadable)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    state = {"torch": torch.get_rng_state(),
             "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss),
                       float(cached)],
             "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    kind, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def atomic_save(obj: Any, path: str | Path) -> Path:
    """``torch.save`` to ``path`` through ``path.tmp`` + fsync + ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def state_digest(module: torch.nn.Module, params_only: bool = False) -> str:
    """SHA-256 of a module's parameters (and buffers unless ``params_only``), in name order."""
    h = hashlib.sha256()
    items = module.named_parameters() if params_only else module.state_dict().items()
    for name, t in sorted(items, key=lambda kv: kv[0]):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """``torch.load(path, weights_only=True)``: tensors and plain values only. A file that
    needs anything else (a pickled object, code) is refused before any of it runs, with an
    :class:`~corri2p.errors.InputError` naming the file; so is a torn or foreign file."""
    path = Path(path)
    import pickle

    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise InputError(path, "not a safe corri2p checkpoint: it holds objects other than "
                               "tensors and plain values (refused unread: loading them could "
                               "run code)") from None
    except Exception as e:  # torch raises RuntimeError, EOFError, ... for torn files
        first = str(e).strip().splitlines()[0] if str(e).strip() else e.__class__.__name__
        raise InputError(path, f"not a safe corri2p checkpoint: torn or not a torch file "
                               f"({first[:120]})") from None
    if not isinstance(ckpt, dict):
        raise InputError(path, "not a corri2p checkpoint (not a dict)")
    return ckpt
