"""The pose-solver interface and registry.

A solver is a class registered by name; ``get_solver(name, **conf)`` builds one with its
``default_conf`` overridden (an unknown key raises). Calling it on a problem returns a
:class:`PoseResult` with ``T_cam_pc`` (maps pc points into the camera) and diagnostics; the
wall time of the call is measured by the base class, so every solver is timed the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = [
    "CorrespondenceProblem",
    "ClassificationProblem",
    "PoseResult",
    "PoseSolver",
    "register_solver",
    "register_alias",
    "get_solver",
    "list_solvers",
    "solver_class",
]


def _as(a: Any, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != len(shape_tail) + 1 or a.shape[1:] != shape_tail:
        raise ValueError(f"{name} must have shape (n, {', '.join(map(str, shape_tail))}), "
                         f"got {a.shape}")
    return a


@dataclass(frozen=True)
class CorrespondenceProblem:
    """2D-3D correspondences: pixel ``uv[i]`` (of the grid of ``K``) sees point ``xyz[i]``.

    uv: (M, 2) pixels; xyz: (M, 3) points in the pc frame (metres); K: (3, 3).
    """

    uv: np.ndarray
    xyz: np.ndarray
    K: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "uv", _as(self.uv, (2,), "uv"))
        object.__setattr__(self, "xyz", _as(self.xyz, (3,), "xyz"))
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be (3, 3), got {K.shape}")
        object.__setattr__(self, "K", K)
        if self.uv.shape[0] != self.xyz.shape[0]:
            raise ValueError(f"uv has {self.uv.shape[0]} rows, xyz {self.xyz.shape[0]}")

    @property
    def n(self) -> int:
        return int(self.uv.shape[0])


@dataclass(frozen=True)
class ClassificationProblem:
    """Per-point frustum classification for inverse camera projection (DeepI2P).

    points: (N, 3) in the pc frame; scores: (N,) in-image probability or 0/1 label;
    a point is predicted in the image when ``score > threshold``. K: (3, 3) of a
    ``width`` x ``height`` image.
    """

    points: np.ndarray
    scores: np.ndarray
    K: np.ndarray
    width: int
    height: int
    threshold: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "points", _as(self.points, (3,), "points"))
        s = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        if s.shape[0] != self.points.shape[0]:
            raise ValueError(f"scores has {s.shape[0]} entries for {self.points.shape[0]} points")
        object.__setattr__(self, "scores", s)
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be (3, 3), got {K.shape}")
        object.__setattr__(self, "K", K)

    @property
    def labels(self) -> np.ndarray:
        """(N,) bool: predicted in the image."""
        return self.scores > self.threshold


@dataclass
class PoseResult:
    """A solver's answer. ``T_cam_pc`` is NaN-filled when ``success`` is False.

    inliers: (M,) bool for correspondence solvers (None otherwise); cost: final robust cost
    (inverse projection) or NaN; info: solver-specific diagnostics.
    """

    T_cam_pc: np.ndarray
    success: bool
    inliers: np.ndarray | None = None
    num_inliers: int = 0
    iterations: int = 0
    time_s: float = float("nan")
    cost: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def failure(reason: str, **kw) -> PoseResult:
        return PoseResult(np.full((4, 4), np.nan), False, info={"reason": reason}, **kw)


class PoseSolver:
    """Base class: subclasses set ``kind`` and ``default_conf`` and implement ``_solve``."""

    name: ClassVar[str] = ""
    kind: ClassVar[str] = "correspondence"  # or "classification"
    default_conf: ClassVar[dict[str, Any]] = {}

    def __init__(self, **conf: Any):
        unknown = set(conf) - set(self.default_conf)
        if unknown:
            raise ValueError(f"{type(self).__name__}: unknown conf keys {sorted(unknown)}; "
                             f"known: {sorted(self.default_conf)}")
        self.conf = {**self.default_conf, **conf}

    def _solve(self, problem):  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, problem) -> PoseResult:
        want = CorrespondenceProblem if self.kind == "correspondence" else ClassificationProblem
        if not isinstance(problem, want):
            raise TypeError(f"{self.name or type(self).__name__} solves {want.__name__}, "
                            f"got {type(problem).__name__}")
        t0 = time.perf_counter()
        res = self._solve(problem)
        res.time_s = time.perf_counter() - t0
        return res


_REGISTRY: dict[str, type[PoseSolver]] = {}
_ALIASES: dict[str, str] = {}


def register_solver(name: str):
    """Class decorator: register a :class:`PoseSolver` subclass under ``name``."""

    def deco(cls: type[PoseSolver]) -> type[PoseSolver]:
        if name in _REGISTRY or name in _ALIASES:
            raise ValueError(f"solver {name!r} is already registered")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def register_alias(alias: str, target: str) -> None:
    """Make ``alias`` (e.g. ``pnp_default``) resolve to the registered solver ``target``."""
    if alias in _REGISTRY:
        raise ValueError(f"{alias!r} is a solver name, not an alias")
    _ALIASES[alias] = target


def solver_class(name: str) -> type[PoseSolver]:
    """The class registered under ``name`` (aliases resolved)."""
    key = _ALIASES.get(name, name)
    if key not in _REGISTRY:
        raise KeyError(f"unknown solver {name!r}; known: {', '.join(list_solvers())}")
    return _REGISTRY[key]


def get_solver(name: str, **conf: Any) -> PoseSolver:
    """Build the solver ``name`` (or alias) with ``conf`` overriding its ``default_conf``."""
    return solver_class(name)(**conf)


def list_solvers(kind: str | None = None, aliases: bool = False) -> list[str]:
    """Registered solver names (sorted), optionally of one ``kind``, optionally with aliases."""
    names = [n for n, c in _REGISTRY.items() if kind is None or c.kind == kind]
    if aliases:
        names += [a for a, t in _ALIASES.items() if kind is None or _REGISTRY[t].kind == kind]
    return sorted(names)
