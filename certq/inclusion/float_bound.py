"""How far a tape's float evaluation may be from its real value over a box: |f~(x) - f(x)| <= E.

CasADi evaluates an SX tape in float64 (``Model.step``); the tape read as a formula over the
reals is the map the mean-value enclosures bound. :class:`FloatErrorBound` bounds the gap
between the two over boxes, by forward error propagation: node by node, beside the numpy
interval value V of the node (which holds both its real and its float value at every point
of the box), it computes a bound e on |node~ - node| with the node's error rule
(:mod:`certq.inclusion.float_error`, registered with the operation in
:mod:`certq.inclusion.ops`). Inputs and constants are exact (e = 0). A bound is inf where V is
unbounded or the node may be undefined on the box (no real value, or a float NaN): there no
finite bound holds. Where every operand's bound is finite it is capped by the width of V, as
both values lie in V; that cap is also the whole rule of steps, comparisons and undecided
selections.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from certq.inclusion.evaluate import IntervalFunction, apply_node
from certq.inclusion.interval import INF, Array, Pair, up
from certq.inclusion.ops import OPERATIONS
from certq.inclusion.values import NO, Value


class FloatErrorBound:
    """Bounds on the rounding error of the float evaluation of an SX function with one output.

    Call with one ``(lo, hi)`` pair per scalar input, broadcasting as for
    :class:`~certq.inclusion.evaluate.IntervalFunction`; returns per nonzero of the output
    (``positions`` holds their (row, column)) an array E >= 0, shaped like the inputs it depends
    on, such that for every float point x of the box (-0.0 included) the float evaluation of
    the tape at x differs from its real value at x by at most E; E is inf where no finite
    bound holds (the function may be undefined on the box, or its float evaluation may not be
    finite).
    """

    def __init__(self, fn: ca.Function, what: str = "the function") -> None:
        self.intervals = IntervalFunction(fn, what, backend="numpy")
        self.tape = self.intervals.tape
        self.positions = self.intervals.positions
        self.n_inputs = self.tape.n_inputs
        self._last_use = self.tape.last_use()

    def __call__(self, inputs: Sequence[Pair]) -> list[Array]:
        if len(inputs) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} input intervals, got {len(inputs)}")
        args = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in inputs]
        tape, constants, last = self.tape, self.intervals.constants, self._last_use
        values: dict[int, Value] = {}
        errors: dict[int, Array] = {}
        with np.errstate(all="ignore"):
            for k, node in enumerate(tape.nodes):
                if not tape.live[k]:
                    continue
                if k in constants:
                    values[k] = constants[k]
                elif node.op == ca.OP_INPUT:
                    values[k] = (*args[node.input], NO, NO)
                else:
                    values[k] = apply_node(node, [values[a] for a in node.args])
                errors[k] = _settled(self._raw_error(k, values, errors), values[k],
                                     [errors[a] for a in node.args])
                for a in node.args:
                    if last[a] == k:
                        values.pop(a, None)
                        errors.pop(a, None)
        return [errors[k] for k in tape.outputs]

    def _raw_error(self, k: int, values: dict[int, Value], errors: dict[int, Array]) -> Array:
        """Node k's error rule on its operands (0 for inputs and constants)."""
        node = self.tape.nodes[k]
        if node.op in (ca.OP_INPUT, ca.OP_CONST):
            return np.zeros(())
        pairs = [values[a][:2] for a in node.args]
        return OPERATIONS[node.op].error(pairs, [errors[a] for a in node.args], values[k][:2])


def _settled(error: Array, value: Value, operand_errors: list[Array]) -> Array:
    """A rule's bound, inf where V is not a finite interval or the node may be undefined, and
    capped by the width of V where every operand has a finite bound (so is a finite float in
    its own V: an operand that may be inf or NaN may make the result NaN, which V need not
    hold)."""
    lo, hi, _, undefined = value[:4]
    width = np.where(lo == hi, 0.0, up(hi - lo))
    finite = np.ones((), bool)
    for e in operand_errors:
        finite = finite & np.isfinite(e)
    error = np.where(np.isnan(error), INF, error)
    error = np.where(finite, np.minimum(error, width), error)
    return np.where(~(np.isfinite(lo) & np.isfinite(hi)) | undefined, INF, error)
