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
  when it lowers the true cost, and converged or duplicate restarts dropped from the batch.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from corri2p.solvers.base import ClassificationProblem, PoseResult, PoseSolver, register_solver
from corri2p.solvers.invproj_model import FrustumCost, initial_guess, params_to_T

__all__ = ["InverseProjection", "InverseProjectionReference", "restart_params", "build_cost",
           "batched_lm"]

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
        built = build_cost(problem, self.mode, c["front_margin"])
        if built is None:
            return PoseResult.failure("no predicted-in points")
        cost, yaw0 = built
        X0 = restart_params(yaw0, self.mode, c)
        lo, hi = _bounds(cost.n_params, c)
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
    ``(H + lam diag(H)) dx = -g``, ``H = sum w J^T J``, ``g = sum w J^T r``, ``w = 1/(1+s)``.
    A restart stops when a step changes the cost by less than ``ftol`` (relative) or x by less
    than ``xtol``, when lam exceeds 1e10, or when it coincides (within ``dedupe_tol``) with a
    restart that is still running (its final cost would be the same).
    """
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
            Jr = np.einsum("ak,akp->ap", r, J) * w[:, None]
            JJ = np.einsum("akp,akq->apq", J, J) * w[:, None, None]
            ub, start = np.unique(b, return_index=True)  # b is sorted (row-major nonzero)
            g[ub] += np.add.reduceat(Jr, start, axis=0)
            H[ub] += np.add.reduceat(JJ, start, axis=0)
        return H, g

    def evaluate(Xa):
        s_in, s_out, cache = cost.residuals(Xa)
        c = 0.5 * (np.log1p(s_in).sum(axis=1) + np.log1p(s_out).sum(axis=1))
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


class InverseProjection(PoseSolver):
    """Fast inverse projection: all restarts in one :func:`batched_lm`, coarse to fine.

    Stage 1 runs every restart on ``coarse_points`` random points (same in/out proportion;
    None: skip), stage 2 refines the ``refine_top`` lowest-cost distinct stage-1 solutions on
    all points (None: all restarts) until convergence; the lowest full-set cost wins.
    """

    kind = "classification"
    mode = "2d"
    default_conf = {**_COMMON, "coarse_points": 1024, "coarse_iterations": 30,
                    "refine_top": 4, "alphas": (1.0, 3.0, 9.0)}

    def _solve(self, problem: ClassificationProblem) -> PoseResult:
        c = self.conf
        built = build_cost(problem, self.mode, c["front_margin"])
        if built is None:
            return PoseResult.failure("no predicted-in points")
        cost, yaw0 = built
        X = restart_params(yaw0, self.mode, c)
        lo, hi = _bounds(cost.n_params, c)
        alphas = tuple(c["alphas"])
        n_all = len(cost.points_in) + len(cost.points_out)
        iters = 0
        if c["coarse_points"] is not None and n_all > c["coarse_points"]:
            rng = np.random.default_rng([int(c["seed"]), 1])
            frac = c["coarse_points"] / n_all
            ni = max(1, int(round(frac * len(cost.points_in))))
            no = max(0, int(c["coarse_points"]) - ni)
            sub = FrustumCost(
                cost.points_in[rng.choice(len(cost.points_in), ni, replace=False)],
                cost.points_out[rng.choice(len(cost.points_out), min(no, len(cost.points_out)),
                                           replace=False)],
                cost.K, cost.width, cost.height, cost.mode)
            X, C1, it1 = batched_lm(sub, X, lo, hi, int(c["coarse_iterations"]), ftol=1e-6,
                                    alphas=alphas)
            iters += it1
            if c["refine_top"] is not None:
                order = np.argsort(np.where(np.isfinite(C1), C1, np.inf), kind="stable")
                keep: list[int] = []
                for k in order:
                    if all(np.abs(X[k] - X[j]).max() > 1e-4 for j in keep):
                        keep.append(int(k))
                    if len(keep) == int(c["refine_top"]):
                        break
                X = X[keep]
        X, C, it2 = batched_lm(cost, X, lo, hi, int(c["max_iterations"]), alphas=alphas)
        iters += it2
        k = int(np.argmin(np.where(np.isfinite(C), C, np.inf)))
        return _result(cost, X[k], C[k], iters, self.mode, {"restart_costs": C, "yaw0": yaw0})


for _mode in ("2d", "3d"):
    register_solver(f"inverse_projection_{_mode}")(
        type(f"InverseProjection{_mode.upper()}", (InverseProjection,),
             {"mode": _mode, "__doc__": InverseProjection.__doc__}))
    register_solver(f"inverse_projection_{_mode}_reference")(
        type(f"InverseProjectionReference{_mode.upper()}", (InverseProjectionReference,),
             {"mode": _mode, "__doc__": InverseProjectionReference.__doc__}))
