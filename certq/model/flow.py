"""A reference for the ODE's solution: scipy's ``solve_ivp`` over each sampling period.

:meth:`certq.Model.flow` integrates dx/dt = f(x, u, w) with the input and the disturbance
held over each period, by DOP853 (an explicit Runge-Kutta method of order 8 with step-size
control) at tight tolerances. It is an accurate float approximation, not an enclosure: the
tests compare the validated abstraction with it, and :func:`certq.simulate` can run a closed
loop on it (``plant="flow"``). Points are integrated in groups of :data:`GROUP`, as one system
whose error the solver controls in the root-mean-square norm over the group's components.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

GROUP = 64
"""Points integrated together as one system of ODEs."""


def solve_flow(rhs: ca.Function, X: np.ndarray, U: np.ndarray, W: np.ndarray, dt: float,
               rtol: float, atol: float) -> np.ndarray:
    """The states (N, n) after ``W.shape[1]`` periods of dt from X (N, n), U (N, m) held,
    and in period i the disturbance W[:, i] (N, periods, p) held."""
    Y = np.array(X, float)
    for i in range(W.shape[1]):
        for start in range(0, len(Y), GROUP):
            part = slice(start, start + GROUP)
            Y[part] = _period(rhs, Y[part], U[part], W[part, i], dt, rtol, atol)
    return Y


def _period(rhs: ca.Function, X: np.ndarray, U: np.ndarray, W: np.ndarray, dt: float,
            rtol: float, atol: float) -> np.ndarray:
    """One period for a group of points; NaN for a point whose solution the solver could not
    continue over the period (an escape to infinity, a value outside f's domain). A group that
    fails is solved again point by point, so that one such point spoils no other."""
    N, n = X.shape
    ut, wt = U.T, W.T

    def f(_t: float, y: np.ndarray) -> np.ndarray:
        return np.asarray(rhs(y.reshape(N, n).T, ut, wt), float).T.reshape(-1)

    sol = solve_ivp(f, (0.0, dt), X.reshape(-1), method="DOP853", rtol=rtol, atol=atol)
    if sol.status == 0 and np.all(np.isfinite(sol.y[:, -1])):
        return sol.y[:, -1].reshape(N, n)
    if N == 1:
        return np.full((1, n), np.nan)
    return np.vstack([_period(rhs, X[i:i + 1], U[i:i + 1], W[i:i + 1], dt, rtol, atol)
                      for i in range(N)])
