"""Tests of certq.certificate.stability: the Eq. 20 recursion, its limit (upper bounds of the
exact ones), and the Theorem 6 LMI."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from certq.certificate.rounding import add_up, mul_up
from certq.certificate.stability import (
    LmiResult,
    lipschitz_recursion,
    paper_eq37_matrix,
    recursion_limit,
    recursion_matrix,
    solve_lmi,
)


def _rho(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def _random_shape(rng: np.random.Generator, kind: int) -> np.ndarray:
    """A random nonnegative 2x2 matrix of one of several structures."""
    a = rng.uniform(0.0, 1.0, (2, 2))
    if kind == 1:  # upper triangular, strongly non-normal
        a[1, 0] = 0.0
        a[0, 1] *= 1e3
    elif kind == 2:  # lower triangular, like M with L_A = 0
        a[0, 1] = 0.0
        a[1, 0] *= rng.choice([1e-4, 1.0, 1e4])
    elif kind == 3:  # the rank-one recursion matrix with random constants
        a = recursion_matrix(*rng.uniform(0.0, 2.0, 2), L_A=rng.uniform(0.0, 5.0))
    elif kind == 4:  # badly scaled off-diagonals (units of u very different)
        a[0, 1] *= 1e5
        a[1, 0] *= 1e-3
    elif kind == 5:  # diagonal
        a[0, 1] = a[1, 0] = 0.0
    return a


NEAR_ONE = [0.95, 1.05, 0.99, 1.01, 0.999, 1.001, 1 - 1e-4, 1 + 1e-4, 1 - 1e-6, 1 + 1e-6]


def test_lmi_decision_matches_spectral_radius() -> None:
    """On 240 seeded nonnegative matrices, LMI feasible <=> rho(gamma*M) < 1 (no band)."""
    rng = np.random.default_rng(20240601)
    disagreements = []
    count = 0
    for i in range(240):
        base = _random_shape(rng, i % 6)
        target = NEAR_ONE[i % len(NEAR_ONE)] if i % 2 == 0 else rng.uniform(0.05, 2.0)
        gamma = float(rng.uniform(0.2, 1.0))
        m = base * (target / (_rho(base) * gamma))
        rho = _rho(gamma * m)
        result = solve_lmi(m, gamma)
        count += 1
        assert isinstance(result, LmiResult)
        assert result.spectral_radius == pytest.approx(rho, rel=1e-12)
        if result.feasible != (rho < 1.0):
            disagreements.append(
                f"rho={rho!r} gamma={gamma!r} M={m.tolist()!r}: {result.status} {result.message}"
            )
    assert count == 240
    assert not disagreements, "\n".join(disagreements)


def test_lmi_certificate_holds_for_original_matrix() -> None:
    """The returned P satisfies P > 0 and gamma^2 M^T P M - P < 0 for M itself."""
    m = np.array([[0.6, 0.3], [0.2, 0.5]])
    gamma = 0.9
    result = solve_lmi(m, gamma)
    assert result.feasible and result.status == "optimal"
    assert result.P is not None
    assert np.all(np.linalg.eigvalsh(result.P) > 0)
    assert np.all(np.linalg.eigvalsh(gamma**2 * m.T @ result.P @ m - result.P) < 0)
    assert result.min_eig_P >= 0.5 and result.max_eig_lmi <= -0.5


def test_lmi_unstable_is_reported_not_raised() -> None:
    result = solve_lmi(np.array([[1.2, 0.1], [0.0, 0.3]]), 1.0)
    assert not result.feasible
    assert result.status != "optimal"
    assert result.message
    assert result.spectral_radius == pytest.approx(1.2)


def test_recursion_matches_hand_computed_fractions() -> None:
    """Exact iterates for L_fx=1/2, L_fu=1/4, L_A=1/2, gamma=1/2, L_g=(1, 1)."""
    got = lipschitz_recursion(0.5, 0.25, 1.0, 1.0, 0.5, steps=3, L_A=0.5)
    # By hand: gamma*M = [[1/4, 1/8], [1/8, 1/16]].
    expected = [(0, 0), (1, 1), (Fraction(11, 8), Fraction(19, 16)),
                (Fraction(191, 128), Fraction(319, 256))]
    assert got.shape == (4, 2)
    assert [tuple(row) for row in got] == [(float(x), float(u)) for x, u in expected]

    lfx, lfu, la, g = Fraction(1, 2), Fraction(1, 4), Fraction(1, 2), Fraction(1, 2)
    lx, lu = Fraction(0), Fraction(0)
    long = lipschitz_recursion(0.5, 0.25, 1.0, 1.0, 0.5, steps=12, L_A=0.5)
    for k in range(1, 13):
        lx, lu = g * (lx * lfx + lu * la * lfx) + 1, g * (lx * lfu + lu * la * lfu) + 1
        assert tuple(long[k]) == pytest.approx((float(lx), float(lu)), rel=1e-15)

    # Fixed point by hand: rho = 5/16, L* = (17/11, 14/11).
    assert recursion_limit(0.5, 0.25, 1.0, 1.0, 0.5, L_A=0.5) == pytest.approx(
        (17 / 11, 14 / 11), rel=1e-15)


def test_recursion_matrix_is_eq20_in_vector_form() -> None:
    m = recursion_matrix(2.0, 3.0, L_A=5.0)
    np.testing.assert_array_equal(m, [[2.0, 10.0], [3.0, 15.0]])
    lx, lu, gamma, lgx, lgu = 0.7, 1.3, 0.8, 0.2, 0.4
    row = lipschitz_recursion(2.0, 3.0, lgx, lgu, gamma, 1, L_A=5.0, init=(lx, lu))[1]
    # Eq. 20a/20b verbatim.
    assert row[0] == pytest.approx(gamma * lx * 2.0 + gamma * lu * 5.0 * 2.0 + lgx)
    assert row[1] == pytest.approx(gamma * lx * 3.0 + gamma * lu * 5.0 * 3.0 + lgu)


def test_spectral_radius_closed_form_and_la_zero_reduction() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        lfx, lfu, la = rng.uniform(0, 2), rng.uniform(0, 2), rng.uniform(0, 3)
        gamma = rng.uniform(0.1, 1)
        assert _rho(gamma * recursion_matrix(lfx, lfu, la)) == pytest.approx(
            gamma * (lfx + la * lfu), rel=1e-9, abs=1e-12)
        # L_A = 0: rho(gamma*M) = gamma*L_fx, whatever L_fu.
        assert _rho(gamma * recursion_matrix(lfx, lfu)) == pytest.approx(gamma * lfx, abs=1e-12)
    for gamma_lfx in (0.5, 0.95, 1.05, 2.0):
        gamma, lfx, lfu = 0.9, gamma_lfx / 0.9, 3.0
        stable = gamma_lfx < 1
        assert solve_lmi(recursion_matrix(lfx, lfu), gamma).feasible == stable
        limit = recursion_limit(lfx, lfu, 1.0, 2.0, gamma)
        if stable:
            lx = 1.0 / (1 - gamma_lfx)
            assert limit == pytest.approx((lx, 2.0 + gamma * lfu * lx), rel=1e-12)
        else:
            assert limit == (math.inf, math.inf)


def test_limit_is_last_iterate_when_stable_and_inf_otherwise() -> None:
    rng = np.random.default_rng(11)
    for _ in range(30):
        lfx, lfu, la = rng.uniform(0, 1.5), rng.uniform(0, 1.5), rng.uniform(0, 1)
        lgx, lgu, gamma = rng.uniform(0, 2), rng.uniform(0, 2), rng.uniform(0.1, 1)
        rho = gamma * (lfx + la * lfu)
        limit = recursion_limit(lfx, lfu, lgx, lgu, gamma, L_A=la)
        last = lipschitz_recursion(lfx, lfu, lgx, lgu, gamma, 3000, L_A=la)[-1]
        if rho < 0.99:
            assert tuple(last) == pytest.approx(limit, rel=1e-9)
            m = recursion_matrix(lfx, lfu, la)
            exact = np.linalg.solve(np.eye(2) - gamma * m, [lgx, lgu])
            assert limit == pytest.approx(tuple(exact))
        elif rho > 1.01:
            assert limit == (math.inf, math.inf)
            assert last.sum() > 1e6 or not np.all(np.isfinite(last))


def test_infinite_constants_propagate_without_nan() -> None:
    inf = math.inf
    np.testing.assert_array_equal(recursion_matrix(inf, 0.1), [[inf, 0.0], [0.1, 0.0]])
    rows = lipschitz_recursion(inf, 0.1, 1.0, 0.5, 0.9, steps=3)
    assert not np.any(np.isnan(rows))
    np.testing.assert_array_equal(rows[:2], [[0, 0], [1.0, 0.5]])
    assert rows[2, 0] == inf and rows[2, 1] == pytest.approx(0.9 * 0.1 * 1.0 + 0.5)
    assert np.all(np.isinf(rows[3]))
    # A zero reward slope in x keeps L_x at 0 even with L_fx = inf.
    rows = lipschitz_recursion(inf, 0.1, 0.0, 0.5, 0.9, steps=3)
    np.testing.assert_array_equal(rows, [[0, 0], [0, 0.5], [0, 0.5], [0, 0.5]])
    # Infinite L_gu with L_A = 0 leaves L_x finite.
    rows = lipschitz_recursion(0.5, 0.1, 1.0, inf, 0.9, steps=4)
    assert np.all(np.isfinite(rows[:, 0])) and np.all(np.isinf(rows[1:, 1]))
    assert recursion_limit(0.5, 0.1, 1.0, inf, 0.9) == (pytest.approx(1 / 0.55), inf)
    assert recursion_limit(inf, 0.1, 1.0, 1.0, 0.9) == (inf, inf)


def test_products_round_up_only_when_inexact() -> None:
    assert mul_up(2.0, 5.0) == 10.0 and mul_up(0.5, 0.25) == 0.125  # exact: kept
    assert 3 * 0.3 < 0.9 and Fraction(3 * 0.3) < 3 * Fraction(0.3)  # nearest rounds down...
    assert mul_up(3.0, 0.3) == 0.9 and Fraction(0.9) >= 3 * Fraction(0.3)  # ...mul_up up
    assert Fraction(0.1 * 3) > 3 * Fraction(0.1) and mul_up(0.1, 3.0) == 0.1 * 3  # already up
    assert mul_up(0.0, math.inf) == 0.0 and mul_up(math.inf, 0.5) == math.inf
    assert mul_up(1e-200, 1e-200) == 5e-324  # underflow: the smallest positive float
    assert mul_up(1e200, 1e200) == math.inf
    assert add_up(0.0, 0.1, 0.0) == 0.1
    assert Fraction(add_up(0.1, 0.2)) > Fraction(0.1) + Fraction(0.2)


def _exact_matrix(fx: float, fu: float, la: float) -> list[list[Fraction]]:
    f = Fraction
    return [[f(fx), f(la) * f(fx)], [f(fu), f(la) * f(fu)]]


def _exact_limit(fx: float, fu: float, gx: float, gu: float, gamma: float,
                 la: float) -> tuple[Fraction, Fraction] | None:
    """(I - gamma M)^-1 L_g in exact arithmetic of the float inputs; None if not stable."""
    f = Fraction
    rho = f(gamma) * (f(fx) + f(la) * f(fu))
    if rho >= 1:
        return None
    scale = f(gamma) * (f(gx) + f(la) * f(gu)) / (1 - rho)
    return f(gx) + f(fx) * scale, f(gu) + f(fu) * scale


def test_matrix_and_limit_bound_the_exact_ones_on_inexact_inputs() -> None:
    """In exact arithmetic (fractions of the float inputs), every entry of M and of the limit
    is >= the exact value: the LMI and the a-priori bound take them as upper bounds. Plain
    float arithmetic falls below the exact limit on some of these inputs."""
    m = recursion_matrix(0.1, 0.3, L_A=3.0)
    assert m[1, 1] == 0.9 > 3 * 0.3  # 3 * 0.3 rounds down to nearest, M rounds it up
    rng = np.random.default_rng(2024)
    cases = [(0.1, 0.3, 0.7, 0.1, 0.9, 3.0), (0.1 * 3, 0.7, 1.1, 0.2, 0.9, 0.3)]
    cases += [tuple(rng.uniform(0.0, 1.0, 5)) + (rng.uniform(0.0, 3.0),) for _ in range(400)]
    below = 0
    for fx, fu, gx, gu, gamma, la in cases:
        m = recursion_matrix(fx, fu, L_A=la)
        exact_m = _exact_matrix(fx, fu, la)
        assert all(Fraction(m[i, j]) >= exact_m[i][j] for i in (0, 1) for j in (0, 1))
        exact = _exact_limit(fx, fu, gx, gu, gamma, la)
        lx, lu = recursion_limit(fx, fu, gx, gu, gamma, L_A=la)
        if exact is None:
            assert lx == lu == math.inf
            continue
        if lx == math.inf:  # rho rounded up to >= 1: only within rounding of 1
            assert Fraction(gamma) * (Fraction(fx) + Fraction(la) * Fraction(fu)) > 1 - 1e-14
            continue
        assert Fraction(lx) >= exact[0] and Fraction(lu) >= exact[1]
        slack = 1 + 1e-14 / (1 - gamma * (fx + la * fu))  # rho's rounding, over 1 - rho
        assert lx <= float(exact[0]) * slack and lu <= float(exact[1]) * slack
        plain = gamma * (gx + la * gu) / (1 - gamma * (fx + la * fu))
        below += Fraction(gx + fx * plain) < exact[0] or Fraction(gu + fu * plain) < exact[1]
    assert below > 0


def test_paper_eq37_matrix_is_not_the_recursion_matrix() -> None:
    """Erratum: Eq. 37 certifies a different matrix, and reaches a different decision."""
    lfx, lfu, la, gamma = 0.5, 2.0, 0.5, 0.9
    printed = paper_eq37_matrix(lfx, la)
    actual = recursion_matrix(lfx, lfu, la)
    np.testing.assert_array_equal(printed, [[0.5, 0.5], [0.5, 0.5]])
    np.testing.assert_array_equal(actual, [[0.5, 0.25], [2.0, 1.0]])
    assert not np.allclose(printed, actual)
    # rho(gamma*printed) = 0.9 < 1 but rho(gamma*actual) = 1.35: the recursion diverges.
    assert solve_lmi(printed, gamma).feasible
    assert not solve_lmi(actual, gamma).feasible
    assert recursion_limit(lfx, lfu, 1.0, 1.0, gamma, L_A=la) == (math.inf, math.inf)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: solve_lmi(np.eye(2), 0.0), "gamma"),
        (lambda: solve_lmi(np.eye(2), 1.5), "gamma"),
        (lambda: solve_lmi(np.eye(2), math.nan), "gamma"),
        (lambda: solve_lmi(np.eye(3), 0.9), "shape"),
        (lambda: solve_lmi(np.ones(2), 0.9), "shape"),
        (lambda: solve_lmi(np.array([[1.0, math.inf], [0.0, 0.0]]), 0.9), "finite"),
        (lambda: solve_lmi(np.array([[1.0, math.nan], [0.0, 0.0]]), 0.9), "finite"),
        (lambda: solve_lmi([["a", "b"], ["c", "d"]], 0.9), "M"),
        (lambda: recursion_matrix(-1.0, 0.1), "L_fx"),
        (lambda: recursion_matrix(1.0, math.nan), "L_fu"),
        (lambda: recursion_matrix(1.0, 0.1, L_A=-0.5), "L_A"),
        (lambda: lipschitz_recursion(1.0, 0.1, -1.0, 0.0, 0.9, 3), "L_gx"),
        (lambda: lipschitz_recursion(1.0, 0.1, 1.0, 0.0, 0.9, -1), "steps"),
        (lambda: lipschitz_recursion(1.0, 0.1, 1.0, 0.0, 0.9, 2.5), "steps"),
        (lambda: lipschitz_recursion(1.0, 0.1, 1.0, 0.0, 0.9, 2, init=(-1.0, 0.0)), "init"),
        (lambda: recursion_limit(1.0, 0.1, 1.0, math.nan, 0.9), "L_gu"),
        (lambda: recursion_limit(1.0, 0.1, 1.0, 1.0, 1.01), "gamma"),
        (lambda: paper_eq37_matrix(math.nan, 0.0), "L_fx"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()


def _exact_rows(fx: float, fu: float, gx: float, gu: float, gamma: float, steps: int,
                la: float) -> list[tuple[Fraction, Fraction]]:
    """Eq. 20 from (0, 0) in exact arithmetic of the float inputs."""
    fx, fu, gx, gu, gamma, la = map(Fraction, (fx, fu, gx, gu, gamma, la))
    rows = [(Fraction(0), Fraction(0))]
    for _ in range(steps):
        lx, lu = rows[-1]
        rows.append((gamma * (fx * lx + la * fx * lu) + gx,
                     gamma * (fu * lx + la * fu * lu) + gu))
    return rows


def test_recursion_iterates_bound_the_exact_ones_on_inexact_inputs() -> None:
    """Every iterate is >= the exact one: rounding only the products with M up (the sums and
    the product with gamma to nearest) fell below, e.g. L_x^(3) for all constants 0.1."""
    rows = lipschitz_recursion(0.1, 0.1, 0.1, 0.1, 0.9, 3)
    assert Fraction(rows[3, 0]) >= _exact_rows(0.1, 0.1, 0.1, 0.1, 0.9, 3, 0.0)[3][0]
    rng = np.random.default_rng(7)
    simple = [0.1, 0.3, 0.1 * 3, 1 / 3, 0.7, 0.9, 1.1, 5e-324, 1e-300, 1e150]
    cases = [tuple(float(rng.choice(simple)) for _ in range(6)) for _ in range(300)]
    cases += [tuple(rng.uniform(0.0, 1.0, 6)) for _ in range(200)]
    for fx, fu, gx, gu, gamma, la in cases:
        gamma = min(gamma, 1.0)
        got = lipschitz_recursion(fx, fu, gx, gu, gamma, 6, L_A=la)
        for row, exact in zip(got, _exact_rows(fx, fu, gx, gu, gamma, 6, la)):
            assert all(math.isinf(g) or Fraction(g) >= e for g, e in zip(row, exact))


def test_exact_sums_stay_exact() -> None:
    """add_up rounds up only what is inexact, as mul_up does: exact recursions stay exact."""
    assert add_up(0.5, 0.25) == 0.75 and add_up(1.0, 2.0**-52) == 1.0 + 2.0**-52
    assert Fraction(add_up(1.0, 2.0**-60)) > 1  # rounds to 1.0 to nearest: moved up
    assert add_up(1e308, 1e308) == math.inf and add_up(math.inf, 1.0) == math.inf


def test_overflow_gives_inf_without_a_warning() -> None:
    """inf is the upper bound of a sum, product or quotient that overflows (no numpy warning,
    which an error filter would turn into a crash)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert add_up(1e308, 1e308) == math.inf
        assert recursion_limit(1 - 2.0**-53, 0.0, 1e300, 0.0, 1.0) == (math.inf, 0.0)
        assert recursion_limit(0.5, 0.0, 1e308, 1e308, 0.9)[0] == math.inf


def test_constants_that_are_not_floats_are_rounded_up() -> None:
    """A Lipschitz constant given as an int or a Fraction is a bound: its float must not be
    below it."""
    assert Fraction(recursion_matrix(2**53 + 1, 0.0)[0, 0]) >= 2**53 + 1
    lx, _ = recursion_limit(0.0, 0.0, Fraction(1, 3), 0.0, 0.5)
    assert Fraction(lx) >= Fraction(1, 3)
