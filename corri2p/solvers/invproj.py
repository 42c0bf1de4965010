"""DeepI2P inverse camera projection (frustum classification -> T_cam_pc), 2D and 3D modes.

Both versions share the cost (:mod:`corri2p.solvers.invproj_model`), the initial guess and the
restarts: ``yaw_k = yaw0 + N(0, yaw_sigma)``, ``t_k = (0, 0, U(-tz_init, tz_init))`` for
``k < restarts``, drawn from ``np.random.default_rng(seed)`` in that order (yaw noise for all
restarts, then tz). The restart with the lowest final cost wins.

- ``inverse_projection_{2d,3d}_reference``: a loop of ``scipy.optimize.least_squares``
  (trf, ``loss='cauchy'``, ``f_scale=1``, ``max_nfev``, the t bounds), one per restart;
  one residual per block (``sqrt`` of the block's squared norm), so scipy's per-residual Cauchy
  loss equals ceres' per-block loss.
- ``inverse_projection_{2d,3d}`` (fast): all restarts at once in a batched Levenberg-Marquardt
  with Cauchy IRLS weights ``1/(1 + s)``, active-set bounds (coordinates pinned at a bound with
  the gradient pointing out are frozen, the step is clipped to the box), a step accepted only
  when it lowers the true cost, and converged or duplicate restarts dropped from the batch;
  run coarse to fine over nested point subsets with a local basin-hopping step
  (:class:`InverseProjection`). Neither version is a global optimiser: on this multi-modal cost
  the fast one ends lower on most seeds, not on all (docs/SOLVERS.md).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from corri2p.solvers.base import ClassificationProblem, PoseResult, PoseSolver, register_solver
from corri2p.solvers.invproj_kernel import frustum_pass, run_lm
from corri2p.solvers.invproj_model import FrustumCost, initial_guess, params_to_T

__all__ = ["InverseProjection", "InverseProjectionReference", "restart_params", "build_cost",
           "batched_lm"]

BACKENDS = ("numba", "numpy")
_COMMON = {
    "restarts": 60,
    "yaw_sigma_deg": 10.0,
    "tz_init": 10.0,
    "t_lower": (-5.0, -0.1, -10.0),
    "t_upper": (5.0, 0.1, 10.0),
    "max_iterations": 500,
    "front_margin": 10.0,
    "seed": 0,
}


def build_cost(problem: ClassificationProblem, mode: str,
               front_margin: float | None) -> tuple[FrustumCost, float] | None:
    """The cost of a problem after DeepI2P's point filter, and yaw0; None without in-points."""
    labels = problem.labels
    if not labels.any():
        return None
    yaw0, keep = initial_guess(problem.points, labels, front_margin)
    pts, lab = problem.points[keep], labels[keep]
    cost = FrustumCost(pts[lab], pts[~lab], problem.K, problem.width, problem.height, mode)
    return cost, yaw0


def restart_params(yaw0: float, mode: str, conf: dict) -> np.ndarray:
    """(restarts, P) initial parameters, clipped into the t bounds."""
    rng = np.random.default_rng(conf["seed"])
    k = int(conf["restarts"])
    yaw = yaw0 + rng.normal(0.0, np.radians(conf["yaw_sigma_deg"]), k)
    tz = rng.uniform(-conf["tz_init"], conf["tz_init"], k)
    t = np.zeros((k, 3))
    t[:, 2] = tz
    t = np.clip(t, conf["t_lower"], conf["t_upper"])
    if mode == "2d":
        return np.c_[yaw, t]
    return np.c_[np.zeros(k), yaw, np.zeros(k), t]


def _bounds(P: int, conf: dict) -> tuple[np.ndarray, np.ndarray]:
    lo = np.r_[np.full(P - 3, -np.inf), conf["t_lower"]]
    hi = np.r_[np.full(P - 3, np.inf), conf["t_upper"]]
    return lo, hi


def _start(problem: ClassificationProblem, mode: str, conf: dict
           ) -> tuple[FrustumCost, float, np.ndarray, np.ndarray, np.ndarray] | None:
    """What both solvers start from: the cost, the initial yaw, the restarts' parameters and
    the bounds (None when no point is predicted in)."""
    built = build_cost(problem, mode, conf["front_margin"])
    if built is None:
        return None
    cost, yaw0 = built
    lo, hi = _bounds(cost.n_params, conf)
    return cost, yaw0, restart_params(yaw0, mode, conf), lo, hi


def _result(cost: FrustumCost, x: np.ndarray, c: float, iterations: int, mode: str,
            info: dict) -> PoseResult:
    T = params_to_T(x, mode)
    return PoseResult(T, bool(np.isfinite(c)), cost=float(c), iterations=int(iterations),
                      num_inliers=0, info={"params": x.copy(), **info})


class InverseProjectionReference(PoseSolver):
    """Faithful reference: one ``scipy.optimize.least_squares`` per restart (see module doc)."""

    kind = "classification"
    mode = "2d"
    default_conf = dict(_COMMON)

    def _fun_jac(self, cost: FrustumCost):
        def fun(x):
            s_in, s_out, _ = cost.residuals(x[None])
            return np.sqrt(np.r_[s_in[0], s_out[0]])

        def jac(x):
            s_in, s_out, cache = cost.residuals(x[None])
            J = np.zeros((s_in.shape[1] + s_out.shape[1], cost.n_params))
            for off, _, n, r, Jb in cost.jacobian_blocks(cache):
                f = np.sqrt((r * r).sum(axis=1))
                J[off + n] = np.einsum("ak,akp->ap", r, Jb) / np.where(f > 0, f, 1.0)[:, None]
            return J

        return fun, jac

    def _solve(self, problem: ClassificationProblem) -> PoseResult:
        c = self.conf
        start = _start(problem, self.mode, c)
        if start is None:
            return PoseResult.failure("no predicted-in points")
        cost, yaw0, X0, lo, hi = start
        fun, jac = self._fun_jac(cost)
        best_x, best_c, nfev, costs = None, np.inf, 0, []
        for x0 in X0:
            r = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", loss="cauchy",
                              f_scale=1.0, max_nfev=int(c["max_iterations"]))
            nfev += r.nfev
            cc = float(cost.cost(r.x[None])[0])
            costs.append(cc)
            if cc < best_c:
                best_x, best_c = r.x, cc
        return _result(cost, best_x, best_c, nfev, self.mode,
                       {"restart_costs": np.array(costs), "yaw0": yaw0})


def batched_lm(cost: FrustumCost, X0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               max_iterations: int = 500, ftol: float = 1e-8, xtol: float = 1e-8,
               dedupe_tol: float = 1e-7, alphas: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)):
    """Minimise ``cost`` from every row of X0 (B, P) at once; returns (X, costs, iterations).

    Levenberg-Marquardt on IRLS-weighted Gauss-Newton normal equations
    ``(H + lam diag(H)) dx = -g``, ``H = sum w J^T J``, ``g = sum w J^T r``, ``w = 1/(1+s)``,
    with active-set bounds (a coordinate at a bound whose gradient points out is frozen) and an
    extrapolating line search (``x + alpha dx`` for each of ``alphas``, clipped to the box; the
    lowest is taken when it lowers the cost: the hinge residuals vanish past the border, so the
    quadratic model's step is often too short). A restart stops when a step changes the cost
    by less than ``ftol`` (relative) or x by less than ``xtol``, when lam exceeds 1e10, or when
    it coincides (within ``dedupe_tol``) with a restart that is still running (its final cost
    would be the same). The whole loop is compiled, each batch's costs and normal equations
    one fused float64 pass over the points (:mod:`corri2p.solvers.invproj_kernel`).
    """
    return run_lm(cost, X0, lo, hi, max_iterations, ftol, xtol, dedupe_tol, alphas)


def _batched_lm_numpy(cost: FrustumCost, X0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      max_iterations: int = 500, ftol: float = 1e-8, xtol: float = 1e-8,
               dedupe_tol: float = 1e-7, alphas: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0)):
    """:func:`batched_lm` as it was before it was compiled (numpy temporaries, residuals in the
    cost's dtype): the ``backend: numpy`` of the fast solver, kept so that ``benchmark/perf.py
    solvers`` can time both on the same problems."""
    X = np.clip(np.array(X0, dtype=np.float64), lo, hi)
    B, P = X.shape
    alphas = np.asarray(alphas, dtype=np.float64)
    lam = np.full(B, 1e-3)
    running = np.ones(B, bool)

    def normal_equations(cache, nb):
        H = np.zeros((nb, P, P))
        g = np.zeros((nb, P))
        for _, b, _, r, J in cost.jacobian_blocks(cache):
            w = 1.0 / (1.0 + (r * r).sum(axis=1))
            k = r.shape[1]
            Jw = (J * np.sqrt(w)[:, None, None]).reshape(-1, P)  # (A k, P), rows grouped by b
            rw = (r * np.sqrt(w)[:, None]).reshape(-1)
            ub, start = np.unique(b, return_index=True)  # b is sorted (row-major nonzero)
            g[ub] += np.add.reduceat(Jw * rw[:, None], k * start, axis=0)
            bounds = np.r_[k * start, len(Jw)]
            for i, bi in enumerate(ub):
                Jb = Jw[bounds[i]:bounds[i + 1]]
                H[bi] += Jb.T @ Jb
        return H, g

    def evaluate(Xa):
        s_in, s_out, cache = cost.residuals(Xa)
        c = 0.5 * (np.log1p(s_in).sum(axis=1, dtype=np.float64)
                   + np.log1p(s_out).sum(axis=1, dtype=np.float64))
        return c, cache

    C, cache0 = evaluate(X)
    H, G = normal_equations(cache0, B)
    it = 0
    for it in range(1, max_iterations + 1):
        idx = np.flatnonzero(running)
        if idx.size == 0:
            break
        Ha, ga, xa = H[idx].copy(), G[idx].copy(), X[idx]
        frozen = ((xa <= lo) & (ga > 0)) | ((xa >= hi) & (ga < 0))
        Ha[np.broadcast_to(frozen[:, :, None], Ha.shape)] = 0.0
        Ha[np.broadcast_to(frozen[:, None, :], Ha.shape)] = 0.0
        ga[frozen] = 0.0
        d = np.einsum("bii->bi", Ha)
        A = Ha + (lam[idx, None] * np.maximum(d, 1e-9))[:, :, None] * np.eye(P)
        A[np.broadcast_to(frozen[:, :, None] & np.eye(P, dtype=bool), A.shape)] = 1.0
        try:
            dx = -np.linalg.solve(A, ga[..., None])[..., 0]
        except np.linalg.LinAlgError:
            dx = -ga / np.maximum(np.einsum("bii->bi", A), 1e-9)
        # extrapolating line search: the hinge residuals vanish past the border, so the
        # quadratic model's step is often too short; try alphas and keep the best
        na = len(alphas)
        cand = np.clip(xa[None] + alphas[:, None, None] * dx[None], lo, hi)  # (na, A, P)
        cc, cache = evaluate(cand.reshape(-1, P))
        cc = cc.reshape(na, -1)
        cc[~np.isfinite(cc)] = np.inf
        best = np.argmin(cc, axis=0)
        rows = best * len(idx) + np.arange(len(idx))
        xn = cand[best, np.arange(len(idx))]
        cn = cc[best, np.arange(len(idx))]
        acc = np.isfinite(cn) & (cn < C[idx])
        Hn, gn = normal_equations(FrustumCost.take(cache, rows[acc]), int(acc.sum()))
        ia = idx[acc]
        rel = (C[ia] - cn[acc]) / np.maximum(C[ia], 1e-12)
        step = np.linalg.norm(xn[acc] - xa[acc], axis=1)
        X[ia], C[ia], H[ia], G[ia] = xn[acc], cn[acc], Hn, gn
        lam[ia] = np.maximum(lam[ia] / 3.0, 1e-9)
        lam[idx[~acc]] *= 4.0
        running[ia[(rel < ftol) | (step < xtol)]] = False
        running[idx[~acc][lam[idx[~acc]] > 1e10]] = False
        # drop running restarts that landed on another running restart
        idx = np.flatnonzero(running)
        if idx.size > 1 and it % 5 == 0:
            D = np.abs(X[idx][:, None, :] - X[idx][None, :, :]).max(axis=2)
            same = np.triu(D < dedupe_tol, 1).any(axis=0)
            running[idx[same]] = False
    return X, C, it


def _subset(cost: FrustumCost, n_points: int | None, perm_in: np.ndarray,
            perm_out: np.ndarray, dtype: type = np.float64) -> FrustumCost:
    """The cost on the first ``n_points`` points of fixed permutations (same in/out proportion);
    nested: a smaller subset is part of a larger one (None or too many: all points), with
    numpy residuals in ``dtype`` (the numpy backend's)."""
    n_all = len(perm_in) + len(perm_out)
    if n_points is None or n_points >= n_all:
        perm_in, perm_out = slice(None), slice(None)
        ni, no = None, None
    else:
        ni = min(len(perm_in), max(1, int(round(n_points * len(perm_in) / n_all))))
        no = min(len(perm_out), max(0, int(n_points) - ni))
    return FrustumCost(cost.points_in[perm_in][:ni], cost.points_out[perm_out][:no], cost.K,
                       cost.width, cost.height, cost.mode, dtype=dtype)


def _distinct_best(X: np.ndarray, C: np.ndarray, k: int | None, tol: float = 1e-4) -> np.ndarray:
    """Indices of the ``k`` lowest-cost rows of X that differ by more than ``tol`` (None: all)."""
    order = np.argsort(np.where(np.isfinite(C), C, np.inf), kind="stable")
    if k is None:
        return order
    keep: list[int] = []
    for i in order:
        if all(np.abs(X[i] - X[j]).max() > tol for j in keep):
            keep.append(int(i))
        if len(keep) == int(k):
            break
    return np.array(keep, dtype=int)


def _perturbations(X: np.ndarray, steps: tuple[float, ...], mode: str,
                   diagonal: bool = True) -> np.ndarray:
    """Starts around each row of X: moves of +-step along yaw (in units of 10 deg), t_x and
    t_z (in m), one axis at a time and (``diagonal``) along the 4 diagonals of each pair of
    these axes. (len(X) * len(steps) * (6 + 12 diagonal), P)."""
    P = X.shape[1]
    axes = np.array([1 if mode == "3d" else 0, P - 3, P - 1])
    scale = np.array([np.radians(10.0), 1.0, 1.0])
    dirs = [np.eye(3)[i] * sg for i in range(3) for sg in (-1.0, 1.0)]
    if diagonal:
        dirs += [(np.eye(3)[i] * si + np.eye(3)[j] * sj) for i in range(3) for j in range(i + 1, 3)
                 for si in (-1.0, 1.0) for sj in (-1.0, 1.0)]
    D = np.array(dirs) * scale  # (nd, 3)
    moves = np.zeros((len(steps) * len(D), P))
    moves[:, axes] = (np.asarray(steps)[:, None, None] * D[None]).reshape(-1, 3)
    return (X[:, None, :] + moves[None]).reshape(-1, P)


class InverseProjection(PoseSolver):
    """Fast inverse projection: all restarts at once in :func:`batched_lm`, coarse to fine.

    ``levels`` is a sequence of ``(points, keep, iterations)``: each level keeps the ``keep``
    lowest-cost distinct solutions of the previous one (None: all) and runs ``iterations`` of
    batched LM on ``points`` random points (nested subsets with the in/out proportion of the
    problem; None: all points). After the level with index ``polish_level``, the
    ``polish_top`` best solutions are perturbed by +-``polish_steps`` (x 10 deg in yaw, x 1 m in
    t_x and t_z) and the perturbed starts join the candidates (a local basin-hopping step that
    the reference does not have). Each iteration's costs and normal equations are one fused
    float64 pass over the points (:mod:`corri2p.solvers.invproj_kernel`); the returned cost is
    the cost on all points, and the lowest one wins.
    """

    kind = "classification"
    mode = "2d"
    default_conf = {**_COMMON,
                    "levels": ((1024, None, 20), (4096, 6, 100), (None, 1, 500)),
                    "polish_level": 1, "polish_top": 1, "polish_steps": (0.05, 0.2),
                    "polish_rounds": 2, "polish_diagonal": True, "polish_iterations": 10,
                    "alphas": (1.0, 3.0, 9.0),
                    # the iterations' arithmetic: numba (one fused float64 pass per batch) |
                    # numpy (the earlier implementation: numpy temporaries, float32 residuals),
                    # kept for benchmark/perf.py solvers
                    "backend": "numba"}

    def _solve(self, problem: ClassificationProblem) -> PoseResult:
        c = self.conf
        start = _start(problem, self.mode, c)
        if start is None:
            return PoseResult.failure("no predicted-in points")
        cost, yaw0, X, lo, hi = start
        alphas = tuple(c["alphas"])
        rng = np.random.default_rng([int(c["seed"]), 1])
        perm_in = rng.permutation(len(cost.points_in))
        perm_out = rng.permutation(len(cost.points_out))
        iters, C = 0, None
        if c["backend"] not in BACKENDS:
            raise ValueError(f"backend {c['backend']!r}; valid: {', '.join(BACKENDS)}")
        numpy_backend = c["backend"] == "numpy"
        lm = _batched_lm_numpy if numpy_backend else batched_lm
        dtype = np.float32 if numpy_backend else np.float64
        levels = list(c["levels"])
        for li, (n_pts, keep, n_it) in enumerate(levels):
            sub = _subset(cost, n_pts, perm_in, perm_out, dtype)
            if C is not None:
                X = X[_distinct_best(X, C, keep)]
            final = li == len(levels) - 1
            X, C, it = lm(sub, X, lo, hi, int(n_it), ftol=1e-8 if final else 1e-6,
                          alphas=alphas)
            iters += it
            if li == c["polish_level"] and c["polish_top"] and not final:
                for _ in range(int(c["polish_rounds"])):
                    best = C.min()
                    top = X[_distinct_best(X, C, int(c["polish_top"]))]
                    starts = _perturbations(top, tuple(c["polish_steps"]), self.mode,
                                            bool(c["polish_diagonal"]))
                    Xp, Cp, it = lm(sub, starts, lo, hi, int(c["polish_iterations"]),
                                    ftol=1e-6, alphas=alphas)
                    iters += it
                    X, C = np.vstack([X, Xp]), np.r_[C, Cp]
                    if not C.min() < best - 1e-9 * abs(best):
                        break
        # the final candidates' costs on all points
        C = cost.cost(X) if numpy_backend else frustum_pass(cost, X, want_normal=False)[0]
        k = int(np.argmin(np.where(np.isfinite(C), C, np.inf)))
        return _result(cost, X[k], C[k], iters, self.mode, {"restart_costs": C, "yaw0": yaw0})


for _mode in ("2d", "3d"):
    register_solver(f"inverse_projection_{_mode}")(
        type(f"InverseProjection{_mode.upper()}", (InverseProjection,),
             {"mode": _mode, "__doc__": InverseProjection.__doc__}))
    register_solver(f"inverse_projection_{_mode}_reference")(
        type(f"InverseProjectionReference{_mode.upper()}", (InverseProjectionReference,),
             {"mode": _mode, "__doc__": InverseProjectionReference.__doc__}))
