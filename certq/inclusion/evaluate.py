"""Verified inclusion functions: interval evaluation of a CasADi SX tape over many boxes at once.

:class:`IntervalFunction` reads the instruction list of an SX ``casadi.Function`` once into
single-assignment nodes (:mod:`certq.inclusion.tape`, which also fuses CasADi's two ``if_else_zero``
halves into one selection, so an undecided condition costs the hull of the two branches and
nothing more) and applies the outward-rounded rules of :mod:`certq.inclusion.interval` to numpy arrays
holding one entry per box, so that a whole grid is bounded in one pass. Large calls go to the
same rules compiled to C (:mod:`certq.inclusion.codegen`) when a C compiler is available.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from certq.inclusion import codegen as compiled, interval as iv
from certq.inclusion.tape import SELECT, Node, Tape

Pair = iv.Pair

_UNARY: dict[int, Callable[[Pair], Pair]] = {
    ca.OP_NEG: iv.neg, ca.OP_TWICE: iv.twice, ca.OP_SQ: iv.sq, ca.OP_EXP: iv.exp,
    ca.OP_EXPM1: iv.expm1, ca.OP_SIN: iv.sin, ca.OP_COS: iv.cos, ca.OP_ATAN: iv.atan,
    ca.OP_SINH: iv.sinh, ca.OP_COSH: iv.cosh, ca.OP_TANH: iv.tanh, ca.OP_ASINH: iv.asinh,
    ca.OP_FABS: iv.fabs, ca.OP_ERF: iv.erf,
}
_UNARY_FLAGGED: dict[int, Callable[[Pair, iv.Flags], Pair]] = {
    ca.OP_SQRT: iv.sqrt, ca.OP_INV: iv.inv, ca.OP_LOG: iv.log, ca.OP_LOG1P: iv.log1p,
    ca.OP_TAN: iv.tan, ca.OP_ASIN: iv.asin, ca.OP_ACOS: iv.acos, ca.OP_ACOSH: iv.acosh,
    ca.OP_ATANH: iv.atanh, ca.OP_FLOOR: iv.floor, ca.OP_CEIL: iv.ceil, ca.OP_SIGN: iv.sign,
    ca.OP_NOT: iv.not_,
}
_BINARY: dict[int, Callable[[Pair, Pair], Pair]] = {
    ca.OP_ADD: iv.add, ca.OP_SUB: iv.sub, ca.OP_MUL: iv.mul, ca.OP_FMIN: iv.fmin,
    ca.OP_FMAX: iv.fmax, ca.OP_HYPOT: iv.hypot,
}
_BINARY_FLAGGED: dict[int, Callable[[Pair, Pair, iv.Flags], Pair]] = {
    ca.OP_DIV: iv.div, ca.OP_POW: iv.pow_, ca.OP_CONSTPOW: iv.pow_, ca.OP_LT: iv.lt,
    ca.OP_LE: iv.le, ca.OP_EQ: iv.eq, ca.OP_NE: iv.ne, ca.OP_AND: iv.and_, ca.OP_OR: iv.or_,
    ca.OP_IF_ELSE_ZERO: iv.if_else_zero, ca.OP_ATAN2: iv.atan2,
}
_STRUCTURAL = {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_ASSIGN}
SUPPORTED_OPS = frozenset(_UNARY) | frozenset(_UNARY_FLAGGED) | frozenset(_BINARY) | \
    frozenset(_BINARY_FLAGGED) | _STRUCTURAL
_OP_NAMES = {getattr(ca, k): k[3:].lower() for k in dir(ca) if k.startswith("OP_")}


def op_name(op: int) -> str:
    """CasADi's name of an operation code, lower case (``'sin'``, ``'if_else_zero'``)."""
    return _OP_NAMES.get(op, f"operation {op}")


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
                f"({', '.join(sorted(op_name(o) for o in SUPPORTED_OPS - _STRUCTURAL))})")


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


Value = tuple  # (lo, hi, jump, undefined) of one node
BACKENDS = ("auto", "numpy", "c")
_NO = np.zeros((), bool)


class IntervalFunction:
    """Interval evaluation of an SX function with one output, over broadcasting boxes.

    Call with one ``(lo, hi)`` pair per scalar input (the nonzeros of all inputs in order);
    the arrays of different inputs only need to broadcast together, so a grid can be passed as
    one array per axis, shaped (K_0, 1, ...), (1, K_1, ...), ..., and every node of the tape is
    then computed over the axes it depends on only. Returns one :class:`Bound` per nonzero of
    the output; ``positions`` holds their (row, column).

    ``backend`` chooses the evaluator: ``"numpy"``, ``"c"`` (the tape compiled to C by
    :mod:`certq.inclusion.codegen`; an error if no C compiler is available) or ``"auto"``, C for calls
    with at least :data:`certq.inclusion.codegen.MIN_POINTS` boxes when a compiler is available.
    Both apply the same outward-rounded rules.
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
        self._kernels: dict = {}

    def _fold_constants(self) -> dict[int, Value]:
        """The values of the live nodes that depend on no input, computed once."""
        values: dict[int, Value] = {}
        for k, node in enumerate(self.tape.nodes):
            if self.tape.constant[k] and self.tape.live[k]:
                values[k] = _apply(node, [values[a] for a in node.args])
        return values

    def __call__(self, inputs: Sequence[Pair]) -> list[Bound]:
        if len(inputs) != self.n_inputs:
            raise ValueError(f"expected {self.n_inputs} input intervals, got {len(inputs)}")
        args = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in inputs]
        if self.backend != "numpy":
            out = compiled.evaluate(self, args, required=self.backend == "c")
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
                values[k] = (*args[node.input], _NO, _NO)
                continue
            values[k] = _apply(node, [values[a] for a in node.args])
            for a in node.args:
                if last[a] == k and a not in self.constants:
                    values.pop(a, None)
        return [values[k] for k in tape.outputs]


def output_value(v: Value) -> Value:
    """An output's value: an undefined point met somewhere makes the bound the whole line."""
    lo, hi, jump, undefined = v
    bad = np.isnan(lo) | np.isnan(hi)
    if bad.any():
        lo, hi = np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)
        undefined = undefined | bad
    return lo, hi, jump, undefined


def _apply(node: Node, operands: list[Value]) -> Value:
    """One node's rule on its operands' values (not for inputs)."""
    op = node.op
    if op == ca.OP_CONST:
        c = np.float64(node.value)
        return c, c, _NO, _NO
    if op == SELECT:
        c, x, y = operands
        flags = _branch_flags(c, x, y)
        lo, hi = iv.select(c[:2], x[:2], y[:2], flags)
        return lo, hi, flags.jump, flags.undefined
    if op == ca.OP_IF_ELSE_ZERO:
        c, x = operands
        flags = _branch_flags(c, x, (0.0, 0.0, _NO, _NO))
        lo, hi = iv.if_else_zero(c[:2], x[:2], flags)
        return lo, hi, flags.jump, flags.undefined
    flags = iv.Flags(operands[0][2], operands[0][3])
    for o in operands[1:]:
        flags.jump = flags.jump | o[2]
        flags.undefined = flags.undefined | o[3]
    pairs = [(o[0], o[1]) for o in operands]
    if op in _UNARY:
        lo, hi = _UNARY[op](pairs[0])
    elif op in _UNARY_FLAGGED:
        lo, hi = _UNARY_FLAGGED[op](pairs[0], flags)
    elif op in _BINARY:
        lo, hi = _BINARY[op](pairs[0], pairs[1])
    else:
        lo, hi = _BINARY_FLAGGED[op](pairs[0], pairs[1], flags)
    return lo, hi, flags.jump, flags.undefined


def _branch_flags(c: tuple, a: tuple, b: tuple) -> iv.Flags:
    """Flags of c ? a : b from (lo, hi, jump, undefined) operands.

    A branch's jumps and domain escapes count only on boxes where it may be taken, so that
    ``if_else(x > 0, log(x), 0)`` is defined everywhere; :func:`certq.inclusion.interval.select` adds the
    jump of an undecided condition.
    """
    may_a, may_b = ~iv.zero(c[:2]), ~iv.nonzero(c[:2])
    return iv.Flags(c[2] | (a[2] & may_a) | (b[2] & may_b), c[3] | (a[3] & may_a) | (b[3] & may_b))


# Operations whose result may jump, and those defined only on part of the real line.
_JUMP_OPS = frozenset({ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND, ca.OP_OR,
                       ca.OP_FLOOR, ca.OP_CEIL, ca.OP_SIGN, ca.OP_IF_ELSE_ZERO, ca.OP_ATAN2})
_PARTIAL_OPS = frozenset({ca.OP_DIV, ca.OP_INV, ca.OP_LOG, ca.OP_LOG1P, ca.OP_SQRT, ca.OP_POW,
                          ca.OP_CONSTPOW, ca.OP_TAN, ca.OP_ASIN, ca.OP_ACOS, ca.OP_ACOSH,
                          ca.OP_ATANH})


def tape_ops(expr: ca.SX, symbols: ca.SX) -> frozenset[int]:
    """The set of operation codes in the tape of ``expr`` as a function of ``symbols``."""
    fn = ca.Function("ops", [symbols], [expr])
    return frozenset(fn.instruction_id(k) for k in range(fn.n_instructions()))


def may_jump(expr: ca.SX, symbols: ca.SX) -> bool:
    """Whether the tape has an operation that can make it discontinuous."""
    return bool(tape_ops(expr, symbols) & _JUMP_OPS)


def may_be_undefined(expr: ca.SX, symbols: ca.SX) -> bool:
    """Whether the tape has an operation with a restricted domain."""
    return bool(tape_ops(expr, symbols) & _PARTIAL_OPS)


@dataclass
class GridBounds:
    """Interval bounds of the entries of a matrix expression over every box of a product grid.

    Each array broadcasts to the grid shape ``(K_0, ..., K_{d-1})``; an entry that depends on
    few axes is stored (and was computed) over those axes only.
    """

    lo: dict[tuple[int, int], np.ndarray]
    hi: dict[tuple[int, int], np.ndarray]
    jump: dict[tuple[int, int], np.ndarray]
    undefined: dict[tuple[int, int], np.ndarray]
    shape: tuple[int, int]
    grid_shape: tuple[int, ...]

    def entry(self, i: int, j: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of entry (i, j), broadcastable to the grid; structural zeros are 0."""
        if (i, j) not in self.lo:
            return np.zeros(()), np.zeros(())
        return self.lo[(i, j)], self.hi[(i, j)]

    def magnitude(self, i: int, j: int = 0) -> np.ndarray:
        """sup |entry (i, j)| over each box: max(|lo|, |hi|), infinite where unknown."""
        lo, hi = self.entry(i, j)
        with np.errstate(invalid="ignore"):
            mag = np.maximum(np.abs(lo), np.abs(hi))
        return np.where(np.isnan(mag), np.inf, mag)

    def flags(self, i: int, j: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """(jump, undefined) of entry (i, j), broadcastable to the grid."""
        if (i, j) not in self.lo:
            return np.zeros((), bool), np.zeros((), bool)
        return self.jump[(i, j)], self.undefined[(i, j)]


@dataclass(frozen=True)
class GridTape:
    """The compiled interval tape of a matrix expression as a function of a grid's axes."""

    fn: IntervalFunction
    shape: tuple[int, int]


def grid_tape(expr: ca.SX, axes: Sequence[ca.SX], what: str = "expression") -> GridTape:
    """The tape that :func:`bound_on_grid` evaluates; ``axes[k]`` is a column of symbols that
    vary together along grid axis k. Made (serialised, read and compiled) once per process for
    each tape, but the serialisation itself costs milliseconds: a caller bounding the same
    expression over many slabs keeps the GridTape."""
    fn = _grid_function(ca.Function("grid", [ca.vertcat(*axes)], [ca.vec(expr)]).serialize(), what)
    return GridTape(fn, expr.shape)


def bound_on_grid(expr: ca.SX, axes: Sequence[ca.SX], boxes: Sequence[Pair],
                  what: str = "expression") -> GridBounds:
    """Bound every entry of ``expr`` over the product grid of per-axis boxes.

    ``boxes[k] = (lo, hi)`` holds the intervals of ``axes[k]``, each of shape
    ``(K_k, len(axes[k]))``; see :func:`grid_tape` and :func:`bounds_of`.
    """
    return bounds_of(grid_tape(expr, axes, what), boxes)


def bounds_of(tape: GridTape, boxes: Sequence[Pair]) -> GridBounds:
    """Bound every entry of a tape over the product grid of per-axis boxes.

    Each axis is fed as an array that is long only in its own dimension, so every node of the
    tape is evaluated over the distinct boxes of the axes it depends on, then broadcast.
    """
    grid_shape = tuple(int(np.shape(b[0])[0]) for b in boxes)
    nd = len(boxes)
    inputs = []
    for k, (lo, hi) in enumerate(boxes):
        shape = tuple(grid_shape[k] if i == k else 1 for i in range(nd))
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        inputs += [(lo[:, j].reshape(shape), hi[:, j].reshape(shape)) for j in range(lo.shape[1])]
    rows = tape.shape[0]
    out = GridBounds({}, {}, {}, {}, tape.shape, grid_shape)
    for (flat, _), b in zip(tape.fn.positions, tape.fn(inputs)):
        key = (flat % rows, flat // rows)
        out.lo[key], out.hi[key], out.jump[key], out.undefined[key] = b.lo, b.hi, b.jump, b.undefined
    return out


@lru_cache(maxsize=64)
def _grid_function(serialized: str, what: str) -> IntervalFunction:
    """The IntervalFunction of a serialised tape, read (and compiled) once per process: an
    abstraction bounds the same expressions slab after slab."""
    return IntervalFunction(ca.Function.deserialize(serialized), what)


def _select_min(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.if_else(a <= b, a, b)


def _select_max(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.if_else(a >= b, a, b)


_REBUILD: dict[int, Callable[..., ca.SX]] = {
    ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b, ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: a / b, ca.OP_NEG: lambda a: -a, ca.OP_EXP: ca.exp,
    ca.OP_LOG: ca.log, ca.OP_POW: lambda a, b: a**b, ca.OP_CONSTPOW: ca.constpow,
    ca.OP_SQRT: ca.sqrt, ca.OP_SQ: lambda a: a * a, ca.OP_TWICE: lambda a: 2 * a,
    ca.OP_SIN: ca.sin, ca.OP_COS: ca.cos, ca.OP_TAN: ca.tan, ca.OP_ASIN: ca.asin,
    ca.OP_ACOS: ca.acos, ca.OP_ATAN: ca.atan, ca.OP_LT: lambda a, b: a < b,
    ca.OP_LE: lambda a, b: a <= b, ca.OP_EQ: lambda a, b: a == b,
    ca.OP_NE: lambda a, b: a != b, ca.OP_NOT: ca.logic_not, ca.OP_AND: ca.logic_and,
    ca.OP_OR: ca.logic_or, ca.OP_FLOOR: ca.floor, ca.OP_CEIL: ca.ceil, ca.OP_FABS: ca.fabs,
    ca.OP_SIGN: ca.sign, ca.OP_IF_ELSE_ZERO: lambda c, a: ca.if_else(c, a, 0), ca.OP_ERF: ca.erf,
    ca.OP_FMIN: _select_min, ca.OP_FMAX: _select_max, ca.OP_INV: lambda a: 1 / a,
    ca.OP_SINH: ca.sinh, ca.OP_COSH: ca.cosh, ca.OP_TANH: ca.tanh, ca.OP_ASINH: ca.asinh,
    ca.OP_ACOSH: ca.acosh, ca.OP_ATANH: ca.atanh, ca.OP_ATAN2: ca.atan2,
    ca.OP_EXPM1: ca.expm1, ca.OP_LOG1P: ca.log1p, ca.OP_HYPOT: ca.hypot,
}


def differentiable_form(expr: ca.SX, symbols: ca.SX) -> ca.SX:
    """The same function with fmin/fmax written as if_else selections, for differentiation.

    CasADi differentiates fmax(a, b) as (a>=b)/((a>=b)+(b>=a)); interval evaluation cannot see
    that the denominator is never 0 and bounds it by infinity. The derivative of the selection,
    if_else(a >= b, da, db), is bounded by the hull of the two branches instead, which holds
    the generalised gradient at the kink, so mean-value bounds stay sound.

    Every nonzero constant c is written c * sign(z_0**2 + 1), an exact 1 (as a float and as an
    interval, without a jump) that CasADi cannot fold: differentiation would otherwise fold
    products and sums of constants to the nearest float (d/dy of 0.1*y + 0.7*y would be the
    constant fl(0.8)), and the interval evaluator could not round them outward.
    """
    fn = ca.Function("rebuild", [symbols], [ca.vec(expr)])
    one = ca.sign(symbols[0] ** 2 + 1) if symbols.numel() else ca.SX(1)
    work: dict[int, ca.SX] = {}
    out = [ca.SX(0)] * fn.nnz_out(0)
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        ins, outs = fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_CONST:
            c = fn.instruction_constant(k)
            work[outs[0]] = ca.SX(c) if c == 0 else c * one
        elif op == ca.OP_INPUT:
            work[outs[0]] = symbols[ins[1]]
        elif op == ca.OP_OUTPUT:
            out[outs[1]] = work[ins[0]]
        elif op == ca.OP_ASSIGN:
            work[outs[0]] = work[ins[0]]
        else:
            work[outs[0]] = _REBUILD[op](*[work[i] for i in ins])
    rows, cols = fn.sparsity_out(0).get_triplet()
    dense = ca.SX.zeros(expr.numel(), 1)
    for t, r in enumerate(rows):
        dense[r] = out[t]
    return ca.reshape(dense, expr.shape[0], expr.shape[1])
