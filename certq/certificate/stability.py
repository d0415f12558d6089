"""Lipschitz recursion of the Q-function (paper Eq. 20) and its stability LMI (Theorem 6).

Eq. 20 of the paper, written as a linear iteration on the pair (L_x, L_u), reads

    [L_x; L_u]^(k) = gamma * M @ [L_x; L_u]^(k-1) + [L_gx; L_gu],
    M = [[L_fx, L_A*L_fx], [L_fu, L_A*L_fu]] = [L_fx; L_fu] @ [1, L_A].

M has rank one, so its eigenvalues are 0 and L_fx + L_A*L_fu: the recursion converges iff
gamma * (L_fx + L_A*L_fu) < 1 (gamma*L_fx < 1 when L_A = 0). Theorem 6 certifies this with
a Lyapunov LMI, solved here by :func:`solve_lmi`. The matrix printed in Eq. 37 is not M;
:func:`paper_eq37_matrix` keeps it only to document that erratum.

All Lipschitz constants are nonnegative and may be ``math.inf``. Products follow the
convention ``0 * inf = 0``: a coefficient that is exactly zero removes its term, so an
infinite constant never turns into nan. The matrix M and the limit are upper bounds of the
exact ones (every product and sum rounds up, certq.certificate.rounding): the a-priori bound
takes its Lipschitz constant of the value function from the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from certq._checks import check_count, check_gamma, check_lipschitz
from certq.certificate.rounding import add_up, div_up, mul_up
from certq.inclusion import down

LMI_MARGIN = 0.5
"""Decision margin of :func:`solve_lmi`, relative to the normalisation P >= I.

The SDP asks for P >= I and P - gamma^2 M^T P M >= I (no loss: the strict LMI is
homogeneous in P); numpy must then confirm, in the balanced coordinates of solve_lmi,
eig(P) >= LMI_MARGIN and eig(P - gamma^2 M^T P M) >= LMI_MARGIN. Half the requested margin
absorbs Clarabel's residuals (~1e-8 relative to P, whose size grows like 1/(1 - rho^2)), so
a rounding error cannot produce a certificate; an unstable M fails this check for every P.
"""

_TRIANGULAR_OFFDIAG = 2.0**-20
"""Size, relative to the diagonal, given to the only nonzero off-diagonal by balancing."""


def recursion_matrix(L_fx: float, L_fu: float, L_A: float = 0.0) -> np.ndarray:
    """The 2x2 matrix M of the recursion (Eq. 20): [[L_fx, L_A*L_fx], [L_fu, L_A*L_fu]], its
    products rounded up."""
    L = check_lipschitz(L_fx=L_fx, L_fu=L_fu, L_A=L_A)
    fx, fu, la = L["L_fx"], L["L_fu"], L["L_A"]
    return np.array([[fx, mul_up(la, fx)], [fu, mul_up(la, fu)]], dtype=float)


def paper_eq37_matrix(L_fx: float, L_A: float) -> np.ndarray:
    """The matrix printed in Eq. 37, [[L_fx, L_A], [L_fx, L_A]].

    It is NOT the matrix of the recursion (see :func:`recursion_matrix`): it lacks L_fu and
    the products with L_A. It is kept only so docs and tests can show the erratum.
    """
    L = check_lipschitz(L_fx=L_fx, L_A=L_A)
    return np.array([[L["L_fx"], L["L_A"]], [L["L_fx"], L["L_A"]]], dtype=float)


def lipschitz_recursion(
    L_fx: float,
    L_fu: float,
    L_gx: float,
    L_gu: float,
    gamma: float,
    steps: int,
    L_A: float = 0.0,
    init: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Iterates [L_x, L_u]^(k), k = 0..steps, of Eq. 20, as an array of shape (steps+1, 2).

    Row 0 is ``init``; the paper's Assumption 4 (constant initial table) gives (0, 0), so
    row k is the paper's (L_xi^(k), L_v^(k)) and row 1 equals (L_gx, L_gu). Infinite
    constants propagate as inf, never nan (0 * inf = 0). Every product and sum rounds up, so
    each row is >= the exact iterate: the a-priori bound takes L_x^(k) as its Lipschitz
    constant of V^(k) (certq.certificate.apriori.value_lipschitz).
    """
    L = check_lipschitz(L_gx=L_gx, L_gu=L_gu, init_x=init[0], init_u=init[1])
    gamma = check_gamma(gamma, allow_one=True)
    steps = check_count(steps, "steps")
    (a, b), (c, d) = recursion_matrix(L_fx, L_fu, L_A).tolist()  # floats: overflow -> inf
    rows = [(L["init_x"], L["init_u"])]
    for _ in range(steps):
        lx, lu = rows[-1]
        rows.append((add_up(mul_up(gamma, add_up(mul_up(a, lx), mul_up(b, lu))), L["L_gx"]),
                     add_up(mul_up(gamma, add_up(mul_up(c, lx), mul_up(d, lu))), L["L_gu"])))
    return np.array(rows, dtype=float)


def recursion_limit(
    L_fx: float, L_fu: float, L_gx: float, L_gu: float, gamma: float, L_A: float = 0.0
) -> tuple[float, float]:
    """Fixed point (I - gamma*M)^-1 [L_gx; L_gu] of Eq. 20, or (inf, inf) if not stable.

    Stability means rho(gamma*M) = gamma*(L_fx + L_A*L_fu) < 1 (M has rank one). With
    M = b c^T, b = [L_fx; L_fu], c = [1; L_A], Sherman-Morrison gives the closed form
    L_g + b * gamma*(c^T L_g) / (1 - rho), which stays exact with infinite L_g entries. It
    increases with every constant, so rounding each step up gives an upper bound of the exact
    limit (rho included: a stable M may be reported unstable at rho ~ 1, never the reverse).
    (inf, inf) means this recursion certifies no finite bound. Theorem 6 names [L_gx; L_gu]
    as the limit; that ignores the affine term and holds only if gamma*M*L_g = 0.
    """
    L = check_lipschitz(L_gx=L_gx, L_gu=L_gu, L_A=L_A)
    gamma = check_gamma(gamma, allow_one=True)
    gx, gu = L["L_gx"], L["L_gu"]
    m = recursion_matrix(L_fx, L_fu, L_A)
    rho = mul_up(gamma, add_up(m[0, 0], m[1, 1]))
    if not rho < 1.0:
        return (math.inf, math.inf)
    scale = div_up(mul_up(gamma, add_up(gx, mul_up(L["L_A"], gu))), float(down(1.0 - rho)))
    return (add_up(gx, mul_up(m[0, 0], scale)), add_up(gu, mul_up(m[1, 0], scale)))


@dataclass(frozen=True)
class LmiResult:
    """Outcome of :func:`solve_lmi`.

    ``status`` is the cvxpy/Clarabel status (or ``"solver_error"``); ``feasible`` is the
    certified decision; ``P`` is the Lyapunov matrix for M itself (None if the solver gave
    none); ``spectral_radius`` is rho(gamma*M) from numpy eigvals; ``min_eig_P`` and
    ``max_eig_lmi`` are numpy's smallest eigenvalue of P and largest of
    gamma^2 M^T P M - P, computed in the balanced coordinates of :func:`solve_lmi` (same
    signs as for P and M; nan without P).
    """

    status: str
    feasible: bool
    P: np.ndarray | None
    spectral_radius: float
    min_eig_P: float
    max_eig_lmi: float
    message: str


def _balancing_scale(a: np.ndarray) -> float:
    """Power of two d such that D^-1 a D, D = diag(1, d), is as close to normal as cheap.

    A diagonal similarity is a change of the unit of L_u: it keeps the spectrum and maps
    LMI solutions exactly (P = D^-1 P_b D^-1, exact in floating point for a power of two),
    but the SDP for a near-normal matrix needs a P of size ~1/(1 - rho^2) only, where a
    non-normal one needs far more. Two nonzero off-diagonals are made equal in size (a
    nonnegative matrix becomes symmetric); a single one (e.g. M with L_A = 0) is shrunk to
    _TRIANGULAR_OFFDIAG times the largest diagonal entry.
    """
    up, low = abs(a[0, 1]), abs(a[1, 0])
    if up == 0.0 and low == 0.0:
        return 1.0
    if up > 0.0 and low > 0.0:
        d = math.sqrt(low / up)
    else:
        size = _TRIANGULAR_OFFDIAG * (max(abs(a[0, 0]), abs(a[1, 1])) or 1.0)
        d = size / up if up > 0.0 else low / size
    return 2.0 ** round(math.log2(d))


def solve_lmi(M: np.ndarray, gamma: float) -> LmiResult:
    """Look for P > 0 with gamma^2 M^T P M - P < 0 (Theorem 6), by SDP with Clarabel.

    The strict LMI is homogeneous in P, so with no loss it is posed with unit margins:
    minimise trace(P) s.t. P >= I and P - B^T P B >= I, where B = D^-1 (gamma*M) D is the
    balanced matrix of :func:`_balancing_scale`. The minimiser is the Stein solution
    sum_k (B^T)^k B^k when rho(gamma*M) < 1, and the problem is infeasible otherwise, so
    Clarabel's status is the decision. Feasible means: status "optimal" and numpy confirms
    eig(P_b) >= LMI_MARGIN and eig(P_b - B^T P_b B) >= LMI_MARGIN. These checks run in the
    balanced coordinates, where they are well conditioned; the returned P = D^-1 P_b D^-1
    is an exact congruence, so by Sylvester's law of inertia the signs of min_eig_P and
    max_eig_lmi (reported from P_b, B) hold for P and M too. Solver failures and
    infeasibility are reported in status/message, never raised. In tests the decision
    matches rho(gamma*M) < 1 down to |rho - 1| ~ 1e-9; closer to 1, a stable M may come back
    "infeasible" or "solver_error" (conservative), an unstable one is never certified.
    """
    import cvxpy as cp  # imported here: it costs a second, and only the LMI needs it

    try:
        arr = np.asarray(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"M must be a real 2x2 matrix: {exc}") from exc
    if arr.shape != (2, 2):
        raise ValueError(f"M must have shape (2, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"M must have finite entries, got {arr.tolist()}")
    gamma = check_gamma(gamma, allow_one=True)
    a = gamma * arr
    rho = float(np.max(np.abs(np.linalg.eigvals(a))))
    d = _balancing_scale(a)
    b = a * np.array([[1.0, d], [1.0 / d, 1.0]])
    eye = np.eye(2)
    P = cp.Variable((2, 2), symmetric=True)
    decrease = P - b.T @ P @ b
    problem = cp.Problem(
        cp.Minimize(cp.trace(P)), [P >> eye, (decrease + decrease.T) / 2 >> eye]
    )
    try:
        problem.solve(solver=cp.CLARABEL)
    except (cp.error.SolverError, ArithmeticError, ValueError) as exc:
        return LmiResult("solver_error", False, None, rho, math.nan, math.nan,
                         f"Clarabel failed: {type(exc).__name__}: {exc}")
    status = str(problem.status)
    if P.value is None:
        return LmiResult(status, False, None, rho, math.nan, math.nan,
                         f"no P: Clarabel status {status!r}")
    p_b = (P.value + P.value.T) / 2
    min_eig_p = float(np.min(np.linalg.eigvalsh(p_b)))
    max_eig_lmi = float(np.max(np.linalg.eigvalsh(b.T @ p_b @ b - p_b)))
    checked = min_eig_p >= LMI_MARGIN and max_eig_lmi <= -LMI_MARGIN
    feasible = status == cp.OPTIMAL and checked
    p = p_b * np.array([[1.0, 1.0 / d], [1.0 / d, 1.0 / d / d]])
    if feasible:
        message = f"LMI feasible: P certified (trace {np.trace(p_b):.3g}, balancing d={d:g})"
    elif status != cp.OPTIMAL:
        message = f"not certified: Clarabel status {status!r}"
    else:
        message = (f"not certified: numpy re-check failed (min eig P={min_eig_p:.3g}, "
                   f"max eig LMI={max_eig_lmi:.3g}, margin {LMI_MARGIN:g})")
    return LmiResult(status, feasible, p, rho, min_eig_p, max_eig_lmi, message)
