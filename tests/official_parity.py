"""Our ``official`` networks against the official CorrI2P / DeepI2P modules (``pytest -m
official``; docs/METHODS.md "Parity with the official code").

No official code is in this repository: the tests import it from a checkout named by
``CORRI2P_OFFICIAL_CORRI2P`` (rsy6318/CorrI2P) or ``CORRI2P_OFFICIAL_DEEPI2P``
(lijx10/DeepI2P), with two stand-ins of ours for what a CPU lacks:

- ``index_max.forward_cuda_shared_mem(features, segment, M)``, SO-Net's CUDA op: for each
  channel and cluster the index of the point with the largest feature
  (:func:`index_max_cpu`);
- ``torchvision.models.utils.load_state_dict_from_url`` where torchvision (or that old module)
  is missing: the official image encoders import it for ImageNet weights that are not used
  here.

:func:`official_modules` makes them importable for the duration of a ``with`` and removes
every module it imported afterwards. :func:`map_weights` copies our network's weights into the
official one by a table of module prefixes (:data:`CORRI2P_PREFIXES`,
:data:`DEEPI2P_PREFIXES`) and, within a prefix, tensor by tensor in registration order, each of
the same shape; a tensor left over on either side, other than the official extras that do not
change the function (the ResNet's unused ``fc``, a convolution bias in front of a BatchNorm,
set to 0 as ours has none), fails the mapping.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import types
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
from torch import nn

ENV = {"corri2p": "CORRI2P_OFFICIAL_CORRI2P", "deepi2p": "CORRI2P_OFFICIAL_DEEPI2P"}
# a file of each checkout the tests import (to tell a checkout from another folder)
MARKER_FILE = {"corri2p": "pointnet2.py", "deepi2p": "models/networks_united.py"}


def checkout(which: str) -> Path | None:
    """The official checkout named by ``ENV[which]``, or None where the variable is unset."""
    value = os.environ.get(ENV[which], "")
    return Path(value).expanduser().resolve() if value else None


def skip_reason(which: str) -> str:
    """Why the parity test of ``which`` cannot run here ("" when it can)."""
    root = checkout(which)
    repo = {"corri2p": "rsy6318/CorrI2P", "deepi2p": "lijx10/DeepI2P"}[which]
    if root is None:
        return (f"{ENV[which]} is not set: point it at a checkout of {repo} to compare our "
                f"network with the official one")
    if not (root / MARKER_FILE[which]).is_file():
        return f"{ENV[which]}={root} is not a checkout of {repo} (no {MARKER_FILE[which]})"
    return ""


def index_max_cpu(features: torch.Tensor, segment: torch.Tensor, num_segments: int
                  ) -> torch.Tensor:
    """Stand-in of SO-Net's ``index_max.forward_cuda_shared_mem``: ``out[b, c, m]`` the lowest
    index ``n`` with ``segment[b, n] == m`` and ``features[b, c, n]`` the largest of its
    cluster (0 for an empty cluster: the official code multiplies those by 0). (B, C, N),
    (B, N) int -> (B, C, M) int32."""
    B, C, N = features.shape
    seg = segment.long()[:, None, :].expand(B, C, N)
    best = features.new_full((B, C, num_segments), float("-inf")).scatter_reduce(
        2, seg, features, reduce="amax", include_self=True)
    is_best = features == torch.gather(best, 2, seg)
    index = torch.arange(N, device=features.device).expand(B, C, N)
    first = torch.full((B, C, num_segments), N, dtype=torch.long, device=features.device)
    first = first.scatter_reduce(2, seg, torch.where(is_best, index, N), reduce="amin",
                                 include_self=True)
    return torch.where(first == N, 0, first).int()


def _stub_modules() -> dict[str, types.ModuleType]:
    stubs: dict[str, types.ModuleType] = {}
    index_max = types.ModuleType("index_max")
    index_max.forward_cuda_shared_mem = index_max_cpu  # type: ignore[attr-defined]
    index_max.forward_cuda = index_max_cpu  # type: ignore[attr-defined]
    stubs["index_max"] = index_max
    try:
        has_utils = importlib.util.find_spec("torchvision.models.utils") is not None
    except ModuleNotFoundError:
        has_utils = False
    if not has_utils:
        def load_state_dict_from_url(*args, **kwargs):
            raise RuntimeError("the parity test builds the official networks from scratch")

        utils = types.ModuleType("torchvision.models.utils")
        utils.load_state_dict_from_url = load_state_dict_from_url  # type: ignore[attr-defined]
        if importlib.util.find_spec("torchvision") is None:
            tv, models = types.ModuleType("torchvision"), types.ModuleType("torchvision.models")
            tv.models = models  # type: ignore[attr-defined]
            stubs["torchvision"], stubs["torchvision.models"] = tv, models
        models_mod = stubs.get("torchvision.models")
        if models_mod is not None:
            models_mod.utils = utils  # type: ignore[attr-defined]
        stubs["torchvision.models.utils"] = utils
    return stubs


@contextmanager
def official_modules(root: Path) -> Iterator[types.ModuleType]:
    """Import the official modules of the checkout ``root`` (``importlib.import_module``
    inside the ``with``); afterwards every module imported inside it, ``sys.path`` and the
    stand-ins are removed again (both checkouts have modules named ``options`` and
    ``layers_pc``)."""
    stubs = _stub_modules()  # (may import a real torchvision: it stays imported)
    saved_path, before = list(sys.path), set(sys.modules)
    stubs = {k: v for k, v in stubs.items() if k not in sys.modules}
    sys.path.insert(0, str(root))
    sys.modules.update(stubs)
    try:
        yield importlib
    finally:
        sys.path[:] = saved_path
        for name in set(sys.modules) - before:
            del sys.modules[name]


# --- weight mapping -------------------------------------------------------------------------

def _leaves(module: nn.Module, prefix: str) -> list[tuple[str, torch.Tensor]]:
    """The parameters and buffers of ``module`` under ``prefix`` (``""``: all), in
    registration order (per submodule: its parameters, then its buffers)."""
    sub = module.get_submodule(prefix) if prefix else module
    out = []
    for name, m in sub.named_modules(prefix=prefix):
        for pname, p in m.named_parameters(recurse=False):
            out.append((f"{name}.{pname}" if name else pname, p))
        for bname, b in m.named_buffers(recurse=False):
            if b is not None:
                out.append((f"{name}.{bname}" if name else bname, b))
    return out


def _extras(official: nn.Module, ignore: tuple[str, ...]) -> set[str]:
    """The official tensors that need no counterpart: those under an ``ignore`` prefix, and
    the bias of a convolution whose next module (in registration order) is a BatchNorm (ours
    has none there; set to 0 it changes nothing)."""
    extras = {n for n, _ in _leaves(official, "") if n.startswith(ignore)}
    mods = list(official.named_modules())
    for (name, m), (_, nxt) in zip(mods, mods[1:]):
        if isinstance(m, (nn.Conv1d, nn.Conv2d)) and m.bias is not None and isinstance(
                nxt, (nn.BatchNorm1d, nn.BatchNorm2d)):
            extras.add(f"{name}.bias")
    return extras


class MappingError(AssertionError):
    """Our weights cannot be mapped one-to-one into the official network."""


def map_weights(ours: nn.Module, official: nn.Module, prefixes: list[tuple[str, str]],
                ignore: tuple[str, ...] = ()) -> dict[str, str]:
    """Copy ``ours``' parameters and buffers into ``official`` (see the module doc); returns
    the mapping ours -> official. Raises :class:`MappingError` naming what is left over or
    differs in shape."""
    extras = _extras(official, ignore)
    mapping: dict[str, str] = {}
    taken: set[str] = set()
    for mine, theirs in prefixes:
        a = _leaves(ours, mine)
        b = [(n, t) for n, t in _leaves(official, theirs) if n not in extras and n not in taken]
        if len(a) != len(b):
            raise MappingError(f"{mine or '<root>'} -> {theirs or '<root>'}: {len(a)} tensors "
                               f"here, {len(b)} there:\n  ours {[n for n, _ in a]}\n  "
                               f"official {[n for n, _ in b]}")
        for (na, ta), (nb, tb) in zip(a, b):
            if na in mapping:
                raise MappingError(f"{na} mapped twice (to {mapping[na]} and {nb})")
            if ta.shape != tb.shape:
                raise MappingError(f"{na} {tuple(ta.shape)} -> {nb} {tuple(tb.shape)}: shapes "
                                   "differ")
            mapping[na] = nb
            taken.add(nb)
    left_ours = [n for n, _ in _leaves(ours, "") if n not in mapping]
    left_theirs = [n for n, _ in _leaves(official, "") if n not in taken and n not in extras]
    if left_ours or left_theirs:
        raise MappingError(f"not mapped: ours {left_ours[:8]} ({len(left_ours)}), official "
                           f"{left_theirs[:8]} ({len(left_theirs)})")
    state = dict(_leaves(official, ""))
    mine = dict(_leaves(ours, ""))
    with torch.no_grad():
        for na, nb in mapping.items():
            state[nb].copy_(mine[na])
        for n in extras:
            if n.endswith(".bias") and not n.startswith(ignore):
                state[n].zero_()
    return mapping


def randomise(model: nn.Module, seed: int) -> None:
    """Give every BatchNorm random affine parameters and running statistics, and every bias a
    random value (seeded), so that a tensor mapped to the wrong place shows in the outputs (a
    fresh BatchNorm is the identity in eval mode, a fresh bias often 0); then
    :func:`calibrate_batchnorm` gives the statistics a trained network's scale."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm):
                n = m.num_features
                m.weight.copy_(0.5 + torch.rand(n, generator=g))
                m.bias.copy_(0.2 * torch.randn(n, generator=g))
                m.running_mean.copy_(0.1 * torch.randn(n, generator=g))
                m.running_var.copy_(0.5 + torch.rand(n, generator=g))
            elif getattr(m, "bias", None) is not None and isinstance(m.bias, torch.Tensor):
                m.bias.copy_(0.05 * torch.randn(m.bias.shape, generator=g))


def calibrate_batchnorm(model: nn.Module, batch: dict) -> None:
    """Set every BatchNorm's running statistics to its batch statistics on ``batch`` (one
    forward in train mode without dropout, cumulative averages), so that in eval mode the
    activations keep the scale of a trained network's (random statistics blow them up through
    the ResNet's depth, and float32 rounding with them)."""
    bns = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    momenta = [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None
    model.train()
    for m in model.modules():  # dropout off: the statistics of what eval mode computes
        if isinstance(m, nn.modules.dropout._DropoutNd):
            m.eval()
    with torch.no_grad():
        model(batch)
    for m, momentum in zip(bns, momenta):
        m.momentum = momentum
    model.eval()
