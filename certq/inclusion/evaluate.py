"""Verified inclusion functions: interval evaluation of a CasADi SX tape over many boxes at once.

:class:`IntervalFunction` reads the instruction list of an SX ``casadi.Function`` once into
single-assignment nodes (:mod:`certq.inclusion.tape`, which also fuses CasADi's two
``if_else_zero`` halves into one selection, so an undecided condition costs the hull of the two
branches and nothing more) and applies the outward-rounded rule of each node's operation
(:mod:`certq.inclusion.ops`) to numpy arrays holding one entry per box, so that a whole grid is
bounded in one pass. Large calls go to the same rules compiled to C
(:mod:`certq.inclusion.codegen`) when a C compiler is available.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from certq.inclusion.codegen import CompiledTape
from certq.inclusion.interval import Flags, Pair, falsy, nonzero
from certq.inclusion.ops import OPERATIONS, STRUCTURAL_OPS, SUPPORTED_OPS, op_name
from certq.inclusion.tape import Node, Tape
from certq.inclusion.values import NO, Value, output_value

_ZERO: Value = (0.0, 0.0, NO, NO)  # the untaken branch of if_else_zero


class UnsupportedOperation(ValueError):
    """The tape holds an operation that has no verified interval rule."""


def _as_sx_function(fn: ca.Function) -> ca.Function:
    if not isinstance(fn, ca.Function):
        raise TypeError(f"expected a casadi.Function, got {type(fn).__name__}")
    if not fn.is_a("SXFunction"):
        try:
            fn = fn.expand()
        except RuntimeError as err:
            raise UnsupportedOperation(
                f"function {fn.name()!r} cannot be expanded to an SX tape: {err}") from err
    return fn


def check_supported(fn: ca.Function, what: str) -> None:
    """Raise :class:`UnsupportedOperation` naming the first operation without an interval rule."""
    fn = _as_sx_function(fn)
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        if op not in SUPPORTED_OPS:
            raise UnsupportedOperation(
                f"{what} uses the operation {op_name(op)!r}, which certq cannot bound with "
                f"verified interval arithmetic; rewrite it with supported operations "
                f"({', '.join(sorted(op_name(o) for o in SUPPORTED_OPS - STRUCTURAL_OPS))})")


@dataclass
class Bound:
    """Interval bounds of one scalar output, with where it may jump or be undefined.

    All four arrays broadcast to the common shape of the inputs; an output that depends on
    few inputs keeps the small shape of those inputs.
    """

    lo: np.ndarray
    hi: np.ndarray
    jump: np.ndarray
    undefined: np.ndarray


BACKENDS = ("auto", "numpy", "c")


class IntervalFunction:
    """Interval evaluation of an SX function with one output, over broadcasting boxes.

    Call with one ``(lo, hi)`` pair per scalar input (the nonzeros of all inputs in order);
    the arrays of different inputs only need to broadcast together, so a grid can be passed as
    one array per axis, shaped (K_0, 1, ...), (1, K_1, ...), ..., and every node of the tape is
    then computed over the axes it depends on only. Returns one :class:`Bound` per nonzero of
    the output; ``positions`` holds their (row, column).

    ``backend`` chooses the evaluator: ``"numpy"``, ``"c"`` (the tape compiled to C by
    :mod:`certq.inclusion.codegen`; an error if no C compiler is available) or ``"auto"``, C
    for calls with at least :data:`certq.inclusion.codegen.MIN_POINTS` boxes when a compiler
    is available. Both apply the same outward-rounded rules.
    """

    def __init__(self, fn: ca.Function, what: str = "the function", backend: str = "auto") -> None:
        fn = _as_sx_function(fn)
        if fn.n_out() != 1:
            raise ValueError(f"{what}: expected a function with one output, got {fn.n_out()}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        check_supported(fn, what)
        self.function = fn
        self.backend = backend
        self.tape = Tape(fn)
        rows, cols = fn.sparsity_out(0).get_triplet()
        self.positions = list(zip(rows, cols))
        self.n_inputs = self.tape.n_inputs
        self.constants = self._fold_constants()
        self._last_use = self.tape.last_use()
        self._compiled = CompiledTape(self.tape, self.constants)

    def _fold_constants(self) -> dict[int, Value]:
        """The values of the live nodes that depend on no input, computed once."""
        values: dict[int, Value] = {}
        for k, node in enumerate(self.tape.nodes):
            if self.tape.constant[k] and self.tape.live[k]:
                values[k] = apply_node(node, [values[a] for a in node.args])
        return values

    def __call__(self, inputs: Sequence[Pair]) -> list[Bound]:
        if len(inputs) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} input intervals, got {len(inputs)}")
        args = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in inputs]
        if self.backend != "numpy":
            out = self._compiled(args, required=self.backend == "c")
            if out is not None:
                return [Bound(*v) for v in out]
        return [Bound(*output_value(v)) for v in self._evaluate_numpy(args)]

    def _evaluate_numpy(self, args: list[Pair]) -> list[Value]:
        """The output nodes' values, node by node, each operand freed after its last use."""
        tape, last = self.tape, self._last_use
        values: dict[int, Value] = dict(self.constants)
        for k, node in enumerate(tape.nodes):
            if not tape.live[k] or k in values:
                continue
            if node.op == ca.OP_INPUT:
                values[k] = (*args[node.input], NO, NO)
                continue
            values[k] = apply_node(node, [values[a] for a in node.args])
            for a in node.args:
                if last[a] == k and a not in self.constants:
                    values.pop(a, None)
        return [values[k] for k in tape.outputs]


def apply_node(node: Node, operands: list[Value]) -> Value:
    """One node's rule on its operands' values (not for inputs). A NaN constant is undefined:
    it is no real number, and its float value is NaN."""
    if node.op == ca.OP_CONST:
        c = np.float64(node.value)
        return c, c, NO, np.asarray(np.isnan(c))
    op = OPERATIONS[node.op]
    if op.selection:
        flags = _branch_flags(*operands)
    else:
        flags = Flags(operands[0][2], operands[0][3])
        for o in operands[1:]:
            flags.jump = flags.jump | o[2]
            flags.undefined = flags.undefined | o[3]
    flags.nan = tuple(o[3] for o in operands)
    pairs = [(o[0], o[1]) for o in operands]
    lo, hi = op.rule(*pairs, flags) if op.flagged else op.rule(*pairs)
    return lo, hi, flags.jump, flags.undefined


def _branch_flags(c: Value, a: Value, b: Value = _ZERO) -> Flags:
    """Flags of c ? a : b (b = 0 for if_else_zero) from (lo, hi, jump, undefined) operands.

    A branch's jumps and domain escapes count only on boxes where it may be taken, so that
    ``if_else(x > 0, log(x), 0)`` is defined everywhere (a condition that may be NaN takes a);
    :func:`certq.inclusion.steps.select` adds the jump of an undecided condition.
    """
    may_a, may_b = ~falsy(c[:2], c[3]), ~nonzero(c[:2])
    return Flags(c[2] | (a[2] & may_a) | (b[2] & may_b), c[3] | (a[3] & may_a) | (b[3] & may_b))
