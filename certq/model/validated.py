"""The validated integrator: the RK4 map over dt and a proven bound on its distance to the flow.

``Model(..., dt=..., integrator="validated")`` keeps the per-cell tape of RK4 (written with an
exact 1/6, so that its real map is RK4 with step h = fl(dt / k)) and proves, once per model,
a radius rho with |phi(dt; x, u, w) - RK4(x, u, w)|_i <= rho_i for every start x in the state
box, every u of the input box and every w of the disturbance box, held over the period. The
model then adds a bounded input e in [-rho, rho] to the map (a disturbance to every later
stage), so that each enclosure method's successor set holds the exact solution. The proof,
per substep j from the start box Z_j (docs/theory.md, "Validated integration"):

1. a-priori enclosure: a box B_j with Z_j + [0, h'] f(B_j) within B_j and f Lipschitz on B_j
   (Picard-Lindeloef; h' >= h + |dt - k h|): every solution from Z_j stays in B_j over [0, h'];
2. local error: RK4 has order 4, so phi(h; z) - RK4(h; z) = h^5 / 5! (f^[5](phi(th; z)) -
   d^5/ds^5 RK4(s; z) at s = th) for some t in (0, 1), bounded by r_j from interval evaluations
   of the Lie derivative f^[5] over B_j and of the fifth s-derivative of RK4 over Z_j x [0, h];
   Z_{j+1} = B_j met with RK4(Z_j) + [-r_j, r_j];
3. composition: the solution after k substeps is G(x, e*), G(x, e) being k RK4 substeps with
   e_j added after substep j and e*_j the true local errors, so by the mean value theorem its
   distance to G(x, 0) = RK4^k(x) is at most sum_j |RK4'_{k-1}| ... |RK4'_{j+1}| r_j, each
   Jacobian bounded over boxes that hold the iterates with any part t e* of the errors; plus
   |dt - k h| sup |f| over B_{k-1} for the rounding of h.

The state box is cut into up to :data:`PIECES` boxes, each carried through the substeps on its
own. The substeps are doubled (from ``substeps``) until the a-priori enclosures exist and rho
is at most :data:`TOLERANCE` of the state box's width, up to :data:`MAX_SUBSTEPS`; dynamics with
an operation that is not smooth (if_else, comparisons, fmin, fmax, fabs, floor, ...) are refused.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from fractions import Fraction
from typing import Callable

import casadi as ca
import numpy as np

from certq.inclusion import IntervalFunction, differentiable_form, down, may_jump, tape_ops, up

TOLERANCE = 1e-5
"""rho_i at most this share of the state box's width in dimension i stops the step doubling."""
MAX_SUBSTEPS = 1024
"""The most RK4 substeps per period the step control tries before it refuses the model."""
PIECES = 4096
"""The most boxes the state box is cut into for the a-priori enclosures and the bound."""
_TRIES = 12  # inflations of a candidate a-priori enclosure before the substep is halved
_NOT_SMOOTH = frozenset({ca.OP_FABS, ca.OP_FMIN, ca.OP_FMAX})

Bounds = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class ValidatedMap:
    """The RK4 map plus the error input, its symbols and bound, and the substeps used."""

    next_state: ca.SX
    error: ca.SX
    radius: np.ndarray
    substeps: int


def rk4_map(rhs: Callable, z: ca.SX, held: tuple, h: object, substeps: int) -> ca.SX:
    """``substeps`` RK4 steps of length h (an SX that is not a constant) with the 1/6 an exact
    division, so that the tape's real map is RK4 itself.

    CasADi folds constants as it builds an expression, each to the nearest float: with h a
    float, ``h / 2 * (c * y)`` becomes ``fl(h c / 2) * y``, and the stages of a constant rate
    sum to one rounded constant, so the tape's real map would differ from RK4 by an ulp of
    those terms, which the remainder bound does not cover. h must be a symbol, or the float
    times an exact 1 that is not a constant, and rhs's constants written likewise
    (:func:`certq.inclusion.differentiable_form`)."""
    for _ in range(substeps):
        k1 = rhs(z, *held)
        k2 = rhs(z + h / 2 * k1, *held)
        k3 = rhs(z + h / 2 * k2, *held)
        k4 = rhs(z + h * k3, *held)
        z = z + (h * (k1 + 2 * k2 + 2 * k3 + k4)) / 6
    return z


def check_smooth(f: ca.SX, symbols: ca.SX) -> None:
    """Refuse dynamics whose tape has an operation that may jump or lose smoothness: the
    remainder of step 2 needs f five times differentiable along every solution."""
    if may_jump(f, symbols) or tape_ops(f, symbols) & _NOT_SMOOTH:
        raise ValueError("integrator='validated' needs smooth dynamics, but dx/dt uses a "
                         "comparison, if_else, floor, sign, fmin, fmax, fabs or atan2, where "
                         "the solution's Taylor remainder has no bound; rewrite it smoothly or "
                         "use integrator='rk4' (guarantees about the RK4 map)")


class _Tapes:
    """Interval evaluators, made once per model, of f, its Jacobian in x and its Lie derivative
    f^[5], and of one RK4 step of length s, its Jacobian in x and its fifth derivative in s, as
    functions of (x, u, w) (and s)."""

    def __init__(self, f: ca.SX, x: ca.SX, held: ca.SX) -> None:
        z = ca.vertcat(x, held)
        s = ca.SX.sym("s")
        zs = ca.vertcat(z, s)
        step = rk4_map(ca.Function("rhs", [x, held], [f]), x, (held,), s, 1)
        self.f = _evaluator(f, [z], "dx/dt")
        self.fx = _evaluator(ca.jacobian(differentiable_form(f, z), x), [z], "d(dx/dt)/dx")
        self.lie = _evaluator(_lie_derivative(f, x, held, 5), [z], "f^[5]")
        self.rk4 = _evaluator(_derivative(step, s, zs, 5), [zs], "d^5/ds^5 RK4")
        self.step = _evaluator(step, [zs], "the RK4 step")
        self.jacobian = _evaluator(ca.jacobian(differentiable_form(step, zs), x), [zs],
                                   "the RK4 step's Jacobian")


def _lie_derivative(f: ca.SX, x: ca.SX, held: ca.SX, order: int) -> ca.SX:
    """f^[order] with f^[1] = f and f^[k+1] = (d f^[k] / dx) f, each step differentiated in
    the form whose constants differentiation cannot fold (:func:`differentiable_form`)."""
    z = ca.vertcat(x, held)
    f = differentiable_form(f, z)
    d = f
    for _ in range(order - 1):
        d = ca.jtimes(differentiable_form(d, z), x, f)
    return d


def _derivative(expr: ca.SX, s: ca.SX, symbols: ca.SX, order: int) -> ca.SX:
    """The order-th derivative of expr in the scalar s."""
    for _ in range(order):
        expr = ca.jacobian(differentiable_form(expr, symbols), s)
    return expr


def _evaluator(expr: ca.SX, inputs: list[ca.SX], what: str) -> IntervalFunction:
    """An interval evaluator of ``expr``, by numpy: the bound is proven once per model, and
    compiling its long tapes (the fifth derivatives) would take far longer than evaluating
    them (the pendulum: 18 s against 0.6 s on an empty cache)."""
    fn = ca.Function("v", [ca.vertcat(*inputs)], [ca.densify(ca.vec(expr))])
    return IntervalFunction(fn, what, backend="numpy")


def _evaluate(fn: IntervalFunction, boxes: list[Bounds], count: int) -> Bounds:
    """(lo, hi), each (outputs, count), of fn over the boxes (one pair per scalar input);
    NaN bounds where the value may be undefined, so that no comparison accepts them."""
    out = fn(boxes)
    lo = np.stack([np.broadcast_to(b.lo, (count,)) for b in out]).astype(float)
    hi = np.stack([np.broadcast_to(b.hi, (count,)) for b in out]).astype(float)
    bad = np.stack([np.broadcast_to(b.undefined, (count,)) for b in out])
    bad |= ~np.isfinite(lo) | ~np.isfinite(hi)
    return np.where(bad, np.nan, lo), np.where(bad, np.nan, hi)


def _pairs(lo: np.ndarray, hi: np.ndarray) -> list[Bounds]:
    return [(lo[i], hi[i]) for i in range(len(lo))]


def _magnitude(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """sup |v| over [lo, hi]; inf where a bound is NaN (no bound)."""
    mag = np.maximum(np.abs(lo), np.abs(hi))
    return np.where(np.isnan(mag), np.inf, mag)


def _time_hull(Z: Bounds, F: Bounds, h: float) -> Bounds:
    """Z + [0, h] F, rounded outwards."""
    return (down(Z[0] + np.minimum(0.0, down(h * F[0]))),
            up(Z[1] + np.maximum(0.0, up(h * F[1]))))


def apriori(tapes: _Tapes, Z: Bounds, held: list[Bounds], h: float) -> Bounds | None:
    """Boxes B (n, count) with Z + [0, h] f(B) within B, for every start box Z, or None when
    none was found for some box: then every solution from Z stays in B over [0, h]."""
    count = Z[0].shape[1]
    B = _time_hull(Z, _evaluate(tapes.f, _pairs(*Z) + held, count), h)
    for _ in range(_TRIES):
        with np.errstate(invalid="ignore"):
            # B is only a candidate, rounded to nearest: any floats will do, since the check
            # below proves Z + [0, h] f(B) within C within B (C rounded outwards), and B's
            # inflation by pad >= 2^-30 |B| moves it by far more than an ulp.
            pad = 0.1 * (B[1] - B[0]) + 2.0 ** -30 * (1.0 + np.maximum(abs(B[0]), abs(B[1])))
            B = (B[0] - pad, B[1] + pad)
            C = _time_hull(Z, _evaluate(tapes.f, _pairs(*B) + held, count), h)
            inside = (C[0] >= B[0]) & (C[1] <= B[1])
        if np.all(inside):  # and f is Lipschitz on B: its Jacobian is bounded there
            lipschitz = _evaluate(tapes.fx, _pairs(*B) + held, count)
            return C if np.all(np.isfinite(lipschitz[0]) & np.isfinite(lipschitz[1])) else None
        if not np.all(np.isfinite(C[0]) & np.isfinite(C[1])):
            return None
        B = (np.minimum(B[0], C[0]), np.maximum(B[1], C[1]))
    return None


def local_errors(tapes: _Tapes, Z: Bounds, B: Bounds, held: list[Bounds], h: float) -> np.ndarray:
    """Radii r (n, count): |phi(h; z) - RK4(h; z)| <= r for z in Z, given the a-priori
    enclosure B (Lagrange remainder of order 5 of phi - RK4, whose first four derivatives in
    the step length vanish at 0)."""
    count = Z[0].shape[1]
    lie = _evaluate(tapes.lie, _pairs(*B) + held, count)
    rk4 = _evaluate(tapes.rk4, _pairs(*Z) + held + [(np.float64(0.0), np.float64(h))], count)
    return remainder(h, lie, rk4)


def remainder(h: float, lie: Bounds, rk4: Bounds) -> np.ndarray:
    """h^5 / 5! sup |l - s| over l in [lie] and s in [rk4], rounded up (inf where a bound
    is NaN). The differences are rounded to nearest: each up() below adds more than 2^-54 of
    its normal result (or half the least subnormal), together more than the 2^-53 that
    rounding a normal difference to nearest may lose; a subnormal difference is exact."""
    with np.errstate(invalid="ignore"):
        diff = _magnitude(lie[0] - rk4[1], lie[1] - rk4[0])
    factor = up(float(Fraction(h) ** 5 / 120))
    return up(factor * diff)


def _perturbed(tapes: _Tapes, Zt: Bounds, held: list[Bounds], h: float, r: np.ndarray
               ) -> tuple[Bounds, np.ndarray]:
    """The boxes that hold RK4(z) + t e for z in Zt, |e| <= r and t in [0, 1], and sup |M'| over
    Zt (n, n, count), M' the Jacobian of the RK4 step: the natural interval image met with the
    mean-value form around the boxes' centres."""
    n, count = Zt[0].shape
    held = held + [(np.float64(h), np.float64(h))]
    jac = _magnitude(*_evaluate(tapes.jacobian, _pairs(*Zt) + held, count))
    jac = jac.reshape(n, n, count).transpose(1, 0, 2)  # vec() is column-major
    image = _evaluate(tapes.step, _pairs(*Zt) + held, count)
    c, rad = centre(Zt)
    at_c = _evaluate(tapes.step, _pairs(c, c) + held, count)
    return mean_value_box(image, at_c, _product(jac, rad[:, None])[:, 0], r), jac


def centre(Z: Bounds) -> tuple[np.ndarray, np.ndarray]:
    """A float c near the middle of each box and a radius rad, rounded up, with
    [c - rad, c + rad] holding the box."""
    c = Z[0] + (Z[1] - Z[0]) / 2
    return c, up(np.maximum(c - Z[0], Z[1] - c))


def mean_value_box(image: Bounds, at_c: Bounds, spread: np.ndarray, r: np.ndarray) -> Bounds:
    """The interval image met with the mean-value box at_c + [-spread, spread], widened by
    r, rounded outwards."""
    with np.errstate(invalid="ignore"):
        lo = np.maximum(image[0], down(at_c[0] - spread))
        hi = np.minimum(image[1], up(at_c[1] + spread))
    return down(lo - r), up(hi + r)


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b per box for nonnegative (n, n, count) a and (n, q, count) b, rounded up; a zero
    factor gives zero next to inf."""
    out = np.zeros((a.shape[0], b.shape[1], a.shape[2]))
    for m in range(a.shape[1]):
        with np.errstate(invalid="ignore"):
            term = np.where((a[:, m, None] == 0) | (b[None, m] == 0), 0.0,
                            a[:, m, None] * b[None, m])
        out = up(out + term)
    return out


def _pieces(lo: np.ndarray, hi: np.ndarray) -> Bounds:
    """The state box cut into up to PIECES boxes, as (n, count) arrays."""
    n = lo.size
    q = max(1, int(math.floor(PIECES ** (1.0 / n) + 1e-9)))
    edges = [np.linspace(a, b, q + 1) for a, b in zip(lo, hi)]
    for e, a, b in zip(edges, lo, hi):
        e[0], e[-1] = a, b
    idx = np.stack(np.meshgrid(*[np.arange(q)] * n, indexing="ij")).reshape(n, -1)
    return (np.stack([edges[i][idx[i]] for i in range(n)]),
            np.stack([edges[i][idx[i] + 1] for i in range(n)]))


def _radius(tapes: _Tapes, dt: float, k: int, box: Bounds, held: list[Bounds],
            periods: int) -> np.ndarray | None:
    """rho (n,) for k substeps over every period of a transition, or None where an a-priori
    enclosure was not found or a bound is not finite."""
    h, slack, h_apriori = substep(dt, k)
    Z = _pieces(*box)
    n, count = Z[0].shape
    best = np.zeros(n)
    for _ in range(periods):
        Zt, radii, jacobians = Z, [], []
        for _ in range(k):
            B = apriori(tapes, Z, held, h_apriori)
            if B is None:
                return None
            radii.append(local_errors(tapes, Z, B, held, h))
            Zt, jac = _perturbed(tapes, Zt, held, h, radii[-1])
            jacobians.append(jac)
            # phi(h; Z) lies in B and in RK4(Z) + [-r, r], within Zt (Z within Zt throughout).
            Z = (np.maximum(B[0], Zt[0]), np.minimum(B[1], Zt[1]))
        # |dG/de_j| <= |M'_{k-1}| ... |M'_{j+1}| entrywise, M'_l over the boxes Zt of step l.
        total = error_sum(radii, jacobians)
        if slack:  # phi(dt) - phi(k h) lies in [-slack, slack] f(B), B of the last substep
            total, Z = with_drift(total, Z, slack, _evaluate(tapes.f, _pairs(*B) + held, count))
        if not np.all(np.isfinite(total)):
            return None
        best = np.maximum(best, total.max(axis=1))
    return best


def substep(dt: float, k: int) -> tuple[float, float, float]:
    """h = fl(dt / k), the slack |dt - k h| and h' >= h + slack, rounded up. The slack is a
    float, not rounded: as 0 < h <= dt, dt is an integer multiple of the spacing 2^e of h, so
    dt - k h is one too, and |dt - k h| <= k 2^e / 2 makes it N 2^e with |N| <= k / 2 < 2^53."""
    h = dt / k
    slack = float(abs(Fraction(dt) - k * Fraction(h)))
    return h, slack, (up(h + slack) if slack else h)


def error_sum(radii: list[np.ndarray], jacobians: list[np.ndarray]) -> np.ndarray:
    """sum_j |M'_{k-1}| ... |M'_{j+1}| r_j (n, count), rounded up, for the radii r_j and the
    Jacobian bounds M'_j of the k substeps."""
    n, count = radii[0].shape
    total, P = np.zeros((n, count)), np.broadcast_to(np.eye(n)[:, :, None], (n, n, count))
    for r, jac in zip(radii[::-1], jacobians[::-1]):
        total = up(total + _product(P, r[:, None])[:, 0])
        P = _product(P, jac)
    return total


def with_drift(total: np.ndarray, Z: Bounds, slack: float, F: Bounds
               ) -> tuple[np.ndarray, Bounds]:
    """total + d and the boxes Z widened by d, rounded outwards, d = slack sup |F|: the
    solution's move over the time |dt - k h| with velocities in F."""
    drift = up(slack * _magnitude(*F))
    return up(total + drift), (down(Z[0] - drift), up(Z[1] + drift))


def validated_map(f: ca.SX, x: ca.SX, held: ca.SX, dt: float, substeps: int, box: Bounds,
                  held_box: Bounds, periods: int) -> ValidatedMap:
    """The RK4 map of dx/dt = f(x, held) plus an error input e, and rho: for every x of the
    state box ``box`` and every value of ``held`` (u, then w) in ``held_box``, the solution at
    dt is RK4(x) + e for some e with |e_i| <= rho_i, in each of ``periods`` periods."""
    check_smooth(f, ca.vertcat(x, held))
    tapes = _Tapes(differentiable_form(f, ca.vertcat(x, held)), x, held)
    held_boxes = [(np.float64(a), np.float64(b)) for a, b in zip(*held_box)]
    width = box[1] - box[0]
    k = substeps
    while True:
        radius = _radius(tapes, dt, k, box, held_boxes, periods)
        if radius is not None and (np.all(radius <= TOLERANCE * width) or 2 * k > MAX_SUBSTEPS):
            break
        if 2 * k > MAX_SUBSTEPS:
            raise ValueError(
                f"integrator='validated': no a-priori enclosure of the solution, or no finite "
                f"bound of its remainder, was found over a substep of {dt / k:g} s ({k} "
                f"substeps of dt={dt:g}) for every start in the state box: the solution may "
                f"leave the region where dx/dt is defined and smooth, or grow too fast; shrink "
                f"dt or the state box, or use integrator='rk4'")
        k *= 2
    if np.any(radius > TOLERANCE * width):
        warnings.warn(f"integrator='validated': at {k} substeps (the most tried) the bound of "
                      f"the integration error, {radius.tolist()}, is more than {TOLERANCE:g} "
                      f"of the state box's width {width.tolist()}: the successor sets will be "
                      f"that much wider; shrink dt or the state box", RuntimeWarning,
                      stacklevel=3)
    e = ca.SX.sym("e", x.numel())
    radius.setflags(write=False)
    return ValidatedMap(_unfolded_rk4(f, x, held, e, dt / k, k) + e, e, radius, k)


def _unfolded_rk4(f: ca.SX, x: ca.SX, held: ca.SX, e: ca.SX, h: float, k: int) -> ca.SX:
    """k RK4 steps of length h whose tape is RK4 in real arithmetic (:func:`rk4_map`): f's
    constants and h times one = sign(e_0^2 + 1), an exact 1 CasADi cannot fold. It depends on
    the error symbol e, on the grid's input axis, so that no part of f that depends on the
    inputs alone comes to depend on a state axis (the interval evaluation of a grid computes a
    node over the axes it depends on)."""
    symbols = ca.vertcat(e, x, held)  # differentiable_form's exact 1 is sign(e_0^2 + 1)
    rhs = ca.Function("rhs", [x, held, e], [differentiable_form(f, symbols)])
    return rk4_map(rhs, x, (held, e), h * ca.sign(e[0] ** 2 + 1), k)
