"""Derived test sets: a prepared ``test.h5`` under one corruption at one severity
(:mod:`.corruptions`), frozen like the clean one.

``derive_test_set(parent, corruption, severity, seed)`` writes the folder
``data/derived/<parent folder>/<corruption>-s<severity>/`` (``-seed<k>`` appended for a seed
other than 0) with ``test.h5`` (every pair of the parent, in its order, corrupted with
``rng_for(seed, pair_id, "corrupt/<corruption>")``), ``test_poses.csv`` and
``manifest.json``. ``test.h5`` keeps the parent's attributes and adds ``derivation`` (JSON: the
parent folder, its test-set fingerprint and sha256, the corruption, its family, severity and
level, the seed and :data:`DERIVE_VERSION`), which the test-set fingerprint hashes
(:func:`corri2p.filehash.test_set_digest`): every derived set has its own ``test_set``, and
predictions made on one are refused on another, or on the clean set.

It is cached and verified like a prepared folder: a folder whose manifest names the same
derivation and whose files match their checksums is reused; one of another derivation is
refused (``overwrite`` replaces it); the parent is verified against its own manifest first.
The folder is written under its lock (:mod:`corri2p.locks`) and each file under a temporary
name, so two processes deriving the same set wait for each other and an interrupted one
leaves nothing that looks finished.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..data.engine import quick_hash, verify_outputs, write_test_poses
from ..data.pairs import PairFile, PairWriter
from ..errors import Corri2pError
from ..filehash import sha256_file, test_set_digest
from ..locks import folder_lock
from ..logs import get_logger
from ..safewrite import atomic_text
from ..settings import data_dir
from .corruptions import CORRUPTIONS, SEVERITIES, corrupt, corruption

__all__ = ["DERIVE_VERSION", "derive_test_set", "derive_all", "derived_folder", "derivation_of",
           "read_derivation"]

DERIVE_VERSION = 1
# the parent's attributes a derived test.h5 keeps (PairWriter writes the format's own)
_KEPT_ATTRS = ("dataset", "split", "preset", "preset_params", "seed", "source_root", "crop_hw")

log = get_logger(__name__)


def derived_folder(parent: str | Path, name: str, severity: int, seed: int = 0,
                   root: str | Path | None = None) -> Path:
    """Where the derived set of ``parent`` lives: ``<root>/<parent name>/<name>-s<severity>``
    (root: ``data/derived``)."""
    root = Path(root) if root else data_dir() / "derived"
    return root / Path(parent).name / (f"{name}-s{severity}" + (f"-seed{seed}" if seed else ""))


def _parent_manifest(parent: Path) -> dict[str, Any]:
    path = parent / "manifest.json"
    if not (parent / "test.h5").is_file():
        raise Corri2pError(f"{parent}: no test.h5 (a prepared folder: prep/kitti.py or "
                           "prep/nuscenes.py)")
    if not path.is_file():
        raise Corri2pError(f"{path}: missing; a derived set is made from a prepared folder "
                           "whose test.h5 its manifest verifies")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise Corri2pError(f"{path}: not JSON ({e})") from None
    verify_outputs(parent, manifest, only=["test.h5"])
    return manifest


def derivation_of(parent: str | Path, name: str, severity: int, seed: int = 0
                  ) -> dict[str, Any]:
    """The ``derivation`` record of a derived set (the parent verified first)."""
    parent = Path(parent)
    c = corruption(name)
    if severity not in SEVERITIES:
        raise Corri2pError(f"severity must be one of {SEVERITIES} (0 is the clean set itself); "
                           f"got {severity}")
    manifest = _parent_manifest(parent)
    with PairFile(parent / "test.h5") as f:
        parent_set = str(f.attrs.get("test_set", ""))
    return {"derive_version": DERIVE_VERSION, "parent": parent.name,
            "parent_test_set": parent_set,
            "parent_sha256": manifest.get("checksums", {}).get("test.h5", ""),
            "corruption": c.name, "family": c.family, "severity": int(severity),
            "level": c.level_text(severity), "seed": int(seed)}


def _data_kind(preset_params: Any) -> str:
    """``kitti`` / ``nuscenes`` from a pair file's ``preset_params`` (JSON text)."""
    try:
        return str(json.loads(preset_params).get("dataset", "kitti"))
    except (TypeError, ValueError, AttributeError):
        return "kitti"


def _text(derivation: dict[str, Any]) -> str:
    return json.dumps(derivation, sort_keys=True, separators=(",", ":"))


def read_derivation(test_file: str | Path) -> dict[str, Any] | None:
    """The ``derivation`` of a test file (None for a clean one)."""
    with PairFile(test_file) as f:
        d = f.attrs.get("derivation")
    return None if d is None else json.loads(d) if isinstance(d, str) else dict(d)


def _reusable(out: Path, fingerprint: str, overwrite: bool) -> bool:
    manifest = out / "manifest.json"
    if not manifest.is_file():
        if out.is_dir() and any(out.glob("*.h5")) and not overwrite:
            raise Corri2pError(f"{out}: holds files but no manifest.json; pass --overwrite to "
                               "derive it again")
        return False
    try:
        done = json.loads(manifest.read_text())
    except json.JSONDecodeError:
        done = {}
    if done.get("fingerprint") != fingerprint:
        if overwrite:
            return False
        raise Corri2pError(f"{out}: holds another derived set ({done.get('derivation')}); pass "
                           "--overwrite to replace it, or choose another --out")
    try:
        verify_outputs(out, done)
    except Corri2pError:
        if not overwrite:
            raise
        return False
    return True


def derive_test_set(parent: str | Path, name: str, severity: int, seed: int = 0,
                    out: str | Path | None = None, overwrite: bool = False,
                    progress: bool = True) -> Path:
    """Derive (or reuse) the test set of ``parent`` under ``name`` at ``severity`` (module
    doc); returns its folder."""
    from tqdm import tqdm

    parent = Path(parent)
    derivation = derivation_of(parent, name, severity, seed)
    text = _text(derivation)
    fingerprint = test_set_digest([], np.zeros((0, 4, 4)), text)  # of the derivation alone
    out = Path(out) if out else derived_folder(parent, name, severity, seed)
    with folder_lock(out, f"deriving {name} severity {severity}"):
        if _reusable(out, fingerprint, overwrite):
            return out
        for f in ("test.h5", "test_poses.csv", "manifest.json"):
            (out / f).unlink(missing_ok=True)
        with PairFile(parent / "test.h5") as src:
            attrs = {k: src.attrs[k] for k in _KEPT_ATTRS if k in src.attrs}
            kind = _data_kind(attrs.get("preset_params"))
            H, W = (int(v) for v in src.attrs["image_hw"])
            N = int(src.attrs["num_points"])
            ids, poses = [], []
            with PairWriter(out / "test.h5", (H, W), N, {**attrs, "derivation": text}) as w:
                for i in tqdm(range(len(src)), desc=f"derive {name} s{severity}", unit="pair",
                              disable=None if progress else True, leave=False):
                    pair = corrupt(src[i], name, severity, seed, kind)
                    w.append(pair)
                    ids.append(str(pair["pair_id"]))
                    poses.append(np.asarray(pair["T_cam_pc"], np.float64))
                w.attrs["test_set"] = test_set_digest(ids, np.asarray(poses), text)
        files = [out / "test.h5", write_test_poses(out)]
        manifest = {"tool_version": f"corri2p {__version__}", "fingerprint": fingerprint,
                    "derivation": derivation, "parent": str(parent),
                    "counts": {"test": len(ids)},
                    "checksums": {p.name: sha256_file(p) for p in files},
                    "sizes": {p.name: p.stat().st_size for p in files},
                    "quick_checksums": {p.name: quick_hash(p) for p in files}}
        atomic_text(out / "manifest.json", json.dumps(manifest, indent=2))
    log.info("%s: %s at severity %d (%s), %d pairs", out, name, severity,
             derivation["level"], len(ids))
    return out


def derive_all(parent: str | Path, names: Iterable[str] = (), severities: Iterable[int] = (),
               seed: int = 0, root: str | Path | None = None, overwrite: bool = False
               ) -> list[Path]:
    """Every derived set of ``names`` (default: all) x ``severities`` (default: 1, 2, 3)."""
    names = list(names) or list(CORRUPTIONS)
    out = []
    for n in names:
        for s in list(severities) or list(SEVERITIES):
            out.append(derive_test_set(parent, n, s, seed,
                                       derived_folder(parent, n, s, seed, root), overwrite))
    return out
