"""certq.refinement and what a partition brings to the rest of the pipeline: the rule's parts
against brute force, the loop's budget and stops, certify(refine=...) end to end, the figures'
image of unequal leaves, shares by volume, the a-priori spread over leaves, saved split trees
and the exported controller's tree walk."""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest

import certq
from certq.abstraction import Grid, InputSet, Partition, abstract_leaves
from certq.certificate.apriori import successor_spread
from certq.certificate.raster import image_grid, plane, slice_ids
from certq.refinement import rules
from certq.solution.export import controller_function

THREE = [[-1.0], [0.0], [1.0]]
START = ([-0.6, 0.0], [-0.4, 0.0])


def _random_partition(model: certq.Model, seed: int, base=(13, 11), rounds: int = 5):
    rng = np.random.default_rng(seed)
    part = Partition.uniform(Grid(*model.state_bounds, list(base)))
    for _ in range(rounds):
        chosen = rng.choice(part.size, part.size // 3, replace=False)
        part = part.split(chosen, rng.integers(0, model.n, chosen.size))
    return part


@pytest.fixture(scope="module")
def car() -> certq.Model:
    return certq.load_model("mountain_car_gym")


@pytest.fixture(scope="module")
def refined(car):
    abst = abstract_leaves(car, _random_partition(car, 0),
                           InputSet(*car.input_bounds, values=THREE))
    return abst, certq.solve(abst, 0.99)


# ------------------------------------------------------------------------------ the rule
def _successor_sets(abst, pairs):
    return [set(abst.indices[abst.indptr[p]:abst.indptr[p + 1]].tolist()) - {abst.n_cells,
                                                                              abst.n_cells + 1}
            for p in pairs]


def test_tube_is_the_closure_of_the_start_under_the_policy(refined):
    abst, sol = refined
    policy = np.argmax(sol.q_low, axis=1)
    start = np.array([3, 40, 41])
    seen, todo = set(start.tolist()), list(start.tolist())
    while todo:
        s = todo.pop()
        for t in _successor_sets(abst, [s * abst.n_inputs + policy[s]])[0] - seen:
            seen.add(t)
            todo.append(t)
    assert rules.tube(abst, policy, start).tolist() == sorted(seen)


def test_boundary_is_the_losing_leaves_next_to_winning_ones(refined):
    abst, _ = refined
    rng = np.random.default_rng(1)
    winning = rng.random(abst.n_cells) < 0.4
    want = set()
    for s in range(abst.n_cells):
        if winning[s] or abst.terminal[s]:
            continue
        pairs = range(s * abst.n_inputs, (s + 1) * abst.n_inputs)
        full = [set(abst.indices[abst.indptr[p]:abst.indptr[p + 1]].tolist()) for p in pairs]
        if abst.goal_meets[s] or any(abst.n_cells + 1 in f or any(winning[t] for t in f
                                                                 if t < abst.n_cells)
                                     for f in full):
            want.add(s)
    assert rules.boundary(abst, winning).tolist() == sorted(want)


def test_balance_leaves_no_successor_coarser_than_a_split_leaf_after_enough_passes(refined):
    abst, _ = refined
    part = abst.grid
    chosen = np.array([5, 17, 60])
    leaves, axes, origin = rules.balanced(abst, chosen, rules.split_axes(part, chosen),
                                          passes=200)
    assert np.array_equal(origin[:3], [0, 1, 2]) and np.all((origin >= 0) & (origin < 3))
    assert np.unique(leaves).size == leaves.size and set(chosen) <= set(leaves.tolist())
    after = part.levels[part.leaf_nodes].astype(int)
    after[leaves, axes] += 1
    k = abst.n_inputs
    pairs = (leaves[:, None] * k + np.arange(k)).reshape(-1)
    split = set(leaves.tolist())  # a leaf is split once a round, so these may still lag
    for p, succ in zip(pairs, _successor_sets(abst, pairs)):
        for t in succ - split:
            if not abst.terminal[t]:
                assert np.all(after[t] >= after[p // k]), (p // k, t)


def test_pick_keeps_within_the_room_and_prefers_the_largest_gap(refined):
    abst, _ = refined
    candidates = np.arange(abst.n_cells)[~abst.terminal]
    gap = np.zeros(abst.n_cells)
    gap[candidates[-1]] = 5.0
    leaves, axes = rules.pick(abst, candidates, gap, 40)
    assert 0 < leaves.size <= 40 and leaves[0] == candidates[-1]
    assert rules.pick(abst, candidates, gap, 0)[0].size == 0


# ------------------------------------------------------------------------------ the loop
def test_refine_keeps_the_budget_and_improves_the_start(car):
    rounds = []
    out = certq.refine(car, [60, 60], leaves=12_000, start=START, input_values=THREE,
                       progress=lambda done, total, note: rounds.append((done, total, note)))
    assert out.abstraction.n_cells <= 12_000 and len(out.rounds) == len(rounds) >= 2
    assert [r[0] for r in rounds] == [r.leaves for r in out.rounds]
    assert rounds[0][2].startswith("round 1: 3,600 leaves") and "from start" in rounds[0][2]
    assert out.rounds[-1].split == 0 and all(r.split > 0 for r in out.rounds[:-1])
    shares = [r.winning_share for r in out.rounds]
    assert shares[-1] > shares[0]
    fresh = abstract_leaves(car, out.abstraction.grid, out.abstraction.inputs)
    assert np.array_equal(fresh.indices, out.abstraction.indices)


def test_refine_stops_at_the_target_and_the_rounds(car):
    out = certq.refine(car, [60, 60], leaves=10**6, start=START, input_values=THREE,
                       rounds=2)
    assert len(out.rounds) == 2
    out = certq.refine(car, [60, 60], leaves=10**6, start=START, input_values=THREE,
                       target=10**6)  # met as soon as the whole start region is certified
    steps = [r.start_steps for r in out.rounds]
    assert np.isfinite(steps[-1]) and not np.isfinite(steps[:-1]).any()


@pytest.mark.parametrize("kwargs, match", [
    (dict(leaves=100), "fewer than the 3,600 cells"),
    (dict(leaves=0), "leaves must be an integer >= 1"),
    (dict(leaves=10**4, start=([0.0], [1.0])), "a region is a box"),
    (dict(leaves=10**4, start=([2.0, 0.0], [3.0, 0.0])), "does not meet the state box"),
    (dict(leaves=10**4, enclosure="lipschitz"), "bounded per leaf"),
    (dict(leaves=10**4, rounds=0), "rounds must be"),
])
def test_refine_refuses_bad_arguments(car, kwargs, match):
    with pytest.raises(ValueError, match=match):
        certq.refine(car, [60, 60], input_values=THREE, **kwargs)


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(leaves=10), ValueError, "fewer than the 4,000,000 cells"),
    (dict(leaves=10**7, gamma=1.5), ValueError, "gamma"),
    (dict(leaves=10**7, objective="bogus"), ValueError, "objective"),
    (dict(leaves=10**7, solve_options={"bogus": 1}), TypeError, "solve_options takes"),
    (dict(leaves=10**7, enclosure="centre"), ValueError, "sound enclosure"),
    (dict(leaves=10**7, start=5), ValueError, "start must be a box"),
])
def test_refine_refuses_bad_arguments_before_any_work(car, monkeypatch, kwargs, error, match):
    def no_work(*args, **kw):
        raise AssertionError("the abstraction was built before the arguments were checked")

    monkeypatch.setattr(certq.refinement.loop, "abstract", no_work)
    with pytest.raises(error, match=match):
        certq.refine(car, [2000, 2000], input_values=THREE, **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    (dict(refine=10**4, solver="q-learning"), "solver='vi'"),
    (dict(refine=10**4, horizon=3), "no horizon"),
    (dict(refine=10**4, enclosure="lipschitz"), "bounded per leaf"),
    (dict(refine=-1), "refine must be"),
])
def test_certify_refuses_refine_with_what_it_cannot_do(car, kwargs, match):
    with pytest.raises(ValueError, match=match):
        certq.certify(car, cells=[20, 20], **kwargs)


def test_certify_refine_end_to_end(car, tmp_path):
    cert = certq.certify(car, cells=[60, 60], refine=9_000, start=START)
    abst = cert.abstraction
    assert isinstance(abst.grid, Partition) and abst.n_cells <= 9_000
    text = cert.summary()
    assert "leaves over 60 x 60" in text and "refinement:" in text and "round 1:" in text
    assert cert.winning_share == pytest.approx(abst.grid.share(np.isfinite(cert.reach_steps)))
    data = json.loads(json.dumps(cert.to_dict()))
    assert data["abstraction"]["cells"] == {"base": [60, 60], "leaves": abst.n_cells}
    assert len(data["abstraction"]["refinement"]) == len(cert.rounds)
    written = {p.name for p in cert.save(tmp_path)}
    assert {"leaves.png", "reach.png", "gap.png", "trajectories.png"} <= written
    # The certified worst case from start holds for the true map from the start states.
    X = np.stack([np.linspace(-0.6, -0.4, 201), np.zeros(201)], axis=1)
    steps = cert.reach_steps[abst.cell_of(X)]
    runs = certq.simulate(car, cert.solution.controller("low"), X, steps=400)
    finite = np.isfinite(steps)
    assert np.all(runs.steps_to_goal[finite] <= steps[finite])


# --------------------------------------------------------------------- the partition's uses
def test_share_is_by_volume(car):
    part = _random_partition(car, 2)
    lo, hi = part.bounds(np.arange(part.size))
    volume = np.prod(hi - lo, axis=1) / np.prod(car.state_bounds[1] - car.state_bounds[0])
    mask = np.random.default_rng(0).random(part.size) < 0.5
    assert part.share(mask) == pytest.approx(volume[mask].sum(), rel=1e-9)
    assert part.share(np.ones(part.size, bool)) == 1.0


def test_the_image_shows_the_leaf_of_every_pixel_centre(car):
    part = _random_partition(car, 3, rounds=3)
    pixels = image_grid(part)
    ids, others = slice_ids(part)
    assert ids.shape == (pixels.shape[1], pixels.shape[0]) and others.size == 0
    xs, ys = np.meshgrid(pixels.centres[0], pixels.centres[1])
    lo, hi = part.bounds(ids.reshape(-1))
    P = np.stack([xs.reshape(-1), ys.reshape(-1)], axis=1)
    assert np.all((lo <= P) & (P <= hi))
    mask = np.random.default_rng(4).random(part.size) < 0.3
    shown = plane(part, mask)
    assert np.array_equal(shown, mask[ids])  # every leaf is wider than a pixel here


@pytest.fixture(scope="module")
def tiny_bound():
    """An abstraction over leaves whose hulls span a tiny negative bound to numbers near 1,
    so that their widths round."""
    import casadi as ca

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    model = certq.Model(x, u, ca.vertcat(0.93 * x[0] + 0.05 * u, 0.8 * x[1] + 0.1 * x[0]),
                        state_bounds=([-1e-17, -3e-17], [1.0, 2.0]), input_bounds=([0.0], [1.0]),
                        reward=-1.0, name="tiny_bound")
    return abstract_leaves(model, _random_partition(model, 8, base=(9, 7)),
                           InputSet(*model.input_bounds, values=[[0.0], [1.0]]))


@pytest.mark.parametrize("which", ["car", "tiny_bound"])
def test_successor_spread_over_leaves_bounds_the_distances_exactly(refined, tiny_bound, which):
    abst = refined[0] if which == "car" else tiny_bound
    spread = successor_spread(abst)
    part = abst.grid
    for p in range(0, abst.n_pairs, 3):
        succ = sorted(_successor_sets(abst, [p])[0])
        if not succ:
            continue
        lo, hi = part.bounds(np.array(succ))
        for k in range(part.dim):  # the hull's width in real arithmetic
            width = Fraction(float(hi[:, k].max())) - Fraction(float(lo[:, k].min()))
            assert Fraction(float(spread.to_any[p])) >= width
            assert Fraction(float(spread.between[p])) >= width
        assert spread.single[p] == (len(succ) == 1)


def test_split_trees_round_trip_and_damaged_ones_are_refused(car):
    part = _random_partition(car, 5)
    again = Partition.from_arrays(part.base, part.arrays())
    assert all(np.array_equal(a, b) for a, b in zip(part.identity(), again.identity()))
    for key, change in [("levels", lambda a: a + 1), ("index", lambda a: a[::-1]),
                        ("child", lambda a: np.where(a >= 0, a + 2, a)),
                        ("axis", lambda a: a[:-1])]:
        broken = dict(part.arrays())
        broken[key] = change(broken[key].copy())
        with pytest.raises(ValueError, match="not a split tree"):
            Partition.from_arrays(part.base, broken)


def test_exported_function_walks_the_tree_as_cell_of(refined, car):
    abst, sol = refined
    controller = sol.controller("low")
    fn = controller_function(controller)
    lo, hi = abst.grid.bounds(np.arange(abst.n_cells))
    mid = (lo + hi) / 2
    X = np.concatenate([lo, hi, mid, np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf),
                        np.stack([lo[:, 0], mid[:, 1]], 1), np.stack([mid[:, 0], hi[:, 1]], 1)])
    U = np.array(fn(X.T)).T
    want = controller(X)
    assert np.array_equal(np.isnan(U), np.isnan(want))
    assert np.array_equal(U[~np.isnan(U)], want[~np.isnan(want)])
    assert np.isnan(U).any()  # states one ulp outside the box


def test_start_region_over_leaves_is_the_leaves_holding_its_points(car):
    part = _random_partition(car, 6)
    abst = abstract_leaves(car, part, InputSet(*car.input_bounds, values=THREE))
    lo, hi = part.bounds(np.arange(part.size))
    for box in (START, ([-1.2, -0.07], [0.6, 0.07]), ([0.6, 0.0], [0.6, 0.07])):
        b_lo, b_hi = np.array(box[0]), np.array(box[1])
        cells = certq.certificate.reach.region_cells(abst, b_lo, b_hi)
        meets = (lo <= b_hi) & ((b_lo < hi) | (hi == part.hi))  # half-open leaves
        assert cells.tolist() == np.flatnonzero(meets.all(axis=1)).tolist()


def test_beyond_the_kernels_dimensions_the_leaf_search_is_numpy():
    """partition_kernel.c holds 16 dimensions; a 24-dimensional partition must not reach it."""
    d = 24
    part = Partition.uniform(Grid(np.zeros(d), np.ones(d), [2] + [1] * (d - 1)))
    indptr, ids = part.meeting(np.zeros((1, d)), np.ones((1, d)))
    assert indptr.tolist() == [0, 2] and ids.tolist() == [0, 1]


def test_a_split_tree_beyond_max_level_is_refused():
    from certq.abstraction.partition import MAX_LEVEL

    part = Partition.uniform(Grid([0.0], [1.0], [1]))
    while part.levels[part.leaf_nodes].max() < MAX_LEVEL:
        part = part.split([part.size - 1], 0)  # the last leaf, always the upper half
    arrays = dict(part.arrays())
    Partition.from_arrays(part.base, arrays)  # at MAX_LEVEL: accepted
    n = arrays["axis"].size
    arrays["axis"] = np.append(arrays["axis"], [-1, -1]).astype(np.int8)
    arrays["axis"][n - 1] = 0
    arrays["child"] = np.append(arrays["child"], [-1, -1])
    arrays["child"][n - 1] = n
    last_level, last_index = arrays["levels"][n - 1], arrays["index"][n - 1]
    arrays["levels"] = np.vstack([arrays["levels"], last_level + 1, last_level + 1])
    arrays["index"] = np.vstack([arrays["index"], 2 * last_index, 2 * last_index + 1])
    with pytest.raises(ValueError, match="not a split tree"):
        Partition.from_arrays(part.base, arrays)


def test_local_lipschitz_boxes_of_a_leaf_do_not_depend_on_its_neighbours():
    import casadi as ca

    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, 0.5 * x + 2 + 0 * u, ([0.0], [4.0]), ([0.0], [0.0]),
                        name="affine")
    inputs = InputSet([0.0], [0.0], values=[[0.0]])
    abst = abstract_leaves(model, Partition.uniform(Grid([0.0], [4.0], [2])), inputs,
                           "local-lipschitz")
    for _ in range(4):
        abst = certq.split_abstraction(abst, [int(abst.grid.cell_of([[0.0]])[0])], [0])
    fresh = abstract_leaves(model, abst.grid, inputs, "local-lipschitz")
    assert np.array_equal(abst.indptr, fresh.indptr)
    assert np.array_equal(abst.indices, fresh.indices)


def test_a_single_cell_exports():
    model = certq.load_model("van_der_pol")
    part = Partition.uniform(Grid(*model.state_bounds, [1, 1]))
    abst = abstract_leaves(model, part, InputSet(*model.input_bounds, values=[[0.5]]))
    controller = certq.solve(abst, 0.9).controller("low")
    fn = controller_function(controller)
    X = np.array([[0.0, 0.0], [2.0, 3.0], [-2.0, -3.0], [2.5, 0.0]])
    U = np.array(fn(X.T)).T
    assert np.array_equal(np.isnan(U), np.isnan(controller(X)))
    assert np.array_equal(U[:3], controller(X)[:3])
