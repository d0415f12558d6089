"""Affine maps: the successor box ``A c + b +- |A| r`` per cell, without a tape per cell.

When, for every input, the map's Jacobian in the varied variables (x and w for input values;
x, u and w for input cells, :func:`certq.abstraction.enclosures._varied`) depends on none of
them, f is affine in them: with the input's reference point z_k (x = 0, u the input value or
its cell's centre, w the disturbance box's centre),

    f(x, u, w) = f(z_k) + A_k x + B_k (u - u_k, w - w_k)

exactly, over the whole space, provided the tape can neither jump nor be undefined anywhere
(mean-value identities need a differentiable map: :func:`affine_form` checks it). The
``"jacobian"`` enclosure of such a map spends its time on what is the same for every cell:
bounds of A over each slab and an interval evaluation of the whole tape (five RK4 steps for
SCOTS's DC-DC converter) at each centre. Here both are done once per input:

* ``A_k`` and ``B_k`` are enclosed by the interval tape of the Jacobian (the differentiable
  form, whose constants the evaluator rounds outward) at one point, ``f(z_k)`` by the tape of
  f at z_k;
* the float error of ``Model.step`` over the whole state box with the input's box is bounded
  by :class:`certq.inclusion.FloatErrorBound` (the enclosures' domain margins), so the boxes
  hold the float map as well as the real one;
* per cell (centre c, half-widths r, both of the grid) the box is

      lo_i = down(s_i - rad_i),  hi_i = up(t_i + rad_i)
      [s_i, t_i] = f(z_k)_i + sum_j A_k[i, j] c_j          (every product and sum outward)
      rad_i = spread_k,i + sum_j |A_k|[i, j] r_j          (rounded up, one ulp per term)

  with ``spread = |B_k| (input half-widths, disturbance half-widths) + float margin``.

Every point of the cell and of the input's box maps into the box: the mean-value identity is
exact, and each float operation is rounded away from the box's inside. :func:`affine_boxes`
is the numpy version; ``certq/native/affine.c`` the compiled one (the same operations in the
same order, so the same bits).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from certq import native
from certq.abstraction.enclosures import (_domain_margins, _may_jump_or_be_undefined, _tape,
                                          _varied)
from certq.abstraction.grid import InputSet
from certq.abstraction.slab import Slab
from certq.inclusion import GridBounds, bounds_of, down, up
from certq.model import Model


@dataclass(frozen=True)
class AffineForm:
    """Per input k: enclosures of A_k (the Jacobian in x), |A_k|, and f(z_k) widened by the
    radius every cell shares (``spread``), all rounded outward."""

    a_lo: np.ndarray  # (K, n, n)
    a_hi: np.ndarray
    mag: np.ndarray  # (K, n, n): max(|a_lo|, |a_hi|)
    base_lo: np.ndarray  # (K, n): down(f(z_k)_lo - spread)
    base_hi: np.ndarray  # (K, n): up(f(z_k)_hi + spread)


def affine_form(model: Model, inputs: InputSet) -> AffineForm | None:
    """The form of :func:`affine_boxes` when the map is affine for every input (and can
    neither jump nor be undefined) and every bound is finite, else None; once per model and
    input set."""
    arrays = (inputs.lo, inputs.hi, inputs.centres, inputs.half_widths)
    return _form(model, inputs.is_finite_set, inputs.lo.shape,
                 tuple(np.ascontiguousarray(a, float).tobytes() for a in arrays))


@lru_cache(maxsize=16)
def _form(model: Model, finite: bool, shape: tuple[int, int],
          arrays: tuple[bytes, ...]) -> AffineForm | None:
    """:func:`affine_form` of the input set whose lo, hi, centres and half-widths are the
    bytes ``arrays``."""
    lo, hi, centres, halves = (np.frombuffer(a).reshape(shape) for a in arrays)
    if _may_jump_or_be_undefined(model) or not is_affine(model, centres if finite else None):
        return None
    n, k = model.n, shape[0]
    point = np.hstack([centres, np.broadcast_to(model.disturbance_centre, (k, model.p))])
    boxes = [(np.zeros((1, 1)), np.zeros((1, 1)))] * n + [(point, point)]
    per_axis = (1,) * n  # the grid's layout: one state variable an axis
    tape = _tape(model, "jacobian x" if finite else "jacobian", per_axis)
    a_lo, a_hi = _per_input(bounds_of(tape, boxes), n, tape.shape[1], k)
    b_lo, b_hi = _per_input(bounds_of(_tape(model, "dynamics", per_axis), boxes), n, 1, k)
    if not (np.all(np.isfinite(a_lo)) and np.all(np.isfinite(a_hi))):
        return None
    mag = np.maximum(np.abs(a_lo), np.abs(a_hi))
    in_lo, in_hi = model.with_disturbances(lo, hi)
    margin = np.stack(_domain_margins(model, in_lo.tobytes(), in_hi.tobytes()), axis=1)
    rest = np.hstack([np.zeros((k, 0)) if finite else halves,
                      np.broadcast_to(model.disturbance_half_widths, (k, model.p))])
    spread = shared_radius(margin, mag[:, :, n:], rest)  # the input cells' and disturbances'
    base_lo, base_hi = widened(b_lo[:, :, 0], b_hi[:, :, 0], spread)
    if not (np.all(np.isfinite(base_lo)) and np.all(np.isfinite(base_hi))):
        return None
    return AffineForm(*(np.ascontiguousarray(v) for v in
                        (a_lo[:, :, :n], a_hi[:, :, :n], mag[:, :, :n], base_lo, base_hi)))


def shared_radius(margin: np.ndarray, mag: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """The radius every cell of an input shares, (K, n): the float margin (K, n) plus each
    input or disturbance axis j's ``mag[:, :, j] * halves[:, j]`` (|B_k| (K, n, J) times the
    half-widths (K, J)), at least the exact sum. The terms are nonnegative, so one ``up`` after
    each addition covers the product's rounding too: the rounded product is at most the
    rounded sum, so its error and the sum's are each at most half the sum's spacing, which
    ``up`` adds once."""
    radius = margin
    for j in range(halves.shape[1]):
        radius = up(radius + mag[:, :, j] * halves[:, j:j + 1])
    return radius


def widened(lo: np.ndarray, hi: np.ndarray,
            radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[lo - radius, hi + radius]`` rounded outward: at most the exact ``lo - radius``, at
    least the exact ``hi + radius`` (to nearest, either may fall a half spacing inside)."""
    return down(lo - radius), up(hi + radius)


def is_affine(model: Model, values: np.ndarray | None) -> bool:
    """Whether the Jacobian in the varied variables is free of them at every input value
    (``values``, (K, m)), or, for input cells (None), in x, u and w at once: CasADi's
    Jacobian of the tape, the input value substituted. The symbolic test decides only what
    the map is; the enclosures of A come from the interval tapes."""
    varied = _varied(model, values is None)
    jac = ca.jacobian(model.next_state, varied)
    if not ca.depends_on(jac, varied):
        return True
    if values is None:
        return False
    return not any(ca.depends_on(ca.substitute(jac, model.u, ca.SX(ca.DM(v))), varied)
                   for v in values)


def _per_input(bounds: GridBounds, rows: int, cols: int, k: int) -> tuple[np.ndarray, ...]:
    """(lo, hi) of every entry of a tape's bounds at K points, each (K, rows, cols)."""
    def entries(side: int) -> np.ndarray:
        return np.stack([np.stack([np.broadcast_to(bounds.entry(i, j)[side], bounds.grid_shape)
                                   .reshape(k) for j in range(cols)], axis=-1)
                         for i in range(rows)], axis=1)
    return entries(0), entries(1)


def axis_terms(form: AffineForm, centres: np.ndarray,
               halves: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
    """The share of state axis j in every box, (K, n, K_j) for its K_j cells: the least and
    the greatest of A_k[i, j] x_j over each cell, rounded outward,
    ``down(down(min(a_lo c, a_hi c)) - m)`` and ``up(up(max(a_lo c, a_hi c)) + m)`` with
    ``m = up(|A_k|[i, j] r)``."""
    p_lo = form.a_lo[:, :, j, None] * centres
    p_hi = form.a_hi[:, :, j, None] * centres
    m = up(form.mag[:, :, j, None] * halves)
    return (down(down(np.minimum(p_lo, p_hi)) - m), up(up(np.maximum(p_lo, p_hi)) + m))


def affine_boxes(form: AffineForm, rows: Slab) -> tuple[list, list, np.ndarray]:
    """The successor boxes of a slab's pairs, as :func:`certq.abstraction.enclosures.
    successor_boxes` returns them: per state dimension (lo, hi) over (K_0, ..., K_{n-1},
    n_inputs), and the undefined mask (none: the map is defined everywhere).

    Box i of a pair is ``base`` plus the shares of axes 0, 1, ..., n - 1 in that order, each
    sum rounded outward: compiled by ``affine.c`` (n <= 16) or broadcast by numpy, the same
    operations in the same order."""
    n, k = len(rows.centres), form.base_lo.shape[0]
    full = rows.shape + (k,)
    terms = [axis_terms(form, c, h, j) for j, (c, h) in
             enumerate(zip(rows.centres, rows.half_widths))]
    lib = _kernel() if n <= 16 else None
    if lib is not None:
        return (*_compiled(lib, form, terms, full), np.zeros(full, bool))
    lo_out, hi_out = [], []
    for i in range(n):
        lo, hi = form.base_lo[:, i], form.base_hi[:, i]
        for j, (t_lo, t_hi) in enumerate(terms):
            shape = tuple(full[a] if a in (j, n) else 1 for a in range(n + 1))
            lo = down(lo + t_lo[:, i].T.reshape(shape))
            hi = up(hi + t_hi[:, i].T.reshape(shape))
        lo_out.append(np.broadcast_to(lo, full))
        hi_out.append(np.broadcast_to(hi, full))
    return lo_out, hi_out, np.zeros(full, bool)


def _compiled(lib: ctypes.CDLL, form: AffineForm, terms: list,
              full: tuple[int, ...]) -> tuple[list, list]:
    """The boxes by ``affine.c``, from the axes' shares laid out (K, n, sum K_j)."""
    n = len(terms)
    t_lo = np.ascontiguousarray(np.concatenate([t[0] for t in terms], axis=2))
    t_hi = np.ascontiguousarray(np.concatenate([t[1] for t in terms], axis=2))
    sizes = np.array(full[:-1], np.int64)
    lo = np.empty((n,) + full)
    hi = np.empty((n,) + full)
    lib.affine_boxes(ctypes.c_int64(n), ctypes.c_int64(full[-1]), sizes.ctypes,
                     form.base_lo.ctypes, form.base_hi.ctypes, t_lo.ctypes, t_hi.ctypes,
                     lo.ctypes, hi.ctypes)
    return list(lo), list(hi)


def _kernel() -> ctypes.CDLL | None:
    """The compiled ``affine.c`` with its signature declared, or None."""
    lib = native.kernel("affine.c")
    if lib is not None and lib.affine_boxes.argtypes is None:
        lib.affine_boxes.argtypes = [ctypes.c_int64, ctypes.c_int64] + [ctypes.c_void_p] * 7
        lib.affine_boxes.restype = None
    return lib
