"""The prepared-pair HDF5 format (``docs/FORMAT.md``, format_version 1): writer, reader, Dataset.

One file per split holds M image / point-cloud pairs, one HDF5 dataset per field with the pair
index first and one chunk per pair, so that reading one random pair touches one chunk per field.

Fields (pair index first):

========== ============== ======= ==========================================================
name        shape          dtype   meaning
========== ============== ======= ==========================================================
pair_id     (M,)           str     e.g. ``kitti/09/000123/image_2``
image       (M, H, W, 3)   uint8   RGB image
K           (M, 3, 3)      float64 intrinsics of exactly that image
points      (M, N, 3)      float32 the cloud in its own, randomly transformed frame ``pc``
intensity   (M, N)         float32 reflectance in [0, 1]
normals     (M, N, 3)      float32 unit normals in frame ``pc`` (zeros where none)
T_cam_pc    (M, 4, 4)      float64 ``X_cam = R X_pc + t``: ground truth of the pair
source      (M,)           str     where the pair came from (frame files, JSON)
========== ============== ======= ==========================================================
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__, exact
from ..errors import InputError
from ..geometry import (
    crop_intrinsics,
    random_ground_plane_transform,
    rng_for,
    se3_inverse,
    transform_points,
)
from ..safewrite import h5_unraisable, release_h5, write_error

# the random ground-plane transform of every pair (prep), as the leaderboards state it
PERTURBATION = "yaw U(-2π, 2π) about camera y; tx, tz U(-10, 10) m; ty = 0"

__all__ = [
    "PERTURBATION",
    "FORMAT_VERSION",
    "FIELDS",
    "PairWriter",
    "PairFile",
    "write_pairs",
    "PairDataset",
    "centre_crop_offset",
]

FORMAT_VERSION = 1
POINT_SUBSETS = ("fixed", "per_read")

# name -> (dtype, per-pair shape given (H, W, N); None marks a string field)
FIELDS: dict[str, tuple[Any, Any]] = {
    "pair_id": (None, lambda H, W, N: ()),
    "image": (np.uint8, lambda H, W, N: (H, W, 3)),
    "K": (np.float64, lambda H, W, N: (3, 3)),
    "points": (np.float32, lambda H, W, N: (N, 3)),
    "intensity": (np.float32, lambda H, W, N: (N,)),
    "normals": (np.float32, lambda H, W, N: (N, 3)),
    "T_cam_pc": (np.float64, lambda H, W, N: (4, 4)),
    "source": (None, lambda H, W, N: ()),
}
REQUIRED_ATTRS = ("format_version", "dataset", "split", "preset", "seed")


def _str_dtype():
    return h5py.string_dtype(encoding="utf-8")


class PairWriter:
    """Append pairs to a new pair file; the file appears under its final name only on
    :meth:`close` (written as ``<name>.partial`` and renamed atomically), so an interrupted
    writer never leaves a truncated file that looks finished.

    Args:
        path: final file path (``train.h5`` / ``test.h5``).
        image_hw: (H, W) of every stored image.
        num_points: N, points per pair.
        attrs: file attributes (dataset, split, preset, seed, ... ; see FORMAT.md).
        compression: HDF5 filter for images (``"lzf"``, ``"gzip"`` or None).
    """

    def __init__(
        self,
        path: str | Path,
        image_hw: tuple[int, int],
        num_points: int,
        attrs: Mapping[str, Any],
        compression: str | None = None,
    ):
        self.path = Path(path)
        self.tmp_path = self.path.with_name(self.path.name + ".partial")
        self.H, self.W = int(image_hw[0]), int(image_hw[1])
        self.N = int(num_points)
        self.attrs = dict(attrs)
        self.count = 0
        try:
            self._h5 = h5py.File(self.tmp_path, "w", rdcc_nbytes=0)
        except OSError as e:
            raise write_error(self.path, e) or e from None
        with self._failing():
            for name, (dtype, shape_fn) in FIELDS.items():
                shape = shape_fn(self.H, self.W, self.N)
                self._h5.create_dataset(
                    name,
                    shape=(0,) + shape,
                    maxshape=(None,) + shape,
                    dtype=_str_dtype() if dtype is None else dtype,
                    chunks=(1,) + shape if shape else (1024,),
                    compression=compression if name == "image" else None,
                )

    @contextmanager
    def _failing(self) -> Iterator[None]:
        """A refused write (disk full, file-size limit) in the block, raised or met where h5py
        closes an object (:func:`~corri2p.safewrite.h5_unraisable`): the partial file is
        released and removed, and :class:`~corri2p.errors.WriteError` names the file."""
        try:
            with h5_unraisable(self.path):
                yield
        except (OSError, RuntimeError) as e:
            err = write_error(self.path, e)
            if err is None:
                raise
            self.abort()
            raise err from None

    def append(self, pair: Mapping[str, Any]) -> None:
        """Append one pair (a mapping with every field of :data:`FIELDS`; ``source`` optional)."""
        values = {}
        for name, (dtype, shape_fn) in FIELDS.items():
            value = pair.get(name, "" if name == "source" else None)
            if value is None:
                raise KeyError(f"pair is missing field {name!r}")
            if dtype is not None:
                value = np.asarray(value, dtype=dtype)
                expected = shape_fn(self.H, self.W, self.N)
                if value.shape != expected:
                    raise ValueError(f"field {name!r} has shape {value.shape}, expected {expected}")
            elif not isinstance(value, str):
                value = json.dumps(value, sort_keys=True)
            values[name] = value
        with self._failing():
            for name, value in values.items():
                ds = self._h5[name]
                ds.resize(self.count + 1, axis=0)
                ds[self.count] = value
                del ds  # closed (and flushed) here, inside the block
        self.count += 1

    def close(self) -> Path:
        """Write the attributes, flush and move the file to its final name."""
        attrs = {
            "format_version": FORMAT_VERSION,
            "tool_version": f"corri2p {__version__}",
            "num_pairs": self.count,
            "image_hw": [self.H, self.W],
            "num_points": self.N,
            **self.attrs,
        }
        with self._failing():
            for key, value in attrs.items():
                if isinstance(value, (dict, list, tuple)) and key not in ("image_hw", "crop_hw"):
                    value = json.dumps(value, sort_keys=True)
                self._h5.attrs[key] = value
            self._h5.close()
            os.replace(self.tmp_path, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the partial file (also one whose writes fail:
        :func:`~corri2p.safewrite.release_h5`)."""
        release_h5(self._h5)
        self.tmp_path.unlink(missing_ok=True)

    def __enter__(self) -> PairWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_pairs(
    path: str | Path,
    pairs: Iterable[Mapping[str, Any]],
    attrs: Mapping[str, Any],
    compression: str | None = None,
) -> Path:
    """Write an iterable of pairs (all of the same image and point sizes) to ``path``."""
    it = iter(pairs)
    first = next(it)
    H, W = np.asarray(first["image"]).shape[:2]
    N = np.asarray(first["points"]).shape[0]
    with PairWriter(path, (H, W), N, attrs, compression) as w:
        w.append(first)
        for p in it:
            w.append(p)
    return Path(path)


def _decode(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, str) and value[:1] in "[{":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


class PairFile:
    """Read a pair file, checking that it is one and that its format_version is known.

    >>> with PairFile("test.h5") as f:  # doctest: +SKIP
    ...     pair = f[0]   # dict of numpy arrays and strings
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "no such pair file")
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as e:
            raise InputError(self.path, f"not an HDF5 file ({e.__class__.__name__})") from e
        attrs = self._h5.attrs
        if "format_version" not in attrs:
            self._h5.close()
            raise InputError(self.path, "not a corri2p pair file (no format_version attribute)")
        version = int(attrs["format_version"])
        if version != FORMAT_VERSION:
            self._h5.close()
            raise InputError(
                self.path,
                f"pair format_version {version}, but this corri2p reads version {FORMAT_VERSION}"
                " (re-run the prep step to rebuild it)",
            )
        missing = [f for f in FIELDS if f not in self._h5] + [
            a for a in REQUIRED_ATTRS if a not in attrs
        ]
        if missing:
            self._h5.close()
            raise InputError(self.path, f"pair file is missing {', '.join(missing)}")
        self.attrs: dict[str, Any] = {k: _decode(v) for k, v in attrs.items()}

    def __len__(self) -> int:
        return int(self._h5["pair_id"].shape[0])

    @property
    def pair_ids(self) -> list[str]:
        return [s.decode() if isinstance(s, bytes) else s for s in self._h5["pair_id"][:]]

    def field(self, name: str) -> h5py.Dataset:
        """The raw h5py dataset of one field (for bulk reads, e.g. every ``T_cam_pc``)."""
        return self._h5[name]

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -len(self) <= index < len(self):
            raise IndexError(index)
        out = {}
        for name in FIELDS:
            value = self._h5[name][index]
            out[name] = value.decode() if isinstance(value, bytes) else value
        return out

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> PairFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def distinct_points(points: np.ndarray) -> np.ndarray:
    """Sorted indices of the first occurrence of each distinct point of a stored cloud: every
    index when it has no repeats (a scan with fewer voxels than the file's point count is tiled
    at prep, :func:`corri2p.data.cloud.sample_fixed`). Points are equal when their
    coordinates compare equal, as for ``np.unique(points, axis=0, return_index=True)``, whose
    indices these are; a stable lexicographic sort and one comparison of neighbours give them
    in a third of its time."""
    p = np.ascontiguousarray(points)
    n = len(p)
    if n < 2:
        return np.arange(n)
    order = np.lexsort(p.reshape(n, -1).T[::-1])  # stable: a group's first is its lowest index
    ranked = p[order].reshape(n, -1)
    first = np.empty(n, bool)
    first[0] = True
    np.any(ranked[1:] != ranked[:-1], axis=1, out=first[1:])
    return np.arange(n) if first.all() else np.sort(order[first])


def pick_points(points: np.ndarray, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of ``num_points`` of the stored points: a random subset of the distinct
    points (all of them tiled and topped up at random when fewer are distinct), so a tiled
    cloud never yields a subset with repeats it could avoid. A cloud without repeats gives
    ``sort(rng.choice(N, num_points, replace=False))``."""
    from .cloud import sample_fixed

    pool = distinct_points(points)
    if len(pool) == len(points):
        return np.sort(rng.choice(len(points), num_points, replace=False))
    return np.sort(pool[sample_fixed(len(pool), num_points, rng)])


def centre_crop_offset(hw: tuple[int, int], crop_hw: tuple[int, int]) -> tuple[int, int]:
    """Top-left (dy, dx) of the centred crop of size crop_hw out of an image of size hw."""
    return (hw[0] - crop_hw[0]) // 2, (hw[1] - crop_hw[1]) // 2


class PairDataset:
    """A ``torch.utils.data.Dataset`` over a pair file.

    Each item is a dict: ``pair_id`` (str), ``image`` float32 (3, h, w) in [0, 1], ``K`` float32
    (3, 3) of exactly that image, ``points`` float32 (N, 3) in frame pc, ``intensity`` (N,),
    ``normals`` (N, 3), ``T_cam_pc`` float32 (4, 4), ``index`` (int).

    Args:
        path: a pair file.
        train: training mode: random crop, and (``redraw_transform``) a new random ground-plane
            transform on every access. Test mode uses the stored transform and a centred crop.
        crop_hw: output image size; default the file's ``crop_hw`` attribute (or no crop).
        num_points: keep this many of the stored points (seeded choice); default all.
        point_subset: which ``num_points`` of the stored ones: ``fixed`` (one subset per pair,
            a function of seed and pair_id only: the same on every read, in training and test)
            or ``per_read`` (training only: a fresh subset on every read, a function of seed,
            pair_id and epoch; the official code's loader).
        redraw_transform: default ``train``. The new cloud is ``X' = G T_cam_pc X`` with
            ``G ~`` the protocol's ground-plane perturbation, and ``T_cam_pc' = inv(G)``.
        max_translation: translation range of the redrawn transform (metres).
        seed: seeds every random choice together with pair_id and epoch (see set_epoch), so
            items do not depend on worker count or order.
    """

    def __init__(
        self,
        path: str | Path,
        train: bool = False,
        crop_hw: tuple[int, int] | None = None,
        num_points: int | None = None,
        redraw_transform: bool | None = None,
        max_translation: float = 10.0,
        seed: int = 0,
        point_subset: str = "fixed",
    ):
        self.path = Path(path)
        with PairFile(self.path) as f:
            self.attrs = f.attrs
            self.pair_ids = f.pair_ids
            stored_hw = tuple(f.field("image").shape[1:3])
            stored_n = int(f.field("points").shape[1])
        self.stored_hw = stored_hw
        self.train = bool(train)
        crop = crop_hw if crop_hw is not None else self.attrs.get("crop_hw", stored_hw)
        self.crop_hw = (int(crop[0]), int(crop[1]))
        if self.crop_hw[0] > stored_hw[0] or self.crop_hw[1] > stored_hw[1]:
            raise InputError(self.path,
                             f"crop {self.crop_hw} larger than stored images {stored_hw}")
        self.num_points = stored_n if num_points is None else int(num_points)
        if self.num_points > stored_n:
            raise InputError(self.path, f"asked for {self.num_points} points, file has {stored_n}")
        if point_subset not in POINT_SUBSETS:
            raise ValueError(f"point_subset {point_subset!r}; valid: {', '.join(POINT_SUBSETS)}")
        self.point_subset = point_subset
        self.redraw_transform = self.train if redraw_transform is None else bool(redraw_transform)
        self.max_translation = float(max_translation)
        self.seed = int(seed)
        self.epoch = 0
        self._file: PairFile | None = None
        self._pid: int | None = None

    def set_epoch(self, epoch: int) -> None:
        """Select the random stream of training augmentations for this epoch."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.pair_ids)

    def _open(self) -> PairFile:
        # h5py handles must not cross a fork: reopen in each worker process.
        if self._file is None or self._pid != os.getpid():
            self._file = PairFile(self.path)
            self._pid = os.getpid()
        return self._file

    def load(self, index: int) -> dict[str, Any]:
        """The item as numpy arrays (what ``__getitem__`` turns into tensors)."""
        raw = self._open()[index]
        pair_id = raw["pair_id"]
        stream = f"epoch{self.epoch}" if self.train else "test"
        rng = rng_for(self.seed, pair_id, stream)

        H, W = self.crop_hw
        if self.train:
            dy = int(rng.integers(0, self.stored_hw[0] - H + 1))
            dx = int(rng.integers(0, self.stored_hw[1] - W + 1))
        else:
            dy, dx = centre_crop_offset(self.stored_hw, self.crop_hw)
        image = raw["image"][dy : dy + H, dx : dx + W]
        K = crop_intrinsics(raw["K"], dx, dy)

        points, intensity, normals = raw["points"], raw["intensity"], raw["normals"]
        stored_n = points.shape[0]
        if self.num_points < stored_n:
            per_read = self.train and self.point_subset == "per_read"
            pick_rng = rng if per_read else rng_for(self.seed, pair_id, "subsample")
            keep = pick_points(points, self.num_points, pick_rng)
            points, intensity, normals = points[keep], intensity[keep], normals[keep]

        T_cam_pc = raw["T_cam_pc"]
        if self.redraw_transform:
            G = random_ground_plane_transform(rng, self.max_translation)
            M = exact.compose(G, T_cam_pc)
            points = transform_points(M, points.astype(np.float64))
            normals = exact.matmul(normals.astype(np.float64), M[:3, :3].T)
            T_cam_pc = se3_inverse(G)
        return {
            "pair_id": pair_id,
            "index": int(index),
            "image": image,
            "K": K,
            "points": np.ascontiguousarray(points, dtype=np.float32),
            "intensity": np.ascontiguousarray(intensity, dtype=np.float32),
            "normals": np.ascontiguousarray(normals, dtype=np.float32),
            "T_cam_pc": T_cam_pc,
        }

    def __getitem__(self, index: int) -> dict[str, Any]:
        import torch

        item = self.load(index)
        return {
            "pair_id": item["pair_id"],
            "index": item["index"],
            "image": torch.from_numpy(np.ascontiguousarray(item["image"].transpose(2, 0, 1)))
            .float()
            .div_(255.0),
            "K": torch.from_numpy(item["K"].astype(np.float32)),
            "points": torch.from_numpy(item["points"]),
            "intensity": torch.from_numpy(item["intensity"]),
            "normals": torch.from_numpy(item["normals"]),
            "T_cam_pc": torch.from_numpy(np.asarray(item["T_cam_pc"], dtype=np.float32)),
        }

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_file"] = None
        state["_pid"] = None
        return state
