"""bss.data.synthetic.fpmath: the renderer's CPU-independent trigonometry and 3-vector algebra, against numpy's
and math's (a few ulp), known values, and its scalar path against its array path (the same bits)."""
import math
from fractions import Fraction

import numpy as np
import pytest

from bss.data.synthetic import fpmath

RNG = np.random.default_rng(0)
ANGLES = np.concatenate([RNG.uniform(-4, 4, 4000), RNG.uniform(-5000, 5000, 4000),
                         [0.0, 1e-300, math.pi / 4, math.pi / 2, math.pi, -3 * math.pi / 2]])
RATIOS = np.concatenate([RNG.standard_cauchy(4000) * 10, RNG.uniform(-1, 1, 4000),
                         [0.0, 1.0, -1.0, fpmath._TAN_TWELFTH_PI, 1e300, np.inf, -np.inf]])


def ulps(ours, reference):
    ours, reference = np.asarray(ours, np.float64), np.asarray(reference, np.float64)
    return np.max(np.abs(ours - reference) / np.spacing(np.maximum(np.abs(reference), 1e-300)))


def test_pi_over_2_is_split_into_exact_parts():
    p1, p2, p3 = fpmath._HALF_PI
    pi_100_bits = Fraction(884279719003555, 281474976710656) + Fraction(4967757600021511, 2**105)  # 2 doubles
    assert abs(Fraction(p1) + Fraction(p2) + Fraction(p3) - pi_100_bits / 2) < Fraction(1, 2**103)
    for part in (p1, p2):  # 32 significant bits: k * part is exact for |k| < 2**21
        mantissa, _ = math.frexp(part)
        assert (mantissa * 2**32) == int(mantissa * 2**32)
    assert abs(p3) < 1e-20


@pytest.mark.parametrize("ours, reference", [(fpmath.sin, np.sin), (fpmath.cos, np.cos)])
def test_sin_cos_within_one_ulp_of_the_value(ours, reference):
    # absolute: near a zero of sin the relative error of any rounded argument reduction is unbounded
    assert np.max(np.abs(ours(ANGLES) - reference(ANGLES))) <= np.spacing(1.0)


def test_tan_arctan_arctan2_hypot_within_a_few_ulp():
    small = RNG.uniform(-1.5, 1.5, 4000)
    assert ulps(fpmath.tan(small), np.tan(small)) <= 4
    assert ulps(fpmath.arctan(RATIOS), np.arctan(RATIOS)) <= 3
    y, x = RNG.standard_cauchy(4000), RNG.standard_cauchy(4000)
    assert ulps(fpmath.arctan2(y, x), np.arctan2(y, x)) <= 4
    assert ulps(fpmath.hypot(y, x), np.hypot(y, x)) <= 1


def test_known_values():
    assert fpmath.sin(0.0) == 0.0 and fpmath.cos(0.0) == 1.0
    assert fpmath.sin(math.pi / 6) == pytest.approx(0.5, abs=1e-16)
    assert fpmath.cos(math.pi / 3) == pytest.approx(0.5, abs=2.3e-16)  # math.cos: 0.5000000000000001
    assert fpmath.tan(math.pi / 4) == pytest.approx(1.0, abs=2e-16)
    assert fpmath.arctan(1.0) == pytest.approx(math.pi / 4, abs=1e-16)
    assert fpmath.arctan(np.inf) == fpmath.arctan(1e300) == pytest.approx(math.pi / 2, abs=0)
    # arctan2's quadrants and axes, as C's atan2 (signed zeros aside)
    for y, x in [(0, 0), (0, 1), (1, 0), (-1, 0), (0, -1), (1, 1), (1, -1), (-1, -1), (-1, 1), (-2, -1e-300)]:
        assert fpmath.arctan2(float(y), float(x)) == pytest.approx(math.atan2(y, x), abs=4.5e-16), (y, x)
    assert fpmath.hypot(3.0, 4.0) == 5.0


@pytest.mark.parametrize("name", ["sin", "cos", "tan", "arctan"])
def test_scalar_and_array_paths_give_the_same_bits(name):
    f = getattr(fpmath, name)
    values = ANGLES if name != "arctan" else RATIOS
    assert np.array_equal(f(values), np.array([f(float(v)) for v in values]), equal_nan=True)
    assert isinstance(f(0.5), float) and f(np.float32([0.5, 1.0])).dtype == np.float32


def test_arctan2_scalar_and_array_paths_give_the_same_bits():
    y = np.concatenate([RNG.standard_cauchy(3000), [0.0, 0.0, 1.0, -1.0]])
    x = np.concatenate([RNG.standard_cauchy(3000), [0.0, -1.0, 0.0, 0.0]])
    assert np.array_equal(fpmath.arctan2(y, x), np.array([fpmath.arctan2(float(a), float(b)) for a, b in zip(y, x)]))


def test_vector_algebra_equals_blas_up_to_rounding_and_is_in_a_fixed_order():
    a, b, c = (RNG.normal(size=(3, 3)) for _ in range(3))
    v = RNG.normal(size=(7, 5, 3))
    np.testing.assert_allclose(fpmath.matmul3(a, b, c), a @ b @ c, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fpmath.rotate(v, a), v @ a.T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fpmath.norm3(v), np.linalg.norm(v, axis=-1), rtol=1e-15)
    # ((a0 b0 + a1 b1) + a2 b2): chosen so that this sum of one large and two cancelling terms shows the order
    assert fpmath.dot3(np.array([1e16, 1.0, -1e16]), np.array([1.0, 1.0, 1.0])) == 0.0
    f32 = fpmath.rotate(v.astype(np.float32), a)
    assert f32.dtype == np.float32
