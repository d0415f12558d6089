"""certq.learn: Algorithm 3 (corrected) reaches certq.solve; the update rule by hand; the
uniform baseline; determinism; soundness through the residual shift; the compiled step equals
the numpy one bit for bit; argument checks."""

from __future__ import annotations

import ctypes
import io

import casadi as ca
import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction import Abstraction
from certq.solution.bellman import Backup
from certq.model.catalog import load_model
from certq.abstraction.grid import Grid, InputSet
from certq.solvers import kernel_available, learn, learn_uniform, solve
from certq.solvers.learning_steps import PAIR, Context
from certq.ui.progress import ProgressBar

THREE = [[-1.0], [0.0], [1.0]]
GAMMA = 0.5
CAR_MODELS = ["mountain_car", "mountain_car_gym"]


@pytest.fixture(scope="module", params=CAR_MODELS)
def car20(request):
    """A 20 x 20 car and its exact tables."""
    abst = certq.abstract(load_model(request.param), cells=(20, 20), input_values=THREE)
    return abst, solve(abst, GAMMA)


def _distance(sol, ref) -> float:
    return max(float(np.max(np.abs(sol.q_low - ref.q_low))),
               float(np.max(np.abs(sol.q_high - ref.q_high))))


def _reaches(abst, ref, episodes: int, max_steps: int) -> None:
    sol = learn(abst, GAMMA, alpha=0.4, exploration=0.4, episodes=episodes, max_steps=max_steps,
                batch=1024, reference=ref, seed=0)
    assert sol.solver == "q-learning"
    assert _distance(sol, ref) <= 1e-3
    # The recorded curve ends at the same distance, and started far away (init 0, values -2).
    h = sol.history
    assert h["episodes"][-1] == episodes
    assert max(h["error_low"][-1], h["error_high"][-1]) == pytest.approx(_distance(sol, ref))
    assert max(h["error_low"][0], h["error_high"][0]) > 1.0
    assert h["gap"][-1] == pytest.approx(float(np.max(ref.q_high - ref.q_low)), abs=2e-3)


@pytest.fixture(scope="module", params=CAR_MODELS)
def car40(request):
    abst = certq.abstract(load_model(request.param), cells=(40, 40), input_values=THREE)
    return abst, solve(abst, GAMMA)


def test_learning_reaches_the_fixed_point_on_40x40(car40):
    """Within 1e-3 of solve() after 110k-136k episodes (seeds 0-3): the count is set by the
    pairs that hardly any episode enters, so short episodes suffice."""
    abst, ref = car40
    _reaches(abst, ref, episodes=200_000, max_steps=20)


@pytest.mark.slow
def test_learning_with_long_episodes_reaches_the_fixed_point(car40):
    """With the default 500 steps per episode: 118k (paper) and 126k (gym) episodes, seed 0."""
    abst, ref = car40
    _reaches(abst, ref, episodes=200_000, max_steps=500)


def test_history_without_reference_and_progress(car20):
    abst, _ = car20
    calls = []
    sol = learn(abst, GAMMA, episodes=300, record_every=100,
                progress=lambda done, total: calls.append((done, total)))
    assert set(sol.history) == {"episodes", "updates", "gap"}
    assert sol.history["episodes"][0] == 0 and sol.history["episodes"][-1] == 300
    assert np.all(np.diff(sol.history["episodes"]) > 0)
    assert np.all(np.diff(sol.history["updates"]) > 0)
    assert sol.history["updates"][-1] == sol.iterations
    assert calls[-1] == (300, 300) and all(t == 300 for _, t in calls)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


# ------------------------------------------------------------------ a hand-made abstraction
def _tiny(indptr, indices) -> Abstraction:
    """Two cells of [0, 2] (cell 1 lies in the goal), two input values, a hand-made relation.

    Pair p = 2 s + a; successor 2 is OUTSIDE, worth -3.
    """
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, x, state_bounds=([0.0], [2.0]), input_bounds=([0.0], [1.0]),
                        goal=([1.0], [2.0]), outside_value=-3.0, name="tiny")
    none = np.zeros(2, bool)
    goal = np.array([False, True])
    return Abstraction(model=model, grid=Grid([0.0], [2.0], [2]),
                       inputs=InputSet([0.0], [1.0], values=[[0.0], [1.0]]), method="jacobian",
                       indptr=np.array(indptr, np.int32), indices=np.array(indices, np.int32),
                       g_low=np.array([[-1.0, -2.0], [0.0, 0.0]]),
                       g_high=np.array([[-0.5, -0.5], [0.0, 0.0]]),
                       goal_inside=goal, goal_meets=goal, avoid_inside=none, avoid_meets=none)


def test_update_rule_by_hand():
    """Two greedy steps from cell 0, alpha = gamma = 0.5, init -1.

    (0, 0) -> {0}: target_low = -1 + 0.5 (-1) = -1.5, target_high = -0.5 + 0.5 (-1) = -1;
    q_low = -1 + 0.5 (-1.5 + 1) = -1.25 and q_high = -1 + 0.5 (-1 + 1) = -1. The printed rule
    Q + alpha target would give -1.75, and g_low in the upper table -1.25.
    Then q_low(0, 0) < q_low(0, 1), so the greedy input is 1: (0, 1) -> {0, 1, OUTSIDE}:
    target_low = -2 + 0.5 min(-1, 0, -3) = -3.5, target_high = -0.5 + 0.5 max(-1, 0, -3) = -0.5;
    q_low = -1 + 0.5 (-3.5 + 1) = -2.25, q_high = -1 + 0.5 (-0.5 + 1) = -0.75.
    """
    abst = _tiny([0, 1, 4, 4, 4], [0, 0, 1, 2])
    sol = learn(abst, 0.5, alpha=0.5, exploration=0.0, episodes=1, max_steps=2, batch=1,
                init=-1.0)
    exact_low = np.array([[-1.25, -2.25], [0.0, 0.0]])
    exact_high = np.array([[-1.0, -0.75], [0.0, 0.0]])
    # Rounded outward, by a few ulps at most.
    assert np.all(sol.q_low <= exact_low) and np.all(sol.q_high >= exact_high)
    np.testing.assert_allclose(sol.q_low, exact_low, rtol=0, atol=8 * np.spacing(2.25))
    np.testing.assert_allclose(sol.q_high, exact_high, rtol=0, atol=8 * np.spacing(2.25))
    assert sol.iterations == 2


def test_duplicate_pairs_in_one_step_are_updated_once():
    """Two episodes start in the only live cell and take the same greedy pair together."""
    abst = _tiny([0, 1, 4, 4, 4], [0, 0, 1, 2])
    sol = learn(abst, 0.5, alpha=0.5, exploration=0.0, episodes=2, max_steps=1, batch=2,
                init=-1.0)
    assert sol.iterations == 1
    assert sol.q_low[0, 0] == pytest.approx(-1.25, abs=8 * np.spacing(1.25))


def test_episodes_end_without_a_successor_cell_or_in_a_terminal_cell():
    """(0, 0) -> {terminal cell 1}, (0, 1) -> {OUTSIDE}: every episode is one step long
    (one episode at a time, so that no two share a step)."""
    abst = _tiny([0, 1, 2, 2, 2], [1, 2])
    sol = learn(abst, 0.5, exploration=0.5, episodes=50, max_steps=100, batch=1)
    assert sol.iterations == 50


# --------------------------------------------------------------------------- properties
def test_same_seed_same_tables(car20):
    abst, ref = car20
    a = learn(abst, GAMMA, episodes=500, seed=3, reference=ref)
    b = learn(abst, GAMMA, episodes=500, seed=3, reference=ref)
    c = learn(abst, GAMMA, episodes=500, seed=4, reference=ref)
    assert np.array_equal(a.q_low, b.q_low) and np.array_equal(a.q_high, b.q_high)
    assert a.iterations == b.iterations
    for key in a.history:
        assert np.array_equal(a.history[key], b.history[key])
    assert not np.array_equal(a.q_low, c.q_low)


def test_batch_size_changes_the_schedule_not_the_limit():
    abst = certq.abstract(load_model("mountain_car_gym"), cells=(20, 20), input_values=THREE)
    ref = solve(abst, GAMMA)
    for batch in (128, 2048):
        sol = learn(abst, GAMMA, episodes=60_000, max_steps=20, batch=batch, reference=ref)
        assert _distance(sol, ref) <= 1e-3, batch


@pytest.mark.parametrize("episodes", [1, 30, 300, 3000])
@pytest.mark.parametrize("behaviour", ["low", "high"])
def test_residual_shift_bounds_the_fixed_points_at_any_stage(car20, episodes, behaviour):
    """Theorem 3 for learned tables: sound_low <= q_low* and sound_high >= q_high*."""
    abst, ref = car20
    sol = learn(abst, GAMMA, episodes=episodes, max_steps=100, behaviour=behaviour)
    assert np.all(sol.sound_low <= ref.q_low + 1e-12)
    assert np.all(sol.sound_high >= ref.q_high - 1e-12)
    assert sol.residual_low >= 0 and sol.residual_high >= 0


def _avoid_car() -> Abstraction:
    """The gym car at 20 x 20 with two avoid boxes, one inside the track and one cutting cells."""
    base = load_model("mountain_car_gym")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        reward=-1.0, goal=base.goal,
                        avoid=[([0.52, 0.003], [0.57, 0.02]), ([-0.9, -0.01], [-0.7, 0.02])],
                        name="mountain_car_gym_avoid")
    return certq.abstract(model, cells=(20, 20), input_values=THREE)


def _no_leaving_car() -> Abstraction:
    """The paper's car at 20 x 20 with outside_value=-inf: leaving is forbidden."""
    base = load_model("mountain_car")
    model = certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                        reward=-1.0, goal=base.goal, outside_value=-np.inf, name="no_leaving")
    return certq.abstract(model, cells=(20, 20), input_values=THREE)


def test_terminal_values_in_the_goal_and_avoid_boxes():
    """Cells that meet the goal and avoid boxes mix their terminal values as solve() does."""
    abst = _avoid_car()
    assert np.any(abst.avoid_meets & ~abst.avoid_inside) and np.any(abst.avoid_inside)
    ref = solve(abst, GAMMA)
    sol = learn(abst, GAMMA, episodes=60_000, max_steps=20, batch=1024)
    assert _distance(sol, ref) <= 1e-3


def test_leaving_forbidden_infinite_values():
    """outside_value=-inf (leaving forbidden): no NaN, the same -inf entries as solve(), and
    within 1e-3 of it elsewhere (after 79k episodes, seed 0)."""
    abst = _no_leaving_car()
    ref = solve(abst, GAMMA)
    assert np.isinf(ref.q_low).any()
    sol = learn(abst, GAMMA, episodes=100_000, max_steps=20, batch=1024, reference=ref)
    assert not np.isnan(sol.q_low).any() and not np.isnan(sol.q_high).any()
    for table, exact in ((sol.q_low, ref.q_low), (sol.q_high, ref.q_high)):
        assert np.array_equal(np.isinf(table), np.isinf(exact))
        finite = np.isfinite(exact)
        assert np.max(np.abs(table[finite] - exact[finite])) <= 1e-3
    assert max(sol.history["error_low"][-1], sol.history["error_high"][-1]) <= 1e-3


def test_targets_of_a_batch_equal_the_full_sweep(car20):
    """learn backs up batches through Backup.targets on the successor values; they must be the
    full sweep's values at those pairs, terminal and partly terminal cells included."""
    abst, _ = car20
    rng = np.random.default_rng(1)
    q_low = -2 * rng.random((abst.n_cells, abst.n_inputs))
    q_high = q_low + rng.random(q_low.shape)
    pairs = rng.integers(0, abst.n_pairs, 500)
    backup = Backup(abst, GAMMA)
    batch = backup.targets(pairs, *backup.values(q_low, q_high))
    sweep = backup.sweep(q_low, q_high)
    for a, b in zip(batch, sweep):
        assert np.array_equal(a, b.reshape(-1)[pairs])


# ------------------------------------------------------------ compiled step and numpy step
def _by_both_steps(monkeypatch, run):
    """run() with the numpy step (CERTQ_NATIVE=0), then with the compiled one."""
    monkeypatch.setenv("CERTQ_NATIVE", "0")
    assert not kernel_available()
    by_numpy = run()
    monkeypatch.setenv("CERTQ_NATIVE", "1")
    if not kernel_available():
        pytest.skip("no C compiler: learn runs the numpy step only")
    return by_numpy, run()


def _assert_bit_identical(a, b) -> None:
    for x, y in ((a.q_low, b.q_low), (a.q_high, b.q_high)):
        assert x.flags.c_contiguous and y.flags.c_contiguous
        assert np.array_equal(x.view(np.int64), y.view(np.int64))
    assert (a.iterations, a.residual_low, a.residual_high) == \
        (b.iterations, b.residual_low, b.residual_high)
    assert a.history.keys() == b.history.keys()
    for key in a.history:
        assert np.array_equal(a.history[key], b.history[key]), key


def _compare_steps(monkeypatch, abst: Abstraction, **kwargs) -> certq.Solution:
    """Learn by both steps, check they agree bit for bit; the compiled result."""
    ref = solve(abst, GAMMA)
    by_numpy, compiled = _by_both_steps(
        monkeypatch, lambda: learn(abst, GAMMA, reference=ref, **kwargs))
    _assert_bit_identical(by_numpy, compiled)
    start = Backup(abst, GAMMA).initial(kwargs.get("init", 0.0))
    assert not np.array_equal(compiled.q_low, start[0])
    assert not np.array_equal(compiled.q_high, start[1])
    return compiled


@pytest.mark.parametrize("kwargs", [
    dict(episodes=2000, max_steps=100, seed=1),
    dict(episodes=2000, max_steps=100, behaviour="high", exploration=0.1, alpha=0.7, batch=100,
         init=-3.0, record_every=150),
])
def test_compiled_step_gives_the_numpy_tables_bit_for_bit(monkeypatch, car20, kwargs):
    """Same seed, same tables, history and residuals to the last bit, greedy on either table."""
    _compare_steps(monkeypatch, car20[0], **kwargs)


def test_compiled_step_matches_on_terminal_cells_infinities_and_duplicates(monkeypatch):
    """Cells partly in the goal or an avoid box, -inf values (leaving forbidden), and a batch
    much larger than the two-cell abstraction, where most pairs repeat within a step."""
    _compare_steps(monkeypatch, _avoid_car(), episodes=3000, max_steps=50, batch=1024)
    forbidden = _compare_steps(monkeypatch, _no_leaving_car(), episodes=3000, max_steps=50,
                               batch=1024)
    assert np.isneginf(forbidden.q_low).any()
    tiny = _compare_steps(monkeypatch, _tiny([0, 1, 4, 4, 4], [0, 0, 1, 2]), episodes=40,
                          max_steps=3, batch=8, exploration=0.5)
    assert tiny.iterations < 40 * 3


def test_compiled_step_gives_the_numpy_uniform_table(monkeypatch):
    model = load_model("mountain_car_gym")
    by_numpy, compiled = _by_both_steps(monkeypatch, lambda: learn_uniform(
        model, cells=(20, 20), input_values=THREE, gamma=GAMMA, episodes=2000, max_steps=50))
    _assert_bit_identical(by_numpy, compiled)


def test_compiled_rounding_is_numpy_nextafter_and_its_reductions_are_numpy_ones():
    """The kernel's inlined nextafter and its min/max/fmin/fmax, on special values, against
    numpy: compiled together with a small exported wrapper."""
    if not kernel_available():
        pytest.skip("no C compiler")
    source = native.read_source("learn_kernel.c") + """
void probe(const double *x, const double *y, double *out, int64_t n) {
    for (int64_t i = 0; i < n; i++) {
        out[i] = down(x[i]); out[n + i] = up(x[i]);
        out[2 * n + i] = nmin_first(x[i], y[i]); out[3 * n + i] = nmax_first(x[i], y[i]);
        out[4 * n + i] = np_fmin(x[i], y[i]); out[5 * n + i] = np_fmax(x[i], y[i]);
    }
}
"""
    lib = native.load(source, "learn_probe")
    tiny, big = np.finfo(float).smallest_subnormal, np.finfo(float).max
    special = np.array([0.0, -0.0, tiny, -tiny, 2 * tiny, np.finfo(float).tiny, 1.0, -1.0,
                        0.1, -2.5, big, -big, np.inf, -np.inf, np.nan])
    x = np.repeat(special, special.size)
    y = np.tile(special, special.size)
    out = np.empty(6 * x.size)
    lib.probe(*(ctypes.c_void_p(a.ctypes.data) for a in (x, y, out)), ctypes.c_int64(x.size))
    with np.errstate(over="ignore"):
        expect = [np.nextafter(x, -np.inf), np.nextafter(x, np.inf), np.minimum(x, y),
                  np.maximum(x, y), np.fmin(x, y), np.fmax(x, y)]
    for got, want in zip(out.reshape(6, -1), expect):
        # Equal bits, except that zeros compare by value (numpy's SIMD loops order them freely).
        same = (got.view(np.int64) == want.view(np.int64)) | (got == want) \
            | (np.isnan(got) & np.isnan(want))
        assert same.all(), (x[~same], y[~same], got[~same], want[~same])


def _layout(kernel_source: str, struct: str, fields: list[str]) -> list[int]:
    """offsetof each field and sizeof each field of ``struct``, then sizeof the struct, as the
    C compiler lays it out, by a probe compiled with the kernel's source."""
    lines = [f"out[{2 * i}] = offsetof({struct}, {f}); "
             f"out[{2 * i + 1}] = sizeof((({struct} *)0)->{f});" for i, f in enumerate(fields)]
    source = kernel_source + f"""
#include <stddef.h>
void layout(int64_t *out) {{
    {" ".join(lines)}
    out[{2 * len(fields)}] = sizeof({struct});
}}
"""
    lib = native.load(source, f"layout_{struct}")
    assert lib is not None, "the layout probe does not compile: a field is missing in C"
    out = np.zeros(2 * len(fields) + 1, np.int64)
    lib.layout(ctypes.c_void_p(out.ctypes.data))
    return out.tolist()


def test_the_context_and_pair_layouts_are_the_kernels():
    """The ctypes Context is learn_kernel.c's learn_ctx and the PAIR dtype its pair_t, field
    for field: the same names in the same order, at the same offsets, of the same sizes."""
    if not kernel_available():
        pytest.skip("no C compiler")
    source = native.read_source("learn_kernel.c")
    names = [name for name, _ in Context._fields_]
    want = [n for name, kind in Context._fields_
            for n in (getattr(Context, name).offset, ctypes.sizeof(kind))]
    assert _layout(source, "learn_ctx", names) == want + [ctypes.sizeof(Context)]
    names = list(PAIR.names)
    want = [n for name in names for n in (PAIR.fields[name][1], PAIR.fields[name][0].itemsize)]
    assert _layout(source, "pair_t", names) == want + [PAIR.itemsize]
    # The value array of NativeStep: (n_cells + 2, 2) doubles, value_t's low and high.
    assert _layout(source, "value_t", ["low", "high"]) == [0, 8, 8, 8, 16]


# ----------------------------------------------------------------------- uniform baseline
def test_learn_uniform_returns_one_table_and_reaches_the_centre_fixed_point():
    model = load_model("mountain_car_gym")
    sol = learn_uniform(model, cells=(20, 20), input_values=THREE, gamma=GAMMA,
                        episodes=60_000, max_steps=20, batch=1024)
    assert sol.solver == "uniform" and sol.abstraction.method == "centre"
    assert not sol.abstraction.sound
    assert np.array_equal(sol.q_low, sol.q_high) and sol.q_low is not sol.q_high
    ref = solve(certq.abstract(model, (20, 20), input_values=THREE, enclosure="centre"), GAMMA)
    assert np.max(np.abs(sol.q_low - ref.q_low)) <= 1e-3
    assert set(sol.history) == {"episodes", "updates"}


def test_learn_uniform_takes_the_widths_by_their_new_names():
    """eta= and mu= are the deprecated names of widths= and input_widths=: the same tables."""
    model = load_model("mountain_car_gym")
    run = dict(gamma=GAMMA, episodes=200, max_steps=20, input_values=THREE)
    new = learn_uniform(model, widths=[0.1, 0.01], **run)
    with pytest.warns(DeprecationWarning, match="eta= is deprecated, use widths="):
        old = learn_uniform(model, eta=[0.1, 0.01], **run)
    assert old.abstraction.grid.shape == new.abstraction.grid.shape
    assert np.array_equal(old.q_low, new.q_low) and np.array_equal(old.q_high, new.q_high)
    with pytest.warns(DeprecationWarning, match="mu= is deprecated, use input_widths="):
        learn_uniform(model, cells=(10, 10), mu=[1.0], gamma=GAMMA, episodes=10, max_steps=5)
    with pytest.raises(TypeError, match="give widths= only"):
        learn_uniform(model, widths=[0.1, 0.01], eta=[0.1, 0.01], **run)


# ------------------------------------------------------------------------- argument checks
@pytest.mark.parametrize("kwargs, message", [
    (dict(alpha=0.0), "alpha must lie in"),
    (dict(alpha=1.5), "alpha must lie in"),
    (dict(alpha="0.4"), "alpha must be a number"),
    (dict(exploration=-0.1), "exploration must lie in"),
    (dict(exploration=1.01), "exploration must lie in"),
    (dict(episodes=0), "episodes must be an integer >= 1"),
    (dict(episodes=2.5), "episodes must be an integer >= 1"),
    (dict(batch=0), "batch must be an integer >= 1"),
    (dict(max_steps=0), "max_steps must be an integer >= 1"),
    (dict(record_every=0), "record_every must be an integer >= 1"),
    (dict(init=float("inf")), "init must be a finite number"),
    (dict(behaviour="mean"), "behaviour must be one of"),
    (dict(seed=-1), "seed must be an integer >= 0"),
])
def test_bad_arguments(car20, kwargs, message):
    abst, _ = car20
    with pytest.raises(ValueError, match=message):
        learn(abst, GAMMA, **kwargs)


def test_bad_gamma_and_method_mismatch(car20):
    abst, ref = car20
    with pytest.raises(ValueError, match="gamma"):
        learn(abst, 1.0)
    with pytest.raises(ValueError, match="gamma=0.5"):
        learn(abst, 0.9, reference=ref)
    centre = certq.abstract(abst.model, (20, 20), input_values=THREE, enclosure="centre")
    with pytest.raises(ValueError, match="method='centre'.*learn_uniform"):
        learn(centre, GAMMA)
    with pytest.raises(ValueError, match="another abstraction"):
        learn(certq.abstract(abst.model, (20, 20), input_values=THREE, enclosure="interval"),
              GAMMA, reference=ref)
    with pytest.raises(ValueError, match="another abstraction"):
        learn(abst, GAMMA, reference=solve(centre, GAMMA))
    with pytest.raises(TypeError, match="certq.Abstraction"):
        learn(abst.model, GAMMA)
    with pytest.raises(TypeError, match="certq.Model"):
        learn_uniform(abst, cells=(20, 20), input_values=THREE, gamma=GAMMA)
    with pytest.raises(ValueError, match="alpha must lie in"):
        learn_uniform(abst.model, cells=(20, 20), input_values=THREE, gamma=GAMMA, alpha=2.0)


# ---------------------------------------------------------------------------- progress bar
class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_draws_on_a_terminal_only():
    piped = io.StringIO()
    ProgressBar("learn", stream=piped)(5, 10)
    assert piped.getvalue() == ""
    forced = io.StringIO()
    bar = ProgressBar("learn", stream=forced, force=True, interval=0.0)
    bar(5, 10)
    bar(10, 10)
    assert "learn [" in forced.getvalue() and " 50% 5/10" in forced.getvalue()
    assert forced.getvalue().endswith("100% 10/10\n")
    tty = _Tty()
    ProgressBar(stream=tty, interval=0.0)(1, 4)
    assert "25% 1/4" in tty.getvalue()
    quiet = _Tty()
    ProgressBar(stream=quiet, quiet=True, force=True)(1, 4)
    assert quiet.getvalue() == ""


def test_progress_bar_as_a_learning_progress():
    abst = _tiny([0, 1, 2, 2, 2], [1, 2])
    out = io.StringIO()
    learn(abst, 0.5, episodes=20, record_every=5, progress=ProgressBar("q", stream=out,
                                                                       force=True, interval=0.0))
    assert out.getvalue().endswith("20/20\n")
