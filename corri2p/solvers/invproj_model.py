"""DeepI2P's inverse-camera-projection cost, its derivatives and its initial guess (batched numpy).

Parametrisation (docs/SOLVERS.md): the candidate pose is ``T_cam_pc = [R | t]``, a point of the
pc frame goes to ``p = R X + t`` in the camera (as DeepI2P's ceres functors do). 2D mode:
``x = (yaw, tx, ty, tz)``, ``R = R_y(yaw)`` (:func:`corri2p.geometry.rotation_about_y`,
Rodrigues about y). 3D mode: ``x = (w, tx, ty, tz)``, ``R = Rodrigues(w)``. The bounds act on
``t`` (protocol: tx in [-5, 5], ty in [-0.1, 0.1], tz in [-10, 10]).

The image spans ``[lo, hi] = [-0.5, W - 0.5] x [-0.5, H - 0.5]`` (pixel centres at integers,
as the ground-truth labels; the DeepI2P code uses ``[0, W - 1]``). With ``(u, v)`` the pixel of p:

- predicted-in point, a block of 3 residuals:
  ``r_u = max(lo_u - u, 0) + max(u - hi_u, 0)`` (likewise ``r_v``) and ``r_z = 100 max(-z, 0)``;
- predicted-out point, 1 residual: ``r_o = (d_u + d_v) 1(d_u > 0, d_v > 0, z > 0)`` with
  ``d_u = (hi_u - lo_u)/2 - |u - (lo_u + hi_u)/2|``: the margins to the nearest borders while
  it still projects inside (DeepI2P sums the u and v margins).

Cost, as ceres with ``CauchyLoss(1)`` per residual block:
``C = 1/2 sum_blocks log(1 + ||r_block||^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from corri2p.geometry import rotation_about_y, se3_from_Rt

__all__ = ["FrustumCost", "initial_guess", "params_to_T", "rodrigues", "wrap_pi"]


def wrap_pi(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _skew(w: np.ndarray) -> np.ndarray:
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -w[..., 2], w[..., 1]
    S[..., 1, 0], S[..., 1, 2] = w[..., 2], -w[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -w[..., 1], w[..., 0]
    return S


def rodrigues(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``exp([w]x)`` and left Jacobian ``J_l(w)``, both (..., 3, 3), for (..., 3) w.

    ``J_l = I + (1 - cos a)/a^2 [w]x + (a - sin a)/a^3 [w]x^2``, so that
    ``d(exp(w) X)/dw = -[exp(w) X]x J_l(w)``.
    """
    w = np.asarray(w, dtype=np.float64)
    a = np.linalg.norm(w, axis=-1)[..., None, None]
    S = _skew(w)
    S2 = S @ S
    small = a < 1e-8
    a_s = np.where(small, 1.0, a)
    A = np.where(small, 1.0, np.sin(a_s) / a_s)
    B = np.where(small, 0.5, (1 - np.cos(a_s)) / a_s**2)
    C = np.where(small, 1.0 / 6.0, (a_s - np.sin(a_s)) / a_s**3)
    eye = np.eye(3)
    return eye + A * S + B * S2, eye + B * S + C * S2


def params_to_T(x: np.ndarray, mode: str) -> np.ndarray:
    """(..., 4) [2D] or (..., 6) [3D] parameters -> (..., 4, 4) T_cam_pc."""
    x = np.asarray(x, dtype=np.float64)
    R = rotation_about_y(x[..., 0]) if mode == "2d" else rodrigues(x[..., :3])[0]
    return se3_from_Rt(R, x[..., -3:])


def initial_guess(points_pc: np.ndarray, labels: np.ndarray,
                  front_margin: float | None = 10.0) -> tuple[float, np.ndarray]:
    """DeepI2P's initial yaw and point filter.

    ``yaw0 = wrap(atan2(m_z, m_x) - pi/2)`` with ``m`` the mean of the predicted-in points
    (``R_y(yaw0)`` turns that bearing onto the optical axis +z). Points are kept when
    ``(R_y(yaw0) X)_z > min_in((R_y(yaw0) X)_z) - front_margin`` (None: keep all).
    Returns (yaw0, keep mask (N,)).
    """
    m = points_pc[labels].mean(axis=0)
    yaw0 = float(wrap_pi(np.arctan2(m[2], m[0]) - np.pi / 2))
    keep = np.ones(len(points_pc), bool)
    if front_margin is not None:
        z = points_pc @ rotation_about_y(yaw0)[2]
        keep = z > z[labels].min() - front_margin
    return yaw0, keep


@dataclass
class FrustumCost:
    """The cost of one classification problem, evaluated for a batch of B parameter vectors."""

    points_in: np.ndarray  # (Ni, 3) predicted-in points, pc frame
    points_out: np.ndarray  # (No, 3) predicted-out points
    K: np.ndarray
    width: int
    height: int
    mode: str = "2d"  # "2d" (4 params) or "3d" (6 params)
    z_weight: float = 100.0
    dtype: type = np.float64  # of the residuals (float32 in the fast solver's iterations)

    def __post_init__(self):
        if self.mode not in ("2d", "3d"):
            raise ValueError(f"mode must be '2d' or '3d', got {self.mode!r}")
        if not np.allclose(self.K[2], [0.0, 0.0, 1.0]):
            raise ValueError("K must have last row (0, 0, 1)")
        self._Xh_in = np.ascontiguousarray(np.c_[self.points_in, np.ones(len(self.points_in))].T,
                                           dtype=self.dtype)
        self._Xh_out = np.ascontiguousarray(
            np.c_[self.points_out, np.ones(len(self.points_out))].T, dtype=self.dtype)
        self.lo = np.array([-0.5, -0.5])
        self.hi = np.array([self.width - 0.5, self.height - 0.5])

    @property
    def n_params(self) -> int:
        return 4 if self.mode == "2d" else 6

    def _rot(self, x: np.ndarray):
        if self.mode == "2d":
            return rotation_about_y(x[:, 0]), None
        return rodrigues(x[:, :3])

    def _project(self, Xh: np.ndarray, R: np.ndarray, t: np.ndarray):
        """(z, u, v), each (B, N), of the homogeneous points ``Xh`` (4, N) in ``self.dtype``:
        one matrix product ``(K [R | t]) Xh`` for the whole batch."""
        M = np.einsum("ij,bjk->bik", self.K, np.concatenate([R, t[:, :, None]], axis=2))
        B, N = len(R), Xh.shape[1]
        Q = (M.reshape(3 * B, 4).astype(self.dtype) @ Xh).reshape(B, 3, N)
        pz = Q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            iz = 1.0 / pz
            u = Q[:, 0] * iz
            v = Q[:, 1] * iz
        return pz, u, v

    def residuals(self, x: np.ndarray):
        """Per-block squared norms ``s_in`` (B, Ni), ``s_out`` (B, No) and intermediates."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        R, Jl = self._rot(x)
        t = x[:, -3:]
        lo, hi = self.lo, self.hi
        zi, ui, vi = self._project(self._Xh_in, R, t)
        c, h = (lo + hi) / 2, (hi - lo) / 2
        with np.errstate(invalid="ignore"):
            # max(lo - u, 0) + max(u - hi, 0) == max(|u - c| - h, 0) for lo < hi
            ru = np.abs(ui - c[0])
            ru -= h[0]
            np.maximum(ru, 0, out=ru)
            rv = np.abs(vi - c[1])
            rv -= h[1]
            np.maximum(rv, 0, out=rv)
        rz = np.maximum(-zi, 0)
        rz *= self.z_weight
        s_in = ru * ru
        s_in += rv * rv
        s_in += rz * rz
        zo, uo, vo = self._project(self._Xh_out, R, t)
        with np.errstate(invalid="ignore"):
            du = h[0] - np.abs(uo - c[0])
            dv = h[1] - np.abs(vo - c[1])
            ind = (du > 0) & (dv > 0) & (zo > 0)
        du += dv
        ro = np.where(ind, du, 0)
        cache = dict(R=R, Jl=Jl, x=x, inside=(ui, vi, zi, ru, rv, rz), outside=(uo, vo, ro, ind))
        s_in[~np.isfinite(s_in)] = np.inf
        return s_in, ro * ro, cache

    @staticmethod
    def take(cache: dict, rows: np.ndarray) -> dict:
        """The cache of :meth:`residuals` restricted to the batch rows ``rows``."""
        return dict(R=cache["R"][rows], Jl=None if cache["Jl"] is None else cache["Jl"][rows],
                    x=cache["x"][rows], inside=tuple(a[rows] for a in cache["inside"]),
                    outside=tuple(a[rows] for a in cache["outside"]))

    def cost(self, x: np.ndarray) -> np.ndarray:
        """(B,) ``1/2 sum log(1 + s)`` over all blocks."""
        s_in, s_out, _ = self.residuals(x)
        return 0.5 * (np.log1p(s_in).sum(axis=1, dtype=np.float64)
                      + np.log1p(s_out).sum(axis=1, dtype=np.float64))

    def _gather(self, X_set, b, n, cache):
        """Camera-frame points p (A, 3), rotated points q = R X (A, 3) at entries (b, n)."""
        q = np.einsum("aij,aj->ai", cache["R"][b], X_set[n])
        return q + cache["x"][b, -3:], q

    def _dpdx(self, X_set, q, b, n, cache) -> np.ndarray:
        """(A, 3, P) derivative of p w.r.t. the parameters at the gathered entries (b, n)."""
        A = len(b)
        D = np.zeros((A, 3, self.n_params))
        if self.mode == "2d":
            yaw = cache["x"][b, 0]
            X = X_set[n]
            cy, sy = np.cos(yaw), np.sin(yaw)
            D[:, 0, 0] = -sy * X[:, 0] + cy * X[:, 2]
            D[:, 2, 0] = -cy * X[:, 0] - sy * X[:, 2]
        else:
            D[:, :, :3] = -_skew(q) @ cache["Jl"][b]
        D[:, 0, -3], D[:, 1, -2], D[:, 2, -1] = 1.0, 1.0, 1.0
        return D

    def _pix_grad(self, pp):
        """(A, 3) du/dp and dv/dp at camera points pp (A, 3)."""
        K = self.K
        izz = 1.0 / pp[:, 2]
        du = np.stack([K[0, 0] * izz, K[0, 1] * izz,
                       -(K[0, 0] * pp[:, 0] + K[0, 1] * pp[:, 1]) * izz * izz], axis=1)
        dv = np.stack([np.zeros_like(izz), K[1, 1] * izz, -K[1, 1] * pp[:, 1] * izz * izz],
                      axis=1)
        return du, dv

    def jacobian_blocks(self, cache):
        """Residuals and Jacobians of the non-zero blocks.

        Returns a list of (offset, b (A,), n (A,), r (A, k), J (A, k, P)): restart b, block
        ``offset + n`` (in-blocks first: offset 0, k = 3; then out-blocks: offset Ni, k = 1);
        zero blocks have zero gradient and are left out.
        """
        lo, hi = self.lo, self.hi
        ui, vi, zi, ru, rv, rz = cache["inside"]
        out = []
        b, n = np.nonzero((ru > 0) | (rv > 0) | (rz > 0))
        if len(b):
            pp, q = self._gather(self.points_in, b, n, cache)
            du, dv = self._pix_grad(pp)
            uu, vv = ui[b, n], vi[b, n]
            su = np.where(uu < lo[0], -1.0, np.where(uu > hi[0], 1.0, 0.0))
            sv = np.where(vv < lo[1], -1.0, np.where(vv > hi[1], 1.0, 0.0))
            gz = np.zeros((len(b), 3))
            gz[:, 2] = np.where(pp[:, 2] < 0, -self.z_weight, 0.0)
            G = np.stack([su[:, None] * du, sv[:, None] * dv, gz], axis=1)  # (A, 3, 3)
            J = G @ self._dpdx(self.points_in, q, b, n, cache)
            r = np.stack([ru[b, n], rv[b, n], rz[b, n]], axis=1)
            out.append((0, b, n, r, J))
        uo, vo, ro, ind = cache["outside"]
        b, n = np.nonzero(ind)
        if len(b):
            pp, q = self._gather(self.points_out, b, n, cache)
            du, dv = self._pix_grad(pp)
            c = (lo + hi) / 2
            G = (-np.sign(uo[b, n] - c[0])[:, None] * du
                 - np.sign(vo[b, n] - c[1])[:, None] * dv)
            J = G[:, None, :] @ self._dpdx(self.points_out, q, b, n, cache)
            out.append((len(self.points_in), b, n, ro[b, n][:, None], J))
        return out
