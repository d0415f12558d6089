"""certq.abstraction.leaves: Sigma_D over a partition's leaves. On the base grid it is the grid's
abstraction entry for entry; on refined partitions every successor of the float map, from
points at leaf corners, edges, one ulp inside and inside, lies in its pair's successor set."""

from __future__ import annotations

import numpy as np
import pytest

import certq
from certq.abstraction.grid import GOAL, OUTSIDE, Grid, InputSet
from certq.abstraction import leaves as leaves_module
from certq.abstraction.leaves import abstract_leaves, split_abstraction
from certq.abstraction.partition import Partition

THREE = [[-1.0], [0.0], [1.0]]


def _car_with_avoid() -> certq.Model:
    base = certq.load_model("mountain_car")
    return certq.Model(base.x, base.u, base.next_state, base.state_bounds, base.input_bounds,
                       reward=-1.0, goal=base.goal,
                       avoid=[([-0.93, -0.011], [-0.71, 0.023])], name="car_avoid")


MODELS = {"mountain_car_gym": lambda: certq.load_model("mountain_car_gym"),
          "car_avoid": _car_with_avoid,
          "van_der_pol": lambda: certq.load_model("van_der_pol")}


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("enclosure", ["jacobian", "interval"])
def test_on_the_base_grid_it_is_the_grids_abstraction(name, enclosure):
    model = MODELS[name]()
    grid = certq.abstract(model, cells=[23, 17], input_values=THREE, enclosure=enclosure)
    leaves = abstract_leaves(model, Partition.uniform(Grid(*model.state_bounds, [23, 17])),
                             InputSet(*model.input_bounds, values=THREE), enclosure)
    for field in ("indptr", "indices", "g_low", "g_high", "goal_inside", "goal_meets",
                  "avoid_inside", "avoid_meets"):
        assert np.array_equal(getattr(leaves, field), getattr(grid, field)), field


def _refined(model: certq.Model, seed: int) -> Partition:
    rng = np.random.default_rng(seed)
    part = Partition.uniform(Grid(*model.state_bounds, [13, 11]))
    for _ in range(5):
        chosen = rng.choice(part.size, part.size // 3, replace=False)
        part = part.split(chosen, rng.integers(0, 2, chosen.size))
    return part


def _points(part: Partition, rng: np.random.Generator, per_leaf: int) -> tuple[np.ndarray, ...]:
    """(leaf, point) samples: each leaf's corners, edge midpoints, one ulp inside its corners
    and random interior points."""
    lo, hi = part.bounds(np.arange(part.size))
    mid = (lo + hi) / 2
    inside_lo, inside_hi = np.nextafter(lo, hi), np.nextafter(hi, lo)
    picks = [np.stack([a[:, 0], b[:, 1]], axis=1) for a in (lo, hi, mid, inside_lo, inside_hi)
             for b in (lo, hi, mid, inside_lo, inside_hi)]
    picks += [rng.uniform(lo, hi) for _ in range(per_leaf)]
    X = np.concatenate(picks)
    return part.cell_of(X), X  # a point on an upper edge is the neighbour's


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("seed", range(2))
def test_every_sampled_successor_is_in_its_pairs_successor_set(name, seed):
    model = MODELS[name]()
    part = _refined(model, seed)
    inputs = InputSet(*model.input_bounds, values=THREE)
    abst = abstract_leaves(model, part, inputs)
    rng = np.random.default_rng(seed)
    leaf, X = _points(part, rng, 4)
    misses = 0
    for a, u in enumerate(THREE):
        U = np.broadcast_to(np.asarray(u, float), (len(X), 1))
        nxt = model.step(X, U)
        to = part.cell_of(nxt)
        live = ~abst.terminal[leaf]
        for s, t, x in zip(leaf[live], to[live], nxt[live]):
            succ = abst.successors(s, a)
            if t == OUTSIDE:
                in_goal = model.goal is not None and np.all(
                    (x >= model.goal[0]) & (x <= model.goal[1]))
                ok = (GOAL in succ) if in_goal else (OUTSIDE in succ)
            else:
                ok = t in succ
            misses += not ok
    assert misses == 0
    assert abst.n_cells == part.size and abst.n_transitions > part.size


FIELDS = ("indptr", "indices", "g_low", "g_high", "goal_inside", "goal_meets", "avoid_inside",
          "avoid_meets")


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("enclosure", ["jacobian", "interval"])
def test_a_split_rebuilds_what_it_changes_and_equals_a_build_from_scratch(name, enclosure):
    model = MODELS[name]()
    inputs = InputSet(*model.input_bounds, values=THREE)
    rng = np.random.default_rng(7)
    abst = abstract_leaves(model, Partition.uniform(Grid(*model.state_bounds, [9, 7])), inputs,
                           enclosure)
    for chosen in (rng.choice(abst.n_cells, 20, replace=False), np.arange(abst.n_cells),
                   np.array([0, abst.n_cells - 1]), np.zeros(0, np.int64)):
        abst = split_abstraction(abst, chosen, rng.integers(0, 2, chosen.size))
        fresh = abstract_leaves(model, abst.grid, inputs, enclosure)
        for field in FIELDS:
            mine, theirs = getattr(abst, field), getattr(fresh, field)
            assert mine.dtype == theirs.dtype and np.array_equal(mine, theirs), field


def test_split_abstraction_refuses_a_grids_abstraction():
    model = certq.load_model("van_der_pol")
    with pytest.raises(ValueError, match="over a Partition"):
        split_abstraction(certq.abstract(model, cells=[5, 5], input_values=THREE), [0], 0)


@pytest.mark.parametrize("enclosure", ["jacobian", "interval", "hybrid"])
@pytest.mark.parametrize("name", ["car_avoid", "van_der_pol"])
def test_grid_rows_and_leaf_slabs_give_the_same_boxes(monkeypatch, name, enclosure):
    """Leaves enclosed on the rows of their refined grid, or in slabs of leaves: the same
    floats, box for box (every leaf is enclosed both ways)."""
    model = MODELS[name]()
    part = _refined(model, 5)
    inputs = InputSet(*model.input_bounds, values=THREE)
    ids = np.arange(part.size)
    monkeypatch.setattr(leaves_module, "dense", lambda *args: 0.0)  # never a grid row
    by_leaves = leaves_module._boxes(model, part, inputs, enclosure, ids)
    monkeypatch.setattr(leaves_module, "dense", lambda *args: 1e9)  # each row with a leaf
    assert sum(w.size for _, w, _ in leaves_module._grid_rows(part, ids, 3, 1e9)) == part.size
    by_rows = leaves_module._boxes(model, part, inputs, enclosure, ids)
    for field in ("lo", "hi", "undefined", "g_lo", "g_hi"):
        mine, theirs = getattr(by_rows, field), getattr(by_leaves, field)
        assert np.array_equal(mine, theirs, equal_nan=True), field


def test_the_rate_of_grid_rows_is_measured_once_per_model_and_enclosure():
    model = certq.load_model("van_der_pol")
    base = Grid(*model.state_bounds, [20, 20])
    inputs = InputSet(*model.input_bounds, values=THREE)
    rate = leaves_module.dense(model, base, inputs, "jacobian")
    assert np.isfinite(rate) and rate > 0
    assert leaves_module.dense(model, base, inputs, "jacobian") == rate  # kept, not re-timed
    assert ("jacobian", 3) in leaves_module._DENSE[model]


def test_leaves_finer_than_any_grid_certq_builds_are_enclosed_alone(monkeypatch):
    """A leaf split 24 times along each axis of a 100 x 100 base is a cell of a grid of 2.8e17
    cells, beyond MAX_CELLS: it is enclosed in a slab of leaves, as sound as the others."""
    model = MODELS["van_der_pol"]()
    part = Partition.uniform(Grid(*model.state_bounds, [100, 100]))
    for step in range(48):
        part = part.split([part.size - 1], step % 2)  # the last leaf, ever smaller
    inputs = InputSet(*model.input_bounds, values=THREE)
    monkeypatch.setattr(leaves_module, "dense", lambda *args: 1e9)  # rows wherever they may
    by_rows = abstract_leaves(model, part, inputs)
    monkeypatch.setattr(leaves_module, "dense", lambda *args: 0.0)
    alone = abstract_leaves(model, part, inputs)
    assert np.array_equal(by_rows.indices, alone.indices)
    assert np.array_equal(by_rows.g_low, alone.g_low)
