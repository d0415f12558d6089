"""Global Lipschitz constants of a model's dynamics and reward, bounded by interval Jacobians.

In the infinity norm of the paper (Assumptions 1 and 2):

* ``L_fx = sup max_i sum_j |df_i/dx_j|`` and ``L_fu = sup max_i sum_k |df_i/du_k|``;
* ``L_gx = sup sum_j |dg/dx_j|`` and ``L_gu = sup sum_k |dg/du_k|``;
* for a model with disturbances, ``L_fw`` and ``L_gw`` alike in w (0 without);

the sup over the state box times the input box times the disturbance box (the disturbance box
enters whole, as one box, so every constant holds for every w). Each sup is bounded by
evaluating the interval Jacobian (of :func:`certq.inclusion.differentiable_form`, so clipping
by fmin/fmax costs the hull of its branches) over every box of a moderate grid and taking the
largest row sum: the grid's boxes cover the domain, so the maximum over them is a sound bound
of the sup, and the mean-value inequality on the convex box turns it into a Lipschitz constant.
Each tape is bounded once, on one grid, with the numpy evaluator: compiling it to C would take
seconds (a 10-step RK4 Jacobian, 20 s on a cold cache), evaluating it a fraction of one.

A map that may jump is not Lipschitz: where the interval image of f or g flags a possible jump
on some box (an undecided comparison, if_else, floor, ...) or an undefined point, the constant
is ``math.inf`` and ``reasons`` says why.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from certq._checks import check_count, check_instance
from certq.inclusion import GridBounds, bound_on_grid, differentiable_form, up
from certq.model import Model

DEFAULT_BOXES = 1 << 15
"""About this many boxes of the state x input grid: 32 per axis for a 2-D state, 1-D input."""


def _axis_edges(lo: float, hi: float, count: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of ``count`` boxes splitting [lo, hi]; one point box if lo == hi."""
    if lo == hi:
        return np.array([lo]), np.array([hi])
    e = np.linspace(lo, hi, count + 1)
    e[0], e[-1] = lo, hi
    return e[:-1], e[1:]


def _input_boxes(model: Model, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The product grid of the input box, ``count`` boxes per input dimension, each with the
    whole disturbance box: (K, m + p) each."""
    parts = [_axis_edges(float(l), float(h), count) for l, h in zip(*model.input_bounds)]
    lo = np.stack(np.meshgrid(*[p[0] for p in parts], indexing="ij"), -1).reshape(-1, model.m)
    hi = np.stack(np.meshgrid(*[p[1] for p in parts], indexing="ij"), -1).reshape(-1, model.m)
    return model.with_disturbances(lo, hi)


def _add_up(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a + b rounded up; exact (no ulp added) where one of them is 0."""
    with np.errstate(invalid="ignore", over="ignore"):
        total = a + b
        return np.where((a == 0) | (b == 0), total, up(total))


def _largest_row_sum(jac: GridBounds, rows: int, cols: range) -> float:
    """max over boxes and rows i of sum_{j in cols} sup|J_ij|, rounded up."""
    best = 0.0
    for i in range(rows):
        row = np.zeros(())
        for j in cols:
            row = _add_up(row, jac.magnitude(i, j))
        best = max(best, float(np.max(row)))
    return best


def _flagged(b: GridBounds, rows: int) -> tuple[int, int]:
    """Boxes on which some entry may jump, and on which some entry may be undefined."""
    jump = np.zeros((), bool)
    undefined = np.zeros((), bool)
    for i in range(rows):
        j, u = b.flags(i)
        jump = jump | j
        undefined = undefined | u
    shape = b.grid_shape
    return int(np.broadcast_to(jump, shape).sum()), int(np.broadcast_to(undefined, shape).sum())


def lipschitz_constants(model: Model, *, input_values: object = None,
                        boxes: int = DEFAULT_BOXES) -> dict:
    """L_fx, L_fu, L_gx, L_gu (and L_fw, L_gw) of ``model`` over its whole domain, or inf with
    the reason.

    Args:
        input_values: a finite input set (k, m); L_fx and L_gx are then bounded over these
            inputs only (the inputs the abstraction uses), L_fu and L_gu over the input box.
        boxes: about how many boxes the state x input grid has (the same count per axis).

    Returns ``{"L_fx", "L_fu", "L_gx", "L_gu", "L_fw", "L_gw": float, "reasons": {name: why
    it is inf}, "boxes_per_axis": int}``.
    """
    check_instance(model, Model, "model")
    boxes = check_count(boxes, "boxes", least=2)
    per_axis = max(2, int(math.floor(boxes ** (1.0 / (model.n + model.m)) + 1e-9)))
    states = [tuple(b[:, None] for b in _axis_edges(float(l), float(h), per_axis))
              for l, h in zip(*model.state_bounds)]
    box_inputs = _input_boxes(model, per_axis)
    if input_values is None:
        point_inputs = box_inputs
    else:
        v = np.asarray(input_values, float).reshape(-1, model.m)
        point_inputs = model.with_disturbances(v, v)
    z = model.input_axis_of_all
    axes = [model.x[k] for k in range(model.n)] + [model.input_axis]
    n, m = model.n, model.m
    out: dict = {"reasons": {}, "boxes_per_axis": per_axis}
    for name, expr, rows in (("f", model.next_state, n), ("g", model.reward, 1)):
        what = "dynamics" if name == "f" else "reward"
        consts = {f"L_{name}w": 0.0}
        parts = [("x", point_inputs, range(n)), ("u", box_inputs, range(n, n + m))]
        if model.p:
            parts.append(("w", box_inputs, range(n + m, n + m + model.p)))
        for part, inputs, cols in parts:
            grid = states + [inputs]
            image = bound_on_grid(expr, axes, grid, what, backend="numpy")
            jac = bound_on_grid(ca.jacobian(differentiable_form(expr, z), z), axes, grid,
                                f"{what} Jacobian", backend="numpy")
            jumps, undefined = _flagged(image, rows)
            total = int(np.prod(image.grid_shape))
            key = f"L_{name}{part}"
            if jumps:
                out["reasons"][key] = (f"the {what} may jump (a comparison, if_else, floor, ceil "
                                       f"or sign changes its outcome) on {jumps} of {total} "
                                       f"boxes of the domain: it is not Lipschitz")
                consts[key] = math.inf
                continue
            if undefined:
                out["reasons"][key] = (f"the {what} may be undefined on {undefined} of {total} "
                                       f"boxes of the domain")
                consts[key] = math.inf
                continue
            consts[key] = _largest_row_sum(jac, rows, cols)
            if math.isinf(consts[key]):
                out["reasons"][key] = (f"the interval Jacobian of the {what} is unbounded on "
                                       f"the domain (a derivative may be infinite)")
        out.update(consts)
    return {k: out[k] for k in ("L_fx", "L_fu", "L_gx", "L_gu", "L_fw", "L_gw", "reasons",
                                "boxes_per_axis")}
