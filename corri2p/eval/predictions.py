"""The predictions file (``docs/FORMAT.md``, predictions_version 1): what a method predicts for
each test pair, written by pass one and scored by pass two (``corri2p.eval.score``).

Only ``pair_id`` and ``T_est`` are required, so any outside method can be scored:

================== ================ ========= ===============================================
field              shape            dtype     meaning
================== ================ ========= ===============================================
pair_id            (M,)             str       test pair id (``test.h5``)
T_est              (M, 4, 4)        float64   estimated T_cam_pc; NaN where no estimate
valid              (M,)             bool      the solver returned a pose (default: finite)
time_net_s         (M,)             float64   network time per pair (s)
time_solver_s      (M,)             float64   pose-solver time per pair (s)
num_corr           (M,)             int32     correspondences / points given to the solver
num_inliers        (M,)             int32     solver inliers
pc_overlap         (M,) vlen        uint8     predicted in-overlap flag of each test point
img_overlap        (M, h, w)        uint8     predicted overlap cells on the output grid
corr_point_index   (M,) vlen        int32     point index (into the test pair) of each match
corr_uv            (M,) vlen        float32   its matched pixel, flattened (u0, v0, u1, ...)
================== ================ ========= ===============================================

Grid fields (``img_overlap``, ``corr_uv``) use the output grid at stride ``grid_stride`` (file
attribute, required with them): its intrinsics are ``scale_intrinsics(K, 1 / grid_stride)`` of
the test image. The reader checks every field's shape and type and refuses a malformed one with
an :class:`~corri2p.errors.InputError` naming the field.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import InputError
from ..filehash import test_set_digest
from ..safewrite import h5_output

__all__ = ["PREDICTIONS_VERSION", "Predictions", "Limits", "read_predictions",
           "write_predictions", "test_set_fingerprint", "recorded_test_set", "checked_test_set",
           "restrict", "limits_of"]

PREDICTIONS_VERSION = 1
SCALARS = {"valid": np.bool_, "time_net_s": np.float64, "time_solver_s": np.float64,
           "num_corr": np.int32, "num_inliers": np.int32}
VLEN = {"pc_overlap": np.uint8, "corr_point_index": np.int32, "corr_uv": np.float32}


@dataclass(frozen=True)
class Limits:
    """What a predictions file of a test set can hold, checked from its metadata before any
    of its data is read (a small file can declare huge compressed datasets): at most
    ``pairs`` pairs (the test set's), ``points`` points per pair and ``pixels`` image pixels.
    None: unbounded (a file of one's own)."""

    pairs: int | None = None
    points: int | None = None
    pixels: int | None = None


MAX_ID_BYTES = 1024  # a fixed-length pair id longer than this is no pair id


def limits_of(test_file: str | Path) -> Limits:
    """The :class:`Limits` of the test pair file ``test_file`` (from its metadata)."""
    test_file = Path(test_file)
    try:
        with h5py.File(test_file, "r") as t:
            n = int(t["pair_id"].shape[0])
            points = int(t["points"].shape[1])
            h, w = (int(x) for x in t["image"].shape[1:3])
    except (OSError, KeyError, ValueError, IndexError) as e:
        raise InputError(test_file, f"not a readable test pair file ({e})") from None
    return Limits(n, points, h * w)


@dataclass
class Predictions:
    """A predictions file in memory; optional fields are None when absent."""

    pair_id: list[str]
    T_est: np.ndarray
    valid: np.ndarray
    attrs: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)  # every optional field present
    path: str = "predictions"  # the file it was read from (for error messages)

    def index(self) -> dict[str, int]:
        return {p: i for i, p in enumerate(self.pair_id)}


def restrict(pred: Predictions, pair_ids: list[str]) -> Predictions:
    """``pred`` with only the pairs of ``pair_ids`` (in ``pred``'s order): a file of every
    test pair scored as a run of the first ``n`` (``max_test_pairs``)."""
    from dataclasses import replace

    keep = set(pair_ids)
    rows = [i for i, p in enumerate(pred.pair_id) if p in keep]
    extra = {k: v[rows] if isinstance(v, np.ndarray) else [v[i] for i in rows]
             for k, v in pred.extra.items()}
    return replace(pred, pair_id=[pred.pair_id[i] for i in rows], T_est=pred.T_est[rows],
                   valid=pred.valid[rows], extra=extra)


def test_set_fingerprint(test_file: str | Path) -> str:
    """The identity of a test set, from its content only: sha256 (hex) of its pair ids, each
    followed by a newline (UTF-8), then its frozen poses ``T_cam_pc`` as little-endian float64
    in C order (:func:`corri2p.filehash.test_set_digest`), and for a derived test set its
    ``derivation`` attribute; no other attribute is hashed, so the
    recorded one (:func:`recorded_test_set`) does not change it. A predictions file carries it
    as the ``test_set`` attribute (docs/FORMAT.md computes it with plain h5py); a file of
    another test set (other pairs or other poses) has another one."""
    test_file = Path(test_file)
    try:
        with h5py.File(test_file, "r") as t:
            ids = [s.decode() if isinstance(s, bytes) else str(s) for s in t["pair_id"][:]]
            T = np.asarray(t["T_cam_pc"][:], dtype="<f8")
            derivation = t.attrs.get("derivation")
    except (OSError, KeyError) as e:
        raise InputError(test_file, f"not a readable test pair file ({e})") from None
    if isinstance(derivation, bytes):
        derivation = derivation.decode()
    return test_set_digest(ids, T, None if derivation is None else str(derivation))


def recorded_test_set(test_file: str | Path) -> str | None:
    """The ``test_set`` root attribute the prep recorded in ``test_file`` (its
    :func:`test_set_fingerprint` when written), or None for a file without one."""
    test_file = Path(test_file)
    try:
        with h5py.File(test_file, "r") as t:
            value = t.attrs.get("test_set")
    except OSError as e:
        raise InputError(test_file, f"not a readable test pair file ({e})") from None
    if value is None:
        return None
    return value.decode() if isinstance(value, bytes) else str(value)


def checked_test_set(test_file: str | Path) -> str:
    """:func:`test_set_fingerprint` of ``test_file``, refusing (:class:`InputError` naming the
    file) one whose recorded ``test_set`` disagrees with its content: pairs or poses changed
    after the prep (a tampered or stale file)."""
    want = test_set_fingerprint(test_file)
    have = recorded_test_set(test_file)
    if have is not None and have != want:
        raise InputError(test_file, f"its recorded test_set ({have[:12]}...) is not the "
                         f"fingerprint of its pairs and poses ({want[:12]}...): the file was "
                         "changed after it was prepared; prepare it again")
    return want


def write_predictions(path: str | Path, rows: list[Mapping[str, Any]],
                      attrs: Mapping[str, Any]) -> Path:
    """Write predictions (a list of per-pair dicts) to ``path`` in one go."""
    path = Path(path)
    with h5_output(path, partial=False) as h:  # a refused write: WriteError, no file left
        _fill_predictions(h, rows, attrs)
    return path


def _fill_predictions(h: h5py.File, rows: list[Mapping[str, Any]],
                      attrs: Mapping[str, Any]) -> None:
    M = len(rows)
    h.create_dataset("pair_id", data=np.array([r["pair_id"] for r in rows], dtype=object),
                     dtype=h5py.string_dtype())
    T = np.stack([np.asarray(r["T_est"], np.float64) for r in rows]) if M else np.zeros(
        (0, 4, 4))
    h.create_dataset("T_est", data=T)
    for name, dt in SCALARS.items():
        if M and all(name in r for r in rows):
            h.create_dataset(name, data=np.array([r[name] for r in rows], dtype=dt))
    for name, dt in VLEN.items():
        if M and all(name in r for r in rows):
            ds = h.create_dataset(name, (M,), dtype=h5py.vlen_dtype(dt))
            for i, r in enumerate(rows):
                ds[i] = np.asarray(r[name], dtype=dt).reshape(-1)
    if M and all("img_overlap" in r for r in rows):
        h.create_dataset("img_overlap", data=np.stack(
            [np.asarray(r["img_overlap"], np.uint8) for r in rows]), compression="gzip")
    h.attrs["predictions_version"] = PREDICTIONS_VERSION
    for k, v in attrs.items():
        h.attrs[k] = json.dumps(v, sort_keys=True, default=str) if isinstance(
            v, (dict, list, tuple)) else v


def _int_attr(path: Path, h: h5py.File, name: str, default: int | None) -> int | None:
    if name not in h.attrs:
        return default
    v = h.attrs[name]
    v = v.decode() if isinstance(v, bytes) else v
    try:
        as_float = float(v)
    except (TypeError, ValueError):
        raise InputError(path, f"attribute {name}={v!r} is not an integer") from None
    if not np.isfinite(as_float) or as_float != int(as_float):
        raise InputError(path, f"attribute {name}={v!r} is not an integer")
    return int(as_float)


def _check_members(path: Path, h: h5py.File) -> None:
    """Every member of the file's root is its own data: no soft or external link, no
    external storage, no virtual dataset (which would read other files, that can change while
    the submitted file's checksum stays the same). Checked without following a link."""
    for name in h:
        link = h.get(name, getlink=True)
        if not isinstance(link, h5py.HardLink):
            where = getattr(link, "filename", None) or getattr(link, "path", "")
            raise InputError(path, f"{name}: a {type(link).__name__} (to {where}); a "
                                   "predictions file holds its own data, links are refused")
        obj = h[name]
        if isinstance(obj, h5py.Dataset):
            if obj.is_virtual:
                raise InputError(path, f"{name}: a virtual dataset (reads other files); "
                                       "refused")
            if obj.external:
                raise InputError(path, f"{name}: stored in external files; refused")


def _numeric(path: Path, name: str, ds: h5py.Dataset, kinds: str = "fiu") -> None:
    if ds.dtype.kind not in kinds:
        raise InputError(path, f"{name}: dtype {ds.dtype} is not numeric (numbers are stored "
                               "as numbers, not text)")


def _check_layout(path: Path, h: h5py.File, limits: Limits) -> int:
    """Shapes and dtypes of the fields, from the metadata only, against ``limits``; returns
    M, the number of predicted pairs."""
    for name in ("pair_id", "T_est"):
        if name not in h:
            raise InputError(path, f"not a predictions file: no {name!r} dataset")
        if not isinstance(h[name], h5py.Dataset):
            raise InputError(path, f"{name}: not a dataset")
    ids = h["pair_id"]
    if ids.ndim != 1:
        raise InputError(path, f"pair_id has shape {ids.shape}, expected (M,)")
    M = int(ids.shape[0])
    if limits.pairs is not None and M > limits.pairs:
        raise InputError(path, f"pair_id declares {M} pairs; the test set has {limits.pairs}")
    if h5py.check_string_dtype(ids.dtype) is None and ids.dtype.kind not in "SU":
        raise InputError(path, f"pair_id: dtype {ids.dtype}, expected strings")
    if ids.dtype.kind in "SU" and ids.dtype.itemsize > MAX_ID_BYTES:
        raise InputError(path, f"pair_id: strings of {ids.dtype.itemsize} bytes; a pair id "
                               f"has at most {MAX_ID_BYTES}")
    T = h["T_est"]
    if T.shape != (M, 4, 4):
        raise InputError(path, f"T_est has shape {T.shape}, expected ({M}, 4, 4)")
    _numeric(path, "T_est", T)
    for name in [*SCALARS, "img_overlap", *VLEN]:
        if name not in h:
            continue
        ds = h[name]
        if not isinstance(ds, h5py.Dataset):
            raise InputError(path, f"{name}: not a dataset")
        base = h5py.check_vlen_dtype(ds.dtype)
        if name in VLEN:
            per_pair = (limits.points or 0) * (2 if name == "corr_uv" else 1)
            if ds.ndim == 2 and ds.shape[0] == M and base is None:
                if limits.points is not None and ds.shape[1] > per_pair:
                    raise InputError(path, f"{name}: {ds.shape[1]} values per pair; a test "
                                           f"pair has {limits.points} points")
                _numeric(path, name, ds, "fiub")
            elif ds.shape != (M,) or base is None:
                raise InputError(path, f"{name}: shape {ds.shape} of {ds.dtype}, expected "
                                       f"({M},) variable-length arrays")
            elif base.kind not in "fiub":
                raise InputError(path, f"{name}: entries of dtype {base} are not numeric")
            continue
        if name == "img_overlap":
            if ds.ndim != 3 or ds.shape[0] != M:
                raise InputError(path, f"img_overlap: shape {ds.shape}, expected ({M}, h, w)")
            if limits.pixels is not None and ds.shape[1] * ds.shape[2] > limits.pixels:
                raise InputError(path, f"img_overlap: a {ds.shape[1]}x{ds.shape[2]} grid is "
                                       "larger than the test images")
            _numeric(path, name, ds, "iub")
            continue
        if ds.shape != (M,):
            raise InputError(path, f"{name}: malformed (shape {ds.shape}, expected ({M},))")
        _numeric(path, name, ds, "fiub")
    return M


def _read_field(path: Path, h: h5py.File, name: str, M: int) -> Any:
    """One optional field, checked: shape (M,) of its kind for the per-pair scalars, M 1-D
    arrays for the variable-length fields, (M, h, w) for img_overlap."""
    ds = h[name]
    if not isinstance(ds, h5py.Dataset):
        raise InputError(path, f"{name}: not a dataset")
    try:
        if name in VLEN:
            if ds.ndim == 2 and len(ds) == M:  # a fixed-size (M, n) array: rows of one length
                values = list(np.asarray(ds[()]))
            elif ds.shape != (M,):
                raise ValueError(f"shape {ds.shape}, expected ({M},) variable-length arrays")
            else:
                values = [np.asarray(x) for x in ds[:]]
            kind = "iub" if name != "corr_uv" else "fiu"
            for x in values:
                if x.ndim != 1 or (x.size and x.dtype.kind not in kind):
                    raise ValueError(f"an entry of dtype {x.dtype} and shape {x.shape}")
            return values
        data = ds[()]
        if name == "img_overlap":
            if data.ndim != 3 or len(data) != M or data.dtype.kind not in "iub":
                raise ValueError(f"shape {data.shape} of dtype {data.dtype}, expected "
                                 f"({M}, h, w) of 0/1")
            return data
        if data.shape != (M,):
            raise ValueError(f"shape {data.shape}, expected ({M},)")
        if data.dtype.kind not in "fiub":
            raise ValueError(f"dtype {data.dtype}")
        if name in ("valid", "num_corr", "num_inliers"):
            if data.dtype.kind == "f":  # integral floats (0.0 / 1.0, counts) are accepted
                if not (np.isfinite(data).all() and (data == np.round(data)).all()):
                    raise ValueError("non-integral values")
                data = data.astype(np.int64)
        if name in ("num_corr", "num_inliers") and (data < 0).any():
            raise ValueError("negative counts")
        if name == "valid" and not np.isin(data, (0, 1)).all():
            raise ValueError("values other than 0 / 1")
        return data
    except (ValueError, TypeError, OSError) as e:
        raise InputError(path, f"{name}: malformed ({e})") from None


def read_predictions(path: str | Path, limits: Limits | None = None) -> Predictions:
    """Read and validate a predictions file; errors name the file, the field and the problem.

    Read defensively (a submission is data from outside): links, external storage and virtual
    datasets are refused, and every field's shape and dtype is checked against ``limits``
    (the test set's, :func:`limits_of`) from the metadata before any data is read. A ``T_est``
    entirely NaN is "no estimate"; any other non-finite entry makes the pose malformed
    (scored as a failure counted by reason, :mod:`corri2p.eval.score`)."""
    path = Path(path)
    limits = limits or Limits()
    if not path.is_file():
        raise InputError(path, "no such predictions file")
    try:
        h = h5py.File(path, "r")
    except OSError:
        raise InputError(path, "not an HDF5 file") from None
    with h:
        _check_members(path, h)
        _check_layout(path, h, limits)
        version = _int_attr(path, h, "predictions_version", PREDICTIONS_VERSION)
        if version != PREDICTIONS_VERSION:
            raise InputError(path, f"predictions_version {version}; this corri2p reads "
                                   f"{PREDICTIONS_VERSION}")
        try:
            ids = [s.decode() if isinstance(s, bytes) else str(s) for s in h["pair_id"][:]]
            T = np.asarray(h["T_est"][:], dtype=np.float64)
        except (ValueError, TypeError, OSError) as e:
            raise InputError(path, f"pair_id / T_est: malformed ({e})") from None
        if T.shape != (len(ids), 4, 4):
            raise InputError(path, f"T_est has shape {T.shape}, expected ({len(ids)}, 4, 4)")
        if len(set(ids)) != len(ids):
            raise InputError(path, "duplicate pair ids")
        M = len(ids)
        estimated = ~np.isnan(T).all(axis=(1, 2))  # all NaN: no estimate (other: malformed)
        fields = {name: _read_field(path, h, name, M)
                  for name in [*SCALARS, "img_overlap", *VLEN] if name in h}
        valid = (fields.pop("valid").astype(bool) & estimated) if "valid" in fields else \
            estimated
        extra: dict[str, Any] = fields
        if ("corr_uv" in extra) != ("corr_point_index" in extra):
            raise InputError(path, "corr_uv and corr_point_index come together")
        if "corr_uv" in extra:
            for i, (idx, uv) in enumerate(zip(extra["corr_point_index"], extra["corr_uv"])):
                if uv.size != 2 * idx.size:
                    raise InputError(path, f"corr_uv of {ids[i]} has {uv.size} values for "
                                           f"{idx.size} matches (2 per match)")
                if idx.size and idx.min() < 0:
                    raise InputError(path, f"corr_point_index of {ids[i]} is negative")
                if not np.isfinite(uv).all():
                    raise InputError(path, f"corr_uv of {ids[i]} is not finite")
        grid = any(k in extra for k in ("img_overlap", "corr_uv"))
        stride = _int_attr(path, h, "grid_stride", None)
        if grid and stride is None:
            raise InputError(path, "grid fields (img_overlap / corr_uv) need the grid_stride "
                                   "attribute (pixels per grid cell)")
        if stride is not None and stride <= 0:
            raise InputError(path, f"grid_stride={stride} must be a positive integer")
        attrs = {}
        for k, v in h.attrs.items():
            v = v.decode() if isinstance(v, bytes) else v
            if isinstance(v, str) and v[:1] in "[{":
                try:
                    v = json.loads(v)
                except json.JSONDecodeError:
                    pass
            attrs[k] = v.item() if isinstance(v, np.generic) else v
        if stride is not None:
            attrs["grid_stride"] = stride
    return Predictions(ids, T, valid, attrs, extra, str(path))
