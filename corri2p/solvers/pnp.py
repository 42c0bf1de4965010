"""Robust PnP solvers on 2D-3D correspondences: the paper's EPnP+RANSAC and fast alternatives.

Every solver returns ``T_cam_pc`` (``X_cam = R X_pc + t``, OpenCV's rvec/tvec convention) and an
inlier mask recomputed with the final pose: ``|| pi(K, T X_i) - uv_i || < threshold`` and z > 0.
"""

from __future__ import annotations

import cv2
import numpy as np

from corri2p.geometry import se3_from_Rt
from corri2p.solvers.base import (
    CorrespondenceProblem,
    PoseResult,
    PoseSolver,
    register_alias,
    register_solver,
)

__all__ = [
    "EPnPRansacPaper", "OpenCVUsac", "OpenCVUsacMsac", "PoseLibLORansac", "SubsampledLORansac",
    "refine_gauss_newton",
    "reprojection_inliers",
]


def reprojection_inliers(problem: CorrespondenceProblem, T_cam_pc: np.ndarray,
                         threshold: float) -> np.ndarray:
    """(M,) bool: z > 0 and reprojection error below ``threshold`` pixels."""
    K = problem.K
    p = problem.xyz @ T_cam_pc[:3, :3].T + T_cam_pc[:3, 3]
    z = p[:, 2]
    ok = z > 0
    iz = 1.0 / np.where(ok, z, 1.0)
    du = (K[0, 0] * p[:, 0] + K[0, 1] * p[:, 1]) * iz + (K[0, 2] - problem.uv[:, 0])
    dv = K[1, 1] * p[:, 1] * iz + (K[1, 2] - problem.uv[:, 1])
    return ok & (du * du + dv * dv < threshold * threshold)


def _T_from_rvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    return se3_from_Rt(cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0],
                       np.asarray(tvec, np.float64).reshape(3))


def refine_gauss_newton(problem: CorrespondenceProblem, T_cam_pc: np.ndarray,
                        mask: np.ndarray, iterations: int = 4, step_tol: float = 1e-6
                        ) -> np.ndarray:
    """Least-squares reprojection refinement of ``T_cam_pc`` on the correspondences ``mask``.

    Gauss-Newton on a left perturbation ``T <- [Rodrigues(w) | v] T``; per point
    ``J = d pi / d p  [-[p]_x | I]`` with ``p = R X + t`` (2x6); stops early when the step
    (|w| rad + |v| m) is below ``step_tol``. Returns the refined (4, 4) T_cam_pc.
    """
    K = problem.K
    fx, fy, s_, cx, cy = K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]
    X, uv = problem.xyz[mask], problem.uv[mask]
    T = np.array(T_cam_pc, dtype=np.float64)
    n = len(X)
    J = np.empty((2 * n, 6))
    for _ in range(iterations):
        p = X @ T[:3, :3].T + T[:3, 3]
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        if np.any(z <= 1e-9):
            break
        iz = 1.0 / z
        r = np.concatenate([(fx * x + s_ * y) * iz + cx - uv[:, 0], fy * y * iz + cy - uv[:, 1]])
        # rows of d pi / d p: a = (fx, s, -(fx x + s y)/z) / z, b = (0, fy, -fy y / z) / z
        a0, a1, a2 = fx * iz, s_ * iz, -(fx * x + s_ * y) * iz * iz
        b1, b2 = fy * iz, -fy * y * iz * iz
        # d/dw of (w x p) . g = (p x g) . w
        J[:n, 0] = y * a2 - z * a1
        J[:n, 1] = z * a0 - x * a2
        J[:n, 2] = x * a1 - y * a0
        J[:n, 3], J[:n, 4], J[:n, 5] = a0, a1, a2
        J[n:, 0] = y * b2 - z * b1
        J[n:, 1] = -x * b2
        J[n:, 2] = x * b1
        J[n:, 3], J[n:, 4], J[n:, 5] = 0.0, b1, b2
        try:
            xi = np.linalg.solve(J.T @ J, -(J.T @ r))
        except np.linalg.LinAlgError:
            break
        T = se3_from_Rt(cv2.Rodrigues(xi[:3].reshape(3, 1))[0], xi[3:]) @ T
        if np.abs(xi).sum() < step_tol:
            break
    return T


def _seed_opencv(seed: int | None) -> None:
    """Seed OpenCV's RANSAC sampling (None leaves it as it is)."""
    if seed is not None:
        cv2.setRNGSeed(int(seed))


def _finish(problem: CorrespondenceProblem, rvec, tvec, threshold: float, refine: str,
            iterations: int, info: dict, refine_max_points: int | None = None,
            seed: int | None = 0) -> PoseResult:
    """Optional refinement on the inliers ('gn': :func:`refine_gauss_newton`, 'lm':
    ``cv2.solvePnPRefineLM``, 'none'; on at most ``refine_max_points`` random inliers), then the
    inlier mask of the final pose over all correspondences."""
    T = _T_from_rvec(rvec, tvec)
    inl = reprojection_inliers(problem, T, threshold)
    ref = inl
    if refine_max_points is not None and inl.sum() > refine_max_points:
        idx = np.flatnonzero(inl)
        pick = np.random.default_rng(seed).choice(idx, int(refine_max_points), replace=False)
        ref = np.zeros_like(inl)
        ref[pick] = True
    if refine not in ("none", "gn", "lm"):
        raise ValueError(f"refine must be 'none', 'gn' or 'lm', got {refine!r}")
    if refine != "none" and inl.sum() >= 4:
        if refine == "lm":
            rvec, tvec = cv2.solvePnPRefineLM(problem.xyz[ref], problem.uv[ref], problem.K,
                                              None,
                                              np.asarray(rvec, np.float64).reshape(3, 1).copy(),
                                              np.asarray(tvec, np.float64).reshape(3, 1).copy())
            T = _T_from_rvec(rvec, tvec)
        else:
            T = refine_gauss_newton(problem, T, ref)
        inl = reprojection_inliers(problem, T, threshold)
    if not np.isfinite(T).all():
        return PoseResult.failure("non-finite pose", iterations=iterations)
    return PoseResult(T, True, inliers=inl, num_inliers=int(inl.sum()), iterations=iterations,
                      info=info)


@register_solver("epnp_ransac_paper")
class EPnPRansacPaper(PoseSolver):
    """The paper's solver: ``cv2.solvePnPRansac(flags=SOLVEPNP_EPNP, iterationsCount=500,
    reprojectionError=1.0, confidence=0.99)`` (OpenCV default confidence), no extra refinement.
    ``seed`` seeds OpenCV's global RNG before the call (None: leave it)."""

    kind = "correspondence"
    default_conf = {"iterations": 500, "threshold": 1.0, "confidence": 0.99, "seed": 0,
                    "refine": "none"}

    def _solve(self, p: CorrespondenceProblem) -> PoseResult:
        c = self.conf
        if p.n < 4:
            return PoseResult.failure("fewer than 4 correspondences")
        _seed_opencv(c["seed"])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            p.xyz, p.uv, p.K, None, iterationsCount=int(c["iterations"]),
            reprojectionError=float(c["threshold"]), confidence=float(c["confidence"]),
            flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None:
            return PoseResult.failure("RANSAC found no model", iterations=int(c["iterations"]))
        return _finish(p, rvec, tvec, c["threshold"], c["refine"], int(c["iterations"]),
                       {"ransac_inliers": int(len(inl))})


_USAC = {
    "magsac": cv2.USAC_MAGSAC,
    "accurate": cv2.USAC_ACCURATE,
    "fast": cv2.USAC_FAST,
    "default": cv2.USAC_DEFAULT,
    "prosac": cv2.USAC_PROSAC,
}


class OpenCVUsac(PoseSolver):
    """OpenCV USAC through ``solvePnPRansac(..., flags=USAC_<method>)`` (OpenCV's own preset of
    sampler, score, local optimisation and polisher), then ``cv2.solvePnPRefineLM`` on the
    inliers. Subclasses pick ``method``."""

    kind = "correspondence"
    method = "default"
    default_conf = {"iterations": 10000, "threshold": 1.0, "confidence": 0.99, "seed": 0,
                    "refine": "gn"}

    def _ransac(self, p: CorrespondenceProblem):
        c = self.conf
        return cv2.solvePnPRansac(
            p.xyz, p.uv, p.K, None, iterationsCount=int(c["iterations"]),
            reprojectionError=float(c["threshold"]), confidence=float(c["confidence"]),
            flags=_USAC[self.method])

    def _solve(self, p: CorrespondenceProblem) -> PoseResult:
        c = self.conf
        if p.n < 4:
            return PoseResult.failure("fewer than 4 correspondences")
        _seed_opencv(c["seed"])
        try:
            out = self._ransac(p)
        except cv2.error as e:
            return PoseResult.failure(f"cv2 error: {e.msg.strip()[:80]}")
        ok, rvec, tvec, inl = out[0], out[-3], out[-2], out[-1]
        if not ok or inl is None or len(inl) < 4:
            return PoseResult.failure("USAC found no model")
        return _finish(p, rvec, tvec, c["threshold"], c["refine"], 0,
                       {"ransac_inliers": int(len(inl))}, c.get("refine_max_points"), c["seed"])


for _m in ("magsac", "accurate", "fast", "default", "prosac"):
    register_solver(f"opencv_usac_{_m}")(
        type(f"OpenCVUsac_{_m}", (OpenCVUsac,), {"method": _m, "__doc__": OpenCVUsac.__doc__}))

_LO = {"none": cv2.LOCAL_OPTIM_NULL, "inner": cv2.LOCAL_OPTIM_INNER_LO,
       "inner_iter": cv2.LOCAL_OPTIM_INNER_AND_ITER_LO, "sigma": cv2.LOCAL_OPTIM_SIGMA}
_SCORE = {"msac": cv2.SCORE_METHOD_MSAC, "ransac": cv2.SCORE_METHOD_RANSAC,
          "magsac": cv2.SCORE_METHOD_MAGSAC}


@register_solver("opencv_usac_msac")
class OpenCVUsacMsac(OpenCVUsac):
    """OpenCV USAC configured through ``cv2.UsacParams``: uniform sampling, MSAC score, no local
    optimisation (``lo``), least-squares polisher; hypotheses are scored on at most
    ``max_points`` random correspondences (None: all); then a Gauss-Newton refinement on at most
    ``refine_max_points`` random inliers of the full set, and the inlier mask over all
    correspondences. Adaptive termination at ``confidence``; ``seed`` drives USAC's generator
    and both subsets."""

    default_conf = {**OpenCVUsac.default_conf, "lo": "none", "score": "msac",
                    "max_points": 2000, "refine_max_points": 1000}

    def _ransac(self, p: CorrespondenceProblem):
        c = self.conf
        if c["max_points"] is not None and p.n > c["max_points"]:
            pick = np.random.default_rng(c["seed"]).choice(p.n, int(c["max_points"]),
                                                           replace=False)
            p = CorrespondenceProblem(p.uv[pick], p.xyz[pick], p.K)
        prm = cv2.UsacParams()
        prm.threshold = float(c["threshold"])
        prm.confidence = float(c["confidence"])
        prm.maxIterations = int(c["iterations"])
        prm.loMethod = _LO[c["lo"]]
        prm.score = _SCORE[c["score"]]
        prm.sampler = cv2.SAMPLING_UNIFORM
        prm.final_polisher = cv2.LSQ_POLISHER
        prm.randomGeneratorState = int(c["seed"] or 0)
        return cv2.solvePnPRansac(p.xyz, p.uv, p.K, None, params=prm)


@register_solver("poselib_lo_ransac")
class PoseLibLORansac(PoseSolver):
    """PoseLib ``estimate_absolute_pose``: P3P LO-RANSAC plus its own non-linear refinement on
    the inliers (``bundle_opt``), optionally followed by ``cv2.solvePnPRefineLM``.

    Adaptive termination at ``success_prob`` after at least ``min_iterations``. Needs the
    optional ``poselib`` package (``pip install corri2p[fast]``).
    """

    kind = "correspondence"
    default_conf = {"threshold": 1.0, "success_prob": 0.99, "min_iterations": 50,
                    "max_iterations": 10000, "dyn_num_trials_mult": 1.0, "seed": 0,
                    "refine": "none",
                    "bundle_loss": "CAUCHY", "bundle_iterations": 25,
                    "max_points": None, "refine_max_points": None}

    def _solve(self, p: CorrespondenceProblem) -> PoseResult:
        import poselib

        c = self.conf
        if p.n < 4:
            return PoseResult.failure("fewer than 4 correspondences")
        full = p
        if c["max_points"] is not None and p.n > c["max_points"]:
            pick = np.random.default_rng(c["seed"]).choice(p.n, int(c["max_points"]),
                                                           replace=False)
            p = CorrespondenceProblem(p.uv[pick], p.xyz[pick], p.K)
        K = p.K
        camera = {"model": "PINHOLE", "width": 0, "height": 0,
                  "params": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]}
        ransac = {"max_reproj_error": float(c["threshold"]),
                  "success_prob": float(c["success_prob"]),
                  "min_iterations": int(c["min_iterations"]),
                  "max_iterations": int(c["max_iterations"]),
                  "dyn_num_trials_mult": float(c["dyn_num_trials_mult"]),
                  "seed": int(c["seed"] or 0)}
        bundle = {"loss_type": c["bundle_loss"], "loss_scale": float(c["threshold"]),
                  "max_iterations": int(c["bundle_iterations"])}
        pose, info = poselib.estimate_absolute_pose(p.uv, p.xyz, camera, ransac, bundle)
        if info.get("num_inliers", 0) < 4:
            return PoseResult.failure("LO-RANSAC found no model",
                                      iterations=int(info.get("iterations", 0)))
        rvec = cv2.Rodrigues(np.asarray(pose.R))[0]
        # PoseLib's bundle adjustment already refined on all inliers when nothing was dropped
        refine = c["refine"] if p is not full else "none"
        return _finish(full, rvec, np.asarray(pose.t), c["threshold"], refine,
                       int(info.get("iterations", 0)),
                       {"ransac_inliers": int(info.get("num_inliers", 0))},
                       c["refine_max_points"], c["seed"])


@register_solver("lo_ransac_subsampled")
class SubsampledLORansac(PoseLibLORansac):
    """The default, a two-stage hybrid picked by the inlier ratio it finds.

    Stage 1: PoseLib P3P LO-RANSAC (with its Cauchy bundle refinement) on at most
    ``max_points`` random correspondences and at most ``max_iterations`` iterations (enough
    for 99% confidence down to ~10% inliers), then a Gauss-Newton refinement on at most
    ``refine_max_points`` random inliers of the full set and the inlier mask over all
    correspondences. Scoring on a small subsample keeps the cost per hypothesis constant in
    the number of correspondences. Stage 2, only when stage 1's inlier ratio over all
    correspondences is below ``fallback_ratio`` (harder than ~90% outliers, or a failed stage
    1): :class:`OpenCVUsacMsac` with its defaults (2,000-point subsample, 10,000 iterations),
    whose larger subsample keeps enough inliers at 95% outliers; the result with more inliers
    wins. Without ``poselib`` only stage 2 runs.
    """

    default_conf = {**PoseLibLORansac.default_conf, "min_iterations": 10,
                    "max_iterations": 5000, "max_points": 250, "bundle_iterations": 5,
                    "refine": "gn", "refine_max_points": 1000, "fallback_ratio": 0.07}

    def _fallback(self, p: CorrespondenceProblem) -> PoseResult:
        c = self.conf
        return OpenCVUsacMsac(threshold=c["threshold"], confidence=c["success_prob"],
                              seed=c["seed"])._solve(p)

    def _solve(self, p: CorrespondenceProblem) -> PoseResult:
        try:
            import poselib  # noqa: F401
        except ImportError:
            res = self._fallback(p)
            res.info["stage"] = "usac_fallback"
            return res
        res = super()._solve(p)
        res.info["stage"] = "poselib"
        if p.n >= 4 and res.num_inliers < self.conf["fallback_ratio"] * p.n:
            res2 = self._fallback(p)
            res2.iterations += res.iterations
            res2.info["stage"] = "usac_fallback"
            if not res.success or (res2.success and res2.num_inliers >= res.num_inliers):
                return res2
        return res


register_alias("pnp_default", "lo_ransac_subsampled")
