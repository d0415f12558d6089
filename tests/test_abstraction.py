"""API behaviour of certq.abstract and Abstraction: lookup, arguments, storage, terminal cells."""

from __future__ import annotations

import re
import warnings
from typing import Callable

import casadi as ca
import numpy as np
import pytest

import certq
from certq import GOAL, OUTSIDE, Abstraction, Model

VALUES = [[-1.0], [0.0], [1.0]]
S_LO, S_HI = np.array([-1.2, -0.07]), np.array([0.6, 0.07])


def mountain_car(goal: tuple | None = ([0.6, -1.0], [1.0, 1.0]), avoid: list = (),
                 reward: Callable[[ca.SX], ca.SX] = lambda x: -1.0) -> Model:
    """The paper's mountain car (Eq. 40); by default its goal x1 >= 0.6 lies beyond the box.
    ``reward`` maps the state symbols to g."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.vertcat(x[0] + x[1], x[1] + 0.001 * u - 0.0025 * ca.cos(3 * x[0]))
    return Model(x, u, dynamics=f, state_bounds=(S_LO, S_HI), input_bounds=([-1], [1]),
                 reward=reward(x), goal=goal, avoid=list(avoid), name="car")


def gym_mountain_car() -> Model:
    """Gymnasium MountainCar-v0 with its goal inside the state box."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    v = ca.fmin(ca.fmax(x[1] + 0.001 * u - 0.0025 * ca.cos(3 * x[0]), -0.07), 0.07)
    p = ca.fmin(ca.fmax(x[0] + v, -1.2), 0.6)
    v = ca.if_else(ca.logic_and(p == -1.2, v < 0), 0, v)
    return Model(x, u, dynamics=ca.vertcat(p, v), state_bounds=(S_LO, S_HI),
                 input_bounds=([-1], [1]), reward=-1.0, goal=([0.5, 0.0], [0.6, 0.07]),
                 name="gym")


@pytest.fixture(scope="module")
def car() -> Abstraction:
    return certq.abstract(mountain_car(), cells=(40, 30), input_values=VALUES)


def edges(abst: Abstraction) -> list[np.ndarray]:
    """The grid's edges along each axis, read from the cell bounds."""
    lo, hi = abst.cell_bounds(np.arange(abst.n_cells))
    return [np.unique(np.concatenate([lo[:, k], hi[:, k]])) for k in range(lo.shape[1])]


def pair_of(abst: Abstraction, x: list[float], v: float) -> tuple[int, int]:
    s, a = abst.cell_of([x])[0], abst.input_of([[v]])[0]
    assert s >= 0 and a >= 0
    return int(s), int(a)


# ----------------------------------------------------------------------------- lookup
def test_cell_of_round_trips_cell_bounds(car: Abstraction) -> None:
    ids = np.arange(car.n_cells)
    lo, hi = car.cell_bounds(ids)
    assert lo.shape == hi.shape == (car.n_cells, 2) and np.all(lo < hi)
    np.testing.assert_array_equal(car.cell_of((lo + hi) / 2), ids)
    np.testing.assert_array_equal(car.cell_of(lo), ids)  # a cell holds its lower corner
    one_lo, one_hi = car.cell_bounds(7)
    np.testing.assert_array_equal(one_lo, lo[7])
    np.testing.assert_array_equal(one_hi, hi[7])
    ex, ev = edges(car)
    assert (ex.size, ev.size) == (41, 31)
    assert (ex[0], ex[-1], ev[0], ev[-1]) == (-1.2, 0.6, -0.07, 0.07)
    # Neighbours share their edge exactly: every cell's upper corner is a grid vertex.
    assert np.all(np.isin(hi[:, 0], ex)) and np.all(np.isin(hi[:, 1], ev))


def test_points_on_edges_follow_the_partition(car: Abstraction) -> None:
    """Interior edges belong to the cell above, the top edge to the last cell."""
    ex, ev = edges(car)
    v = np.full(ex.size, ev[3])
    ids = car.cell_of(np.column_stack([ex, v]))
    lo, _ = car.cell_bounds(ids)
    np.testing.assert_array_equal(lo[:-1, 0], ex[:-1])
    _, hi_last = car.cell_bounds(ids[-1])
    assert hi_last[0] == 0.6
    below = car.cell_of(np.column_stack([np.nextafter(ex[1:], -np.inf), v[1:]]))
    _, hi = car.cell_bounds(below)
    np.testing.assert_array_equal(hi[:, 0], ex[1:])
    assert car.cell_of([[0.6, 0.07]])[0] == car.n_cells - 1
    assert car.cell_of([[-1.2, -0.07]])[0] == 0


def test_points_outside_or_nan_are_outside(car: Abstraction) -> None:
    inside = np.array([-0.5, 0.0])
    down, up = -np.inf, np.inf
    bad = [[np.nextafter(-1.2, down), 0.0], [np.nextafter(0.6, up), 0.0],
           [0.0, np.nextafter(-0.07, down)], [0.0, np.nextafter(0.07, up)], [np.nan, 0.0],
           [0.0, np.nan], [np.inf, 0.0], [-np.inf, 0.0], [5.0, 5.0]]
    np.testing.assert_array_equal(car.cell_of(bad), OUTSIDE)
    assert car.cell_of([inside])[0] >= 0
    with pytest.raises(ValueError, match="2 coordinates"):
        car.cell_of([[0.0, 0.0, 0.0]])


def test_input_of_matches_values_exactly(car: Abstraction) -> None:
    np.testing.assert_array_equal(car.input_of(VALUES), [0, 1, 2])
    np.testing.assert_array_equal(car.input_of([[np.nextafter(0.0, 1)], [np.nextafter(1.0, 0)],
                                                [0.5], [np.nan], [2.0]]), OUTSIDE)
    lo, hi = car.input_bounds(np.arange(3))
    np.testing.assert_array_equal(lo, VALUES)
    np.testing.assert_array_equal(hi, VALUES)
    with pytest.raises(ValueError, match="1 coordinates"):
        car.input_of([[0.0, 0.0]])


def test_input_of_looks_up_input_cells() -> None:
    abst = certq.abstract(mountain_car(), cells=(4, 4), inputs=(4,))
    lo, hi = abst.input_bounds(np.arange(4))
    np.testing.assert_array_equal(lo.ravel(), [-1.0, -0.5, 0.0, 0.5])
    np.testing.assert_array_equal(hi.ravel(), [-0.5, 0.0, 0.5, 1.0])
    np.testing.assert_array_equal(abst.inputs.lo, lo)
    np.testing.assert_array_equal(abst.inputs.hi, hi)
    U = [[-1.0], [-0.75], [-0.5], [np.nextafter(-0.5, -1)], [0.0], [0.99], [1.0]]
    np.testing.assert_array_equal(abst.input_of(U), [0, 0, 1, 0, 2, 3, 3])
    np.testing.assert_array_equal(abst.input_of([[np.nextafter(1.0, 2)], [-1.5], [np.nan]]),
                                  OUTSIDE)


# -------------------------------------------------------------------------- arguments
def test_widths_and_input_widths_give_the_documented_counts() -> None:
    """The widest cells that fit a whole number of times and are no wider than asked."""
    model = mountain_car()
    abst = certq.abstract(model, widths=(1.8 / 40, 0.14 / 40), input_widths=0.5)
    assert (abst.n_cells, abst.n_inputs) == (1600, 4)
    ex, ev = edges(abst)
    assert (ex.size, ev.size) == (41, 41)
    abst = certq.abstract(model, widths=0.05, input_widths=0.3)
    ex, ev = edges(abst)
    assert (ex.size - 1, ev.size - 1, abst.n_inputs) == (36, 3, 7)  # ceil(1.8/.05), ceil(.14/.05)
    assert np.all(np.diff(ex) <= 0.05 * (1 + 1e-12)) and np.all(np.diff(ev) <= 0.05)
    lo, hi = abst.input_bounds(np.arange(7))
    assert np.all(hi - lo <= 0.3) and lo[0, 0] == -1.0 and hi[-1, 0] == 1.0


RENAMED = [
    ({"widths": (1.8 / 40, 0.14 / 40), "input_widths": 0.5},
     {"eta": (1.8 / 40, 0.14 / 40), "mu": 0.5}),
    ({"cells": (20, 16), "input_values": VALUES, "enclosure": "interval"},
     {"cells": (20, 16), "input_values": VALUES, "method": "interval"}),
    ({"widths": 0.1, "inputs": (3,), "enclosure": "lipschitz"},
     {"eta": 0.1, "inputs": (3,), "method": "lipschitz"}),
]


@pytest.mark.parametrize("new, old", RENAMED, ids=["widths", "enclosure", "all-three"])
def test_deprecated_names_warn_and_build_the_same_abstraction(new: dict, old: dict) -> None:
    """eta=, mu= and method= still work for one release: a DeprecationWarning for each, at
    the caller's line, and the abstraction of the new names to the bit."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new names warn of nothing
        current = certq.abstract(mountain_car(), **new)
    with pytest.warns(DeprecationWarning) as caught:
        deprecated = certq.abstract(mountain_car(), **old)
    assert sorted(str(w.message).split("=")[0] for w in caught) == sorted(old.keys() - new.keys())
    assert all(w.filename == __file__ for w in caught)
    for name in ("indptr", "indices", "g_low", "g_high", "goal_inside", "goal_meets",
                 "avoid_inside", "avoid_meets"):
        a, b = getattr(current, name), getattr(deprecated, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert [e.tobytes() for e in current.grid.edges] == \
        [e.tobytes() for e in deprecated.grid.edges]
    assert np.array_equal(current.inputs.lo, deprecated.inputs.lo)
    assert np.array_equal(current.inputs.hi, deprecated.inputs.hi)
    assert (current.digest, current.method, current.lipschitz, current.info) == \
        (deprecated.digest, deprecated.method, deprecated.lipschitz, deprecated.info)
    assert current.enclosure == current.method == new.get("enclosure", "jacobian")


@pytest.mark.parametrize("both", [{"widths": 0.1, "eta": 0.1}, {"input_widths": 0.5, "mu": 0.5},
                                  {"enclosure": "interval", "method": "interval"}])
def test_a_keyword_by_both_names_is_refused(both: dict) -> None:
    new = next(k for k in both if k not in ("eta", "mu", "method"))
    with pytest.raises(TypeError, match=f"give {new}= only"):
        certq.abstract(mountain_car(), **{"cells": (4, 4), "input_values": VALUES, **both})


BAD_ARGUMENTS = [
    ({"enclosure": "ball"}, ValueError, r"enclosure must be one of jacobian, interval"),
    ({"enclosure": 3}, ValueError, r"enclosure must be one of"),
    ({"cells": (4, 4), "widths": 0.1}, ValueError, r"exactly one of cells= and widths="),
    ({"cells": None}, ValueError, r"exactly one of cells= and widths="),
    ({"cells": (4, 4, 4)}, ValueError, r"cells must be 2 positive integers"),
    ({"cells": (4.5, 4)}, ValueError, r"cells must be 2 positive integers"),
    ({"cells": (0, 4)}, ValueError, r"cells must be 2 positive integers"),
    ({"cells": None, "widths": (0.1, -1.0)}, ValueError, r"widths must be 2 positive finite"),
    ({"cells": None, "widths": (0.1, np.inf)}, ValueError, r"widths must be 2 positive finite"),
    ({"inputs": (3,)}, ValueError, r"exactly one of inputs=, input_widths= and input_values="),
    ({"input_values": None}, ValueError,
     r"exactly one of inputs=, input_widths= and input_values="),
    ({"input_values": [[2.0]]}, ValueError, r"outside the input box"),
    ({"input_values": [[1.0], [1.0]]}, ValueError, r"must be distinct"),
    ({"input_values": [[1.0, 0.0]]}, ValueError, r"shape \(k, 1\)"),
    ({"input_values": [[np.nan]]}, ValueError, r"must be finite"),
    ({"lipschitz": (1.0, 1.0)}, ValueError, r"only used by enclosure='lipschitz'"),
    ({"enclosure": "local-lipschitz", "lipschitz": (1.0, 1.0)}, ValueError, r"only used by"),
    ({"enclosure": "lipschitz", "lipschitz": (-1.0, 0.1)}, ValueError,
     r"lipschitz's L_fx must be a nonnegative number or inf"),
    ({"enclosure": "lipschitz", "lipschitz": (1.0, np.nan)}, ValueError,
     r"lipschitz's L_fu must be a nonnegative number or inf"),
    ({"enclosure": "lipschitz", "lipschitz": (1.0,)}, ValueError, r"a pair of numbers"),
    ({"enclosure": "lipschitz", "lipschitz": (1.0, 2.0, 3.0)}, ValueError, r"a pair of numbers"),
]


@pytest.mark.parametrize("kwargs, error, message", BAD_ARGUMENTS,
                         ids=[re.sub(r"\W+", "-", str(k)) for k, _, _ in BAD_ARGUMENTS])
def test_bad_arguments_raise(kwargs: dict, error: type, message: str) -> None:
    args = {"cells": (4, 4), "input_values": VALUES, **kwargs}
    with pytest.raises(error, match=message):
        certq.abstract(mountain_car(), **args)


DEPRECATED_BAD_ARGUMENTS = [
    ({"method": "ball"}, r"method must be one of jacobian, interval"),
    ({"cells": (4, 4), "eta": 0.1}, r"exactly one of cells= and eta="),
    ({"cells": None, "eta": (0.1, -1.0)}, r"eta must be 2 positive finite widths"),
    ({"input_values": None, "mu": -1.0}, r"mu must be 1 positive finite widths"),
    ({"mu": 0.5}, r"exactly one of inputs=, mu= and input_values="),
    ({"lipschitz": (1.0, 1.0), "method": "interval"}, r"only used by method='lipschitz'"),
    ({"method": "centre", "backend": "dask"}, r"method='centre' is built in memory only"),
]


@pytest.mark.parametrize("kwargs, message", DEPRECATED_BAD_ARGUMENTS,
                         ids=[re.sub(r"\W+", "-", str(k)) for k, _ in DEPRECATED_BAD_ARGUMENTS])
def test_bad_arguments_by_deprecated_names_raise_naming_them(kwargs: dict, message: str) -> None:
    """The deprecated names are checked as before, and the messages name them."""
    if kwargs.get("backend") == "dask":
        pytest.importorskip("distributed")
    args = {"cells": (4, 4), "input_values": VALUES, **kwargs}
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match=message):
        certq.abstract(mountain_car(), **args)


@pytest.mark.parametrize("kwargs, name", [
    ({"input_widths": -1.0}, "input_widths"),
    ({"mu": -1.0}, "mu"),
    ({"inputs": (0,)}, "inputs"),
    ({"enclosure": "lipschitz", "lipschitz": 5.0}, "lipschitz"),
    ({"enclosure": "lipschitz", "lipschitz": ("a", "b")}, "lipschitz"),
])
def test_bad_input_arguments_name_the_argument(kwargs: dict, name: str) -> None:
    """The message must name the argument the user wrote, not an internal one."""
    args = {"cells": (4, 4), **kwargs}
    if not {"inputs", "input_widths", "mu"} & kwargs.keys():
        args["input_values"] = VALUES
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises((ValueError, TypeError), match=rf"\b{name}\b"):
            certq.abstract(mountain_car(), **args)


def test_infinite_lipschitz_constants_give_the_whole_box() -> None:
    """An infinite constant, like every Lipschitz constant certq takes, is a valid (useless)
    bound: every successor box is the whole space, so every live pair may reach every cell,
    leave, and reach the goal beyond the box."""
    abst = certq.abstract(mountain_car(), cells=(4, 4), input_values=VALUES,
                          enclosure="lipschitz", lipschitz=(np.inf, 0.0))
    live = ~abst.terminal
    assert abst.lipschitz == (np.inf, 0.0) and not abst.enabled[live].any()
    assert np.all(abst.counts[live] == abst.n_cells + 2)


def test_non_model_and_bad_ids_raise(car: Abstraction) -> None:
    with pytest.raises(TypeError, match="certq.Model"):
        certq.abstract("mountain_car", cells=(4, 4), input_values=VALUES)
    with pytest.raises(TypeError, match="integers"):
        car.cell_bounds(1.5)
    with pytest.raises(IndexError, match=r"\[0, 1200\)"):
        car.cell_bounds(1200)
    with pytest.raises(TypeError, match="integers"):
        car.input_bounds(np.array([0.0]))
    with pytest.raises(IndexError, match=r"\[0, 3\)"):
        car.input_bounds(3)
    for s, a in [(-1, 0), (1200, 0), (0, 3), (0, -1)]:
        with pytest.raises(IndexError, match="outside"):
            car.successors(s, a)


def test_memory_limit_refuses_with_the_estimate() -> None:
    model = mountain_car()
    full = certq.abstract(model, cells=(40, 30), input_values=VALUES)
    with pytest.raises(MemoryError) as err:
        certq.abstract(model, cells=(40, 30), input_values=VALUES, memory_limit=full.nbytes - 1)
    assert f"{full.n_transitions:,} transitions" in str(err.value)
    assert "limit" in str(err.value) and "GiB" in str(err.value)
    exact = certq.abstract(model, cells=(40, 30), input_values=VALUES, memory_limit=full.nbytes)
    assert exact.digest == full.digest


# ---------------------------------------------------------------------- goal and terminal
def test_goal_beyond_the_box_gives_goal_successors(car: Abstraction) -> None:
    """Cells at the right end moving right reach x1 > 0.6, which is goal, not outside."""
    s, a = pair_of(car, [0.58, 0.03], 1.0)
    succ = car.successors(s, a)
    assert GOAL in succ and OUTSIDE not in succ
    assert np.all(succ[succ >= 0] < car.n_cells)
    # A goal that ends at 0.61 leaves the rest of the overflow outside.
    narrow = certq.abstract(mountain_car(goal=([0.6, -1.0], [0.61, 1.0])), cells=(40, 30),
                            input_values=VALUES)
    succ = narrow.successors(s, a)
    assert GOAL in succ and OUTSIDE in succ
    # Without a goal there is no GOAL anywhere, and the same pair leaves the box.
    none = certq.abstract(mountain_car(goal=None), cells=(40, 30), input_values=VALUES)
    assert np.all(none.indices <= none.n_cells)
    assert OUTSIDE in none.successors(s, a) and not none.goal_inside.any()
    # Moving left from the same cell stays in the box.
    s, a = pair_of(car, [0.58, -0.03], -1.0)
    assert GOAL not in car.successors(s, a) and OUTSIDE not in car.successors(s, a)


def test_terminal_cells_have_no_successors() -> None:
    model = mountain_car(goal=([0.5, 0.0], [0.6, 0.07]), avoid=[([-1.2, -0.07], [-1.0, -0.05])])
    abst = certq.abstract(model, cells=(36, 28), input_values=VALUES)
    lo, hi = abst.cell_bounds(np.arange(abst.n_cells))
    goal_in = np.all((lo >= [0.5, 0.0]) & (hi <= [0.6, 0.07]), axis=1)
    avoid_in = np.all((lo >= [-1.2, -0.07]) & (hi <= [-1.0, -0.05]), axis=1)
    goal_meet = np.all((lo <= [0.6, 0.07]) & (hi >= [0.5, 0.0]), axis=1)
    np.testing.assert_array_equal(abst.goal_inside, goal_in)
    np.testing.assert_array_equal(abst.avoid_inside, avoid_in)
    np.testing.assert_array_equal(abst.goal_meets, goal_meet)
    assert goal_in.any() and avoid_in.any() and (goal_meet & ~goal_in).any()
    counts = np.diff(abst.indptr).reshape(abst.n_cells, abst.n_inputs)
    np.testing.assert_array_equal(counts[goal_in | avoid_in], 0)
    assert np.all(counts[~(goal_in | avoid_in)] >= 1)
    np.testing.assert_array_equal(abst.terminal, goal_in | avoid_in)


@pytest.mark.parametrize("method", certq.METHODS)
def test_goal_inside_the_box_is_never_a_pseudo_successor(method: str) -> None:
    """GOAL marks successor boxes meeting the goal beyond the state box; the gym goal lies
    inside it, so its cells are successors and GOAL never is (a box touching the face
    x1 = 0.6 from beyond does not reach the goal, which ends at 0.6)."""
    gym = certq.abstract(gym_mountain_car(), cells=(36, 28), input_values=VALUES,
                         enclosure=method)
    assert np.isin(np.flatnonzero(gym.goal_meets), gym.indices).all()
    assert not np.any(gym.indices == gym.n_cells + 1)


def test_enabled_marks_pairs_that_cannot_leave(car: Abstraction) -> None:
    pair = np.repeat(np.arange(car.n_pairs), np.diff(car.indptr))
    leaves = np.zeros(car.n_pairs, bool)
    leaves[pair[car.indices == car.n_cells]] = True
    np.testing.assert_array_equal(car.enabled, ~leaves.reshape(car.n_cells, car.n_inputs))
    assert not car.enabled[pair_of(car, [-1.19, -0.065], -1.0)]  # pushed through the left wall
    assert car.enabled[pair_of(car, [-0.5, 0.0], 0.0)]
    assert car.enabled[pair_of(car, [0.58, 0.03], 1.0)]  # the goal is not outside


def test_successors_read_the_csr_segment(car: Abstraction) -> None:
    for s, a in [pair_of(car, [0.58, 0.03], 1.0), pair_of(car, [-1.19, -0.065], -1.0),
                 pair_of(car, [-0.5, 0.0], 0.0)]:
        p = s * car.n_inputs + a
        raw = car.indices[car.indptr[p]:car.indptr[p + 1]]
        expected = np.where(raw == car.n_cells, OUTSIDE,
                            np.where(raw == car.n_cells + 1, GOAL, raw))
        np.testing.assert_array_equal(np.sort(car.successors(s, a)), np.sort(expected))
        assert len(np.unique(raw)) == raw.size
    np.testing.assert_array_equal(car.counts.ravel(), np.diff(car.indptr))
    assert car.indptr[0] == 0 and car.indptr[-1] == car.n_transitions == car.indices.size


# ---------------------------------------------------------------------- rewards and NaN
def test_reward_bounds_hold_the_reward_and_are_infinite_where_undefined() -> None:
    car_sq = certq.abstract(mountain_car(reward=lambda x: -x[0] ** 2), cells=(6, 2),
                            input_values=VALUES)
    g_lo, g_hi = car_sq.reward_bounds
    lo, hi = car_sq.cell_bounds(np.arange(12))
    truth_lo = -np.maximum(lo[:, 0] ** 2, hi[:, 0] ** 2)
    truth_hi = np.where((lo[:, 0] <= 0) & (hi[:, 0] >= 0), 0.0, -np.minimum(lo[:, 0] ** 2,
                                                                             hi[:, 0] ** 2))
    assert g_lo.shape == g_hi.shape == (12, 3)
    assert np.all(g_lo <= truth_lo[:, None]) and np.all(g_hi >= truth_hi[:, None])
    np.testing.assert_allclose(g_lo, np.repeat(truth_lo[:, None], 3, 1), rtol=1e-12)
    sqrt = certq.abstract(mountain_car(reward=lambda x: ca.sqrt(x[0] + 0.5)), cells=(6, 2),
                          input_values=VALUES)
    g_lo, g_hi = sqrt.reward_bounds
    undefined = lo[:, 0] < -0.5
    assert np.all(g_lo[undefined] == -np.inf) and np.all(g_hi[undefined] == np.inf)
    assert np.all(np.isfinite(g_lo[~undefined])) and np.all(np.isfinite(g_hi[~undefined]))


def test_undefined_dynamics_lead_outside() -> None:
    """Where f is NaN somewhere on a pair (sqrt of a negative), OUTSIDE is a successor."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    model = Model(x, u, dynamics=ca.sqrt(x[0]) + 0 * u[0], state_bounds=([-1.0], [1.0]),
                  input_bounds=([0.0], [0.0]), name="sqrt")
    abst = certq.abstract(model, cells=(8,), input_values=[[0.0]])
    lo, _ = abst.cell_bounds(np.arange(8))
    assert np.all(~abst.enabled[lo[:, 0] < 0, 0]) and abst.enabled[5, 0]
    assert OUTSIDE in abst.successors(0, 0)


# ------------------------------------------------------------------------------ storage
def test_digest_is_stable_and_distinguishes(car: Abstraction) -> None:
    same = certq.abstract(mountain_car(), cells=(40, 30), input_values=VALUES)
    assert same.digest == car.digest and len(car.digest) == 20
    assert certq.abstract(mountain_car(), cells=(40, 31), input_values=VALUES).digest != car.digest
    assert certq.abstract(mountain_car(), cells=(40, 30), input_values=VALUES,
                          enclosure="interval").digest != car.digest


@pytest.mark.parametrize("build", [mountain_car, gym_mountain_car])
def test_storage_is_under_six_bytes_per_transition(build) -> None:
    abst = certq.abstract(build(), cells=(100, 100), input_values=VALUES)
    assert abst.indices.dtype == np.int32 and abst.indptr.dtype == np.int32
    assert abst.nbytes == abst.indptr.nbytes + abst.indices.nbytes
    assert abst.nbytes / abst.n_transitions <= 6.0


def test_lipschitz_constants_are_recorded() -> None:
    given = certq.abstract(mountain_car(), cells=(10, 10), input_values=VALUES,
                           enclosure="lipschitz", lipschitz=(1.0025, 0.001))
    assert given.lipschitz == (1.0025, 0.001)
    computed = certq.abstract(mountain_car(), cells=(10, 10), input_values=VALUES,
                              enclosure="lipschitz")
    assert computed.lipschitz[0] >= 2.0 and computed.lipschitz[1] >= 0.001
    assert np.all(computed.counts >= given.counts)


def test_sound_flag_and_progress() -> None:
    calls: list[tuple[int, int]] = []
    abst = certq.abstract(mountain_car(), cells=(40, 30), input_values=VALUES,
                          progress=lambda done, total: calls.append((done, total)))
    assert abst.sound and calls and calls[-1] == (abst.n_pairs, abst.n_pairs)
    done = [d for d, _ in calls]
    assert done == sorted(done) and all(t == abst.n_pairs for _, t in calls)
    baseline = certq.abstract(mountain_car(), cells=(40, 30), input_values=VALUES,
                              enclosure="centre")
    assert not baseline.sound and np.all(baseline.counts[~baseline.terminal] == 1)


@pytest.mark.parametrize("method", ["jacobian", "interval"])
def test_rows_split_along_axis_1_give_the_same_relation(method: str, monkeypatch) -> None:
    """A row of more than twice _SLAB_PAIRS pairs is built in pieces along axis 1; the
    relation is the one built a whole row at a time."""
    from certq.abstraction import build as abstraction

    model = certq.load_model("unicycle")
    kwargs = dict(cells=(2, 160, 300), input_values=[[0.5, 0.2], [1.0, -0.3], [0.2, 0.0]],
                  enclosure=method)
    pieces = certq.abstract(model, **kwargs)
    grid, inputs = pieces.grid, pieces.inputs
    builder = abstraction.Builder(model, grid, inputs, method, None)
    slabs = list(builder.slabs(0, grid.shape[0]))
    assert len(slabs) > grid.shape[0]  # rows were split
    assert [s.cells.start for s in slabs[1:]] == [s.cells.stop for s in slabs[:-1]]
    monkeypatch.setattr(abstraction, "_SLAB_PAIRS", 1 << 22)
    whole_rows = certq.abstract(model, **kwargs)
    assert pieces.digest == whole_rows.digest


@pytest.mark.slow
def test_a_relation_past_memory_is_refused_with_the_estimate_not_numpys_error() -> None:
    """The global ball on the unicycle: the first slab extrapolates to about 48 GiB of ids.
    The reservation stays within the memory limit, and the build is refused by certq's own
    check once the ids built reach it (numpy used to fail first, allocating the extrapolation)."""
    model = certq.load_model("unicycle")
    with pytest.raises(MemoryError, match="would store at least .* over the limit"):
        certq.abstract(model, cells=(2, 160, 300), enclosure="lipschitz",
                       input_values=[[0.5, 0.2], [1.0, -0.3], [0.2, 0.0]])


@pytest.mark.parametrize("kwargs, name", [
    (dict(widths=1e-300, inputs=3), "widths=1e-300"),
    (dict(cells=10**12, inputs=3), "cells=1000000000000"),
    (dict(cells=10, input_widths=1e-300), "input_widths=1e-300"),
])
def test_a_grid_no_machine_holds_is_refused_by_name(kwargs: dict, name: str) -> None:
    """Before numpy fails with 'Maximum allowed size exceeded' or a 7 TiB allocation."""
    model = certq.load_model("mountain_car")
    with pytest.raises(ValueError, match=f"{name} asks for more than .* cells"):
        certq.abstract(model, **kwargs)

