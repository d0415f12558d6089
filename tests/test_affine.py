"""The affine path of the ``jacobian`` build (certq.abstraction.affine, native/affine.c) and the
compiled index ranges (``ranges`` in native/successors.c): when the path applies, that its
boxes hold the true map (float and exact) at corners, edges and one ulp off them, that the
compiled kernels agree with their numpy twins bit for bit, and that on SCOTS's DC-DC converter
its boxes are the general jacobian boxes to within a few ulps, with the same successors."""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

import certq
from certq import native
from certq.abstraction.affine import affine_boxes, affine_form
from certq.abstraction.enclosures import successor_boxes
from certq.abstraction.grid import Grid, InputSet
from certq.abstraction.slab import Slab
from certq.abstraction.successors import index_ranges
from certq.models import dcdc

TWO = [[1.0], [2.0]]


def _linear(disturbance: float = 0.0, dim: int = 2, bilinear: bool = False,
            multiplicative: bool = False, jump: bool = False) -> certq.Model:
    """x+ = A x + b u (+ w): affine; ``bilinear`` makes the gain u x_0 (affine for each input
    value, not for input cells), ``multiplicative`` a disturbance w x_0 (never affine in
    (x, w)), ``jump`` an if_else between two affine maps."""
    x, u, w = ca.SX.sym("x", dim), ca.SX.sym("u", 1), ca.SX.sym("w", dim)
    A = 0.9 * np.eye(dim) + 0.13 * np.eye(dim, k=1) - 0.07 * np.eye(dim, k=-1)
    f = ca.mtimes(ca.DM(A), x) + 0.2 * u
    if bilinear:
        f[0] = f[0] + 0.1 * u * x[0]
    if multiplicative:
        f[0] = f[0] + w[0] * x[0]
    if jump:
        f[0] = ca.if_else(x[0] > 0, f[0], 0.5 * x[0])
    extra = {}
    if disturbance or multiplicative:
        f = f + w
        extra = dict(w=w, disturbance_bounds=([-disturbance] * dim, [disturbance] * dim))
    return certq.Model(x, u, f, ([-1.0] * dim, [1.0] * dim), ([-1.0], [1.0]), reward=0.0,
                       name="linear", **extra)


def _inputs(model, values=None, cells=None) -> InputSet:
    return InputSet(*model.input_bounds, counts=cells, values=values)


# ------------------------------------------------------------------ detection
@pytest.mark.parametrize("model, inputs, affine", [
    (dcdc.build(), dict(values=TWO), True),
    (_linear(), dict(values=[[-1.0], [0.5]]), True),
    (_linear(), dict(cells=[4]), True),
    (_linear(0.05), dict(values=[[0.0]]), True),
    (_linear(0.05), dict(cells=[3]), True),
    (_linear(bilinear=True), dict(values=[[-1.0], [1.0]]), True),
    (_linear(bilinear=True), dict(cells=[4]), False),
    (_linear(0.05, multiplicative=True), dict(values=[[0.0]]), False),
    (_linear(jump=True), dict(values=[[0.0]]), False),
    (certq.load_model("van_der_pol"), dict(values=[[0.0]]), False),
    (dcdc.build(), dict(cells=[2]), False),  # the modes interpolated over an input cell
])
def test_detection(model, inputs, affine):
    assert (affine_form(model, _inputs(model, **inputs)) is not None) == affine
    abst = certq.abstract(model, cells=[6] * model.n, **(
        {"input_values": inputs["values"]} if "values" in inputs else
        {"inputs": inputs["cells"]}))
    assert abst.info["affine"] == affine


def test_other_methods_do_not_take_the_affine_path():
    abst = certq.abstract(_linear(), cells=[5, 5], input_values=[[0.0]], enclosure="hybrid")
    assert "affine" not in abst.info


# ------------------------------------------------------------------ soundness
def _samples(lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per box row, a corner, a point on an edge, one ulp either side of an edge, or uniform."""
    n, d = lo.shape
    kind = rng.integers(4, size=(n, 1))
    bound = np.where(rng.random((n, d)) < 0.5, hi, lo)
    near = np.nextafter(bound, np.where(rng.random((n, d)) < 0.5, np.inf, -np.inf))
    uniform = lo + rng.random((n, d)) * (hi - lo)
    some = rng.random((n, d)) < 0.5
    return np.select([kind == 0, (kind == 1) & some, (kind == 2) & some],
                     [bound, bound, near], uniform)


def _boxes_of_pairs(model, grid, inputs, cells, ins):
    """The affine boxes (lo, hi), (N, n), of the pairs (cells[i], ins[i])."""
    form = affine_form(model, inputs)
    lo, hi, undefined = affine_boxes(form, Slab.of(grid, 0, grid.shape[0]))
    assert not undefined.any()
    flat = cells * inputs.size + ins
    return (np.stack([a.reshape(-1)[flat] for a in lo], 1),
            np.stack([a.reshape(-1)[flat] for a in hi], 1))


@pytest.mark.parametrize("name", ["dcdc", "disturbed", "cells", "3-d"])
def test_boxes_hold_the_float_map(name):
    """Model.step at sampled points of each pair (cell, input, disturbance) lies in its box;
    points one ulp outside a cell belong to the neighbour and are checked there."""
    model, inputs = {
        "dcdc": (dcdc.build(), dict(values=TWO)),
        "disturbed": (_linear(0.05), dict(values=[[-0.5], [1.0]])),
        "cells": (_linear(0.02), dict(cells=[5])),
        "3-d": (_linear(0.01, dim=3), dict(values=[[0.3]])),
    }[name]
    inp = _inputs(model, **inputs)
    grid = Grid(*model.state_bounds, [40] * model.n if model.n == 2 else [12] * 3)
    rng = np.random.default_rng(7)
    N = 60_000
    X = _samples(*grid.cell_bounds(rng.integers(grid.size, size=N)), rng)
    cells = grid.cell_of(X)
    ins = rng.integers(inp.size, size=N)
    U = _samples(inp.lo[ins], inp.hi[ins], rng)
    W = None
    if model.p:
        W = _samples(*(np.broadcast_to(b, (N, model.p)) for b in model.disturbance_bounds),
                     rng)
    inside = cells >= 0  # one ulp beyond the state box: no pair holds the point
    lo, hi = _boxes_of_pairs(model, grid, inp, cells[inside], ins[inside])
    Y = model.step(X[inside], U[inside], None if W is None else W[inside])
    assert inside.mean() > 0.95 and np.all((lo <= Y) & (Y <= hi))


def _exact_dcdc(x: tuple[Fraction, Fraction], mode: int) -> tuple[Fraction, Fraction]:
    """The real map of the model's tape: its float constants as exact rationals, the RK4 of
    :mod:`certq.models.dcdc` in exact arithmetic."""
    xc, xl, rc, rl, ro, vs = dcdc.XC, dcdc.XL, dcdc.RC, dcdc.RL, dcdc.RO, dcdc.VS
    F = Fraction
    if mode == 1:
        a = [[F(-rl / xl), F(0)], [F(0), F(-1 / (xc * (ro + rc)))]]
    else:
        a = [[F(-(1 / xl) * (rl + ro * rc / (ro + rc))), -F((1 / xl) * ro / (5 * (ro + rc)))],
             [F((1 / xc) * 5 * ro / (ro + rc)), -F((1 / xc) * (1 / (ro + rc)))]]
    b = [F(vs / xl), F(0)]

    def rhs(z):
        return [a[i][0] * z[0] + a[i][1] * z[1] + b[i] for i in range(2)]

    h = F(0.5) / 5
    z = list(x)
    for _ in range(5):
        k0 = rhs(z)
        k1 = rhs([z[i] + h / 2 * k0[i] for i in range(2)])
        k2 = rhs([z[i] + h / 2 * k1[i] for i in range(2)])
        k3 = rhs([z[i] + h * k2[i] for i in range(2)])
        z = [z[i] + h / 6 * (k0[i] + 2 * k1[i] + 2 * k2[i] + k3[i]) for i in range(2)]
    return z[0], z[1]


def test_dcdc_boxes_hold_the_exact_map_at_cell_corners():
    """At 300 corners of SCOTS's cells (both modes), the exact value of the real map lies in
    the box (Fractions compare with floats exactly)."""
    model = dcdc.build()
    grid = Grid(*model.state_bounds, dcdc.CELLS)
    inp = _inputs(model, values=TWO)
    rng = np.random.default_rng(3)
    cells = rng.integers(grid.size, size=300)
    lo_c, hi_c = grid.cell_bounds(cells)
    corner = np.where(rng.random(lo_c.shape) < 0.5, lo_c, hi_c)
    ins = rng.integers(2, size=300)
    lo, hi = _boxes_of_pairs(model, grid, inp, cells, ins)
    for x, a, l, h in zip(corner, ins, lo, hi):
        exact = _exact_dcdc((Fraction(x[0]), Fraction(x[1])), int(a) + 1)
        assert all(Fraction(l[i]) <= exact[i] <= Fraction(h[i]) for i in range(2))


@pytest.mark.parametrize("compiled", [True, False])
def test_boxes_without_the_float_margin_hold_the_exact_real_image(compiled, monkeypatch):
    """With the float-evaluation margin set to 0 (a map whose float evaluation were exact),
    each box must still hold the exact real image of its cell, input cell and disturbance box,
    computed term by term in Fractions: the margin covers Model.step's rounding, not the
    box's own, so every rounding of the path must be outward on its own (decimal
    coefficients, cells and disturbances, whose products round)."""
    import certq.abstraction.affine as affine

    model = _linear(0.05)
    monkeypatch.setattr(affine, "_domain_margins",
                        lambda m, lo, hi: [np.zeros(len(np.frombuffer(lo)) // (m.m + m.p))]
                        * m.n)
    affine._form.cache_clear()
    grid = Grid(*model.state_bounds, [21, 19])
    inp = _inputs(model, cells=[3])
    with native.disabled(not compiled):
        lo, hi, _ = affine_boxes(affine_form(model, inp), Slab.of(grid, 0, grid.shape[0]))
    affine._form.cache_clear()
    A = 0.9 * np.eye(2) + 0.13 * np.eye(2, k=1) - 0.07 * np.eye(2, k=-1)
    edges = [[Fraction(e) for e in axis] for axis in grid.edges]
    u_edges = [(Fraction(a), Fraction(b)) for a, b in zip(inp.lo[:, 0], inp.hi[:, 0])]
    for i in range(2):
        for c0, c1, k in np.ndindex(21, 19, 3):
            terms = [sorted((Fraction(A[i, j]) * edges[j][c], Fraction(A[i, j]) * edges[j][c + 1]))
                     for j, c in enumerate((c0, c1))]
            terms.append(sorted(Fraction(0.2) * v for v in u_edges[k]))
            least = sum(t[0] for t in terms) - Fraction(0.05)
            most = sum(t[1] for t in terms) + Fraction(0.05)
            assert Fraction(lo[i][c0, c1, k]) <= least and most <= Fraction(hi[i][c0, c1, k])


def test_each_axis_share_is_rounded_outward_on_its_own():
    """axis_terms' bounds of A_ij x_j over a cell, [min(a_lo c, a_hi c) - |A| r, max + |A| r],
    against Fractions, on the inputs where its roundings matter: products that cancel the
    radius (a c close to |A| r) and decimal coefficients, centres and half-widths."""
    from certq.abstraction.affine import AffineForm, axis_terms

    rng = np.random.default_rng(11)
    k, n, cells = 4, 3, 500
    a = rng.integers(-999, 1000, (k, n, n)) / 10.0 ** rng.integers(1, 4, (k, n, n))
    a_lo, a_hi = a, a + rng.integers(0, 3, a.shape) * np.spacing(np.abs(a) + 1.0)
    mag = np.maximum(np.abs(a_lo), np.abs(a_hi))
    form = AffineForm(a_lo, a_hi, mag, np.zeros((k, n)), np.zeros((k, n)))
    halves = rng.integers(1, 999, cells) / 10.0 ** rng.integers(1, 5, cells)
    centres = np.where(rng.random(cells) < 0.5, halves, -halves)  # |c| = r: a c = +-|A| r
    centres = np.where(rng.random(cells) < 0.3, rng.integers(-99, 99, cells) / 7.0, centres)
    for j in range(n):
        t_lo, t_hi = axis_terms(form, centres, halves, j)
        for kk, i, c in np.ndindex(k, n, cells):
            lo_a, hi_a = Fraction(a_lo[kk, i, j]), Fraction(a_hi[kk, i, j])
            x, r = Fraction(centres[c]), Fraction(halves[c])
            m = Fraction(mag[kk, i, j]) * r
            assert Fraction(t_lo[kk, i, c]) <= min(lo_a * x, hi_a * x) - m
            assert Fraction(t_hi[kk, i, c]) >= max(lo_a * x, hi_a * x) + m


@pytest.mark.parametrize("compiled", [True, False])
def test_each_box_sums_its_base_and_the_axes_shares_outward(compiled):
    """affine_boxes' box is base + share of axis 0 + ... + share of axis n - 1, each sum
    rounded outward: against the exact sum of those floats (Fractions), on decimal bases and
    coefficients of both signs and several scales, whose sums cancel and round, so that to
    nearest a sum falls inside the exact one on a share of the pairs; both twins, each on its
    own (the comparison of the twins would not see the same slip made in both)."""
    from certq.abstraction.affine import AffineForm, axis_terms

    if compiled and not native.enabled():
        pytest.skip("no C compiler")
    rng = np.random.default_rng(12)
    k, n = 3, 3
    a = rng.integers(-999, 1000, (k, n, n)) / 10.0 ** rng.integers(0, 4, (k, n, n))
    base = rng.integers(-9999, 9999, (k, n)) / 10.0 ** rng.integers(0, 5, (k, n))
    form = AffineForm(a, a, np.abs(a), base, base + rng.integers(0, 9, (k, n)) / 7.0)
    grid = Grid([-1.3, -0.7, -2.1], [0.9, 1.1, 0.3], [4, 5, 6])
    rows = Slab.of(grid, 0, grid.shape[0])
    with native.disabled(not compiled):
        lo, hi, _ = affine_boxes(form, rows)
    terms = [axis_terms(form, c, h, j)
             for j, (c, h) in enumerate(zip(rows.centres, rows.half_widths))]
    for *cell, kk in np.ndindex(*grid.shape, k):
        for i in range(n):
            least = Fraction(form.base_lo[kk, i]) + sum(Fraction(t[0][kk, i, c])
                                                        for t, c in zip(terms, cell))
            most = Fraction(form.base_hi[kk, i]) + sum(Fraction(t[1][kk, i, c])
                                                       for t, c in zip(terms, cell))
            assert Fraction(lo[i][(*cell, kk)]) <= least and most <= Fraction(hi[i][(*cell, kk)])


# ------------------------------------------------------------------ twins
@pytest.mark.parametrize("name", ["dcdc", "3-d, 70 inputs", "1-d"])
def test_compiled_boxes_equal_numpy_bit_for_bit(name):
    if not native.enabled():
        pytest.skip("no C compiler")
    model, values, cells = {
        "dcdc": (dcdc.build(), TWO, [90, 70]),
        "3-d, 70 inputs": (_linear(0.01, dim=3), np.linspace(-1, 1, 70)[:, None], [7, 5, 6]),
        "1-d": (_linear(0.0, dim=1), [[0.5], [-0.25]], [33]),
    }[name]
    grid = Grid(*model.state_bounds, cells)
    form = affine_form(model, _inputs(model, values=values))
    for rows in (Slab.of(grid, 0, grid.shape[0]), Slab.of(grid, 3, 4, slice(1, 4))
                 if grid.dim > 1 else Slab.of(grid, 5, 9)):
        c_lo, c_hi, _ = affine_boxes(form, rows)
        with native.disabled():
            n_lo, n_hi, _ = affine_boxes(form, rows)
        for a, b in zip(c_lo + c_hi, n_lo + n_hi):
            assert a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


@pytest.mark.parametrize("name", ["dcdc", "mountain_car", "pendulum"])
def test_compiled_ranges_equal_numpy(name):
    """Random boxes, some beyond the state box, some infinite, some undefined: the same
    ranges and markers (goals beyond the state box: the mountain car's)."""
    if not native.enabled():
        pytest.skip("no C compiler")
    model = certq.load_model(name)
    grid = Grid(*model.state_bounds, [37] * model.n)
    rng = np.random.default_rng(11)
    m = 20_000
    s_lo, s_hi = model.state_bounds
    span = s_hi - s_lo
    a = s_lo - 0.3 * span + rng.random((m, model.n)) * 1.6 * span
    b = a + rng.random((m, model.n)) * 0.4 * span
    a[rng.random((m, model.n)) < 0.01] = -np.inf
    b[rng.random((m, model.n)) < 0.01] = np.inf
    edge = rng.random((m, model.n)) < 0.1  # exactly on grid edges
    a = np.where(edge, grid.edges[0][rng.integers(grid.shape[0] + 1, size=(m, 1))], a)
    args = (grid, model.state_bounds, model.goal, list(a.T), list(b.T), rng.random(m) < 0.02,
            rng.random(m) < 0.95)
    got = index_ranges(*args)
    with native.disabled():
        want = index_ranges(*args)
    for x, y in zip(got.first + got.span + [got.n_in, got.outside, got.goal],
                    want.first + want.span + [want.n_in, want.outside, want.goal]):
        assert np.array_equal(x, y)


# ------------------------------------------------------------------ tightness
def test_as_tight_as_the_general_jacobian_on_dcdc():
    """On SCOTS's DC-DC box at 200 x 200 cells: the affine boxes are the general jacobian
    boxes to within a few ulps (the same exact radii |A| r; the centre enclosed as f(0) + A c
    instead of by the tape at c), and every pair's successor cells are the same."""
    model = dcdc.build()
    grid = Grid(*model.state_bounds, [200, 200])
    inp = _inputs(model, values=TWO)
    rows = Slab.of(grid, 0, grid.shape[0])
    a_lo, a_hi, _ = affine_boxes(affine_form(model, inp), rows)
    j_lo, j_hi, _ = successor_boxes(model, rows, inp, "jacobian", None)
    for al, ah, jl, jh in zip(a_lo, a_hi, j_lo, j_hi):
        scale = np.maximum(np.abs(jl), np.abs(jh))
        assert np.all(np.abs(al - jl) <= 16 * np.spacing(scale))
        assert np.all(np.abs(ah - jh) <= 16 * np.spacing(scale))
    m = a_lo[0].size
    live = np.ones(m, bool)
    no = np.zeros(m, bool)

    def ranges(lo, hi):
        return index_ranges(grid, model.state_bounds, None, [v.reshape(m) for v in lo],
                            [v.reshape(m) for v in hi], no, live)

    ra, rj = ranges(a_lo, a_hi), ranges(j_lo, j_hi)
    for x, y in zip(ra.first + ra.span + [ra.outside], rj.first + rj.span + [rj.outside]):
        assert np.array_equal(x, y)
