"""The rounding steps of the validated integrator (certq.model.validated) against exact arithmetic.

Sampling the integrator cannot see an ulp of its bound rho, so each rounded quantity is a small
function with an exact contract, tested here against ``fractions.Fraction`` on inputs chosen so
that rounding to nearest lands on the wrong side (decimal values, sums that cancel to a few
ulps, inexact products): ``python tests/mutants/run.py --rounding-calls`` removes each
``up``/``down`` of the module in turn, and each removal fails a test here.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from certq.model import validated

F = Fraction


def decimals(rng: np.random.Generator, shape: tuple, digits: int = 4) -> np.ndarray:
    """Decimal values of both signs and several scales, mostly inexact in binary."""
    return (rng.integers(-10 ** digits, 10 ** digits, shape)
            / 10.0 ** rng.integers(0, digits + 1, shape))


def ulps_off(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """x moved by a few relative ulps, so that a sum with -x cancels to a few ulps of x."""
    return x * (1 + rng.integers(-3, 4, x.shape) * 2.0 ** -52)


def sorted_pairs(rng: np.random.Generator, count: int) -> np.ndarray:
    return np.sort(decimals(rng, (2, count)), axis=0)


@pytest.mark.parametrize("h", [0.1 / 3, 0.03, 0.7])
def test_time_hull_holds_z_plus_h_times_f(h: float) -> None:
    """Z + [0, h] F: lo <= Z0 + min(0, h F0) and hi >= Z1 + max(0, h F1) exactly, on decimal
    boxes, and on velocities whose h F cancels Z to a few ulps (where the product's rounding
    is all that is left)."""
    rng = np.random.default_rng(1)
    z, f, m = sorted_pairs(rng, 900), sorted_pairs(rng, 900), 300
    f[0, :m] = -ulps_off(z[0, :m], rng) / h
    f[1, m:2 * m] = -ulps_off(z[1, m:2 * m], rng) / h
    f = np.sort(f, axis=0)
    lo, hi = validated._time_hull((z[0], z[1]), (f[0], f[1]), h)
    for i in range(z.shape[1]):
        assert F(lo[i]) <= F(z[0, i]) + min(0, F(h) * F(f[0, i])), i
        assert F(hi[i]) >= F(z[1, i]) + max(0, F(h) * F(f[1, i])), i


@pytest.mark.parametrize("h", [0.1 / 3, 0.03, 1 / 7, 0.0011])
def test_remainder_is_at_least_h5_over_120_times_the_largest_difference(h: float) -> None:
    """h^5 / 5! max |l - s| over l in lie and s in rk4, rounded up, against the exact value on
    decimal intervals: the factor's and the product's rounding each matter (the differences
    are rounded to nearest, which the two up() cover)."""
    rng = np.random.default_rng(2)
    lie, rk4 = sorted_pairs(rng, 3000), sorted_pairs(rng, 3000)
    r = validated.remainder(h, (lie[0], lie[1]), (rk4[0], rk4[1]))
    factor = F(h) ** 5 / 120
    for i in range(lie.shape[1]):
        largest = max(abs(F(lie[0, i]) - F(rk4[1, i])), abs(F(lie[1, i]) - F(rk4[0, i])))
        assert F(r[i]) >= factor * largest, i
    nan = validated.remainder(h, (np.array([np.nan]), np.array([1.0])), (rk4[0, :1], rk4[1, :1]))
    assert nan[0] == np.inf


def test_centre_and_radius_hold_the_box() -> None:
    """[c - rad, c + rad] holds [lo, hi] exactly, c a float near the middle."""
    rng = np.random.default_rng(3)
    z = sorted_pairs(rng, 2000)
    c, rad = validated.centre((z[0], z[1]))
    for i in range(z.shape[1]):
        assert F(c[i]) - F(rad[i]) <= F(z[0, i]) and F(c[i]) + F(rad[i]) >= F(z[1, i]), i
        assert z[0, i] <= c[i] <= z[1, i]


def test_mean_value_box_holds_the_met_boxes_widened_by_r() -> None:
    """lo <= max(image0, at_c0 - spread) - r and hi >= min(image1, at_c1 + spread) + r
    exactly, on decimal boxes, and on radii r that cancel the lower end to a few ulps."""
    rng = np.random.default_rng(4)
    image, at_c, m = sorted_pairs(rng, 2000), sorted_pairs(rng, 2000), 1000
    spread, r = np.abs(decimals(rng, (2000,))), np.abs(decimals(rng, (2000,)))
    r[:m] = ulps_off(np.abs(np.maximum(image[0, :m], at_c[0, :m] - spread[:m])), rng)
    lo, hi = validated.mean_value_box((image[0], image[1]), (at_c[0], at_c[1]), spread, r)
    for i in range(len(r)):
        least = max(F(image[0, i]), F(at_c[0, i]) - F(spread[i])) - F(r[i])
        most = min(F(image[1, i]), F(at_c[1, i]) + F(spread[i])) + F(r[i])
        assert F(lo[i]) <= least and F(hi[i]) >= most, i


def _exact_product(a: list, b: list) -> list:
    return [[sum(a[i][m] * b[m][j] for m in range(len(b))) for j in range(len(b[0]))]
            for i in range(len(a))]


def _fractions(a: np.ndarray, box: int) -> list:
    return [[F(v) for v in row] for row in a[:, :, box]]


def test_product_is_at_least_the_exact_matrix_product() -> None:
    """a @ b per box for nonnegative decimal a and b, against the exact product: each term
    rounds to nearest, and the up() of each sum covers it and the sum's rounding (for floats
    s >= 0 and a real p >= 0, up(s + fl(p)) >= s + p)."""
    rng = np.random.default_rng(5)
    a, b = np.abs(decimals(rng, (3, 3, 300))), np.abs(decimals(rng, (3, 2, 300)))
    out = validated._product(a, b)
    for box in range(a.shape[2]):
        exact = _exact_product(_fractions(a, box), _fractions(b, box))
        assert all(F(out[i, j, box]) >= exact[i][j] for i in range(3) for j in range(2)), box


@pytest.mark.parametrize("n", [1, 2])
def test_error_sum_is_at_least_the_exact_composed_sum(n: int) -> None:
    """sum_j |M'_{k-1}| ... |M'_{j+1}| r_j against the same sum of the floats' exact products,
    on positive decimal radii and Jacobian bounds of three substeps; in one dimension the
    first box is one where the sum rounded to nearest falls below the exact one (the terms'
    and the earlier sums' ups cover it on most boxes)."""
    rng = np.random.default_rng(6)
    radii = [rng.integers(1, 10 ** 4, (n, 500)) / 10.0 ** rng.integers(0, 3, (n, 500))
             for _ in range(3)]
    jacobians = [rng.integers(1, 10 ** 3, (n, n, 500)) / 10.0 ** rng.integers(0, 3, (n, n, 500))
                 for _ in range(3)]
    if n == 1:
        for r, j, a, b in zip(radii, jacobians, (0.03, 68.88, 7.4), (4.33, 6.0, 0.01)):
            r[0, 0], j[0, 0, 0] = a, b
    total = validated.error_sum(radii, jacobians)
    for box in range(500):
        exact, P = [F(0)] * n, [[F(int(i == j)) for j in range(n)] for i in range(n)]
        for r, jac in zip(radii[::-1], jacobians[::-1]):
            term = _exact_product(P, [[F(v)] for v in r[:, box]])
            exact = [e + t[0] for e, t in zip(exact, term)]
            P = _exact_product(P, _fractions(jac, box))
        assert all(F(total[i, box]) >= exact[i] for i in range(n)), box


@pytest.mark.parametrize("slack", [3 * 2.0 ** -60, 1e-17, 0.1])
def test_with_drift_adds_slack_times_the_largest_speed(slack: float) -> None:
    """total + d and Z + [-d, d], d = slack sup |F|, rounded outwards: against the exact d, on
    decimal inputs and on boxes whose ends cancel d to a few ulps."""
    rng = np.random.default_rng(7)
    total, z, f, m = np.abs(decimals(rng, (900,))), sorted_pairs(rng, 900), sorted_pairs(rng,
                                                                                     900), 300
    d = slack * np.maximum(np.abs(f[0]), np.abs(f[1]))
    z[0, :m], z[1, m:2 * m] = ulps_off(d[:m], rng), -ulps_off(d[m:2 * m], rng)
    z = np.sort(z, axis=0)
    out, (lo, hi) = validated.with_drift(total, (z[0], z[1]), slack, (f[0], f[1]))
    for i in range(len(total)):
        drift = F(slack) * max(abs(F(f[0, i])), abs(F(f[1, i])))
        assert F(out[i]) >= F(total[i]) + drift, i
        assert F(lo[i]) <= F(z[0, i]) - drift and F(hi[i]) >= F(z[1, i]) + drift, i


@pytest.mark.parametrize("dt, k", [(2.9999999999999996, 6), (5.999999999999998, 12),
                                   (0.1, 3), (0.05, 7), (0.3, 1000), (0.25, 16)])
def test_substep_slack_is_exact_and_the_apriori_step_covers_it(dt: float, k: int) -> None:
    """The slack is exactly |dt - k h| (the argument in substep's docstring), and h' >= h +
    slack: the first two (dt, k) have h just below a power of two and a slack of several of
    its ulps, where h + slack rounds to nearest below the exact sum."""
    h, slack, h_apriori = validated.substep(dt, k)
    assert h == dt / k and F(slack) == abs(F(dt) - k * F(h))
    assert F(h_apriori) >= F(h) + F(slack)


def test_substep_slack_is_exact_for_every_step_count() -> None:
    """|dt - k fl(dt / k)| is a float for decimal dt and every k up to MAX_SUBSTEPS, as the
    argument in substep's docstring says, so the slack needs no rounding."""
    rng = np.random.default_rng(8)
    for dt in rng.integers(1, 10 ** 6, 40) / 10.0 ** rng.integers(0, 7, 40):
        for k in range(1, validated.MAX_SUBSTEPS + 1, 7):
            h = dt / k
            mismatch = abs(F(dt) - k * F(h))
            assert F(float(mismatch)) == mismatch, (dt, k)
