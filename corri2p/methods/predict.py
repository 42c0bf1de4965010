"""Pass one for a method: run its network(s) on the test pairs, its pipeline on each pair's
outputs, and write a predictions file (``corri2p.eval.predictions``) that
``corri2p.eval.score`` scores. :func:`predict_group` does it for several methods at once and
runs a network they share once a pair (the harness's jobs: ``corri2p.bench.harness
.share_groups``); each file is the one :func:`predict` writes alone.

The pipeline (:mod:`corri2p.methods.pipelines`) gets ``out``, the network outputs of one pair
as numpy arrays without the batch axis (with a ``score_network``, its ``img_score`` /
``pc_score`` replace the network's), and ``ctx``: ``pair_id``, ``image`` (H, W, 3) uint8,
``K`` (3, 3) of that image, ``points`` (N, 3) the points the network saw, and ``oracle(stride)``
giving the ground-truth overlap (points (N,), cells (h, w)) for the oracle sampler of Fig. 7a
only. Its row may carry ``grid_stride`` (written as the file attribute).

Points: the network sees the test pair's points subsampled to its training ``num_points``
(``PairDataset(train=False)``, the seeded ``subsample`` draw). Predictions refer to the stored
points of the test file: ``corr_point_index`` indexes them, and ``pc_overlap`` gives each stored
point the flag of its nearest point seen by the network (identical when it saw every point).

Model statistics (file attributes): ``num_params``; ``size_mb``, the float32 size of parameters
and buffers in MiB (2^20 bytes); ``gflops``, ``torch.utils.flop_counter.FlopCounterMode`` on one
test item at batch 1 (it counts 2 FLOPs per multiply-add); ``peak_memory_mb`` of that forward
pass: ``torch.cuda.max_memory_allocated`` above the memory held before it on a GPU; on the CPU
the peak of the live tensor storages allocated during the pass, tracked by a
``TorchDispatchMode`` (activations; weights and inputs are not counted, nor allocator overhead
and scratch memory inside an operator).
"""

from __future__ import annotations

import json
import time
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from omegaconf import DictConfig
from torch.utils._python_dispatch import TorchDispatchMode
from tqdm import tqdm

from ..data.pairs import PairDataset, PairFile, pick_points
from ..errors import Corri2pError, InputError
from ..eval.predictions import test_set_fingerprint, write_predictions
from ..filehash import record_checksum
from ..geometry import pair_seed, rng_for
from ..logs import get_logger
from ..losses import overlap_ground_truth
from ..train.checkpoint import load_checkpoint
from .config import Method
from .family import Family

__all__ = ["PredictTask", "ROW_FIELDS", "check_row", "check_contract", "load_network",
           "model_stats", "predict", "predict_group", "subsample_index"]

# what a pipeline's row may hold (docs/ADDING_A_METHOD.md "The contract"): T_est is required,
# every other field optional (in every row of a method or in none)
ROW_FIELDS = ("T_est", "valid", "time_solver_s", "num_corr", "num_inliers", "pc_overlap",
              "img_overlap", "corr_point_index", "corr_uv", "grid_stride")

log = get_logger(__name__)


def load_network(path: str | Path, family: Family, device: str | torch.device = "cpu"
                 ) -> tuple[torch.nn.Module, dict[str, Any]]:
    """A trained network of ``family`` from a run folder (``model.pt``, else
    ``checkpoint.pt``) or a checkpoint file, in eval mode on ``device``, and its training
    config (a dict; ``{}`` when the folder has no ``conf.yaml`` and the checkpoint no
    ``conf``)."""
    from omegaconf import OmegaConf

    path = Path(path)
    conf: dict[str, Any] = {}
    if path.is_dir():
        if (path / "conf.yaml").is_file():
            conf = OmegaConf.to_container(OmegaConf.load(path / "conf.yaml"), resolve=True)
        path = path / "model.pt" if (path / "model.pt").is_file() else path / "checkpoint.pt"
    if not path.is_file():
        raise InputError(path, "no trained network (model.pt or checkpoint.pt)")
    ckpt = load_checkpoint(path)
    if "model_conf" not in ckpt or "model" not in ckpt:
        raise InputError(path, "not a corri2p checkpoint (no model / model_conf)")
    conf = conf or dict(ckpt.get("conf", {}))
    trained_for = ckpt.get("family", conf.get("family", family.name))
    if trained_for != family.name:
        raise InputError(path, f"a network of family {trained_for!r}, not {family.name!r}")
    model = family.build(OmegaConf.create(ckpt["model_conf"]))
    model.load_state_dict(ckpt["model"])
    return model.to(device).eval(), conf


def subsample_index(stored: np.ndarray, num_points: int, seed: int, pair_id: str) -> np.ndarray:
    """The indices of the ``stored`` points (N, 3) that ``PairDataset(train=False,
    num_points, seed)`` keeps."""
    if num_points >= len(stored):
        return np.arange(len(stored))
    return pick_points(stored, num_points, rng_for(seed, pair_id, "subsample"))


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class _TensorMemory(TorchDispatchMode):
    """Live bytes of the tensor storages created inside the mode (by data pointer; a storage
    is freed when the last tensor created on it is), and their peak."""

    def __init__(self):
        super().__init__()
        self.live = self.peak = 0
        self.refs: dict[int, list[int]] = {}  # data_ptr -> [tensor count, bytes]

    def _release(self, key: int) -> None:
        ref = self.refs[key]
        ref[0] -= 1
        if ref[0] == 0:
            self.live -= ref[1]
            del self.refs[key]

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        seen = {id(a) for a in torch.utils._pytree.tree_leaves((args, kwargs))}
        for t in torch.utils._pytree.tree_leaves(out):
            if not torch.is_tensor(t) or id(t) in seen or t.device.type != "cpu":
                continue
            st = t.untyped_storage()
            key = st.data_ptr()
            if key == 0:
                continue
            if key not in self.refs:
                self.refs[key] = [0, st.nbytes()]
                self.live += st.nbytes()
                self.peak = max(self.peak, self.live)
            self.refs[key][0] += 1
            weakref.finalize(t, self._release, key)
        return out


def _cpu_peak_mb(model: torch.nn.Module, batch: dict, gen_seed: int) -> float:
    """Peak of the tensor memory allocated during one forward pass (inputs and weights not
    counted), MiB."""
    mode = _TensorMemory()
    with mode:
        model(batch, generator=torch.Generator().manual_seed(gen_seed))
    return mode.peak / 2**20


@torch.no_grad()
def model_stats(model: torch.nn.Module, batch: dict, device: torch.device,
                gen_seed: int = 0) -> dict[str, float]:
    """``num_params``, ``size_mb``, ``gflops``, ``peak_memory_mb`` of one forward pass on
    ``batch`` (see module doc)."""
    from torch.utils.flop_counter import FlopCounterMode

    n_params = sum(p.numel() for p in model.parameters())
    n_buffers = sum(b.numel() for b in model.buffers())
    fc = FlopCounterMode(display=False)
    # the counter's module tracker hooks every output that requires a gradient, and fails on
    # one without a gradient function (an output that is a view of a parameter): count with
    # the parameters frozen (the same operations, the same count)
    frozen = [p for p in model.parameters() if p.requires_grad]
    try:
        for p in frozen:
            p.requires_grad_(False)
        with fc:
            model(batch, generator=torch.Generator().manual_seed(gen_seed))
    finally:
        for p in frozen:
            p.requires_grad_(True)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
        base = torch.cuda.memory_allocated(device)
        model(batch, generator=torch.Generator().manual_seed(gen_seed))
        _sync(device)
        peak = (torch.cuda.max_memory_allocated(device) - base) / 2**20
    else:
        peak = _cpu_peak_mb(model, batch, gen_seed)
    return {"num_params": int(n_params), "size_mb": 4.0 * (n_params + n_buffers) / 2**20,
            "gflops": fc.get_total_flops() / 1e9, "peak_memory_mb": float(peak)}


def _runs_by_role(method: Method, runs: str | Path | Mapping[str, str | Path]
                  ) -> dict[str, Path]:
    roles = list(method.networks())
    if isinstance(runs, Mapping):
        missing = [r for r in roles if r not in runs]
        if missing:
            raise Corri2pError(f"method {method.name}: no trained network for {missing}")
        return {r: Path(runs[r]) for r in roles}
    if len(roles) > 1:
        raise Corri2pError(f"method {method.name} needs the networks {roles}: pass a mapping "
                           "{role: run folder}")
    return {"network": Path(runs)}


def _oracle(batch: dict, image_hw: tuple[int, int]) -> Callable[[int], tuple]:
    """``oracle(stride)``: the ground-truth overlap of the pair at that output stride."""

    def oracle(stride: int) -> tuple[np.ndarray, np.ndarray]:
        gt = overlap_ground_truth(batch["K"], batch["T_cam_pc"], batch["points"], image_hw,
                                  stride)
        return gt["in_image"][0].cpu().numpy(), gt["overlap"][0].cpu().numpy()

    return oracle


def _numpy_out(out: dict, b: int = 0, keys: tuple[str, ...] | None = None
               ) -> dict[str, np.ndarray]:
    """Item ``b`` of the tensor outputs (or of those named ``keys``) as numpy copies
    (pipelines sharing a forward pass cannot change each other's outputs)."""
    return {k: np.array(v[b].detach().float().cpu().numpy()) for k, v in out.items()
            if torch.is_tensor(v) and (keys is None or k in keys)}


def _nearest_seen(keep: np.ndarray, stored_points: np.ndarray) -> np.ndarray | None:
    """Per stored point, the index (into ``keep``) of its nearest point seen by the network;
    None when it saw every point."""
    if len(keep) == len(stored_points):
        return None
    from scipy.spatial import cKDTree

    return cKDTree(stored_points[keep]).query(stored_points, k=1)[1]


def _propagate(flags_seen: np.ndarray, nearest: np.ndarray | None) -> np.ndarray:
    """Per stored point: the flag of the nearest point seen by the network
    (:func:`_nearest_seen`)."""
    if nearest is None:
        return flags_seen.astype(np.uint8)
    out = np.zeros(len(nearest), np.uint8)
    out[:] = flags_seen[nearest]
    return out


@dataclass
class PredictTask:
    """One method of :func:`predict_group`: ``runs`` and ``options`` as in :func:`predict`,
    and the predictions file it writes."""

    method: Method
    runs: str | Path | Mapping[str, str | Path]
    out_path: str | Path
    options: Mapping[str, Any] | None = None
    num_points: int | None = None
    # role -> (network, its training config) given in memory instead of ``runs`` (the
    # contract check of :func:`check_contract`, on untrained networks)
    networks: Mapping[str, tuple[torch.nn.Module, dict[str, Any]]] | None = None


def predict(method: Method, runs: str | Path | Mapping[str, str | Path], test_file: str | Path,
            out_path: str | Path, device: str = "cpu", max_pairs: int | None = None,
            seed: int = 0, num_points: int | None = None, progress: bool = False,
            options: Mapping[str, Any] | None = None) -> Path:
    """Predict every test pair (or the first ``max_pairs``) with ``method`` and write
    ``out_path``.

    Args:
        runs: the run folder or checkpoint of the method's network, or a mapping
            ``{role: run folder or checkpoint}`` for every role of ``method.networks()``
            (the Score rows of Table II need ``network`` and ``score_network``).
        num_points: points the network sees (default: its training ``num_points``; 0 or
            missing: every stored point).
        seed: seeds the test-point subsample, the FPS nodes, random samplers and solvers.
        options: the pipeline's options (default ``method.options()``).
    Returns: ``out_path``.
    """
    task = PredictTask(method, runs, out_path, options, num_points)
    return predict_group([task], test_file, device, max_pairs, seed, progress)[0]


@dataclass
class _View:
    """What a network sees of the test pairs: its crop and point count, and the current pair."""

    ds: PairDataset
    i: int = -1
    item: dict | None = None
    batch: dict | None = None
    keep: np.ndarray | None = None
    stored: np.ndarray | None = None
    nearest: np.ndarray | None = None  # _nearest_seen of the current pair


@dataclass
class _MethodPlan:
    """One method of :func:`predict_group`: its networks (run paths and keys into the loaded
    networks, by role), the view of the pairs they see, its options and pipeline, and what it
    has predicted so far (rows, grid strides, the fields of its first row)."""

    task: PredictTask
    paths: dict[str, Path]
    keys: dict[str, tuple[Path, str]]
    view: tuple[tuple[int, int], int | None]
    n: int
    opt: dict[str, Any]
    run: Callable[..., dict]
    rows: list[dict[str, Any]] = field(default_factory=list)
    strides: set[int] = field(default_factory=set)
    fields: tuple[str, ...] | None = None

    @property
    def name(self) -> str:
        return self.task.method.name


_Nets = dict[tuple[Path, str], tuple[torch.nn.Module, dict[str, Any]]]


def predict_group(tasks: list[PredictTask], test_file: str | Path, device: str = "cpu",
                  max_pairs: int | None = None, seed: int = 0, progress: bool = False
                  ) -> list[Path]:
    """:func:`predict` for several methods at once, pair by pair: a network that several
    methods use (the same run folder, family and view of the pairs) is loaded once and run
    once per pair, and each method's pipeline gets its own copy of the outputs. Every draw is
    seeded by (seed, pair, method) or (seed, pair), so each file is the one :func:`predict`
    writes for its method alone (timings aside; a method's ``time_net_s`` is the forward time
    of its networks). Returns the predictions files, in the order of ``tasks``; a method
    that fails fails them all (its error names the method and pair), and none is written."""
    dev = torch.device(device)
    nets: _Nets = {}
    views: dict[tuple, _View] = {}
    plans = [_plan_task(t, test_file, dev, seed, nets, views) for t in tasks]
    first = next(iter(views.values())).ds if views else None
    n_all = len(first) if first is not None else 0
    total = n_all if max_pairs is None else min(n_all, int(max_pairs))
    stats: dict[tuple, dict[str, float]] = {}  # (network key, view) -> its model statistics
    names = ",".join(p.name for p in plans)
    t0 = time.perf_counter()
    with PairFile(test_file) as pf:
        for i in tqdm(range(total), desc=names, disable=not progress, leave=False):
            outs: dict[tuple, tuple[dict, float]] = {}  # this pair's forward passes
            for plan in plans:
                v = views[plan.view]
                if v.i != i:
                    _load_pair(v, i, pf, dev, seed, test_file)
                out, t_net = _network_outputs(plan, v, outs, stats, nets, seed, dev)
                plan.rows.append(_run_pipeline(plan, v, out, t_net, nets, seed))
    if progress:
        log.info("%s: predicted %d pairs in %.1f s", names, total, time.perf_counter() - t0)
    test_set = test_set_fingerprint(test_file)
    return [_write(plan, views, stats, test_file, test_set, dev) for plan in plans]


def _plan_task(t: PredictTask, test_file: str | Path, dev: torch.device, seed: int,
               nets: _Nets, views: dict[tuple, _View]) -> _MethodPlan:
    """Load ``t``'s networks into ``nets`` (once per run folder and family) and its view of
    the pairs into ``views`` (once per crop and point count)."""
    fam = t.method.family.name
    if t.networks is not None:  # in memory
        paths = {r: Path(f"<{r} in memory>") for r in t.networks}
        keys = {r: (Path(f"<{id(net)}>"), fam) for r, (net, _) in t.networks.items()}
        for r, (net, conf) in t.networks.items():
            nets[keys[r]] = (net.to(dev).eval(), conf)
    else:
        paths = _runs_by_role(t.method, t.runs)
        keys = {r: (p.resolve(), fam) for r, p in paths.items()}
        for r, p in paths.items():
            if keys[r] not in nets:
                nets[keys[r]] = load_network(p, t.method.family, dev)
    model, train_conf = nets[keys["network"]]
    n = t.num_points if t.num_points is not None else int(train_conf.get("num_points", 0) or 0)
    vkey = (tuple(model.image_hw), n or None)
    if vkey not in views:
        views[vkey] = _View(PairDataset(test_file, train=False, crop_hw=model.image_hw,
                                        num_points=n or None, seed=seed))
    opt = dict(t.options) if t.options is not None else t.method.options()
    return _MethodPlan(t, paths, keys, vkey, n, opt,
                       t.method.family.pipeline(t.method.pipeline).run)


def _load_pair(v: _View, i: int, pf: PairFile, dev: torch.device, seed: int,
               test_file: str | Path) -> None:
    """Make pair ``i`` the view's current pair: its item, batch, kept points and their
    nearest seen point."""
    v.i, v.item = i, v.ds[i]
    v.batch = {k: x[None].to(dev) for k, x in v.item.items() if torch.is_tensor(x)}
    raw_points = pf[i]["points"]
    v.stored = raw_points.astype(np.float64)
    v.keep = subsample_index(raw_points, len(v.item["points"]), seed, v.item["pair_id"])
    if not np.allclose(v.stored[v.keep], v.item["points"].double().numpy(), atol=1e-4):
        raise Corri2pError(f"{test_file}: test points of {v.item['pair_id']} do not match the "
                           "subsample (the PairDataset subsampling changed)")
    v.nearest = _nearest_seen(v.keep, v.stored)


def _network_outputs(plan: _MethodPlan, v: _View, outs: dict, stats: dict, nets: _Nets,
                     seed: int, dev: torch.device) -> tuple[dict, float]:
    """The method's network outputs on the view's pair (numpy; a score network's scores
    over its own) and their seconds."""
    pid = v.item["pair_id"]
    gseed = pair_seed(seed, pid, "nodes")
    out, t_net = _forward(outs, stats, nets, plan.keys["network"], plan.view, v.batch, gseed,
                          dev, (plan.name, "network", pid))
    out = _numpy_out(out)
    if "score_network" in plan.keys:
        s_out, t_score = _forward(outs, stats, nets, plan.keys["score_network"], plan.view,
                                  v.batch, gseed, dev, (plan.name, "score_network", pid))
        out.update(_numpy_out(s_out, keys=("img_score", "pc_score")))
        t_net += t_score
    return out, t_net


def _run_pipeline(plan: _MethodPlan, v: _View, out: dict, t_net: float, nets: _Nets,
                  seed: int) -> dict[str, Any]:
    """The method's pipeline on one pair's outputs: its checked row, its point indices and
    flags mapped back to the stored points."""
    item, name = v.item, plan.name
    pid = item["pair_id"]
    H, W = nets[plan.keys["network"]][0].image_hw
    image = (item["image"].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
    ctx: dict[str, Any] = {"pair_id": pid, "image": image, "K": item["K"].double().numpy(),
                           "points": item["points"].double().numpy(),
                           "oracle": _oracle(v.batch, (H, W))}
    method = plan.task.method
    try:
        row = plan.run(out, ctx, plan.opt, rng_for(seed, pid, f"predict/{name}"))
    except Corri2pError as e:  # one line that names the method of the group
        raise Corri2pError(f"method {name}, pair {pid}: {e}") from e
    except Exception as e:  # a bug: its traceback, with the method and pair
        e.add_note(f"while running the pipeline {method.pipeline!r} of method {name} on pair "
                   f"{pid}")
        raise
    plan.fields = check_row(row, len(item["points"]), plan.fields, f"method {name}, pair {pid}",
                            method.family.pipeline(method.pipeline).fields)
    if "grid_stride" in row:
        plan.strides.add(int(row.pop("grid_stride")))
    if "pc_overlap" in row:
        row["pc_overlap"] = _propagate(np.asarray(row["pc_overlap"]), v.nearest)
    if "corr_point_index" in row:
        row["corr_point_index"] = v.keep[row["corr_point_index"]].astype(np.int32)
        row["corr_uv"] = np.asarray(row["corr_uv"], np.float32).reshape(-1)
    return {"pair_id": pid, "time_net_s": t_net, **row}


def _forward(outs: dict, stats: dict, nets: dict, nkey: tuple, vkey: tuple, batch: dict,
             gseed: int, dev: torch.device, who: tuple[str, str, str]) -> tuple[dict, float]:
    """The outputs of network ``nkey`` on this pair's ``batch`` (view ``vkey``) and the
    seconds they took: computed on the first call for this pair, then the same outputs (and
    ``stats[nkey, vkey]``, its model statistics, on its first pair ever, also the warm-up pass
    before any timing). ``who``: (method, role, pair), named by an error."""
    if (nkey, vkey) not in outs:
        model = nets[nkey][0]
        gseed %= 2**63
        method, role, pid = who
        if (nkey, vkey) not in stats:
            try:
                stats[nkey, vkey] = model_stats(model, batch, dev, gseed)
            except Exception as e:  # the suite's counters on a network of any family
                raise Corri2pError(
                    f"method {method}: {role}: the model statistics of Table IV (FLOPs, "
                    f"peak memory) fail on pair {pid}: {type(e).__name__}: "
                    f"{str(e).splitlines()[0] if str(e) else ''}") from e
        _sync(dev)
        t0 = time.perf_counter()
        try:
            with torch.no_grad():
                out = model(batch, generator=torch.Generator().manual_seed(gseed))
        except Exception as e:
            e.add_note(f"while running the {role} of method {method} on pair {pid}")
            raise
        _sync(dev)
        if not isinstance(out, Mapping):
            raise Corri2pError(f"method {method}: {role}: forward must return a dict of "
                               f"tensors (docs/ADDING_A_METHOD.md), got {type(out).__name__}")
        outs[nkey, vkey] = (out, time.perf_counter() - t0)
    return outs[nkey, vkey]


def _write(plan: _MethodPlan, views: dict, stats: dict, test_file: str | Path, test_set: str,
           dev: torch.device) -> Path:
    """Write one method's predictions of :func:`predict_group` (atomically, with its
    checksum)."""
    t: PredictTask = plan.task
    method = t.method
    if len(plan.strides) > 1:
        raise Corri2pError(f"method {method.name}: its pipeline gave grid strides "
                           f"{sorted(plan.strides)}; one file has one grid")
    st: dict[str, float] = {}
    for key in plan.keys.values():  # the method's networks' statistics, summed
        for k, x in stats.get((key, plan.view), {}).items():
            st[k] = st.get(k, 0) + x
    paths = plan.paths
    attrs = {"method": method.name, "label": method.label, "family": method.family.name,
             "network": ",".join(method.network_name(r) for r in paths),
             "pipeline": method.pipeline, "protocol": method.protocol,
             "options": json.dumps(plan.opt, sort_keys=True),
             "num_points": int(plan.n or views[plan.view].ds.num_points),
             "device": _device_name(dev),
             "test_file": str(test_file), "test_set": test_set,
             "runs": json.dumps({r: str(p) for r, p in paths.items()}), **st}
    if plan.strides:
        attrs["grid_stride"] = next(iter(plan.strides))
    out_path = Path(t.out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".partial")
    write_predictions(tmp, plan.rows, attrs)
    record_checksum(tmp, for_path=out_path)  # before the rename: a kill never leaves a stale one
    tmp.replace(out_path)
    return out_path


def _device_name(dev: torch.device) -> str:
    if dev.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(dev)})"
    return "cpu"


def _shown(x: np.ndarray) -> str:
    """A value in an error line: a scalar as itself, an array by its shape and dtype."""
    return repr(x.item()) if x.ndim == 0 and x.dtype.kind in "biuf" else \
        f"shape {x.shape} of {x.dtype}"


def _field_problem(name: str, value: Any, n_points: int, row: Mapping[str, Any]) -> str:
    """What is wrong with field ``name`` of a row ("" when nothing)."""
    try:
        x = np.asarray(value)
    except Exception as e:  # anything that is no array
        return f"not an array ({type(e).__name__})"
    if name == "T_est":
        return "" if x.shape == (4, 4) and x.dtype.kind in "fiu" else \
            f"shape {x.shape} of {x.dtype}, expected a (4, 4) float matrix (NaN: no estimate)"
    if name == "valid":
        return "" if x.shape == () and x.dtype.kind in "bi" and int(x) in (0, 1) else \
            f"{_shown(x)}, expected a bool"
    if name == "time_solver_s":
        return "" if x.shape == () and x.dtype.kind in "fiu" and np.isfinite(x) and x >= 0 \
            else f"{_shown(x)}, expected seconds (a number >= 0)"
    if name in ("num_corr", "num_inliers", "grid_stride"):
        least = 1 if name == "grid_stride" else 0
        return "" if x.shape == () and x.dtype.kind in "iu" and x >= least else \
            f"{_shown(x)}, expected an integer >= {least}"
    if name == "pc_overlap":
        return "" if x.shape == (n_points,) and x.dtype.kind in "biu" else \
            f"shape {x.shape} of {x.dtype}, expected ({n_points},) flags, one per point " \
            "the network saw"
    if name == "img_overlap":
        return "" if x.ndim == 2 and x.dtype.kind in "biu" else \
            f"shape {x.shape} of {x.dtype}, expected (h, w) flags on the output grid"
    if name == "corr_point_index":
        if "corr_uv" not in row:
            return "given without corr_uv (both or neither)"
        ok = x.ndim == 1 and x.dtype.kind in "iu" and (x.size == 0 or (
            x.min() >= 0 and x.max() < n_points))
        return "" if ok else f"shape {x.shape} of {x.dtype}, expected indices into the " \
                             f"{n_points} points the network saw"
    if name == "corr_uv":
        n = np.asarray(row.get("corr_point_index", [])).size
        if "corr_point_index" not in row:
            return "given without corr_point_index (both or neither)"
        return "" if x.dtype.kind in "fiu" and x.size == 2 * n else \
            f"{x.size} numbers for {n} matches, expected (M, 2) pixels"
    return ""


def check_row(row: Any, n_points: int, first: tuple[str, ...] | None, where: str,
              declared: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """Check a pipeline's row against the contract (:data:`ROW_FIELDS`; the points the
    network saw: ``n_points``) and against the fields of the method's first row (``first``)
    or, for that one, its pipeline's ``declared`` fields; return the row's fields. A
    violation raises one line: ``where``, the field and the problem."""
    if not isinstance(row, Mapping):
        raise Corri2pError(f"{where}: the pipeline returned {type(row).__name__}, not a dict "
                           "of fields (docs/ADDING_A_METHOD.md, \"The contract\")")
    unknown = sorted(set(row) - set(ROW_FIELDS))
    if unknown:
        raise Corri2pError(f"{where}: field {unknown[0]!r} is not a predictions field; a row "
                           f"holds {', '.join(ROW_FIELDS)} (docs/FORMAT.md)")
    if "T_est" not in row:
        raise Corri2pError(f"{where}: field 'T_est' is missing: every row needs one (NaN "
                           "when the pipeline gives no pose)")
    for name in ROW_FIELDS:
        if name in row:
            problem = _field_problem(name, row[name], n_points, row)
            if problem:
                raise Corri2pError(f"{where}: field {name!r}: {problem}")
    fields = tuple(f for f in ROW_FIELDS if f in row)
    expected = first if first is not None else (
        tuple(f for f in ROW_FIELDS if f in {"T_est", *declared}) if declared is not None
        else None)
    if expected is not None and fields != expected:
        missing = sorted(set(expected) - set(fields))
        extra = sorted(set(fields) - set(expected))
        what = "declared by its pipeline" if first is None else "of its first pair"
        raise Corri2pError(
            f"{where}: " + (f"field {missing[0]!r} is missing" if missing else
                            f"field {extra[0]!r} is not") + f" among the fields {what} "
            f"({', '.join(expected)}); a field is in every row of a method or in none")
    return fields


def check_contract(method: Method, train_confs: Mapping[str, DictConfig | Mapping[str, Any]],
                   test_file: str | Path,
                   options: Mapping[str, Any] | None = None, device: str = "cpu",
                   score: bool = True) -> tuple[str, ...]:
    """The contract of a method checked before its networks train: its networks, built
    untrained from ``train_confs`` (role -> training config), and its pipeline run on the
    first test pair, the row checked (:func:`check_row`), the predictions file written and
    (with ``score``: the harness, which scores on this test file) scored; return the row's
    fields. A violation raises one line naming the method, the field
    or the step (network, model statistics, pipeline, scoring)."""
    import tempfile

    from omegaconf import OmegaConf

    from ..eval.predictions import read_predictions
    from ..eval.score import score_predictions

    torch.manual_seed(0)
    networks = {}
    for role, tconf in train_confs.items():
        conf = OmegaConf.to_container(tconf, resolve=True) if isinstance(tconf, DictConfig) \
            else dict(tconf)
        try:
            net = method.family.build(OmegaConf.create(conf["model"]))
        except Exception as e:
            e.add_note(f"while building the {role} of method {method.name} (its family's "
                       "build(model_conf))")
            raise
        if not isinstance(net, torch.nn.Module) or not hasattr(net, "image_hw"):
            raise Corri2pError(f"method {method.name}: {role}: build(model_conf) must give an "
                               "nn.Module with image_hw (docs/ADDING_A_METHOD.md)")
        networks[role] = (net, conf)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "contract.h5"
        task = PredictTask(method, {}, out, options, networks=networks)
        predict_group([task], test_file, device=device, max_pairs=1)
        if score:
            try:
                score_predictions(read_predictions(out), test_file, 1)
            except Corri2pError as e:
                raise Corri2pError(f"method {method.name}: its predictions cannot be scored: "
                                   f"{e}") from e
        with h5py.File(out, "r") as h:
            return tuple(k for k in h if k != "pair_id")
