"""The validated map's tape is RK4 itself in real arithmetic: CasADi folds no constant into a
rounded one, so the proven bound rho covers the map the abstraction encloses.

Folding had made a constant rate's stages one rounded float (3 * 0.9 as 2.7000000000000006)
and h / 2 * (a * x) a rounded coefficient: an ulp of those terms beyond rho, and a missed
exact successor where rho is ulp-sized. The referee is the tape evaluated in Fractions.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import mpmath
import numpy as np
import pytest

import certq

_EXACT = {ca.OP_ADD: lambda a, b: a + b, ca.OP_SUB: lambda a, b: a - b,
          ca.OP_MUL: lambda a, b: a * b, ca.OP_DIV: lambda a, b: a / b,
          ca.OP_NEG: lambda a: -a, ca.OP_TWICE: lambda a: 2 * a, ca.OP_SQ: lambda a: a * a,
          ca.OP_INV: lambda a: 1 / a, ca.OP_SIGN: lambda a: Fraction((a > 0) - (a < 0))}


def tape_in_fractions(model: certq.Model, x: list[float]) -> list[Fraction]:
    """The model's next state at x (w = 0) with every operation of its tape exact."""
    fn = ca.Function("map", [model.x, model.u, model.w], [model.next_state])
    args = [[Fraction(v) for v in x], [Fraction(0)] * model.m, [Fraction(0)] * model.p]
    work, out = {}, [None] * fn.nnz_out(0)
    for k in range(fn.n_instructions()):
        op, ins, outs = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_CONST:
            work[outs[0]] = Fraction(fn.instruction_constant(k))
        elif op == ca.OP_INPUT:
            work[outs[0]] = args[ins[0]][ins[1]]
        elif op == ca.OP_OUTPUT:
            out[outs[1]] = work[ins[0]]
        elif op == ca.OP_ASSIGN:
            work[outs[0]] = work[ins[0]]
        else:
            work[outs[0]] = _EXACT[op](*[work[i] for i in ins if i >= 0][:1 if op in (
                ca.OP_NEG, ca.OP_TWICE, ca.OP_SQ, ca.OP_INV, ca.OP_SIGN) else 2])
    return out


def rk4_in_fractions(f, x: list[Fraction], h: Fraction, k: int) -> list[Fraction]:
    for _ in range(k):
        k1 = f(x)
        k2 = f([a + h / 2 * b for a, b in zip(x, k1)])
        k3 = f([a + h / 2 * b for a, b in zip(x, k2)])
        k4 = f([a + h * b for a, b in zip(x, k3)])
        x = [a + h * (b1 + 2 * b2 + 2 * b3 + b4) / 6
             for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


def _model(rhs, box, dt: float, k: int) -> certq.Model:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return certq.Model(x, u, ca.vertcat(*rhs(x, u)), box, ([0.0], [0.0]), dt=dt, substeps=k,
                       integrator="validated")


CASES = [  # dx/dt in SX and in Fractions, the state box, dt, substeps
    (lambda x, u: (0.9 + 0 * u, x[0]), lambda z: [Fraction(0.9), z[0]],
     ([-2.7, -10.0], [2.7, 10.0]), 3.0, 1),
    (lambda x, u: (0.7 * x[0] + 0 * u, -0.3 * x[1] + 0.1),
     lambda z: [Fraction(0.7) * z[0], Fraction(-0.3) * z[1] + Fraction(0.1)],
     ([0.5, 0.5], [1.0, 1.0]), 1e-6, 2),
    (lambda x, u: (x[1] + 0 * u, -9.81 * x[0] - 0.1 * x[1] + 0.37),
     lambda z: [z[1], Fraction(-9.81) * z[0] - Fraction(0.1) * z[1] + Fraction(0.37)],
     ([-1.0, -1.0], [1.0, 1.0]), 0.05, 4),
]


@pytest.mark.parametrize("case", range(len(CASES)))
def test_the_tape_is_rk4_in_exact_arithmetic(case: int) -> None:
    rhs, exact_rhs, box, dt, k = CASES[case]
    model = _model(rhs, box, dt, k)
    h = Fraction(dt / model.substeps)
    for x in ([box[0][0], box[1][1]], [0.3, -0.7], [box[1][0], box[0][1]]):
        assert tape_in_fractions(model, x) == rk4_in_fractions(
            exact_rhs, [Fraction(v) for v in x], h, model.substeps)


def test_a_constant_rate_keeps_its_exact_successor() -> None:
    """x0' = 0.9 over dt = 3 from x0 = -2.7: the solution is 3 * fl(0.9) - 2.7 = -1.1e-16, in
    the cell just below 0, which every method's successor set of the corner's cell holds."""
    model = _model(*[CASES[0][i] for i in (0, 2, 3, 4)][:1], CASES[0][2], 3.0, 1)
    with mpmath.workdps(40):
        phi0 = float(mpmath.mpf(-2.7) + 3 * mpmath.mpf(0.9))
    assert phi0 == float(Fraction(-2.7) + 3 * Fraction(0.9)) < 0
    for method in ("interval", "jacobian", "hybrid"):
        abst = certq.abstract(model, cells=(2000, 1), enclosure=method, input_values=[[0.0]])
        cell = abst.cell_of(np.array([[phi0, 0.0]]))[0]
        assert cell in abst.successors(0, 0), method


@pytest.mark.parametrize("a, dt, k", [(1.3, 1e-5, 1), (0.7, 1e-6, 1), (-0.3, 3e-6, 1),
                                      (3.0, 1e-6, 2)])
def test_slow_linear_flows_stay_within_rho(a: float, dt: float, k: int) -> None:
    """x' = a x with a x h tiny, where rho is a few ulps of the map: the exact solution stays
    within rho of the tape's real map (mpmath's exp at 60 digits)."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    model = certq.Model(x, u, a * x + 0 * u, ([0.5], [1.0]), ([0.0], [0.0]), dt=dt,
                        substeps=k, integrator="validated")
    fn = ca.Function("map", [model.x, model.u, model.w], [model.next_state])
    with mpmath.workdps(60):
        for x0 in np.linspace(0.5, 1.0, 9):
            got = tape_in_fractions(model, [x0])[0]
            phi = mpmath.mpf(x0) * mpmath.exp(mpmath.mpf(a) * mpmath.mpf(dt))
            gap = abs(phi - mpmath.mpf(got.numerator) / got.denominator)
            assert gap <= mpmath.mpf(model.integration_error[0]), (x0, gap)
    assert fn.n_instructions() > 0


def test_a_loose_bound_at_the_most_substeps_is_said(monkeypatch) -> None:
    """A fast oscillation whose bound stays large at the most substeps tried is accepted (the
    bound holds) with a warning that the successor sets will be that much wider."""
    from certq.model import validated

    monkeypatch.setattr(validated, "MAX_SUBSTEPS", 64)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    with pytest.warns(RuntimeWarning, match="more than 1e-05 of the state box's width"):
        model = certq.Model(x, u, ca.vertcat(100 * x[1], -100 * x[0] + u), ([-1, -1], [1, 1]),
                            ([0.0], [0.0]), dt=0.3, substeps=4, integrator="validated")
    assert model.substeps == 64 and np.all(model.integration_error > 1e-5 * 2)
