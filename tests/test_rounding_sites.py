"""Rounding steps that only the rounding-call mutants found untested, against exact arithmetic.

``python tests/mutants/run.py --rounding-calls`` removes each ``up``/``down`` of certq in turn;
this module holds the tests written for the calls that survived the rest of the suite: each
computes the rounded quantity again in ``fractions.Fraction`` arithmetic on inputs chosen so
that a rounding to nearest lands on the wrong side, and asserts the sound side.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import mpmath as mp
import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction import affine, enclosures
from certq.abstraction.grid import Grid
from certq.abstraction.slab import Slab
from certq.certificate import apriori
from certq.inclusion import float_bound as fb
from certq.inclusion import float_error as fe
from certq.model.catalog import load_model
from certq.solution import Backup


def exact(x: float) -> Fraction:
    return Fraction(float(x))


def exact_all(a: np.ndarray) -> list[Fraction]:
    return [exact(x) for x in np.ravel(a)]


# ------------------------------------------------------------------ the enclosure path
def _decimal_model(rng: np.random.Generator) -> certq.Model:
    """A map with decimal coefficients (affine, and one product x0 x1): its float margins are
    a few ulps of the outputs, not a multiple of an ulp of the radii, so radius + margin
    rounds."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    a = rng.integers(1, 100, 4) / 100.0 * rng.choice([-1, 1], 4)
    b = rng.integers(1, 100, 2) / 100.0
    f = ca.vertcat(a[0] * x[0] + a[1] * x[1] + b[0] * u - 0.1,
                   a[2] * x[0] * x[1] + a[3] * x[1] - b[1] * u + 0.3)
    return certq.Model(x, u, f, state_bounds=([-0.3, 0.1], [0.7, 0.4]),
                       input_bounds=([-1.0], [1.0]), name="decimal")


@pytest.mark.parametrize("method", ["jacobian", "hybrid", "lipschitz", "local-lipschitz"])
def test_radius_widened_by_the_float_margin_is_never_below_their_exact_sum(
        method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The box around the centre has radius r + e (r the method's radius of the real map, e
    the bound on |Model.step - f|), rounded up: to nearest it falls below the exact sum on a
    share of the pairs, and the float step may then leave the box by that much."""
    seen: list[list[np.ndarray]] = []
    around = enclosures._around_centre

    def spy(model, rows, inputs, radii):
        seen.append(radii)
        return around(model, rows, inputs, radii)

    monkeypatch.setattr(enclosures, "_around_centre", spy)
    rng = np.random.default_rng(31)
    checked = 0
    for _ in range(4):
        model = _decimal_model(rng)
        abst = certq.abstract(model, cells=(6, 5), inputs=(3,), enclosure=method)
        ball = None if method != "lipschitz" else (*abst.lipschitz, 0.0, abst.info["eta"],
                                                   abst.info["mu"], 0.0)
        rows = Slab.of(abst.grid, 0, abst.grid.shape[0])
        seen.clear()
        enclosures.successor_boxes(model, rows, abst.inputs, method, ball)
        radii = enclosures._RADII[method](model, rows, abst.inputs, ball)
        margins = enclosures._float_margins(model, rows, abst.inputs)
        for widened, r, e in zip(seen[0], radii, margins):
            assert np.all(np.isfinite(e)) and np.any(e > 0)
            shape = np.broadcast_shapes(np.shape(widened), np.shape(r), np.shape(e))
            for w, rr, ee in zip(*(exact_all(np.broadcast_to(v, shape))
                                   for v in (widened, r, e))):
                assert w >= rr + ee
                checked += 1
    assert checked > 0


# ---------------------------------------------------------------------------- the grid
def _cancelling_axes(rng: np.random.Generator, n: int):
    """Axes (lo, hi, K) whose exact edge lo + (hi - lo) i / K lies within a few ulps of 0 at
    some i: there lo + (hi - lo) i / K cancels, its rounding is a spacing of a tiny number,
    and the product (hi - lo) i / K must be rounded outward by its own two steps."""
    for _ in range(n):
        count = int(rng.integers(2, 50))
        i = int(rng.integers(1, count))
        width = float(rng.uniform(0.5, 1.0)) * 2.0 ** int(rng.integers(-5, 5))
        lo = -(width * i / count) * (1 + int(rng.integers(-3, 4)) * 2.0 ** -52)
        yield lo, lo + width, count


def test_the_cells_widened_to_the_exact_grid_hold_the_exact_edges() -> None:
    """Grid.exact_axis_boxes against the exact edges lo + (hi - lo) i / K (Fractions), on axes
    whose edges cancel to near 0 (a random axis rarely does), and on one whose width hi - lo
    overflows, where only rounding it down keeps the boxes finite and sound."""
    rng = np.random.default_rng(64)
    huge = 0.75 * np.finfo(float).max
    for lo, hi, count in [*_cancelling_axes(rng, 1000), (-huge, huge, 8)]:
        with np.errstate(over="ignore", invalid="ignore"):  # the last grid overflows
            grid = Grid([lo], [hi], [count])
            low, high = (v[:, 0] for v in grid.exact_axis_boxes(0))
        assert np.all(low <= grid.edges[0][:-1]) and np.all(high >= grid.edges[0][1:])
        a, b = exact(lo), exact(hi)
        for i in range(count):
            assert exact(low[i]) <= a + (b - a) * Fraction(i, count), (lo, hi, count, i)
            assert high[i] == np.inf or exact(high[i]) >= a + (b - a) * Fraction(i + 1, count)


# ------------------------------------------------------------------- the affine path
def test_the_radius_every_cell_of_an_input_shares_is_never_below_the_exact_sum() -> None:
    """affine.shared_radius, the float margin plus |B_k| times the input cell's and the
    disturbance box's half-widths: decimal factors whose products and sums round, so that to
    nearest the radius falls below the exact sum on a share of the inputs (the boxes' later
    roundings hide that from a test of the boxes)."""
    rng = np.random.default_rng(61)
    k, n, axes = 60, 3, 4
    margin = rng.permutation(_ragged(rng, k * n // 4))[:k * n].reshape(k, n) * 1e-6
    mag = rng.permutation(_ragged(rng, k * n * axes // 4)).reshape(k, n, axes)
    halves = rng.permutation(_ragged(rng, k * axes // 4)).reshape(k, axes)
    mag[:, 0, 1] = 0.0  # a disturbance that does not enter row 0
    radius = affine.shared_radius(margin, mag, halves)
    for a, i in np.ndindex(k, n):
        total = exact(margin[a, i]) + sum(exact(mag[a, i, j]) * exact(halves[a, j])
                                          for j in range(axes))
        assert exact(radius[a, i]) >= total


def test_the_base_box_is_widened_outward_by_the_shared_radius() -> None:
    """affine.widened, [lo - r, hi + r] of f(z_k)'s enclosure: at most the exact lo - r and
    at least the exact hi + r, on decimal bounds of both signs and radii at many scales."""
    rng = np.random.default_rng(62)
    size = 4000
    lo = rng.integers(-9999, 9999, size) / 10.0 ** rng.integers(0, 6, size)
    hi = lo + rng.integers(0, 999, size) / 10.0 ** rng.integers(0, 6, size)
    radius = rng.permutation(_ragged(rng, size // 4)) * 10.0 ** rng.integers(-9, 1, size)
    w_lo, w_hi = affine.widened(lo, hi, radius)
    for a, b, r, x, y in zip(*(exact_all(v) for v in (lo, hi, radius, w_lo, w_hi))):
        assert x <= a - r and y >= b + r


# ----------------------------------------------------------- the float-error rules
def _ragged(rng: np.random.Generator, n: int) -> np.ndarray:
    """Positive values that round badly: decimal fractions at several scales, and values a
    few ulps from 1 and from powers of two."""
    dec = rng.integers(1, 10 ** 4, n) / 10.0 ** rng.integers(0, 6, n)
    near = np.ldexp(1.0 - rng.integers(1, 64, n) * 2.0 ** -53, rng.integers(-8, 8, n))
    return np.concatenate([dec, near, dec * 1e-9, near * 3.0])


def test_error_sums_products_quotients_and_roots_are_on_the_sound_side() -> None:
    """The arithmetic every error rule is built of: sums, products and quotients rounded up,
    square roots rounded each way."""
    rng = np.random.default_rng(41)
    a, b, c = (_ragged(rng, 200) for _ in range(3))
    for x, y, z, s in zip(a, b, c, exact_all(fe.total(a, b, c))):
        assert s >= exact(x) + exact(y) + exact(z)
    for x, y, p, q in zip(a, b, exact_all(fe.times(a, b)), exact_all(fe._over(a, b))):
        assert p >= exact(x) * exact(y) and q >= exact(x) / exact(y)
    for x, lo, hi in zip(a, exact_all(fe._sqrt_down(a)), exact_all(fe._sqrt_up(a))):
        assert 0 <= lo and lo * lo <= exact(x) <= hi * hi


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    """Magnitudes in [0, 1): decimals, values a few ulps below 1 (where 1 - m^2 is small and
    the rounding of m^2 a large share of it), and values whose m^2 is near 1/2 (where 1 - m^2
    rounds, up at half its ties)."""
    dec = rng.integers(0, 10 ** 4, n) / 10.0 ** 4
    near = 1.0 - rng.integers(1, 2 ** 12, n) * 2.0 ** -53
    half = np.sqrt(0.5) + np.arange(-300, 300) * 2.0 ** -53
    return np.concatenate([dec, near, np.sqrt(near), half])


def test_slopes_bound_the_exact_derivative() -> None:
    """Each smooth function's bound of |f'| over an interval, against the exact formula its
    docstring states, on intervals whose ends round badly."""
    rng = np.random.default_rng(42)
    m = _unit(rng, 300)
    wide = (-m, m)  # magnitude m, least magnitude 0
    big = _ragged(rng, 100)
    out_big = (big * 0.5, big)
    M, B = exact_all(m), exact_all(big)
    for r, x in zip(exact_all(fe._slope_expm1(None, out_big)), B):
        assert r >= x + 1
    for r, x in zip(exact_all(fe._slope_sinh(None, out_big)), B):
        assert r >= x + 1
    for r, x in zip(exact_all(fe._slope_trig(None, (m, m))), M):
        assert r >= 0 and r * r >= 1 - x * x
    for r, x in zip(exact_all(fe._slope_tanh(None, (m, m))), M):
        assert r >= 1 - x * x
    for r, x in zip(exact_all(fe._slope_tan(None, (-big, big))), B):
        assert r >= 1 + x * x
    low = np.concatenate([-_unit(rng, 100) * 0.9, -0.5 + np.arange(1, 600) * 2.0 ** -54,
                          _ragged(rng, 100)])  # 1 + x rounds, up at ties near 1/2
    for r, x in zip(exact_all(fe._slope_log1p((low, low + 1.0), None)), exact_all(low)):
        assert r * (1 + x) >= 1
    for r, x in zip(exact_all(fe._slope_asin(wide, None)), M):
        assert x == 1 or r * r * (1 - x * x) >= 1
    for r, x in zip(exact_all(fe._slope_atanh(wide, None)), M):
        assert x == 1 or r * (1 - x * x) >= 1
    above = np.concatenate([1.0 + big, 1.0 + m[m > 0], np.ldexp(1.0 + m, 53)])
    for r, x in zip(exact_all(fe._slope_acosh((above, above + 1.0), None)), exact_all(above)):
        assert r * r * (x * x - 1) >= 1


def test_hoelder_bound_of_asin_and_the_atan2_and_power_rules_bound_their_formulas() -> None:
    """pi sqrt(e/2) for asin; (e_y + e_x) / |p| plus libm's error for atan2; the mean-value
    bound |b| a^b / a e_a + a^b |log a| e_b plus libm's error for a**b."""
    with mp.workdps(60):
        pi = Fraction(mp.nstr(mp.pi, 55))  # within 1e-54 of pi
    rng = np.random.default_rng(43)
    e = np.concatenate([_ragged(rng, 200) * 1e-12,
                        np.arange(1, 64) * fe.TINY])  # subnormal: e / 2 rounds
    for r, x in zip(exact_all(fe._holder_asin(e)), exact_all(e)):
        assert r >= 0 and r * r >= pi * pi * x / 2
    mx, my = _ragged(rng, 50), _ragged(rng, 50)
    ex, ey = (_ragged(rng, 50) * 1e-16 for _ in range(2))
    out = (np.full(mx.size, 0.1), np.full(mx.size, 0.7))
    lib = exact_all(fe.library(out))
    got = exact_all(fe.atan2([(my, my * 2), (mx, mx * 2)], [ey, ex], out))
    for r, x, y, a, b, ell in zip(got, *(exact_all(v) for v in (mx, my, ex, ey)), lib):
        bound = a + b  # (e_y + e_x) / |p| <= r - ell, squared
        assert r >= ell and (r - ell) ** 2 * (x * x + y * y) >= bound * bound


def test_power_rules_bound_their_formulas() -> None:
    """x**n: |n| max|x|^(n-1) (n > 0) and |n| / min|x|^(1-n) (n < 0); a**b: the mean-value
    bound |b| f / a e_a + f max(a - 1, 1/a - 1) e_b plus libm's error, f = max |a**b|."""
    rng = np.random.default_rng(44)
    lo = _ragged(rng, 60) + 0.5
    hi = lo * 1.5
    L, H = exact_all(lo), exact_all(hi)
    for n in (2, 3, 5, 7, -1, -2, -3, -6):
        got = exact_all(fe._integer_slope((lo, hi), n))
        for r, x, y in zip(got, L, H):
            assert r >= (abs(n) * y ** (n - 1) if n > 0 else abs(n) / x ** (1 - n))
    b = (np.full(lo.size, 0.3), np.full(lo.size, 1.7))
    out = (lo ** 0.3 * 0.99, hi ** 1.7 * 1.01)
    e = [_ragged(rng, 60) * 1e-15 for _ in range(2)]
    got = exact_all(fe.power([(lo, hi), b], e, out))
    lib = exact_all(fe.library(out))
    f_max = exact_all(fe.magnitude(out))
    for r, x, y, f, ea, eb, ell in zip(got, L, H, f_max, *map(exact_all, e), lib):
        log_max = max(y - 1, 1 / x - 1, Fraction(0))
        assert r >= exact(1.7) * f / x * ea + f * log_max * eb + ell


def _magnitudes(rng: np.random.Generator, n: int, lo: int, hi: int) -> np.ndarray:
    """Positives from 2^lo to 2^hi: powers of two a few half-ulps off, random mantissas and
    decimals (their squares and sums round in every way, and overflow near 2^512)."""
    p2 = np.ldexp(1.0, rng.integers(lo, hi, n))
    return np.concatenate([p2 + rng.integers(-40, 40, n) * np.spacing(p2) / 2,
                           np.ldexp(rng.random(n) + 1.0, rng.integers(lo, hi, n)),
                           rng.integers(1, 10 ** 6, n) / 10.0 ** rng.integers(0, 8, n)])


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_squares_under_a_root_are_bounded_below() -> None:
    """atan2's x^2 + y^2 and acosh's x^2 - 1 enter a root rounded down: never above the
    exact value, even where a square or the sum overflows (inf must become MAX, not stay)."""
    rng = np.random.default_rng(47)
    x = np.concatenate([_magnitudes(rng, 3000, -500, 520),
                        [4.5342972095483416e-68, 5.641866999796078e+61, 1e154, 2.0 ** 511]])
    y = np.concatenate([x[:6000] * rng.random(6000), _magnitudes(rng, 1000, -30, 30),
                        [2.4186942812293594e-68, 4.4017449319364013e+61, 1e154, 2.0 ** 511]])
    for r, a, b in zip(fe._sum_of_squares_down(x, y), x, y):
        assert np.isfinite(r) and exact(r) <= exact(a) ** 2 + exact(b) ** 2
    t = np.concatenate([1.0 + _magnitudes(rng, 2000, -60, 0), _magnitudes(rng, 2000, 0, 600),
                        2.0 ** 53 + 2.0 * np.arange(-8, 64)])
    for r, a in zip(fe._square_minus_one_down(t), t):
        assert np.isfinite(r) and exact(r) <= max(exact(a) ** 2 - 1, Fraction(0))


def test_the_power_rule_bounds_its_ratio_and_logarithm() -> None:
    """s f / lo rounded up, and max(hi - 1, 1/lo - 1, 0), which bounds |log a| on [lo, hi]:
    hi - 1 rounds down past 2^53 and 1/lo - 1 below 2^-53."""
    rng = np.random.default_rng(48)
    s, f, lo = (_magnitudes(rng, 1500, -30, 30) for _ in range(3))
    for r, a, b, c in zip(fe._scaled_ratio(s, f, lo), s, f, lo):
        assert exact(r) >= exact(a) * exact(b) / exact(c)
    lo = _magnitudes(rng, 4000, -80, 80)
    hi = np.concatenate([lo[:4000] * (1.0 + rng.random(4000)), lo[4000:]])
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    for r, a, b in zip(fe._log_bound(lo, hi), lo, hi):
        assert exact(r) >= max(exact(b) - 1, 1 / exact(a) - 1, Fraction(0))


def test_slopes_hold_on_every_float_near_their_critical_points() -> None:
    """The slopes of sin and cos, asin and acos, and atanh take 1 - m^2 without rounding it
    (the docstrings say why): every float within 2^13 of sqrt(1/2), 1/2 and 1, where the
    difference and its root round worst, checked exactly."""
    m = np.concatenate([c + np.arange(-2 ** 13, 2 ** 13) * np.spacing(c)
                        for c in (np.sqrt(0.5), 0.5, 1.0, np.sqrt(0.25 + 2.0 ** -30))])
    m = m[(m >= 0) & (m < 1)]  # at 1 both asin's and atanh's slopes are inf
    wide = (-m, m)
    for x, trig, asin, atanh in zip(exact_all(m), exact_all(fe._slope_trig(None, (m, m))),
                                    exact_all(fe._slope_asin(wide, None)),
                                    exact_all(fe._slope_atanh(wide, None))):
        assert trig * trig >= 1 - x * x
        assert asin * asin * (1 - x * x) >= 1 and atanh * (1 - x * x) >= 1


def test_the_width_that_caps_an_error_bound_is_never_below_the_exact_width() -> None:
    """Both the real and the float value lie in V = [lo, hi], so hi - lo bounds the error: the
    cap must be that width rounded up."""
    rng = np.random.default_rng(45)
    lo, hi = -_ragged(rng, 100), _ragged(rng, 100) * 3.0
    value = (lo, hi, np.zeros(lo.size, bool), np.zeros(lo.size, bool))
    capped = fb._settled(np.full(lo.size, np.inf), value, [np.zeros(lo.size)])
    for c, a, b in zip(exact_all(capped), exact_all(lo), exact_all(hi)):
        assert c >= b - a


# ------------------------------------------------------------------------ the solution
@pytest.mark.parametrize("compiled", [True, False])
def test_how_far_a_sweep_moved_the_values_is_never_below_the_exact_distance(compiled):
    """Backup.step's ``moved``, max over the cells of |v' - v| for each table rounded up (the
    strategy solver weighs it against the residual), compiled and in numpy, each against
    Fractions: finite tables with decimal noise, whose distances round, so that to nearest the
    greatest falls below the exact one in some sweeps (checked: the test can fail)."""
    if compiled and not native.enabled():
        pytest.skip("no C compiler")
    abst = certq.abstract(load_model("van_der_pol"), cells=[6, 5],
                          input_values=[[-1.0], [0.0], [1.0]])
    backup, n = Backup(abst, 0.95), abst.n_cells
    rng = np.random.default_rng(63)
    short = 0
    for _ in range(12):
        q = backup.sweep(*backup.initial(0.0))
        q = tuple(t + rng.integers(-999, 999, t.shape) / 10.0 ** rng.integers(1, 6, t.shape)
                  for t in q)
        v = backup.values(*q)
        with native.disabled(not compiled):
            done = backup.step(*v, values=True)
        for moved, new, old in zip(done.moved, (done.v_low, done.v_high), v):
            distance = max(abs(exact(a) - exact(b)) for a, b in zip(new[:n], old[:n]))
            assert exact(moved) >= distance
            short += exact(np.max(np.abs(new[:n] - old[:n]))) < distance
    assert short > 0


# ------------------------------------------------------------------- the certificates
def test_corrected_bound_takes_each_reward_gap_rounded_up(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """eps_corrected's Dg = g_high - g_low per pair enters the recursion unrounded after it
    (the single-successor term is its maximum): it must not fall below the exact gap."""
    seen: list = []
    coefficients = apriori._Coefficients

    def spy(dg, *rest):
        seen.append(dg)
        return coefficients(dg, *rest)

    monkeypatch.setattr(apriori, "_Coefficients", spy)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.vertcat(0.2 + 0.5 * (x[0] - 0.2) + 0.01 * x[1] * u,  # maps the box into itself
                   0.25 + 0.5 * (x[1] - 0.25) + 0.02 * x[0])
    model = certq.Model(x, u, f, state_bounds=([-0.3, 0.1], [0.7, 0.4]),
                        input_bounds=([-1.0], [1.0]), reward=0.3 * x[0] - 0.7 * x[1] * u + 0.1,
                        name="gaps")
    abst = certq.abstract(model, cells=(7, 5), inputs=(3,))
    assert np.isfinite(apriori.eps_corrected(abst, 0.9, 5).epsilon)
    has = np.diff(abst.indptr) > 0
    g_lo, g_hi = abst.g_low.reshape(-1)[has], abst.g_high.reshape(-1)[has]
    assert len(seen) == 1 and seen[0].size == g_lo.size
    for d, a, b in zip(exact_all(seen[0]), exact_all(g_lo), exact_all(g_hi)):
        assert d >= b - a


def test_the_table_bound_is_above_every_iterate() -> None:
    """|init| + g / (1 - gamma), whose spacing sizes the rounding margin: 1 - gamma must be
    rounded down, which it is not by nearest rounding for gamma < 1/2."""
    rng = np.random.default_rng(49)
    for gamma in rng.random(2000) * 0.5:
        g = float(np.ldexp(1.0 - gamma, int(rng.integers(-20, 20))))
        init = float(rng.integers(0, 3)) * g
        bound = exact(apriori.table_bound(g, init, gamma))
        assert bound >= exact(init) + exact(g) / (1 - exact(gamma))


# ------------------------------------------------------------------------- the model
def test_disturbance_half_widths_reach_both_ends_of_the_box() -> None:
    """Every w of the disturbance box lies within the half-widths of its float centre: they
    are max(c - lo, hi - c) rounded up, inexact for decimal bounds."""
    rng = np.random.default_rng(46)
    x, u, w = ca.SX.sym("x"), ca.SX.sym("u"), ca.SX.sym("w", 3)
    for _ in range(40):
        lo = -rng.integers(1, 1000, 3) / 10.0 ** rng.integers(1, 4, 3)
        hi = lo + rng.integers(1, 1000, 3) / 10.0 ** rng.integers(1, 4, 3)
        model = certq.Model(x, u, x + w[0] * u + w[1] - w[2], state_bounds=([-1.0], [1.0]),
                            input_bounds=([0.0], [1.0]), w=w, disturbance_bounds=(lo, hi),
                            name="disturbed")
        c, h = model.disturbance_centre, model.disturbance_half_widths
        for a, b, m, r in zip(*(exact_all(v) for v in (lo, hi, c, h))):
            assert r >= max(m - a, b - m)
