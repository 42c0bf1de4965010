"""The inverse-projection cost and its Gauss-Newton normal equations in one pass over the points
(numba): what :class:`corri2p.solvers.invproj_model.FrustumCost` computes with numpy
temporaries, fused per restart and point, in float64.

For each parameter vector ``b`` of a batch: ``c_b = 1/2 sum_blocks log(1 + ||r||^2)`` and, with
``want_normal``, the IRLS-weighted normal equations of :func:`corri2p.solvers.invproj.batched_lm`:
``H_b = sum_blocks w J^T J``, ``g_b = sum_blocks w J^T r``, ``w = 1 / (1 + ||r||^2)``, over the
non-zero blocks (the residuals, their Jacobians and the conventions of ``FrustumCost``: image
span ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``, ``r_z = 100 max(-z, 0)``, out-points' summed
margins). A block whose squared norm is not finite makes ``c_b`` infinite and adds nothing to
``H_b`` or ``g_b``. One thread, sums in point order: the same bits on every run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .invproj_model import FrustumCost

__all__ = ["frustum_pass", "run_lm", "log1p"]


@njit(cache=True, inline="always", error_model="numpy")
def log1p(s: float) -> float:
    """``log(1 + s)`` for ``s >= 0``, to 1e-13 relative, in basic arithmetic (twice as fast as
    libm's here): a series below 1e-3; above, ``1 + s = m 2^e`` with ``m`` in
    ``[sqrt(1/2), sqrt(2))`` and ``log m = 2 atanh(f)``, ``f = (m - 1) / (m + 1)``,
    ``|f| < 0.172``, by its series to ``f^15``."""
    if s < 1e-3:
        return s * (1.0 - s * (0.5 - s * (1.0 / 3.0 - s * (0.25 - s * 0.2))))
    m, e = math.frexp(1.0 + s)
    if m < 0.7071067811865476:
        m *= 2.0
        e -= 1
    f = (m - 1.0) / (m + 1.0)
    f2 = f * f
    p = 1.0 + f2 * (1.0 / 3.0 + f2 * (1.0 / 5.0 + f2 * (1.0 / 7.0 + f2 * (
        1.0 / 9.0 + f2 * (1.0 / 11.0 + f2 * (1.0 / 13.0 + f2 * (1.0 / 15.0)))))))
    return e * 0.6931471805599453 + 2.0 * f * p


@njit(cache=True, inline="always", error_model="numpy")
def _rotation(x, mode3d, R, D):
    """``R`` (3, 3) of the parameters ``x`` and ``D``: 2D ``dR / dyaw`` (``R = R_y(yaw)``),
    3D the left Jacobian ``J_l(w)`` of ``R = exp([w]x)`` (:func:`.invproj_model.rodrigues`)."""
    if not mode3d:
        s, c = math.sin(x[0]), math.cos(x[0])
        R[:] = 0.0
        D[:] = 0.0
        R[0, 0], R[0, 2], R[1, 1], R[2, 0], R[2, 2] = c, s, 1.0, -s, c
        D[0, 0], D[0, 2], D[2, 0], D[2, 2] = -s, c, -c, -s
        return
    w0, w1, w2 = x[0], x[1], x[2]
    a = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if a < 1e-8:
        A, B, C = 1.0, 0.5, 1.0 / 6.0
    else:
        A, B, C = math.sin(a) / a, (1.0 - math.cos(a)) / (a * a), (a - math.sin(a)) / (a * a * a)
    S = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    S2 = S @ S
    for i in range(3):
        for j in range(3):
            e = 1.0 if i == j else 0.0
            R[i, j] = e + A * S[i, j] + B * S2[i, j]
            D[i, j] = e + B * S[i, j] + C * S2[i, j]


@njit(cache=True, inline="always", error_model="numpy")
def _block_norms(R, t0, t1, t2, K, PinT, PoutT, cu, cv, hu, hv, zw, buf):
    """Each block's squared norm into ``buf`` (in-blocks, then out-blocks) at the pose
    ``[R | t]``: ``u = M_0 X / M_2 X`` etc. with ``M = K [R | t]``. Selects, not branches or
    max(): the two loops vectorise."""
    ni, no = PinT.shape[1], PoutT.shape[1]
    x0, x1, x2 = PinT[0], PinT[1], PinT[2]
    y0, y1, y2 = PoutT[0], PoutT[1], PoutT[2]
    a00 = K[0, 0] * R[0, 0] + K[0, 1] * R[1, 0] + K[0, 2] * R[2, 0]
    a01 = K[0, 0] * R[0, 1] + K[0, 1] * R[1, 1] + K[0, 2] * R[2, 1]
    a02 = K[0, 0] * R[0, 2] + K[0, 1] * R[1, 2] + K[0, 2] * R[2, 2]
    a03 = K[0, 0] * t0 + K[0, 1] * t1 + K[0, 2] * t2
    a10 = K[1, 1] * R[1, 0] + K[1, 2] * R[2, 0]
    a11 = K[1, 1] * R[1, 1] + K[1, 2] * R[2, 1]
    a12 = K[1, 1] * R[1, 2] + K[1, 2] * R[2, 2]
    a13 = K[1, 1] * t1 + K[1, 2] * t2
    a20, a21, a22, a23 = R[2, 0], R[2, 1], R[2, 2], t2
    for n in range(ni):
        z = a20 * x0[n] + a21 * x1[n] + a22 * x2[n] + a23
        iz = 1.0 / z
        u = (a00 * x0[n] + a01 * x1[n] + a02 * x2[n] + a03) * iz - cu
        v = (a10 * x0[n] + a11 * x1[n] + a12 * x2[n] + a13) * iz - cv
        ru = (-u if u < 0.0 else u) - hu
        ru = 0.0 if ru <= 0.0 else ru  # (NaN stays NaN: a non-finite in-block)
        rv = (-v if v < 0.0 else v) - hv
        rv = 0.0 if rv <= 0.0 else rv
        rz = -zw * z if z < 0.0 else 0.0
        buf[n] = ru * ru + rv * rv + rz * rz
    for n in range(no):
        z = a20 * y0[n] + a21 * y1[n] + a22 * y2[n] + a23
        iz = 1.0 / z
        u = (a00 * y0[n] + a01 * y1[n] + a02 * y2[n] + a03) * iz - cu
        v = (a10 * y0[n] + a11 * y1[n] + a12 * y2[n] + a13) * iz - cv
        du = hu - (-u if u < 0.0 else u)
        dv = hv - (-v if v < 0.0 else v)
        ro = du + dv if (du > 0.0) & (dv > 0.0) & (z > 0.0) else 0.0
        buf[ni + n] = ro * ro


@njit(cache=True, inline="always", error_model="numpy")
def _half_log1p_lanes(vals, ones, out, m):
    """``out[i] = 1/2 log1p(vals[i])`` for the first ``m`` values (finite, > 0): the
    arithmetic of :func:`log1p` exactly, written so that the loops vectorise: ``frexp`` from
    the bits of ``1 + s`` (``ones``, scratch), selects for its branches."""
    for i in range(m):
        ones[i] = 1.0 + vals[i]
    bits = ones.view(np.int64)
    for i in range(m):
        b = bits[i]
        out[i] = float(((b >> 52) & 0x7FF) - 1022)  # frexp's exponent (1 + s is normal)
        bits[i] = (b & 0x000FFFFFFFFFFFFF) | 0x3FE0000000000000  # its mantissa, in [0.5, 1)
    for i in range(m):
        s, mm, e = vals[i], ones[i], out[i]
        low = mm < 0.7071067811865476
        mm = mm * 2.0 if low else mm
        e = e - 1.0 if low else e
        f = (mm - 1.0) / (mm + 1.0)
        f2 = f * f
        p = 1.0 + f2 * (1.0 / 3.0 + f2 * (1.0 / 5.0 + f2 * (1.0 / 7.0 + f2 * (
            1.0 / 9.0 + f2 * (1.0 / 11.0 + f2 * (1.0 / 13.0 + f2 * (1.0 / 15.0)))))))
        big = e * 0.6931471805599453 + 2.0 * f * p
        small = s * (1.0 - s * (0.5 - s * (1.0 / 3.0 - s * (0.25 - s * 0.2))))
        out[i] = 0.5 * (small if s < 1e-3 else big)


@njit(cache=True, inline="always", error_model="numpy")
def _sum_log1p(buf, scratch):
    """``1/2 sum log1p(s)`` over the blocks' squared norms (zeros skipped, in block order);
    infinite when one is not finite (only an in-block can be: an out-block counts only while
    its point projects inside). The non-zero norms are gathered first (without a branch),
    their halved logs computed in lanes (:func:`_half_log1p_lanes`), then summed in order:
    the same bits as adding ``0.5 * log1p(s)`` block by block. ``scratch`` (3, blocks)."""
    vals, ones, out = scratch[0], scratch[1], scratch[2]
    m = 0
    bad = False
    for n in range(buf.shape[0]):
        s = buf[n]
        vals[m] = s
        m += s > 0.0
        bad |= not (s >= 0.0 and s < np.inf)
    if bad:
        return np.inf
    _half_log1p_lanes(vals, ones, out, m)
    cost = 0.0
    for i in range(m):
        cost += out[i]
    return cost


@njit(cache=True, nogil=True, error_model="numpy")
def _costs(X, mode3d, PinT, PoutT, K, cu, cv, hu, hv, zw, c, bufs):
    """The costs alone, per batch row (:func:`_block_norms`, :func:`_sum_log1p`); each row's
    blocks' squared norms are left in ``bufs`` (B, blocks) for :func:`_normal`."""
    R, D = np.empty((3, 3)), np.empty((3, 3))
    P = X.shape[1]
    scratch = np.empty((3, bufs.shape[1]))
    for b in range(X.shape[0]):
        _rotation(X[b], mode3d, R, D)
        _block_norms(R, X[b, P - 3], X[b, P - 2], X[b, P - 1], K, PinT, PoutT, cu, cv, hu, hv,
                     zw, bufs[b])
        c[b] = _sum_log1p(bufs[b], scratch)


@njit(cache=True, nogil=True, error_model="numpy")
def _pass(X, mode3d, Pin, Pout, PinT, PoutT, K, cu, cv, hu, hv, zw, c, H, g):
    """Costs and normal equations (module doc): the blocks' norms first
    (:func:`_block_norms`), then the Jacobians of the non-zero blocks only (:func:`_normal`)."""
    buf = np.empty(Pin.shape[0] + Pout.shape[0])
    scratch = np.empty((3, buf.shape[0]))
    R, D = np.empty((3, 3)), np.empty((3, 3))
    P = H.shape[1]
    for b in range(X.shape[0]):
        _rotation(X[b], mode3d, R, D)
        _block_norms(R, X[b, P - 3], X[b, P - 2], X[b, P - 1], K, PinT, PoutT, cu, cv, hu, hv,
                     zw, buf)
        c[b] = _sum_log1p(buf, scratch)
        _normal(X[b], mode3d, R, D, buf, Pin, Pout, K, cu, cv, hu, hv, zw, H[b], g[b])


@njit(cache=True, nogil=True, error_model="numpy")
def _normal(x, mode3d, R, D, buf, Pin, Pout, K, cu, cv, hu, hv, zw, H, g):  # noqa: C901
    """The normal equations ``H`` (P, P), ``g`` (P,) at the parameters ``x`` (its rotation
    ``R`` and ``D``, :func:`_rotation`) from its blocks' squared norms ``buf``: the Jacobians
    of the non-zero blocks only."""
    P = H.shape[0]
    ni = Pin.shape[0]
    k00, k01, k02 = K[0, 0], K[0, 1], K[0, 2]
    k11, k12 = K[1, 1], K[1, 2]
    Jrow = np.zeros((3, P))
    dpdx = np.zeros((3, P))
    t0, t1, t2 = x[P - 3], x[P - 2], x[P - 1]
    for i in range(P):
        g[i] = 0.0
        for j in range(P):
            H[i, j] = 0.0
    # the translation columns of dp/dx are the identity
    for a in range(3):
        for j in range(P):
            dpdx[a, j] = 0.0
        dpdx[a, P - 3 + a] = 1.0
    for n in range(buf.shape[0]):
        s = buf[n]
        if not (s > 0.0 and s < np.inf):
            continue
        inside = n < ni
        if inside:
            X0, X1, X2 = Pin[n, 0], Pin[n, 1], Pin[n, 2]
        else:
            X0, X1, X2 = Pout[n - ni, 0], Pout[n - ni, 1], Pout[n - ni, 2]
        q0 = R[0, 0] * X0 + R[0, 1] * X1 + R[0, 2] * X2
        q1 = R[1, 0] * X0 + R[1, 1] * X1 + R[1, 2] * X2
        q2 = R[2, 0] * X0 + R[2, 1] * X1 + R[2, 2] * X2
        p0, p1, p2 = q0 + t0, q1 + t1, q2 + t2
        iz = 1.0 / p2
        u = (k00 * p0 + k01 * p1 + k02 * p2) * iz
        v = (k11 * p1 + k12 * p2) * iz
        # dp/dx: the rotation's columns (2D: dR/dyaw X; 3D: -[q]x J_l)
        if mode3d:
            for j in range(3):
                a0, a1, a2 = D[0, j], D[1, j], D[2, j]
                dpdx[0, j] = -(-q2 * a1 + q1 * a2)
                dpdx[1, j] = -(q2 * a0 - q0 * a2)
                dpdx[2, j] = -(-q1 * a0 + q0 * a1)
        else:
            dpdx[0, 0] = D[0, 0] * X0 + D[0, 1] * X1 + D[0, 2] * X2
            dpdx[1, 0] = D[1, 0] * X0 + D[1, 1] * X1 + D[1, 2] * X2
            dpdx[2, 0] = D[2, 0] * X0 + D[2, 1] * X1 + D[2, 2] * X2
        # du/dp, dv/dp
        izz = iz * iz
        du0, du1, du2 = k00 * iz, k01 * iz, -(k00 * p0 + k01 * p1) * izz
        dv1, dv2 = k11 * iz, -k11 * p1 * izz
        w = 1.0 / (1.0 + s)
        if inside:
            r0 = max(abs(u - cu) - hu, 0.0)
            r1 = max(abs(v - cv) - hv, 0.0)
            r2 = zw * max(-p2, 0.0)
            su = -1.0 if u < cu - hu else (1.0 if u > cu + hu else 0.0)
            sv = -1.0 if v < cv - hv else (1.0 if v > cv + hv else 0.0)
            gz = -zw if p2 < 0.0 else 0.0
            for j in range(P):
                Jrow[0, j] = su * (du0 * dpdx[0, j] + du1 * dpdx[1, j] + du2 * dpdx[2, j])
                Jrow[1, j] = sv * (dv1 * dpdx[1, j] + dv2 * dpdx[2, j])
                Jrow[2, j] = gz * dpdx[2, j]
            nk = 3
        else:
            r0 = (hu - abs(u - cu)) + (hv - abs(v - cv))
            r1, r2 = 0.0, 0.0
            su = -1.0 if u - cu < 0.0 else (1.0 if u - cu > 0.0 else 0.0)
            sv = -1.0 if v - cv < 0.0 else (1.0 if v - cv > 0.0 else 0.0)
            for j in range(P):
                Jrow[0, j] = (-su * (du0 * dpdx[0, j] + du1 * dpdx[1, j] + du2 * dpdx[2, j])
                              - sv * (dv1 * dpdx[1, j] + dv2 * dpdx[2, j]))
            nk = 1
        for k in range(nk):
            rk = r0 if k == 0 else (r1 if k == 1 else r2)
            for i in range(P):
                wi = w * Jrow[k, i]
                g[i] += wi * rk
                for j in range(i, P):
                    H[i, j] += wi * Jrow[k, j]
    for i in range(P):
        for j in range(i):
            H[i, j] = H[j, i]


@njit(cache=True, inline="always", error_model="numpy")
def _solve_small(A, b, out):
    """``out = A^-1 b`` for a small dense ``A`` by Gaussian elimination with partial pivoting
    (``A`` and ``b`` are overwritten); False when ``A`` is singular."""
    n = A.shape[0]
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(A[i, k]) > abs(A[p, k]):
                p = i
        if A[p, k] == 0.0 or not np.isfinite(A[p, k]):
            return False
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k, n):
                A[i, j] -= f * A[k, j]
            b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for j in range(k + 1, n):
            acc -= A[k, j] * out[j]
        out[k] = acc / A[k, k]
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _lm(X, lo, hi, max_iterations, ftol, xtol, dedupe_tol, alphas, mode3d, Pin, Pout, PinT,
        PoutT, K, cu, cv, hu, hv, zw, C):  # noqa: C901
    """:func:`corri2p.solvers.invproj.batched_lm`'s loop, compiled (its doc); ``X`` (B, P)
    is updated in place, ``C`` (B,) receives the costs; returns the iterations run."""
    B, P = X.shape
    na = alphas.shape[0]
    for b in range(B):
        for j in range(P):
            X[b, j] = min(max(X[b, j], lo[j]), hi[j])
    lam = np.full(B, 1e-3)
    running = np.ones(B, np.bool_)
    H = np.zeros((B, P, P))
    G = np.zeros((B, P))
    _pass(X, mode3d, Pin, Pout, PinT, PoutT, K, cu, cv, hu, hv, zw, C, H, G)
    nblocks = Pin.shape[0] + Pout.shape[0]
    R, D = np.empty((3, 3)), np.empty((3, 3))
    Am = np.empty((P, P))
    rhs = np.empty(P)
    dx = np.empty(P)
    frozen = np.empty(P, np.bool_)
    it = 0
    for it in range(1, max_iterations + 1):
        idx = np.flatnonzero(running)
        A = idx.shape[0]
        if A == 0:
            break
        cand = np.empty((na * A, P))
        for r in range(A):
            b = idx[r]
            for j in range(P):
                gj = G[b, j]
                frozen[j] = (X[b, j] <= lo[j] and gj > 0.0) or (X[b, j] >= hi[j] and gj < 0.0)
            for i in range(P):
                for j in range(P):
                    Am[i, j] = 0.0 if (frozen[i] or frozen[j]) else H[b, i, j]
                rhs[i] = 0.0 if frozen[i] else G[b, i]
            for i in range(P):
                Am[i, i] = 1.0 if frozen[i] else Am[i, i] + lam[b] * max(Am[i, i], 1e-9)
            diag = np.empty(P)
            for i in range(P):
                diag[i] = Am[i, i]
            g0 = rhs.copy()
            if not _solve_small(Am, rhs, dx):
                for i in range(P):
                    dx[i] = g0[i] / max(diag[i], 1e-9)
            for a in range(na):
                for j in range(P):
                    cand[a * A + r, j] = min(max(X[b, j] - alphas[a] * dx[j], lo[j]), hi[j])
        cc = np.empty(na * A)
        bufs = np.empty((na * A, nblocks))
        _costs(cand, mode3d, PinT, PoutT, K, cu, cv, hu, hv, zw, cc, bufs)
        acc = np.zeros(A, np.bool_)
        pick = np.empty(A, np.int64)
        cn = np.empty(A)
        for r in range(A):
            best, bc = 0, np.inf
            for a in range(na):
                v = cc[a * A + r]
                if np.isfinite(v) and v < bc:
                    best, bc = a, v
            pick[r], cn[r] = best * A + r, bc
            acc[r] = np.isfinite(bc) and bc < C[idx[r]]
        na_acc = 0
        for r in range(A):
            na_acc += acc[r]
        # the accepted candidates' normal equations, from the norms their costs left
        xs = np.empty((na_acc, P))
        Hn = np.zeros((na_acc, P, P))
        Gn = np.zeros((na_acc, P))
        k = 0
        for r in range(A):
            if acc[r]:
                xs[k] = cand[pick[r]]
                _rotation(xs[k], mode3d, R, D)
                _normal(xs[k], mode3d, R, D, bufs[pick[r]], Pin, Pout, K, cu, cv, hu, hv, zw,
                        Hn[k], Gn[k])
                k += 1
        k = 0
        for r in range(A):
            b = idx[r]
            if acc[r]:
                rel = (C[b] - cn[r]) / max(C[b], 1e-12)
                step = 0.0
                for j in range(P):
                    step += (xs[k, j] - X[b, j]) ** 2
                step = math.sqrt(step)
                X[b] = xs[k]
                C[b] = cn[r]
                H[b] = Hn[k]
                G[b] = Gn[k]
                lam[b] = max(lam[b] / 3.0, 1e-9)
                if rel < ftol or step < xtol:
                    running[b] = False
                k += 1
            else:
                lam[b] *= 4.0
                if lam[b] > 1e10:
                    running[b] = False
        # drop running restarts that landed on another running restart
        idx = np.flatnonzero(running)
        if idx.shape[0] > 1 and it % 5 == 0:
            drop = np.zeros(idx.shape[0], np.bool_)
            for jj in range(idx.shape[0]):
                for ii in range(jj):
                    d = 0.0
                    for q in range(P):
                        d = max(d, abs(X[idx[ii], q] - X[idx[jj], q]))
                    if d < dedupe_tol:
                        drop[jj] = True
                        break
            for jj in range(idx.shape[0]):
                if drop[jj]:
                    running[idx[jj]] = False
    return it


def run_lm(cost: FrustumCost, X0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           max_iterations: int, ftol: float, xtol: float, dedupe_tol: float,
           alphas: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray, int]:
    """The compiled batched LM (:func:`_lm`) on ``cost``'s points: (X, costs, iterations)."""
    X = np.array(X0, dtype=np.float64, order="C", ndmin=2)
    box = _box(cost)
    C = np.empty(len(X))
    it = _lm(X, np.asarray(lo, np.float64), np.asarray(hi, np.float64), int(max_iterations),
             float(ftol), float(xtol), float(dedupe_tol), np.asarray(alphas, np.float64),
             cost.mode == "3d", _points(cost, "in"), _points(cost, "out"),
             _points(cost, "in", True), _points(cost, "out", True),
             np.ascontiguousarray(cost.K, dtype=np.float64), *box, C)
    return X, C, int(it)


def frustum_pass(cost: FrustumCost, X: np.ndarray, want_normal: bool = True
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(c (B,), H (B, P, P), g (B, P))`` of the parameter vectors ``X`` (B, P) on the points
    of ``cost`` (module doc); ``H`` and ``g`` zero without ``want_normal``."""
    X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
    B, P = X.shape
    box = _box(cost)
    K = np.ascontiguousarray(cost.K, dtype=np.float64)
    mode3d = cost.mode == "3d"
    c = np.empty(B)
    H = np.zeros((B, P, P))
    g = np.zeros((B, P))
    if want_normal:
        _pass(X, mode3d, _points(cost, "in"), _points(cost, "out"), _points(cost, "in", True),
              _points(cost, "out", True), K, *box, c, H, g)
    else:
        bufs = np.empty((B, len(_points(cost, "in")) + len(_points(cost, "out"))))
        _costs(X, mode3d, _points(cost, "in", True), _points(cost, "out", True), K, *box, c, bufs)
    return c, H, g


def _box(cost: FrustumCost) -> tuple[float, float, float, float, float]:
    """The image span's centre and half sizes ``(cu, cv, hu, hv)`` and the z weight."""
    lo, hi = cost.lo, cost.hi
    return (float((lo[0] + hi[0]) / 2), float((lo[1] + hi[1]) / 2), float((hi[0] - lo[0]) / 2),
            float((hi[1] - lo[1]) / 2), float(cost.z_weight))


def _points(cost: FrustumCost, which: str, transposed: bool = False) -> np.ndarray:
    """The cost's in / out points as contiguous float64, (N, 3) or (3, N) (cached on the
    cost)."""
    key = f"_f64_{which}_{'T' if transposed else 'N'}"
    if not hasattr(cost, key):
        pts = np.asarray(cost.points_in if which == "in" else cost.points_out, np.float64)
        pts = pts.reshape(-1, 3)
        setattr(cost, key, np.ascontiguousarray(pts.T if transposed else pts))
    return getattr(cost, key)
