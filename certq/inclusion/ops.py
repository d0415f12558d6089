"""The registry of tape operations: everything certq knows about one operation, in one record.

One :class:`Operation` per CasADi operation code that certq can bound, plus the structural
codes of a tape (constants, inputs, outputs, copies) and the selection that the tape reader
fuses from CasADi's two ``if_else_zero`` halves. A record holds the numpy rule and whether it
takes :class:`~certq.inclusion.interval.Flags`, the name of its C twin in
certq/native/interval.c, whether the result may jump or be undefined, whether both rules use
IEEE arithmetic only (then the two evaluators agree bit for bit) and how
:func:`~certq.inclusion.forms.differentiable_form` rebuilds it in SX. The evaluators, the C
code generator, the tape queries and the tests all read this table: supporting a new
operation means adding its rules and one record here. A record without a rule it needs fails
at import.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Callable

import casadi as ca

from certq.inclusion import (arithmetic as ar, elementary as el, float_error as fe,
                             steps as sp)
from certq.inclusion.interval import Pair

SELECT = -1  # the code of a fused if_else node (CasADi's codes are non-negative)
_CASADI_NAMES = {getattr(ca, k): k[3:].lower() for k in dir(ca) if k.startswith("OP_")}


def op_name(op: int) -> str:
    """CasADi's name of an operation code, lower case (``'sin'``, ``'if_else_zero'``)."""
    return _CASADI_NAMES.get(op, f"operation {op}")


@dataclass(frozen=True)
class Operation:
    """One tape operation and every fact certq uses about it.

    ``rule`` is the numpy rule, called with one (lo, hi) pair per operand and, if ``flagged``,
    a Flags it may mark; ``c_rule`` names its twin in certq/native/interval.c. ``jumps``: the
    result may be discontinuous; ``partial``: defined on part of the real line only; ``ieee``:
    both rules use IEEE arithmetic only, no libm. ``rebuild`` writes the operation in SX on
    rebuilt operands. ``structural`` codes carry no rule (the evaluators handle them);
    ``fused`` marks the selection that exists only in certq's tapes; ``selection`` marks
    c ? a : b rules, whose branches' flags count only where they may be taken. ``error`` bounds
    the rounding error of its float evaluation (:mod:`certq.inclusion.float_error`).

    Two facts of the float evaluation, for flagged rules: ``nan_at_inf``, it is NaN at some
    infinite operand though the real map is defined (inf - inf, 0 * inf, sin(inf)), and the
    rule marks ``undefined`` there; ``drops_nan``, it may turn a NaN operand into a number (C's
    fmin, comparisons, a NaN condition taken as true), and the rule reads ``Flags.nan``, holds
    that number and marks ``jump`` where an operand may be NaN.
    """

    opcode: int
    arity: int
    rule: Callable[..., Pair] | None = None
    flagged: bool = False
    c_rule: str | None = None
    error: fe.ErrorRule | None = None
    jumps: bool = False
    partial: bool = False
    ieee: bool = False
    rebuild: Callable[..., ca.SX] | None = None
    structural: bool = False
    fused: bool = False
    selection: bool = False
    nan_at_inf: bool = False
    drops_nan: bool = False

    @property
    def name(self) -> str:
        return "select" if self.fused else op_name(self.opcode)

    def __post_init__(self) -> None:
        if self.structural:
            return
        missing = [what for what, value in (("a numpy rule", self.rule), ("a C rule", self.c_rule),
                                            ("an error rule", self.error),
                                            ("an SX rebuild", self.rebuild or self.fused))
                   if not value]
        if missing:
            raise TypeError(f"operation {self.name!r} is registered without "
                            f"{' and '.join(missing)}")
        if (self.nan_at_inf or self.drops_nan) and not self.flagged:
            raise TypeError(f"operation {self.name!r}: a rule that marks float NaNs takes flags")
        params = len(inspect.signature(self.rule).parameters)
        if params != self.arity + self.flagged:
            raise TypeError(f"operation {self.name!r}: its numpy rule takes {params} arguments, "
                            f"not {self.arity} operands{' and flags' if self.flagged else ''}")


def _structural(opcode: int, arity: int) -> Operation:
    return Operation(opcode, arity, structural=True, ieee=True)


def _select_min(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.if_else(a <= b, a, b)


def _select_max(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.if_else(a >= b, a, b)


_EXACT = dict(ieee=True)  # IEEE arithmetic only
_JUMPS = dict(flagged=True, jumps=True, ieee=True)  # steps, comparisons and logic
_PARTIAL = dict(flagged=True, partial=True)  # libm functions defined on part of the line
_NAN_AT_INF = dict(flagged=True, nan_at_inf=True)  # NaN in floats at some infinite operand
_DROPS_NAN = dict(flagged=True, drops_nan=True)  # may turn a NaN operand into a number
_LOGIC = dict(_JUMPS, drops_nan=True)  # comparisons, logic and selections

_REGISTRY = [
    _structural(ca.OP_CONST, 0), _structural(ca.OP_INPUT, 0), _structural(ca.OP_OUTPUT, 1),
    _structural(ca.OP_ASSIGN, 1),
    # ------------------------------------------------------------------------ arithmetic
    Operation(ca.OP_ADD, 2, ar.add, c_rule="r_add", error=fe.add, rebuild=lambda a, b: a + b,
              **_EXACT, **_NAN_AT_INF),
    Operation(ca.OP_SUB, 2, ar.sub, c_rule="r_sub", error=fe.add, rebuild=lambda a, b: a - b,
              **_EXACT, **_NAN_AT_INF),
    Operation(ca.OP_MUL, 2, ar.mul, c_rule="r_mul", error=fe.mul, rebuild=lambda a, b: a * b,
              **_EXACT, **_NAN_AT_INF),
    Operation(ca.OP_DIV, 2, ar.div, c_rule="r_div", error=fe.div, rebuild=lambda a, b: a / b,
              partial=True, **_EXACT, **_NAN_AT_INF),
    Operation(ca.OP_NEG, 1, ar.neg, c_rule="r_neg", error=fe.exact, rebuild=lambda a: -a,
              **_EXACT),
    Operation(ca.OP_TWICE, 1, ar.twice, c_rule="r_twice", error=fe.twice, rebuild=lambda a: 2 * a,
              **_EXACT),
    Operation(ca.OP_INV, 1, ar.inv, c_rule="r_inv", error=fe.inv, rebuild=lambda a: 1 / a,
              partial=True, flagged=True, **_EXACT),
    Operation(ca.OP_SQ, 1, ar.sq, c_rule="r_sq", error=fe.sq, rebuild=lambda a: a * a, **_EXACT),
    Operation(ca.OP_FABS, 1, ar.fabs, c_rule="r_fabs", error=fe.exact, rebuild=ca.fabs, **_EXACT),
    Operation(ca.OP_FMIN, 2, ar.fmin, c_rule="r_fmin", error=fe.lipschitz_max, rebuild=_select_min,
              **_EXACT, **_DROPS_NAN),
    Operation(ca.OP_FMAX, 2, ar.fmax, c_rule="r_fmax", error=fe.lipschitz_max, rebuild=_select_max,
              **_EXACT, **_DROPS_NAN),
    # -------------------------------------------------------------- elementary functions
    Operation(ca.OP_SQRT, 1, el.sqrt, c_rule="r_sqrt", error=fe.sqrt, rebuild=ca.sqrt,
              flagged=True, partial=True, **_EXACT),
    Operation(ca.OP_EXP, 1, el.exp, c_rule="r_exp", error=fe.exp, rebuild=ca.exp),
    Operation(ca.OP_EXPM1, 1, el.expm1, c_rule="r_expm1", error=fe.expm1, rebuild=ca.expm1),
    Operation(ca.OP_LOG, 1, el.log, c_rule="r_log", error=fe.log, rebuild=ca.log, **_PARTIAL),
    Operation(ca.OP_LOG1P, 1, el.log1p, c_rule="r_log1p", error=fe.log1p, rebuild=ca.log1p,
              **_PARTIAL),
    Operation(ca.OP_ASIN, 1, el.asin, c_rule="r_asin", error=fe.asin_acos, rebuild=ca.asin,
              **_PARTIAL),
    Operation(ca.OP_ACOS, 1, el.acos, c_rule="r_acos", error=fe.asin_acos, rebuild=ca.acos,
              **_PARTIAL),
    Operation(ca.OP_ATAN, 1, el.atan, c_rule="r_atan", error=fe.atan_asinh, rebuild=ca.atan),
    Operation(ca.OP_SINH, 1, el.sinh, c_rule="r_sinh", error=fe.sinh, rebuild=ca.sinh),
    Operation(ca.OP_COSH, 1, el.cosh, c_rule="r_cosh", error=fe.cosh, rebuild=ca.cosh),
    Operation(ca.OP_TANH, 1, el.tanh, c_rule="r_tanh", error=fe.tanh, rebuild=ca.tanh),
    Operation(ca.OP_ASINH, 1, el.asinh, c_rule="r_asinh", error=fe.atan_asinh, rebuild=ca.asinh),
    Operation(ca.OP_ACOSH, 1, el.acosh, c_rule="r_acosh", error=fe.acosh, rebuild=ca.acosh,
              **_PARTIAL),
    Operation(ca.OP_ATANH, 1, el.atanh, c_rule="r_atanh", error=fe.atanh, rebuild=ca.atanh,
              **_PARTIAL),
    Operation(ca.OP_ERF, 1, el.erf, c_rule="r_erf", error=fe.erf, rebuild=ca.erf),
    Operation(ca.OP_HYPOT, 2, el.hypot, c_rule="r_hypot", error=fe.hypot, rebuild=ca.hypot,
              **_DROPS_NAN),
    # Integer exponents are taken by cases (the C code generator calls r_powi for them).
    Operation(ca.OP_POW, 2, el.pow_, c_rule="r_pow", error=fe.power, rebuild=lambda a, b: a**b,
              drops_nan=True, **_PARTIAL),
    Operation(ca.OP_CONSTPOW, 2, el.pow_, c_rule="r_pow", error=fe.power, rebuild=ca.constpow,
              drops_nan=True, **_PARTIAL),
    Operation(ca.OP_SIN, 1, el.sin, c_rule="r_sin", error=fe.sin_cos, rebuild=ca.sin,
              **_NAN_AT_INF),
    Operation(ca.OP_COS, 1, el.cos, c_rule="r_cos", error=fe.sin_cos, rebuild=ca.cos,
              **_NAN_AT_INF),
    Operation(ca.OP_TAN, 1, el.tan, c_rule="r_tan", error=fe.tan, rebuild=ca.tan, nan_at_inf=True,
              **_PARTIAL),
    Operation(ca.OP_ATAN2, 2, el.atan2, c_rule="r_atan2", error=fe.atan2, rebuild=ca.atan2,
              flagged=True, jumps=True),
    # ------------------------------------------------------------ steps, logic, selection
    Operation(ca.OP_FLOOR, 1, sp.floor, c_rule="r_floor", error=fe.width_only, rebuild=ca.floor,
              **_JUMPS),
    Operation(ca.OP_CEIL, 1, sp.ceil, c_rule="r_ceil", error=fe.width_only, rebuild=ca.ceil,
              **_JUMPS),
    Operation(ca.OP_SIGN, 1, sp.sign, c_rule="r_sign", error=fe.width_only, rebuild=ca.sign,
              **_JUMPS),
    Operation(ca.OP_LT, 2, sp.lt, c_rule="r_lt", error=fe.width_only, rebuild=lambda a, b: a < b,
              **_LOGIC),
    Operation(ca.OP_LE, 2, sp.le, c_rule="r_le", error=fe.width_only, rebuild=lambda a, b: a <= b,
              **_LOGIC),
    Operation(ca.OP_EQ, 2, sp.eq, c_rule="r_eq", error=fe.width_only, rebuild=lambda a, b: a == b,
              **_LOGIC),
    Operation(ca.OP_NE, 2, sp.ne, c_rule="r_ne", error=fe.width_only, rebuild=lambda a, b: a != b,
              **_LOGIC),
    Operation(ca.OP_NOT, 1, sp.not_, c_rule="r_not", error=fe.width_only, rebuild=ca.logic_not,
              **_LOGIC),
    Operation(ca.OP_AND, 2, sp.and_, c_rule="r_and", error=fe.width_only, rebuild=ca.logic_and,
              **_LOGIC),
    Operation(ca.OP_OR, 2, sp.or_, c_rule="r_or", error=fe.width_only, rebuild=ca.logic_or,
              **_LOGIC),
    Operation(ca.OP_IF_ELSE_ZERO, 2, sp.if_else_zero, c_rule="r_select", error=fe.if_else_zero,
              selection=True, rebuild=lambda c, a: ca.if_else(c, a, 0), **_LOGIC),
    Operation(SELECT, 3, sp.select, c_rule="r_select", error=fe.select, fused=True, selection=True,
              **_LOGIC),
]
OPERATIONS: dict[int, Operation] = {o.opcode: o for o in _REGISTRY}
if len(OPERATIONS) != len(_REGISTRY):
    raise TypeError("an operation code is registered twice")
_BY_NAME = {o.name: o.opcode for o in _REGISTRY}

SUPPORTED_OPS = frozenset(o.opcode for o in _REGISTRY if not o.fused)
STRUCTURAL_OPS = frozenset(o.opcode for o in _REGISTRY if o.structural)
JUMP_OPS = frozenset(o.opcode for o in _REGISTRY if o.jumps)
PARTIAL_OPS = frozenset(o.opcode for o in _REGISTRY if o.partial)


def code(name: str) -> int:
    """The code of a registered operation by its name (``code('add')``); a KeyError for an
    operation certq does not know."""
    return _BY_NAME[name]
