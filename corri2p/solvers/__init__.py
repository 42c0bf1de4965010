"""Pluggable pose solvers: 2D-3D correspondences or per-point classifications in,
``T_cam_pc`` plus diagnostics out. ``get_solver(name, **conf)(problem) -> PoseResult``."""

from corri2p.solvers import invproj as _invproj  # noqa: F401  (registers the solvers)
from corri2p.solvers import pnp as _pnp  # noqa: F401
from corri2p.solvers.base import (
    ClassificationProblem,
    CorrespondenceProblem,
    PoseResult,
    PoseSolver,
    get_solver,
    list_solvers,
    register_alias,
    register_solver,
    solver_class,
)

__all__ = [
    "ClassificationProblem", "CorrespondenceProblem", "PoseResult", "PoseSolver", "get_solver",
    "list_solvers", "register_alias", "register_solver", "solver_class",
]
