"""Questions about a tape and a rewritten form of it, answered from the operation registry.

:func:`tape_ops` lists a tape's operation codes, :func:`may_jump` and :func:`may_be_undefined`
say whether one of them may be discontinuous or has a restricted domain, and
:func:`differentiable_form` rebuilds an expression operation by operation so that its
derivatives can be bounded soundly.
"""

from __future__ import annotations

import casadi as ca

from certq.inclusion.ops import JUMP_OPS, OPERATIONS, PARTIAL_OPS


def tape_ops(expr: ca.SX, symbols: ca.SX) -> frozenset[int]:
    """The set of operation codes in the tape of ``expr`` as a function of ``symbols``."""
    fn = ca.Function("ops", [symbols], [expr])
    return frozenset(fn.instruction_id(k) for k in range(fn.n_instructions()))


def may_jump(expr: ca.SX, symbols: ca.SX) -> bool:
    """Whether the tape has an operation that can make it discontinuous."""
    return bool(tape_ops(expr, symbols) & JUMP_OPS)


def may_be_undefined(expr: ca.SX, symbols: ca.SX) -> bool:
    """Whether the tape has an operation with a restricted domain."""
    return bool(tape_ops(expr, symbols) & PARTIAL_OPS)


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
            work[outs[0]] = OPERATIONS[op].rebuild(*[work[i] for i in ins])
    rows, cols = fn.sparsity_out(0).get_triplet()
    dense = ca.SX.zeros(expr.numel(), 1)
    for t, r in enumerate(rows):
        dense[r] = out[t]
    return ca.reshape(dense, expr.shape[0], expr.shape[1])
