"""The renderer's trigonometry and 3-vector algebra from IEEE-exact operations only, so that a world renders to
the same bytes on every x86-64 CPU (docs/training.md, "What is the same on every CPU").

Written by hand because every library path depends on the CPU: `@` and np.linalg go through OpenBLAS, whose
kernels are picked per CPU at run time; numpy's float64 sin, cos, arctan and arctan2 use SVML on AVX-512
machines and glibc elsewhere; glibc's libm (Python's `math` too) has separate FMA and non-FMA variants. Each
function here is a fixed sequence of numpy +, -, *, / and sqrt on float64, each correctly rounded by IEEE 754
whatever the SIMD width, so its result depends on its input's bits alone. Accuracy: a few ulp (tests).

The trigonometric functions take a scalar or an array: arrays keep their floating dtype (float32 in, float32 out;
the work is done in float64), Python numbers and 0-d inputs give a Python float, like `math`.
"""
from __future__ import annotations

from decimal import Decimal, getcontext
from fractions import Fraction
from math import factorial, floor, frexp, ldexp

import numpy as np

getcontext().prec = 60
_PI = Fraction(Decimal("3.14159265358979323846264338327950288419716939937510582097494459"))


def _split(value: Fraction, bits: int, parts: int) -> tuple[float, ...]:
    """value as `parts` floats whose sum is value to ~parts * bits bits; all but the last carry `bits`
    significant bits, so that k * part is exact for integers |k| < 2**(53 - bits) (Cody and Waite's reduction)."""
    out, rest = [], value
    for _ in range(parts - 1):
        mantissa, exponent = frexp(float(rest))  # 0.5 <= |mantissa| < 1
        head = ldexp(floor(mantissa * 2.0 ** bits), exponent - bits)  # float(rest) cut to `bits` bits: exact
        out.append(head)
        rest -= Fraction(head)
    out.append(float(rest))
    return tuple(out)


PI = float(_PI)
_HALF_PI = _split(_PI / 2, 32, 3)  # pi/2 = P1 + P2 + P3, to ~100 bits
_TWO_OVER_PI = float(2 / _PI)
_SIXTH_PI = float(_PI / 6)
_SQRT3 = float(Fraction(Decimal(3).sqrt()))
_TAN_TWELFTH_PI = float(Fraction(2) - Fraction(Decimal(3).sqrt()))  # tan(pi/12) = 2 - sqrt(3)
# Taylor coefficients: on |r| <= pi/4 the first omitted terms are below 1e-19 (sin: r^19/19!, cos: r^20/20!)
_SIN = tuple(float(Fraction((-1) ** n, factorial(2 * n + 1))) for n in range(1, 9))
_COS = tuple(float(Fraction((-1) ** n, factorial(2 * n))) for n in range(2, 10))
# arctan's series on |t| <= tan(pi/12) = 0.268: the first omitted term t^31/31 is below 1e-19 of t
_ATAN = tuple(float(Fraction((-1) ** n, 2 * n + 1)) for n in range(1, 15))


def _horner(x2, coefficients: tuple[float, ...]):
    """c0 + x2 * (c1 + x2 * (c2 + ...)), highest order first, one rounding per operation (floats or arrays)."""
    acc = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        acc = acc * x2 + c
    return acc


def _as_float64(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _like(result: np.ndarray, *inputs):
    """An array of the inputs' floating dtype (float64 for integer inputs)."""
    dtype = np.result_type(*[np.asarray(x).dtype for x in inputs])
    return result.astype(dtype if dtype.kind == "f" else np.float64, copy=False)


def _scalar(*inputs) -> bool:
    return all(np.ndim(x) == 0 for x in inputs)


# Each function below has a scalar path in Python floats (a numpy call per scalar costs ~50x more, and the
# worlds' layouts make thousands) and an array path; both run the same operations in the same order, so they
# give the same bits (tests/test_fpmath.py).

def _sin_cos_kernel(r):
    """(sin r, cos r) for |r| <= pi/4."""
    r2 = r * r
    sin = r + r * (r2 * _horner(r2, _SIN))
    cos = (1.0 - 0.5 * r2) + (r2 * r2) * _horner(r2, _COS)
    return sin, cos


def sincos(x):
    """(sin x, cos x) of x in radians; x = k pi/2 + r, |r| <= pi/4, exact for |x| < 2**20 (Cody and Waite)."""
    if _scalar(x):
        k = round(float(x) * _TWO_OVER_PI)  # to nearest, ties to even: np.rint's rounding
        r = ((float(x) - k * _HALF_PI[0]) - k * _HALF_PI[1]) - k * _HALF_PI[2]
        s, c = _sin_cos_kernel(r)
        return ((s, c), (c, -s), (-s, -c), (-c, s))[k & 3]
    x64 = _as_float64(x)
    k = np.rint(x64 * _TWO_OVER_PI)
    r = ((x64 - k * _HALF_PI[0]) - k * _HALF_PI[1]) - k * _HALF_PI[2]
    s, c = _sin_cos_kernel(r)
    quadrant = [(k.astype(np.int64) & 3) == q for q in range(3)]
    return (_like(np.select(quadrant, [s, c, -s], -c), x), _like(np.select(quadrant, [c, -s, -c], s), x))


def sin(x):
    return sincos(x)[0]


def cos(x):
    return sincos(x)[1]


def tan(x):
    s, c = sincos(x)
    return s / c


def _atan_series(t):
    """arctan t for |t| <= tan(pi/12)."""
    t2 = t * t
    return t + t * (t2 * _horner(t2, _ATAN))


def _atan_nonnegative(a):
    """arctan of a >= 0 (inf included): folded to t in [0, 1] by atan(a) = pi/2 - atan(1/a), then, where
    t > tan(pi/12), to |t'| <= tan(pi/12) by atan(t) = pi/6 + atan((t sqrt3 - 1) / (t + sqrt3))."""
    if isinstance(a, float):
        big = a > 1.0
        t = 1.0 / a if big else a
        atan = _SIXTH_PI + _atan_series((t * _SQRT3 - 1.0) / (t + _SQRT3)) if t > _TAN_TWELFTH_PI \
            else _atan_series(t)
        return (_HALF_PI[0] - atan) + _HALF_PI[1] if big else atan
    with np.errstate(divide="ignore"):
        big = a > 1.0
        t = np.where(big, 1.0 / a, a)
    mid = t > _TAN_TWELFTH_PI
    atan = _atan_series(np.where(mid, (t * _SQRT3 - 1.0) / (t + _SQRT3), t))
    atan = np.where(mid, _SIXTH_PI + atan, atan)
    return np.where(big, (_HALF_PI[0] - atan) + _HALF_PI[1], atan)


def arctan(x):
    """arctan x in (-pi/2, pi/2)."""
    if _scalar(x):
        atan = _atan_nonnegative(abs(float(x)))
        return -atan if x < 0 else atan
    x64 = _as_float64(x)
    atan = _atan_nonnegative(np.abs(x64))
    return _like(np.where(x64 < 0, -atan, atan), x)


def arctan2(y, x):
    """The angle of (x, y) from the +x axis in [-pi, pi] (numpy's and C's convention, signed zeros aside):
    pi/2 - ... folded from atan(|y / x|), pi - atan in the left half-plane, negated below the x axis."""
    if _scalar(y, x):
        y, x = float(y), float(x)
        if x == 0.0:
            atan = 0.0 if y == 0.0 else _atan_nonnegative(float("inf"))
        else:
            atan = _atan_nonnegative(abs(y / x))
        angle = PI - atan if x < 0 else atan
        return -angle if y < 0 else angle
    y64, x64 = _as_float64(y), _as_float64(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        atan = _atan_nonnegative(np.abs(y64 / x64))  # x = 0: |y / 0| = inf -> pi/2; 0 / 0 -> nan, set below
    atan = np.where((x64 == 0) & (y64 == 0), 0.0, atan)
    angle = np.where(x64 < 0, PI - atan, atan)
    return _like(np.where(y64 < 0, -angle, angle), y, x)


def hypot(x, y):
    """sqrt(x^2 + y^2) (no guard against overflow: the renderer's lengths are metres)."""
    if _scalar(x, y):
        return float(np.sqrt(float(x) * float(x) + float(y) * float(y)))
    x64, y64 = _as_float64(x), _as_float64(y)
    return _like(np.sqrt(x64 * x64 + y64 * y64), x, y)


def dot3(a, b):
    """a . b over the last axis of length 3, as ((a0 b0 + a1 b1) + a2 b2), in the inputs' dtype."""
    a, b = np.asarray(a), np.asarray(b)
    return (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]) + a[..., 2] * b[..., 2]


def norm3(v):
    """|v| over the last axis of length 3."""
    return np.sqrt(dot3(v, v))


def rotate(vectors, matrix):
    """matrix @ v for every 3-vector v on the last axis of `vectors` (..., 3) -> (..., 3), in the vectors'
    dtype: `vectors @ matrix.T` without BLAS, each row as dot3's ((m0 v0 + m1 v1) + m2 v2)."""
    v = np.asarray(vectors)
    dtype = v.dtype if v.dtype.kind == "f" else np.float64
    m = np.asarray(matrix).astype(dtype)
    out, term = np.empty(v.shape, dtype), np.empty(v.shape[:-1], dtype)
    for i in range(3):
        row = out[..., i]
        np.multiply(v[..., 0], m[i, 0], out=row)
        np.multiply(v[..., 1], m[i, 1], out=term)
        row += term
        np.multiply(v[..., 2], m[i, 2], out=term)
        row += term
    return out


def matmul3(*matrices) -> np.ndarray:
    """The product of 3x3 matrices, left to right, without BLAS."""
    out = np.asarray(matrices[0], np.float64)
    for m in matrices[1:]:
        out = rotate(np.asarray(m, np.float64).T, out).T  # out @ m, column by column
    return out
