"""Machine-independent arithmetic: the same bits on every x86-64 CPU, BLAS and SIMD level.

numpy's ``@`` / ``dot`` / ``linalg`` go through OpenBLAS, whose kernel (chosen at run time per
CPU, or by ``OPENBLAS_CORETYPE``) changes the order and fusing (FMA) of the sums; numpy's
``sin``, ``cos``, ``exp``, ``arctan2``, ... pick SIMD loops per CPU (AVX-512, AVX2, SSE), and
glibc's ``libm`` (``math.sin``, scipy's rotations) picks FMA or non-FMA code per CPU. Each
gives a different last bit on another machine, so data written through them are not
byte-identical across machines (``docs/REPRODUCIBILITY.md``).

Every function here uses only IEEE-754 basic operations (``+ - * /``, ``sqrt``), which are
correctly rounded on every machine, as separate numpy ufunc calls in a fixed order (separate
calls cannot be fused into FMAs), plus exact operations (``rint``, ``ldexp``, comparisons). The
transcendental functions are accurate to a few ulp (tested against numpy), not correctly
rounded: what matters here is that they round the same way everywhere.

Use these wherever a value is written to a file that a checksum guards (the synthetic
generator, the preps); hot paths of training and inference may use numpy and torch freely.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["matmul", "compose", "norm", "sin", "cos", "sincos", "exp", "atan2",
           "rotation_z", "rotation_zyx", "rotation_from_rotvec", "quaternion_to_matrix",
           "matrix_to_quaternion"]


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for (..., n, k) and (..., k, m), broadcasting like ``np.matmul``.

    ``out[i, j] = (((a[i, 0] b[0, j]) + a[i, 1] b[1, j]) + ...)``: products and sums in index
    order, each rounded once. Meant for small ``k`` (3 or 4); ``n`` may be millions.
    """
    a = np.asarray(a)
    b = np.asarray(b)
    if a.ndim < 2 or b.ndim < 2 or a.shape[-1] != b.shape[-2]:
        raise ValueError(f"matmul: shapes {a.shape} and {b.shape} do not chain")
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for k in range(1, a.shape[-1]):
        out = out + a[..., :, k, None] * b[..., None, k, :]
    return out


def compose(*Ts: np.ndarray) -> np.ndarray:
    """``T_1 @ T_2 @ ... @ T_n`` (left to right) with :func:`matmul`."""
    out = np.asarray(Ts[0])
    for T in Ts[1:]:
        out = matmul(out, T)
    return out


def norm(v: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """Euclidean norm along ``axis``: ``sqrt(((v_0^2) + v_1^2) + ...)`` in index order."""
    v = np.moveaxis(np.asarray(v, dtype=np.float64), axis, -1)
    s = v[..., 0] * v[..., 0]
    for k in range(1, v.shape[-1]):
        s = s + v[..., k] * v[..., k]
    out = np.sqrt(s)
    return np.expand_dims(out, axis) if keepdims else out


def _horner(x: np.ndarray, coeffs: tuple[float, ...]) -> np.ndarray:
    """``c0 + x (c1 + x (c2 + ...))``."""
    out = np.full_like(x, coeffs[-1])
    for c in coeffs[-2::-1]:
        out = out * x + c
    return out


# pi/2 in three parts of 33 bits each (Cody-Waite): k * _PIO2_1 and k * _PIO2_2 are exact for
# |k| < 2^20, so x - k pi/2 loses no accuracy for |x| < 1.6e6.
_PIO2_1 = 1.57079632673412561417e00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624879595063154e-21
# minimax kernels of sin and cos on [-pi/4, pi/4] (the classic fdlibm coefficients)
_SIN = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
        2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_COS = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
        -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
_MAX_TRIG = float(1 << 20)


def sincos(x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """``(sin x, cos x)`` of float64 ``x`` with ``|x| < 2^20`` (about 1e6 radians).

    Reduction ``r = x - k pi/2`` with ``k = rint(2x/pi)`` and three-part pi/2, then
    ``sin r = r + r^3 S(r^2)``, ``cos r = 1 - r^2/2 + r^4 C(r^2)`` and the quadrant ``k mod 4``.
    """
    x = np.asarray(x, dtype=np.float64)
    if np.any(np.abs(x) >= _MAX_TRIG) or not np.all(np.isfinite(x)):
        raise ValueError(f"exact.sincos: arguments must be finite with |x| < {_MAX_TRIG:g}")
    k = np.rint(x * (2 / math.pi))
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    s = r + (r * z) * _horner(z, _SIN)
    c = (1.0 - 0.5 * z) + (z * z) * _horner(z, _COS)
    q = k.astype(np.int64) & 3
    sin_x = np.where(q == 0, s, np.where(q == 1, c, np.where(q == 2, -s, -c)))
    cos_x = np.where(q == 0, c, np.where(q == 1, -s, np.where(q == 2, -c, s)))
    return sin_x, cos_x


def sin(x: np.ndarray | float) -> np.ndarray:
    """``sin x`` (see :func:`sincos`)."""
    return sincos(x)[0]


def cos(x: np.ndarray | float) -> np.ndarray:
    """``cos x`` (see :func:`sincos`)."""
    return sincos(x)[1]


_LN2_HI = 6.93147180369123816490e-01  # ln 2 in two parts: k * _LN2_HI is exact for |k| < 2^11
_LN2_LO = 1.90821492927058770002e-10
_EXP = tuple(1.0 / math.factorial(n) for n in range(14))  # Taylor: |r|^14/14! < 5e-18 at ln2/2


def exp(x: np.ndarray | float) -> np.ndarray:
    """``e^x`` of float64 ``x``: ``2^k e^r`` with ``k = rint(x / ln 2)``, ``|r| <= ln2 / 2``,
    ``e^r`` by its Taylor polynomial of degree 13 (``ldexp`` overflows to inf above
    709.78 and underflows through the subnormals to 0 below -745)."""
    x = np.asarray(x, dtype=np.float64)
    xc = np.clip(x, -746.0, 710.0)
    k = np.rint(xc * (1 / math.log(2)))
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    with np.errstate(over="ignore", under="ignore"):
        out = np.ldexp(_horner(r, _EXP), k.astype(np.int32))
    return np.where(x > 710.0, np.inf, np.where(x < -746.0, 0.0, out))


_ATAN = tuple((-1.0) ** n / (2 * n + 1) for n in range(12))  # |a|^25/25 < 1e-19 at tan(pi/16)


def _atan_unit(a: np.ndarray) -> np.ndarray:
    """``atan a`` for ``0 <= a <= 1``: two half-angle steps ``a -> a / (1 + sqrt(1 + a^2))``
    bring ``a`` under tan(pi/16) = 0.199, then the odd Taylor series, times 4."""
    for _ in range(2):
        a = a / (1.0 + np.sqrt(1.0 + a * a))
    return 4.0 * (a * _horner(a * a, _ATAN))


def atan2(y: np.ndarray | float, x: np.ndarray | float) -> np.ndarray:
    """The angle of ``(x, y)`` in ``[-pi, pi]``, like ``np.arctan2`` (finite inputs)."""
    y, x = np.broadcast_arrays(np.asarray(y, np.float64), np.asarray(x, np.float64))
    ay, ax = np.abs(y), np.abs(x)
    swap = ay > ax
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(swap, ax / np.where(swap, ay, 1.0), ay / np.where(ax > 0, ax, 1.0))
    a = np.where((ax == 0) & (ay == 0), 0.0, a)
    t = _atan_unit(a)
    t = np.where(swap, math.pi / 2 - t, t)  # first-octant angle of (|x|, |y|)
    t = np.where(np.signbit(x), math.pi - t, t)
    return np.where(np.signbit(y), -t, t)


def rotation_z(yaw: float) -> np.ndarray:
    """Rotation by ``yaw`` about z, (3, 3)."""
    s, c = (float(v) for v in sincos(yaw))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Intrinsic z-y'-x'' rotation ``R_z(yaw) R_y(pitch) R_x(roll)`` (scipy's ``"ZYX"``)."""
    (sy, sp, sr), (cy, cp, cr) = sincos(np.array([yaw, pitch, roll], np.float64))
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return compose(Rz, Ry, Rx)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion ``(w, x, y, z)`` (normalised first), (3, 3)."""
    w, x, y, z = np.asarray(q, np.float64) / norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd's method:
    the largest of ``w, x, y, z`` is taken from the diagonal, the rest from off-diagonals)."""
    R = np.asarray(R, np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = [tr, R[0, 0], R[1, 1], R[2, 2]]
    i = int(np.argmax(cands))
    if i == 0:
        w = 0.5 * math.sqrt(1.0 + tr)
        q = [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
             (R[1, 0] - R[0, 1]) / (4 * w)]
    elif i == 1:
        x = 0.5 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / (4 * x), x, (R[0, 1] + R[1, 0]) / (4 * x),
             (R[0, 2] + R[2, 0]) / (4 * x)]
    elif i == 2:
        y = 0.5 * math.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), y,
             (R[1, 2] + R[2, 1]) / (4 * y)]
    else:
        z = 0.5 * math.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q = [(R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z),
             (R[1, 2] + R[2, 1]) / (4 * z), z]
    q = np.array(q)
    q = q / norm(q)
    return -q if q[0] < 0 else q


def rotation_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Rodrigues: ``R = I + sin(th) K + (1 - cos(th)) K^2`` for the axis-angle vector ``v``."""
    v = np.asarray(v, np.float64)
    th = float(norm(v))
    if th == 0.0:
        return np.eye(3)
    kx, ky, kz = v / th
    K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    s, c = (float(t) for t in sincos(th))
    return (np.eye(3) + s * K) + (1.0 - c) * matmul(K, K)
