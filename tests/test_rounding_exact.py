"""Every rounding step of the pipeline against exact arithmetic, on inputs chosen to round badly.

The interval rules have their own mpmath checks (tests/test_interval.py, tests/test_inclusion.py)
and the Eq. 20 recursion, its matrix (the LMI's input) and its limit theirs
(tests/test_stability.py). This module covers the rest: the radius sums of the enclosures and
the mean-value box around the centre, the reward bounds, the Bellman backups of both tables (the
numpy sweep and, through the residual, the compiled one; the learning step in both twins), the
residual, the sound shift, the upward-rounded arithmetic of the certificates, the a-priori
recursion and the Lipschitz row sums.

Each test computes the quantity in exact rational arithmetic (``fractions.Fraction`` of the
float inputs) and asserts that the float result lies on the sound side of it. The inputs are
decimal fractions, products like ``0.1 * 3`` and sums that cancel: a rounding to nearest that
replaces a directed one falls on the wrong side of the exact value on a share of them, which a
sampled soundness test never sees (an ulp at a grid edge).
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction import Abstraction, Grid, InputSet
from certq.abstraction.enclosures import (_row_sum_max, _scaled_sum, reward_bounds,
                                          successor_boxes)
from certq.abstraction.slab import Slab
from certq.certificate.apriori import (_Coefficients, _recursion, _rounding_margin, eps_apriori,
                                       successor_spread)
from certq.certificate.lipschitz import _largest_row_sum, lipschitz_constants
from certq.certificate.rounding import add_up, div_up, mul_up
from certq.certificate.stability import recursion_limit
from certq.inclusion import GridBounds, down, up
from certq.solution.bellman import Backup, max_change, sound_shift
from certq.solvers import games
from certq.solvers.learning import learn
from certq.solvers.learning_steps import _relax_high, _relax_low

GAMMAS = (0.1, 0.3, 0.7, 0.9, 0.95, 0.99, 0.999)
"""Discounts whose 1 - gamma is inexact (0.1, 0.3) or exact (the others, by Sterbenz)."""
NEAR_HALF = tuple(0.5 - k * 2.0 ** -54 for k in (1, 3, 5, 7, 9, 11))
"""Discounts just below 1/2: 1 - gamma rounds up by half an ulp of 1/2 (the most, relative)."""


def exact(x: float) -> Fraction:
    return Fraction(float(x))


def decimals(rng: np.random.Generator, n: int, digits: int = 3, scales: int = 4) -> np.ndarray:
    """Positive decimal fractions k / 10^e: inexact in binary, their products and sums round."""
    return rng.integers(1, 10 ** digits, n) / 10.0 ** rng.integers(0, scales, n)


@pytest.fixture(params=["compiled", "numpy"])
def twin(request, monkeypatch) -> str:
    """Run the test on the compiled kernels, then on their numpy twins (CERTQ_NATIVE=0)."""
    if request.param == "compiled" and not native.enabled():
        pytest.skip("no C compiler: the numpy twin is the only one")
    if request.param == "numpy":
        monkeypatch.setenv("CERTQ_NATIVE", "0")
    return request.param


# ------------------------------------------------------------------ enclosure arithmetic
def test_scaled_sum_is_never_below_the_exact_sum_of_products() -> None:
    """sum_j mag_j * width_j of the "jacobian" radius: rounded to nearest, the sum falls below
    the exact one on about 2 % of these cases; a zero width contributes 0 even next to inf."""
    rng = np.random.default_rng(20)
    n, k = 3000, 5
    terms = [(decimals(rng, n), decimals(rng, n, scales=6)) for _ in range(k)]
    got = _scaled_sum(terms)
    for i in range(n):
        assert exact(got[i]) >= sum(exact(m[i]) * exact(w[i]) for m, w in terms), i
    edge = _scaled_sum([(np.array([np.inf, 0.1]), np.array([0.0, 3.0])),
                        (np.array([0.7]), np.array([0.1]))])
    assert edge[0] >= 0.7 * 0.1 and np.isfinite(edge[0])
    assert exact(edge[1]) >= exact(0.1) * 3 + exact(0.7) * exact(0.1)


def _bounds_of(entries: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]],
               rows: int, cols: int) -> GridBounds:
    lo = {key: lh[0] for key, lh in entries.items()}
    hi = {key: lh[1] for key, lh in entries.items()}
    flags = {key: np.zeros((), bool) for key in entries}
    size = next(iter(entries.values()))[0].shape
    return GridBounds(lo, hi, flags, dict(flags), (rows, cols), size)


def _random_jacobian(rng: np.random.Generator, rows: int, cols: int, n: int) -> GridBounds:
    """Interval entries of both signs; one entry left out (a structural zero)."""
    entries = {}
    for i in range(rows):
        for j in range(cols):
            if (i, j) != (0, 1):
                a, b = decimals(rng, n) * rng.choice([-1, 1], n), decimals(rng, n)
                entries[(i, j)] = (np.minimum(a, b), np.maximum(a, b))
    return _bounds_of(entries, rows, cols)


def _exact_row_sums(jac: GridBounds, rows: int, cols: range, p: int) -> list[Fraction]:
    return [sum((max(abs(exact(jac.entry(i, j)[0][p])), abs(exact(jac.entry(i, j)[1][p])))
                 if (i, j) in jac.lo else Fraction(0)) for j in cols) for i in range(rows)]


def test_row_sum_max_is_never_below_the_exact_row_sums() -> None:
    """The "local-lipschitz" and global ball constants: max_i sum_j sup |J_ij|, per pair."""
    rng = np.random.default_rng(21)
    n, rows, cols = 2000, 3, 4
    jac = _random_jacobian(rng, rows, cols, n)
    for part in (range(cols), range(1, 3)):
        got = _row_sum_max(jac, rows, part)
        for p in range(n):
            assert exact(got[p]) >= max(_exact_row_sums(jac, rows, part, p)), p


def test_lipschitz_row_sums_are_never_below_the_exact_ones() -> None:
    """certq.certificate.lipschitz sums the magnitudes of a row rounded up (exactly where a
    term is 0), box by box; and the constants of a linear map are its row sums, rounded up."""
    rng = np.random.default_rng(22)
    rows, cols = 3, 4
    for _ in range(600):
        jac = _random_jacobian(rng, rows, cols, 1)
        got = _largest_row_sum(jac, rows, range(cols))
        assert exact(got) >= max(_exact_row_sums(jac, rows, range(cols), 0))
    a = decimals(rng, 4, 1, 2).reshape(2, 2)
    b = decimals(rng, 2, 1, 2)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    model = certq.Model(x, u, ca.vertcat(a[0, 0] * x[0] + a[0, 1] * x[1] + b[0] * u,
                                         a[1, 0] * x[0] + a[1, 1] * x[1] + b[1] * u),
                        state_bounds=([0.0, 0.0], [1.0, 1.0]), input_bounds=([-1.0], [1.0]),
                        name="linear")
    got = lipschitz_constants(model, boxes=64)
    assert exact(got["L_fx"]) >= max(exact(a[i, 0]) + exact(a[i, 1]) for i in (0, 1))
    assert exact(got["L_fu"]) >= max(exact(b[0]), exact(b[1]))


@pytest.mark.parametrize("bounds", [(0.1, 0.7), (-0.3, 2.9), (1e-3, 1e-3 + 0.1 * 3),
                                    (-1.2, 0.6)])
def test_half_widths_reach_both_edges_of_every_cell(bounds: tuple[float, float]) -> None:
    """The mean-value box is centred on each cell's float centre: its half-width must reach
    both edges, exactly, on grids whose centres are not midpoints."""
    for count in (1, 3, 7, 10, 33):
        grid = Grid(np.array([bounds[0]]), np.array([bounds[1]]), (count,))
        e, c, h = grid.edges[0], grid.centres[0], grid.half_widths[0]
        for k in range(count):
            assert exact(h[k]) >= max(exact(c[k]) - exact(e[k]), exact(e[k + 1]) - exact(c[k]))


def _identity(lo: float, hi: float) -> certq.Model:
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return certq.Model(x, u, x, state_bounds=([lo], [hi]), input_bounds=([0.0], [0.0]),
                       name="identity")


def test_ball_around_the_centre_holds_the_exact_ball() -> None:
    """"lipschitz" with given constants around f(centre) = centre (the identity map is exact):
    the box holds [c - r, c + r] for the exact r = L_fx eta + L_fu mu, on radii from far
    below an ulp of the centre to far above it."""
    model = _identity(-0.7, 1.3)
    grid = Grid(*model.state_bounds, (9,))
    inputs = InputSet(*model.input_bounds, values=[[0.0]])
    rows = Slab.of(grid, 0, 9)
    rng = np.random.default_rng(23)
    for scale in (2.0 ** -60, 2.0 ** -52, 2.0 ** -45, 1e-9, 0.01, 0.3):
        for _ in range(25):
            lfx, lfu, eta, mu = decimals(rng, 4, 2, 2) * np.array([1, 1, scale, scale])
            lo, hi, _ = successor_boxes(model, rows, inputs, "lipschitz",
                                        (lfx, lfu, 0.0, eta, mu, 0.0))
            r = exact(lfx) * exact(eta) + exact(lfu) * exact(mu)
            for k, c in enumerate(grid.centres[0]):
                assert exact(lo[0][k, 0]) <= exact(c) - r <= exact(c) + r <= exact(hi[0][k, 0])


def _linear_model(rng: np.random.Generator) -> certq.Model:
    """f = A x + B u + c with decimal coefficients, one product per term (nothing folds)."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    a = decimals(rng, 4, 2, 2) * rng.choice([-1, 1], 4)
    b = decimals(rng, 2, 2, 2)
    f = ca.vertcat(a[0] * x[0] + a[1] * x[1] + b[0] * u - 0.1,
                   a[2] * x[0] + a[3] * x[1] - b[1] * u + 0.3)
    g = a[0] * x[0] - a[3] * x[1] + b[1] * u
    return certq.Model(x, u, f, state_bounds=([-0.3, 0.1], [0.7, 0.4]),
                       input_bounds=([-1.0], [1.0]), reward=g, name="linear")


def _exact_linear(expr: ca.SX, model: certq.Model) -> tuple[list[Fraction], Fraction]:
    """The coefficients and the constant of an affine SX expression, as exact fractions."""
    z = ca.vertcat(model.x, model.u)
    coeffs = ca.Function("c", [z], [ca.jacobian(expr, z)])(np.zeros(3)).full().ravel()
    const = ca.Function("k", [z], [expr])(np.zeros(3)).full().item()
    return [exact(c) for c in coeffs], exact(const)


def _vertex_range(coeffs: list[Fraction], const: Fraction,
                  box: list[tuple[float, float]]) -> tuple[Fraction, Fraction]:
    """The exact range of an affine map over a box: each term at the end it is least/most."""
    ends = [sorted((c * exact(lo), c * exact(hi))) for c, (lo, hi) in zip(coeffs, box)]
    return const + sum(e[0] for e in ends), const + sum(e[1] for e in ends)


@pytest.mark.parametrize("method", certq.METHODS)
def test_every_method_holds_the_exact_image_of_an_affine_map(method: str) -> None:
    """The successor box of every (cell, input cell) pair holds the exact range of the map
    over the pair's box, and the reward bounds the exact range of the reward."""
    rng = np.random.default_rng(24)
    model = _linear_model(rng)
    abst = certq.abstract(model, cells=(7, 5), inputs=(3,), enclosure=method)
    grid, inputs = abst.grid, abst.inputs
    ball = None if method != "lipschitz" else (*abst.lipschitz, 0.0, abst.info["eta"],
                                               abst.info["mu"], 0.0)
    rows = Slab.of(grid, 0, grid.shape[0])
    lo, hi, undefined = successor_boxes(model, rows, inputs, method, ball)
    g_lo, g_hi = reward_bounds(model, rows, inputs)
    maps = [_exact_linear(model.next_state[i], model) for i in range(2)]
    reward = _exact_linear(model.reward, model)
    assert not undefined.any()
    for cell in range(grid.size):
        c_lo, c_hi = grid.cell_bounds(cell)
        idx = np.unravel_index(cell, grid.shape)
        for a in range(inputs.size):
            box = [(c_lo[0], c_hi[0]), (c_lo[1], c_hi[1]), (inputs.lo[a, 0], inputs.hi[a, 0])]
            for i, (coeffs, const) in enumerate(maps):
                least, most = _vertex_range(coeffs, const, box)
                assert exact(lo[i][idx + (a,)]) <= least and most <= exact(hi[i][idx + (a,)])
            least, most = _vertex_range(*reward, box)
            assert exact(g_lo[cell, a]) <= least and most <= exact(g_hi[cell, a])


@pytest.mark.parametrize("kind", ["if_else", "floor"])
def test_a_jump_is_held_by_the_box(kind: str) -> None:
    """Where a component may jump on a pair the mean-value bound alone does not hold: the box
    must still hold both sides of the jump (the interval image, or the rounding margin of the
    undecided operation, covers it)."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    f = ca.if_else(x < 0.35, 0.1 * x, 0.1 * x + 0.3) if kind == "if_else" else \
        ca.floor(x * (1 / 0.35)) * 0.3 + 0.1 * x
    model = certq.Model(x, u, f, state_bounds=([0.0], [1.0]), input_bounds=([0.0], [0.0]),
                        name="jump")
    grid = Grid(*model.state_bounds, (10,))
    inputs = InputSet(*model.input_bounds, values=[[0.0]])
    below, above = 0.3, 0.4  # the cell [0.3, 0.4] holds the jump at 0.35
    for method in ("jacobian", "hybrid", "local-lipschitz"):
        lo, hi, _ = successor_boxes(model, Slab.of(grid, 0, 10), inputs, method, None)
        step = model.step(np.array([[below], [above]]), np.zeros((2, 1)))[:, 0]
        assert lo[0][3, 0] <= min(step) and max(step) <= hi[0][3, 0]
        assert exact(lo[0][3, 0]) <= exact(0.1) * exact(below)
        assert exact(hi[0][3, 0]) >= exact(0.1) * exact(above) + exact(0.3)


def test_an_undefined_reward_is_the_whole_line() -> None:
    """A reward undefined somewhere on a pair (sqrt of a negative number) bounds nothing."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, x, state_bounds=([-1.0], [1.0]), input_bounds=([0.0], [0.0]),
                        reward=-ca.sqrt(x), name="sqrt")
    grid = Grid(*model.state_bounds, (4,))
    g_lo, g_hi = reward_bounds(model, Slab.of(grid, 0, 4),
                               InputSet(*model.input_bounds, values=[[0.0]]))
    assert np.all(g_lo[:2] == -np.inf) and np.all(g_hi[:2] == np.inf)
    assert np.all(np.isfinite(g_lo[2:])) and exact(g_lo[3, 0]) <= -1


# --------------------------------------------------------------------------- backups
def _leaving_model(w: float) -> certq.Model:
    """One cell whose every successor leaves the state box, worth w."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return certq.Model(x, u, x + 2.0, state_bounds=([0.0], [1.0]), input_bounds=([0.0], [0.0]),
                       outside_value=w, name="leaving")


def _leaving(model: certq.Model, g_low: np.ndarray, g_high: np.ndarray) -> Abstraction:
    """A hand-made abstraction of len(g) cells, one input each, every pair -> OUTSIDE."""
    n = g_low.size
    none = np.zeros(n, bool)
    return Abstraction(model=model, grid=Grid([0.0], [1.0], [n]),
                       inputs=InputSet([0.0], [0.0], values=[[0.0]]), method="jacobian",
                       indptr=np.arange(n + 1, dtype=np.int32),
                       indices=np.full(n, n, np.int32), g_low=g_low.reshape(n, 1),
                       g_high=g_high.reshape(n, 1), goal_inside=none, goal_meets=none,
                       avoid_inside=none, avoid_meets=none)


def _backup_cases(rng: np.random.Generator, w: float, gamma: float, n: int) -> np.ndarray:
    """Rewards g for successor value w: plain decimals, and g = -gamma * w (+- a little), where
    g + gamma * w cancels and the product's rounding dominates the sum's."""
    plain = -decimals(rng, n // 2) * rng.choice([1, -1], n // 2)
    cancel = -gamma * w * rng.choice([1.0, 1.0 + 2.0 ** -40, 1.0 - 2.0 ** -30, 0.999], n - n // 2)
    return np.concatenate([plain, cancel])


WS = (-3.7, -0.1 * 3, 1.1, -123.456, 0.7e-5)


@pytest.mark.parametrize("w", WS)
def test_bellman_backups_of_both_tables_are_on_the_sound_side(w: float) -> None:
    """The numpy sweep and the batch targets (value iteration, learning): q_low's backup is at
    most g_low + gamma * (least successor value), q_high's at least g_high + gamma * greatest,
    exactly."""
    rng = np.random.default_rng(25)
    model = _leaving_model(w)
    for gamma in GAMMAS:
        g = _backup_cases(rng, w, gamma, 400)
        backup = Backup(_leaving(model, g, g), gamma)
        q = np.zeros((g.size, 1))
        low, high = backup.sweep(q, q)
        t_low, t_high = backup.targets(np.arange(g.size), *backup.values(q, q))
        for p in range(g.size):
            target = exact(g[p]) + exact(gamma) * exact(w)
            assert exact(low[p, 0]) <= target <= exact(high[p, 0]), (gamma, g[p])
            assert exact(t_low[p]) <= target <= exact(t_high[p]), (gamma, g[p])


def _tables_near(target: float, rng: np.random.Generator) -> list[float]:
    """Tables for a pair whose exact backup is about ``target``: what each rounding of it
    gives, an ulp either side, and values of other sizes and signs (whose difference with the
    backup rounds)."""
    near = [target, float(down(target)), float(up(target))]
    near += [float(np.nextafter(t, s)) for t in near for s in (-np.inf, np.inf)]
    far = [target * -(2.0 ** rng.integers(1, 60)),
           2.0 ** rng.integers(-60, 60) * rng.choice([-1, 1])]
    return near + far


@pytest.mark.parametrize("w", WS)
def test_residuals_bound_the_exact_one_sided_residuals(w: float, twin: str) -> None:
    """The residual of each table, by solve_kernel.c (the games) and by Backup.residuals:
    residual_low >= q_low - T_low q_low and residual_high >= T_high q_high - q_high in exact
    arithmetic, the sides the sound shift needs. The tables are near the backup, so a backup
    rounded to nearest gives a change of 0 where the exact one is not."""
    rng = np.random.default_rng(26)
    model = _leaving_model(w)
    for gamma in GAMMAS[::2]:
        for g in _backup_cases(rng, w, gamma, 12):
            backup = Backup(_leaving(model, np.array([g]), np.array([g])), gamma)
            plain, d_prod = g + gamma * w, g + float(down(gamma * w))
            for q in {*_tables_near(plain, rng), *_tables_near(d_prod, rng),
                      *_tables_near(g + float(up(gamma * w)), rng)}:
                table = np.array([[q]])
                r_low, r_high = games._residuals(backup, table, table)
                t = exact(g) + exact(gamma) * exact(w)
                assert exact(r_low) >= exact(q) - t and exact(r_high) >= t - exact(q), (g, q)


def test_max_change_bounds_the_exact_distance() -> None:
    """max |a - b|, rounded up: the subtraction itself rounds (1 - (-2^-60) is 1 to nearest)."""
    rng = np.random.default_rng(27)
    a = np.concatenate([[1.0, 1.0 + 2.0 ** -52], decimals(rng, 3000, scales=8)])
    b = np.concatenate([[-2.0 ** -60, -2.0 ** -58],
                        -decimals(rng, 3000, scales=8) * 2.0 ** rng.integers(-60, 0, 3000)])
    for i in range(a.size):
        got = max_change(a[i:i + 1], b[i:i + 1])
        assert exact(got) >= abs(exact(a[i]) - exact(b[i])), (a[i], b[i])
    assert max_change(np.array([np.inf, 1.0]), np.array([np.inf, 1.0])) <= 5e-324  # up(0)


def _margins(r: float, gamma: float) -> list[float]:
    """r / (1 - gamma) as each rounding of its two operations gives it, both signs."""
    d = np.float64(1.0 - gamma)
    quotients = [np.float64(r) / d, np.float64(r) / down(d)]
    return [float(s * m) for q in quotients for m in (q, up(q)) for s in (1, -1)]


def test_sound_shift_moves_beyond_the_exact_shift() -> None:
    """sound_low <= q - residual / (1 - gamma) and sound_high >= q + residual / (1 - gamma),
    exactly, with 1 - gamma inexact (gamma = 0.1, 0.3, just below 1/2) or exact, on tables
    of every size and on tables equal to the margin (where q - margin cancels and no later
    rounding hides a margin rounded to nearest)."""
    rng = np.random.default_rng(28)
    q = np.concatenate([[0.0, 1.0, -1.0], decimals(rng, 40) * rng.choice([-1, 1], 40)])
    for gamma in GAMMAS + NEAR_HALF + (1 - 1e-9, 0.5 + 2.0 ** -40):
        for r in np.concatenate([[2.0 ** -60, 1e-17, 0.1 * 3, 7.0], decimals(rng, 60, 6, 6)]):
            table = np.concatenate([q, _margins(r, gamma)])
            low = sound_shift(table, r, gamma, "low")
            high = sound_shift(table, r, gamma, "high")
            shift = exact(r) / (1 - exact(gamma))
            for i in range(table.size):
                assert exact(low[i]) <= exact(table[i]) - shift, (gamma, r, table[i])
                assert exact(high[i]) >= exact(table[i]) + shift, (gamma, r, table[i])


def test_relax_steps_round_outward() -> None:
    """Learning's update q + alpha (target - q): below the exact one for q_low, above for
    q_high, and unchanged where target == q."""
    rng = np.random.default_rng(29)
    n = 3000
    q = decimals(rng, n) * rng.choice([-1, 1], n)
    target = np.where(rng.random(n) < 0.5, q * (1 + 2.0 ** -50), decimals(rng, n) - 0.5)
    target[:5] = q[:5]
    for alpha in (0.1, 0.4, 0.7, 1.0):
        low, high = _relax_low(q, target, alpha), _relax_high(q, target, alpha)
        for i in range(n):
            new = exact(q[i]) + exact(alpha) * (exact(target[i]) - exact(q[i]))
            assert exact(low[i]) <= new <= exact(high[i]), (alpha, q[i], target[i])
        assert np.array_equal(low[:5], q[:5]) and np.array_equal(high[:5], q[:5])


def test_learning_updates_are_on_the_sound_side(twin: str) -> None:
    """One update of learn_kernel.c and of the numpy step, from init on a pair that leaves:
    q_low <= init + alpha (g_low + gamma w - init) <= q_high, exactly."""
    rng = np.random.default_rng(30)
    for w in WS[:3]:
        model = _leaving_model(w)
        for gamma in (0.1, 0.9):
            for g in _backup_cases(rng, w, gamma, 6):
                abst = _leaving(model, np.array([g]), np.array([g]))
                for init, alpha in ((0.0, 1.0), (g + gamma * w, 0.5), (-1.3, 0.4)):
                    sol = learn(abst, gamma, alpha=alpha, exploration=0.0, episodes=1,
                                max_steps=1, batch=1, init=init)
                    new = exact(init) + exact(alpha) * (exact(g) + exact(gamma) * exact(w)
                                                         - exact(init))
                    assert exact(sol.q_low[0, 0]) <= new <= exact(sol.q_high[0, 0]), (w, g)


# ------------------------------------------------------------------- the certificates
def test_upward_rounded_arithmetic_bounds_the_exact_results() -> None:
    """mul_up, add_up and div_up of certq.certificate.rounding: >= the exact result."""
    rng = np.random.default_rng(31)
    a, b, c = (decimals(rng, 2000, scales=6).tolist() for _ in range(3))
    for x, y, z in zip(a, b, c):
        assert exact(mul_up(x, y)) >= exact(x) * exact(y)
        assert exact(add_up(x, y, z)) >= exact(x) + exact(y) + exact(z)
        assert exact(div_up(x, y)) >= exact(x) / exact(y)
    assert add_up(0.1, 0.7) > 0.1 + 0.7  # which rounds down to nearest


def _exact_rows(L: dict, gamma: float, steps: int) -> list[tuple[Fraction, Fraction]]:
    """The Eq. 20 iterates (L_x, L_u) with L_A = 0, exactly."""
    fx, fu, gx, gu = (exact(L[k]) for k in ("L_fx", "L_fu", "L_gx", "L_gu"))
    g = exact(gamma)
    rows = [(Fraction(0), Fraction(0))]
    for _ in range(steps):
        lx, _ = rows[-1]
        rows.append((g * fx * lx + gx, g * fu * lx + gu))
    return rows


def _exact_eps(L: dict, gamma: float, horizon: int | None, eta: float, mu: float,
               rho: float) -> Fraction:
    """eps_apriori's recursion (certq.certificate.apriori._recursion) in exact arithmetic."""
    g, rho = exact(gamma), exact(rho)
    dg = 2 * (exact(L["L_gx"]) * exact(eta) + exact(L["L_gu"]) * exact(mu))
    r = exact(1.0 + 1e-9) * (exact(L["L_fx"]) * exact(eta) + exact(L["L_fu"]) * exact(mu))
    w_any, w_between = 2 * r + 2 * exact(eta), 2 * r
    if horizon is None:
        lv = exact(L["L_gx"]) / (1 - g * exact(L["L_fx"]))
        e = (dg + g * lv * w_any + rho) / (1 - g)
        return max(2 * rho / (1 - g), dg + g * lv * w_between + 2 * g * e + 2 * rho)
    lv = [row[0] for row in _exact_rows(L, gamma, horizon)]
    e = big = Fraction(0)
    for k in range(1, horizon + 1):
        big = dg + g * lv[k - 1] * w_between + 2 * g * e + 2 * rho
        e = dg + g * lv[k - 1] * w_any + g * e + rho
    return big


def test_eps_apriori_bounds_its_exact_recursion() -> None:
    """The a-priori bound, every product, sum and quotient rounded up, against the same
    recursion (and its limit) in exact arithmetic of the float constants."""
    rng = np.random.default_rng(32)
    for gamma in GAMMAS + NEAR_HALF:
        for _ in range(12):
            fx, fu, gx, gu = decimals(rng, 4, 2, 2).tolist()
            fx = fx if gamma * fx < 0.999 else 0.5 / gamma
            L = {"L_fx": fx, "L_fu": fu, "L_gx": gx, "L_gu": gu}
            eta, mu = decimals(rng, 2, 2, 3).tolist()
            rho = _rounding_margin(0.0, 0.0, gamma)
            for horizon in (1, 4, None):
                got = eps_apriori(L, gamma, horizon, eta, mu)
                assert exact(got) >= _exact_eps(L, gamma, horizon, eta, mu, rho), \
                    (L, gamma, horizon)


def test_recursion_limit_bounds_the_exact_limit_with_rho_just_below_one_half() -> None:
    """The limit L_g + b gamma (c^T L_g) / (1 - rho) where 1 - rho rounds up (random inputs
    are in tests/test_stability.py): rho = gamma L_fx just below 1/2, exactly."""
    rng = np.random.default_rng(34)
    for rho in NEAR_HALF:
        for fu, gx, gu in decimals(rng, 600, 4, 4).reshape(-1, 3).tolist():
            for gamma, fx in ((1.0, rho), (0.5, 2 * rho)):
                lx, lu = recursion_limit(fx, fu, gx, gu, gamma)
                scale = exact(gamma) * exact(gx) / (1 - exact(gamma) * exact(fx))
                assert exact(lx) >= exact(gx) + exact(fx) * scale, (rho, fu, gx, gu)
                assert exact(lu) >= exact(gu) + exact(fu) * scale, (rho, fu, gx, gu)


@pytest.mark.parametrize("gamma", [0.1, 0.2, 0.45])
def test_fixed_point_of_the_corrected_recursion_divides_by_1_minus_gamma_rounded_down(
        gamma: float) -> None:
    """For gamma < 1/2, 1 - gamma is inexact and these round up: a single-successor gap equal
    to that float, with no rounding margin, must still give at least Dg / (1 - gamma)."""
    margin = 1.0 - gamma
    assert exact(margin) > 1 - exact(gamma)
    coeffs = _Coefficients(np.array([margin]), np.zeros(1), np.zeros(1), np.ones(1, bool))
    got = _recursion(gamma, np.array([0.0]), None, 0.0, coeffs)[0]
    assert exact(got) >= exact(margin) / (1 - exact(gamma))


def test_hull_coefficients_bound_the_exact_maximum() -> None:
    """max over pairs of Dg + c w, the corrected recursion's coefficient, rounded up."""
    rng = np.random.default_rng(33)
    for _ in range(300):
        dg, w = decimals(rng, 6), decimals(rng, 6, scales=6)
        c = float(decimals(rng, 1)[0])
        coeffs = _Coefficients(dg, w, w, np.zeros(6, bool))
        want = max(exact(d) + exact(c) * exact(x) for d, x in zip(dg, w))
        assert exact(coeffs.best_any(c)) >= want and exact(coeffs.best_between(c)) >= want


@pytest.mark.parametrize("bounds", [(-0.73, 0.31, 23), (-1.2, 0.6, 40), (-0.3, 2.9, 7)])
def test_successor_spread_bounds_the_exact_distances(bounds: tuple) -> None:
    """w1 and w2 of a successor set of cells first..last, from the edges e: at least
    max(e[last] - e[first], e[last + 1] - e[first + 1]) and e[last] - e[first + 1], exactly.
    Every range of cells is one pair's set (edges of both signs do not subtract exactly)."""
    lo, hi, cells = bounds
    ranges = [(f, l) for l in range(cells) for f in range(l + 1)]
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, x, state_bounds=([lo], [hi]), input_bounds=([0.0], [1.0]),
                        name="spread")
    counts = np.zeros(cells * len(ranges), np.int64)
    counts[:len(ranges)] = [l - f + 1 for f, l in ranges]  # the pairs of cell 0
    none, zeros = np.zeros(cells, bool), np.zeros((cells, len(ranges)))
    ids = np.concatenate([np.arange(f, l + 1) for f, l in ranges]).astype(np.int32)
    abst = Abstraction(model=model, grid=Grid([lo], [hi], [cells]),
                       inputs=InputSet([0.0], [1.0],
                                       values=np.arange(len(ranges))[:, None] / len(ranges)),
                       method="jacobian", indptr=np.concatenate([[0], np.cumsum(counts)]),
                       indices=ids, g_low=zeros, g_high=zeros, goal_inside=none,
                       goal_meets=none, avoid_inside=none, avoid_meets=none)
    spread = successor_spread(abst)
    e = abst.grid.edges[0]
    for p, (first, last) in enumerate(ranges):
        d1 = max(exact(e[last]) - exact(e[first]), exact(e[last + 1]) - exact(e[first + 1]))
        d2 = exact(e[last]) - exact(e[first + 1]) if last > first else Fraction(0)
        assert exact(spread.to_any[p]) >= d1 and exact(spread.between[p]) >= d2, (first, last)
