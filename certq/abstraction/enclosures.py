"""The enclosures: boxes that hold f over every (cell, input cell) pair of a slab, and the reward
bounds.

Each method is sound (they differ in tightness); its rule is one function:

* ``"jacobian"`` (default, :func:`_jacobian_radii`): per-dimension radii r_i = sum_j
  sup|df_i/dx_j| h_j + sum_k sup|df_i/du_k| w_k + sum_l sup|df_i/dw_l| d_l around an enclosure
  of f(centre, input centre, disturbance centre);
* ``"interval"``: the natural interval image of the pair's box (in :func:`successor_boxes`);
* ``"hybrid"``: the intersection of the two boxes above ("jacobian" takes this intersection
  too wherever the interval image is computed anyway, i.e. for tapes that may jump or be
  undefined: :func:`_within_image`);
* ``"lipschitz"`` (:func:`_lipschitz_radii`): the paper's ball f(s_c, a_c) + (L_fx eta + L_fu
  mu + L_fw omega) B in the infinity norm, with global constants bounded over the whole domain
  (:func:`ball_constants`) or given;
* ``"local-lipschitz"`` (:func:`_local_lipschitz_radii`): the same ball with the constants
  bounded cell by cell.

Where a component of f may jump on a pair (an undecided comparison, if_else, floor, ...) the
mean-value bounds do not hold, and that component falls back to its interval image.

The radius rules bound the real map f. ``Model.step`` evaluates the tape in floating point, and
may differ from f by its accumulated rounding: every radius is widened by a rigorous bound on
that difference (:func:`_float_margins`, from :class:`certq.inclusion.FloatErrorBound`), so
that every method encloses the float map as well as the real one. The interval image holds
both by construction.

A disturbed model's disturbances ride on the input axis (:attr:`Model.input_axis`, u then w):
every input cell is paired with the whole disturbance box, so every box and reward bound holds
for every w of it, and the mean-value methods bound the derivative in w as they do in u.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable, Iterable

import casadi as ca
import numpy as np

from certq.abstraction.grid import InputSet
from certq.abstraction.slab import Slab, broadcast_shape
from certq.inclusion import (FloatErrorBound, GridBounds, GridTape, bounds_of,
                             differentiable_form, down, grid_inputs, grid_tape, may_be_undefined,
                             may_jump, up)
from certq.model import Model

METHODS = ("jacobian", "interval", "hybrid", "lipschitz", "local-lipschitz")
"""The sound enclosures, ``abstract(enclosure=...)``."""

Ball = tuple[float, float, float, float, float, float]
"""(L_fx, L_fu, L_fw, eta, mu, omega) of the global "lipschitz" ball, eta, mu and omega the
largest half-widths of the cells, the input cells and the disturbance box."""
Boxes = tuple[list[np.ndarray], list[np.ndarray], np.ndarray]


# ------------------------------------------------------------------------------ tapes
def _axes(model: Model, widths: tuple[int, ...]) -> list[ca.SX]:
    """The tape's axes: the state variables in groups of ``widths`` (one a cell axis of a grid
    slab, all n on the one axis of a slab of leaves), then the input axis."""
    ends = np.cumsum(widths)
    return [model.x[int(e - w):int(e)] for e, w in zip(ends, widths)] + [model.input_axis]


def input_boxes(model: Model, inputs: InputSet) -> tuple[np.ndarray, np.ndarray]:
    """The boxes of the last grid axis: each input cell with the whole disturbance box."""
    return model.with_disturbances(inputs.lo, inputs.hi)


def _input_centres(model: Model, inputs: InputSet) -> tuple[np.ndarray, np.ndarray]:
    """The point boxes of the input cells' centres with the disturbance box's centre."""
    c = np.hstack([inputs.centres, np.broadcast_to(model.disturbance_centre,
                                                   (inputs.size, model.p))])
    return c, c


def _varied(model: Model, inputs_too: bool) -> ca.SX:
    """The variables a mean-value radius sums over: x, u unless the input cells are single
    values (zero widths: their columns would only ever be multiplied by 0), then w."""
    return ca.vertcat(model.x, model.u, model.w) if inputs_too else \
        ca.vertcat(model.x, model.w)


def _jacobian(model: Model, inputs_too: bool = True) -> ca.SX:
    """df/d(x, u, w), or df/d(x, w) when the input cells are single values; its tape is made
    once per model by :func:`_tape`."""
    z = model.input_axis_of_all
    return ca.jacobian(differentiable_form(model.next_state, z), _varied(model, inputs_too))


@lru_cache(maxsize=64)
def _tape(model: Model, kind: str, widths: tuple[int, ...]) -> GridTape:
    """The grid tape of the model's ``"dynamics"``, ``"reward"``, ``"jacobian"`` (in x and u)
    or ``"jacobian x"`` over slabs whose axes hold ``widths`` state variables
    (:attr:`Slab.widths`), once per model and layout: making one costs milliseconds, 4 of them
    a slab."""
    axes = _axes(model, widths)
    if kind == "dynamics":
        return grid_tape(model.next_state, axes, "dynamics")
    if kind == "reward":
        return grid_tape(model.reward, axes, "reward")
    return grid_tape(_jacobian(model, kind == "jacobian"), axes, "dynamics Jacobian")


@lru_cache(maxsize=16)
def _may_jump_or_be_undefined(model: Model) -> bool:
    """Whether the dynamics' tape has an operation that may jump or leave its domain; once per
    model (a walk over the tape)."""
    z = model.input_axis_of_all
    return may_jump(model.next_state, z) or may_be_undefined(model.next_state, z)


_SMALL_MARGIN = 2.0 ** -40
"""A rounding-error bound below this share of the state box's scale needs no finer boxes."""


@lru_cache(maxsize=16)
def _float_error_bound(model: Model) -> FloatErrorBound:
    """The rounding-error bound of the tape ``Model.step`` evaluates, once per model."""
    return FloatErrorBound(model.dynamics_function, "dynamics")


@lru_cache(maxsize=16)
def _domain_margins(model: Model, lo: bytes, hi: bytes) -> tuple[np.ndarray, ...]:
    """Per state dimension, a bound of |Model.step - f| over the whole state box with each input
    box (``lo``, ``hi``: the (K, m + p) boxes as bytes, for the cache), shaped (K,)."""
    k = len(np.frombuffer(lo)) // (model.m + model.p)
    in_lo = np.frombuffer(lo).reshape(k, -1)
    in_hi = np.frombuffer(hi).reshape(k, -1)
    boxes = [(np.float64(a), np.float64(b)) for a, b in zip(*model.state_bounds)]
    boxes += [(in_lo[:, j], in_hi[:, j]) for j in range(in_lo.shape[1])]
    return tuple(np.broadcast_to(e, (k,)) for e in _float_error_bound(model)(boxes))


def _float_margins(model: Model, rows: Slab, inputs: InputSet) -> list[np.ndarray]:
    """Per state dimension, a bound of |Model.step - f| over each pair of the slab, broadcast
    over (K_0, ..., K_{n-1}, n_inputs): the bound over the whole state box with the pair's
    input box where it is small (a few thousand ulps of the state box's scale at most), and
    elsewhere the least of it and the bound over the pair's own box (inf where no finite bound
    holds: there the enclosure takes the interval image). Over the whole box a comparison or a
    clip may be undecided and cost the width of its range; over one pair it rarely is."""
    nd = len(rows.centres) + 1
    in_lo, in_hi = input_boxes(model, inputs)
    shape = broadcast_shape(nd - 1, nd, inputs.size)
    margins = [e.reshape(shape) for e in _domain_margins(model, in_lo.tobytes(),
                                                          in_hi.tobytes())]
    small = [e <= _SMALL_MARGIN * max(1.0, abs(lo), abs(hi))
             for e, lo, hi in zip(margins, *model.state_bounds)]
    if all(np.all(ok) for ok in small):
        return margins
    finer = _float_error_bound(model)(grid_inputs(rows.boxes + [(in_lo, in_hi)]))
    return [np.where(ok, e, np.minimum(e, f)) for e, f, ok in zip(margins, finer, small)]


# ----------------------------------------------------------------------- arithmetic
def _scaled_sum(terms: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """sum of magnitude * width, rounded up; a zero width contributes zero even next to inf.

    One ``up`` per term covers both roundings of ``total + mag * width``: every term is >= 0,
    so the product's rounding error (at most half a spacing of the product) and the sum's (at
    most half a spacing of the sum) together are at most one spacing of the sum, which ``up``
    adds. Rounding the product up as well would add nothing a test could see.
    """
    total = np.zeros(())
    for mag, width in terms:
        with np.errstate(invalid="ignore", over="ignore"):
            total = up(total + np.where(width == 0, 0.0, mag * width))
    return total


def _row_sum_max(jac: GridBounds, n: int, cols: range) -> np.ndarray:
    """Per pair, the infinity norm bound max_i sum_j sup|J_ij| over the given columns."""
    best = np.zeros(())
    for i in range(n):
        row = np.zeros(())
        for j in cols:
            row = up(row + jac.magnitude(i, j))
        best = np.maximum(best, row)
    return best


def _half_widths(model: Model, rows: Slab, inputs: InputSet) -> list[np.ndarray]:
    """Per variable of :func:`_varied`, its half-widths shaped to broadcast over
    (K_0, ..., K_{n-1}, n_inputs)."""
    nd = len(rows.centres) + 1
    out = [column.reshape(broadcast_shape(k, nd, column.size))
           for k, h in enumerate(rows.half_widths) for column in h.reshape(len(h), -1).T]
    if not inputs.is_finite_set:
        for j in range(inputs.dim):
            out.append(inputs.half_widths[:, j].reshape(
                broadcast_shape(nd - 1, nd, inputs.size)))
    return out + [np.float64(h) for h in model.disturbance_half_widths]


# -------------------------------------------------------------------- the radii
def _jacobian_bounds(model: Model, rows: Slab, inputs: InputSet) -> tuple[GridBounds, int]:
    """The Jacobian's bounds over the slab's pairs and its number of columns (:func:`_varied`)."""
    columns = model.n + model.p + (0 if inputs.is_finite_set else model.m)
    jac = bounds_of(_tape(model, "jacobian x" if inputs.is_finite_set else "jacobian",
                          rows.widths),
                    rows.boxes + [input_boxes(model, inputs)])
    return jac, columns


def _jacobian_radii(model: Model, rows: Slab, inputs: InputSet,
                    ball: Ball | None) -> list[np.ndarray]:
    """"jacobian" and "hybrid": r_i = sum_j sup|df_i/dz_j| h_j over the pair, per dimension."""
    jac, columns = _jacobian_bounds(model, rows, inputs)
    widths = _half_widths(model, rows, inputs)
    return [_scaled_sum([(jac.magnitude(i, j), widths[j]) for j in range(columns)])
            for i in range(model.n)]


def _lipschitz_radii(model: Model, rows: Slab, inputs: InputSet,
                     ball: Ball | None) -> list[np.ndarray]:
    """"lipschitz": the paper's radius L_fx eta + L_fu mu (+ L_fw omega), the global constants
    of ``ball``."""
    lfx, lfu, lfw, eta, mu, omega = (np.float64(v) for v in ball)
    r = _scaled_sum([(lfx, eta), (lfu, mu), (lfw, omega)])
    return [r] * model.n


def _local_lipschitz_radii(model: Model, rows: Slab, inputs: InputSet,
                           ball: Ball | None) -> list[np.ndarray]:
    """"local-lipschitz": the paper's radius with the constants bounded on each pair. eta is
    the slab's largest cell half-width (a grid's cells are one size), or each leaf's own, so
    that a leaf's box does not depend on the leaves enclosed beside it."""
    n = model.n
    jac, columns = _jacobian_bounds(model, rows, inputs)
    eta = np.max(rows.half_widths[0], axis=1)[:, None] if rows.leafwise else \
        np.float64(max(np.max(h) for h in rows.half_widths))
    mu = np.float64(np.max(inputs.half_widths)) if inputs.half_widths.size else 0.0
    omega = np.float64(model.disturbance_radius)
    w_first = columns - model.p
    r = _scaled_sum([(_row_sum_max(jac, n, range(n)), eta),
                     (_row_sum_max(jac, n, range(n, w_first)), np.float64(mu)),
                     (_row_sum_max(jac, n, range(w_first, columns)), omega)])
    return [r] * n


_RADII: dict[str, Callable[[Model, Slab, InputSet, Ball | None], list[np.ndarray]]] = {
    "jacobian": _jacobian_radii, "hybrid": _jacobian_radii, "lipschitz": _lipschitz_radii,
    "local-lipschitz": _local_lipschitz_radii}
"""The radius rule of each method that encloses f around its value at the centres."""


# -------------------------------------------------------------------- the boxes
def successor_boxes(model: Model, rows: Slab, inputs: InputSet, enclosure: str,
                    ball: Ball | None) -> Boxes:
    """Per state dimension, (lo, hi) arrays over the slab's pairs, and the undefined mask.

    ``ball`` is the :data:`Ball` of the global "lipschitz" method.
    """
    full = rows.shape + (inputs.size,)
    n = model.n
    radii, margins = None, []
    if enclosure != "interval":
        margins = _float_margins(model, rows, inputs)
        radii = [np.where(e == 0, r, up(r + e))
                 for r, e in zip(_RADII[enclosure](model, rows, inputs, ball), margins)]
    need_image = enclosure in ("interval", "hybrid") or _may_jump_or_be_undefined(model) \
        or not all(np.all(np.isfinite(e)) for e in margins)
    image = bounds_of(_tape(model, "dynamics", rows.widths),
                      rows.boxes + [input_boxes(model, inputs)]) \
        if need_image else None
    undefined = np.zeros(full, bool)
    if image is not None:
        for i in range(n):
            undefined |= image.flags(i)[1]
    if enclosure == "interval":
        lo_out = [image.entry(i)[0] for i in range(n)]
        hi_out = [image.entry(i)[1] for i in range(n)]
    else:
        lo_out, hi_out, centre_undefined = _around_centre(model, rows, inputs, radii)
        undefined |= centre_undefined
        if image is not None:
            lo_out, hi_out = _within_image(lo_out, hi_out, image, enclosure, margins)
    lo_out = [np.nan_to_num(np.broadcast_to(a, full), nan=-np.inf) for a in lo_out]
    hi_out = [np.nan_to_num(np.broadcast_to(a, full), nan=np.inf) for a in hi_out]
    return lo_out, hi_out, undefined


def _around_centre(model: Model, rows: Slab, inputs: InputSet,
                   radii: list[np.ndarray]) -> Boxes:
    """The boxes of ``radii`` around an enclosure of f(centre, input centre), rounded
    outwards, and where f may be undefined at the centres."""
    centre_boxes = [(c.reshape(len(c), -1),) * 2 for c in rows.centres] + \
        [_input_centres(model, inputs)]
    centre = bounds_of(_tape(model, "dynamics", rows.widths), centre_boxes)
    undefined = np.zeros(rows.shape + (inputs.size,), bool)
    lo_out, hi_out = [], []
    for i in range(model.n):
        c_lo, c_hi = centre.entry(i)
        with np.errstate(invalid="ignore"):
            lo_out.append(down(c_lo - radii[i]))
            hi_out.append(up(c_hi + radii[i]))
        undefined |= centre.flags(i)[1]
    return lo_out, hi_out, undefined


def _within_image(lo_out: list[np.ndarray], hi_out: list[np.ndarray], image: GridBounds,
                  enclosure: str, margins: list[np.ndarray]
                  ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The boxes around the centre where the interval image is at hand: met with it by
    "jacobian" and "hybrid", and replaced by it where a component may jump or has no finite
    bound on its rounding error."""
    lo_new, hi_new = [], []
    for i, (lo, hi) in enumerate(zip(lo_out, hi_out)):
        i_lo, i_hi = image.entry(i)
        if enclosure in ("jacobian", "hybrid"):
            # Both boxes hold the image: where the interval image is at hand anyway,
            # the intersection is free. The ball methods stay the paper's ball.
            lo, hi = np.maximum(lo, i_lo), np.minimum(hi, i_hi)
        # Where the component may jump, mean-value bounds fail, and where its rounding error
        # has no finite bound the box around the centre is the whole line: use the image.
        jump = image.flags(i)[0] | ~np.isfinite(margins[i])
        lo_new.append(np.where(jump, i_lo, lo))
        hi_new.append(np.where(jump, i_hi, hi))
    return lo_new, hi_new


def ball_constants(model: Model, inputs: InputSet,
                   slabs: Iterable[Slab]) -> tuple[float, float, float]:
    """Global L_fx, L_fu, L_fw (infinity norm) over the whole domain: the max of per-cell
    bounds over the ``slabs`` that cover it (L_fw is 0 for a model without disturbances)."""
    n, m = model.n, model.m
    parts = (range(n), range(n, n + m), range(n + m, n + m + model.p))
    best = [np.float64(0.0)] * 3
    for rows in slabs:
        jac = bounds_of(_tape(model, "jacobian", rows.widths),
                        rows.boxes + [input_boxes(model, inputs)])
        best = [max(b, np.max(_row_sum_max(jac, n, cols))) for b, cols in zip(best, parts)]
    return float(best[0]), float(best[1]), float(best[2])


# ------------------------------------------------------------------------ the reward
def reward_bounds(model: Model, rows: Slab, inputs: InputSet) -> tuple[np.ndarray, np.ndarray]:
    """g_low, g_high over a slab's pairs, (cells, inputs); infinite where g may be undefined.
    A constant reward (a number: its float is the real value) needs no tape."""
    cells = int(np.prod(rows.shape))
    if model.reward.is_constant() and np.isfinite(float(model.reward)):
        lo = np.full((cells, inputs.size), float(model.reward))
        return lo, lo.copy()
    reward = bounds_of(_tape(model, "reward", rows.widths),
                       rows.boxes + [input_boxes(model, inputs)])
    full = rows.shape + (inputs.size,)
    lo, hi = (np.broadcast_to(a, full).reshape(cells, inputs.size).copy()
              for a in reward.entry(0))
    bad = np.broadcast_to(reward.flags(0)[1], full).reshape(cells, inputs.size)
    lo[bad], hi[bad] = -np.inf, np.inf
    return lo, hi
