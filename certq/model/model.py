"""The control system as the user writes it: CasADi SX dynamics, boxes, reward and terminal sets.

A :class:`Model` is checked completely at construction, so that every later step can trust it:
bounds are finite and ordered, shapes agree, expressions use only the declared symbols, and
every operation in the dynamics and reward tapes has a verified interval rule.
"""

from __future__ import annotations

import math
import numbers
import re
from functools import cached_property
from typing import Sequence

import casadi as ca
import numpy as np

from certq.inclusion import IntervalFunction, check_supported

Box = tuple[np.ndarray, np.ndarray]


def _symbols(arg: object, what: str) -> ca.SX:
    if not isinstance(arg, ca.SX):
        raise TypeError(f"{what} must be a casadi.SX column of symbols (casadi.SX.sym), "
                        f"got {type(arg).__name__}")
    if arg.size2() != 1 or arg.numel() < 1:
        raise ValueError(f"{what} must be a non-empty column vector, got shape {arg.shape}")
    if not all(arg[i].is_symbolic() for i in range(arg.numel())):
        raise ValueError(f"{what} must hold only plain symbols (casadi.SX.sym), not expressions")
    if len(_ids(arg)) != arg.numel():
        raise ValueError(f"{what} holds the same symbol more than once")
    return arg


def _ids(expr: ca.SX) -> dict[int, str]:
    """The symbols of an expression by identity (CasADi node), with their names.

    Names do not identify symbols: two ``SX.sym("x")`` calls make two different symbols.
    """
    return {s.element_hash(): str(s) for s in ca.symvar(expr)}


def _identifier(name: str) -> str:
    """A CasADi Function name made from a model name: letters, digits and single underscores."""
    ident = "_".join(re.findall(r"[A-Za-z0-9]+", name))
    return ident if ident[:1].isalpha() else f"m{ident}"


def _box(arg: object, dim: int, what: str, strict: bool = True) -> Box:
    """A (lo, hi) pair of finite (dim,) arrays with lo < hi (lo <= hi if not strict)."""
    if not isinstance(arg, (tuple, list)) or len(arg) != 2:
        raise ValueError(f"{what} must be a pair (lo, hi), got {arg!r}")
    try:
        lo = np.asarray(arg[0], dtype=float).reshape(-1)
        hi = np.asarray(arg[1], dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what}: lo and hi must be numbers: {err}") from None
    if lo.shape != (dim,) or hi.shape != (dim,):
        raise ValueError(f"{what}: lo and hi must each have {dim} entries, "
                         f"got {lo.size} and {hi.size}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"{what} must be finite, got lo={lo.tolist()}, hi={hi.tolist()}")
    bad = ~(lo < hi) if strict else ~(lo <= hi)
    if np.any(bad):
        j = int(np.argmax(bad))
        rel = "<" if strict else "<="
        raise ValueError(f"{what}: need lo {rel} hi in every dimension, but in dimension {j} "
                         f"lo={lo[j]} and hi={hi[j]}")
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def _expression(arg: object, x: ca.SX, u: ca.SX, rows: int, what: str) -> ca.SX:
    """An SX expression of shape (rows, 1) in x and u only, from SX, numbers, a list of
    either, or a Function of (x, u)."""
    if isinstance(arg, ca.Function):
        if arg.n_in() != 2 or arg.n_out() != 1:
            raise ValueError(f"{what}: a casadi.Function must map (x, u) to one output, "
                             f"it has {arg.n_in()} inputs and {arg.n_out()} outputs")
        if arg.numel_in(0) != x.numel() or arg.numel_in(1) != u.numel():
            raise ValueError(f"{what}: the casadi.Function takes inputs of shapes "
                             f"{arg.size_in(0)} and {arg.size_in(1)}, but x has "
                             f"{x.numel()} and u {u.numel()} entries")
        try:
            arg = arg(x, u)
        except RuntimeError as err:
            raise ValueError(f"{what}: the casadi.Function cannot be called with x and u: "
                             f"{str(err).splitlines()[-1]}") from None
    if isinstance(arg, (list, tuple)):
        try:
            arg = ca.vertcat(*arg)
        except (TypeError, NotImplementedError, RuntimeError):
            raise TypeError(f"{what}: a list must hold numbers or SX expressions, "
                            f"got {arg!r}") from None
    if isinstance(arg, ca.MX):
        raise TypeError(f"{what} is a casadi.MX expression; certq needs SX (build it from "
                        f"casadi.SX.sym symbols, or pass a Function that expands to SX)")
    if isinstance(arg, (int, float, np.floating, np.integer, ca.DM, np.ndarray)):
        try:
            arg = ca.SX(ca.DM(np.asarray(arg, dtype=float).reshape(-1, 1)))
        except (TypeError, ValueError, RuntimeError):
            raise TypeError(f"{what} must be numbers, SX or a Function, got {arg!r}") from None
    if not isinstance(arg, ca.SX):
        raise TypeError(f"{what} must be a casadi.SX expression, a number or a casadi.Function, "
                        f"got {type(arg).__name__}")
    if arg.numel() != rows or min(arg.shape) > 1:
        raise ValueError(f"{what} must have {rows} entr{'y' if rows == 1 else 'ies'}, "
                         f"got shape {arg.shape}")
    arg = ca.reshape(arg, rows, 1)
    allowed = _ids(ca.vertcat(x, u))
    free = sorted(name for key, name in _ids(arg).items() if key not in allowed)
    if free:
        raise ValueError(f"{what} uses symbols that are neither states nor inputs: "
                         f"{', '.join(free)}")
    if arg.is_constant() and not np.all(np.isfinite(np.asarray(ca.DM(arg)))):
        raise ValueError(f"{what} is a constant that is not finite")
    return arg


def rk4(rhs: ca.Function, x: ca.SX, u: ca.SX, dt: float, substeps: int) -> ca.SX:
    """Fixed-step RK4 written out in SX, so the result stays a plain tape of elementary ops."""
    h = dt / substeps
    z = x
    for _ in range(substeps):
        k1 = rhs(z, u)
        k2 = rhs(z + h / 2 * k1, u)
        k3 = rhs(z + h / 2 * k2, u)
        k4 = rhs(z + h * k3, u)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


class Model:
    """A discrete-time (or RK4-discretised continuous-time) control system.

    Args:
        x, u: ``casadi.SX.sym`` column vectors of state and input symbols.
        dynamics: the next state f(x, u) (discrete time), or dx/dt when ``dt`` is given;
            an SX expression of x and u or a ``casadi.Function`` (x, u) -> (n,).
        state_bounds, input_bounds: ``(lo, hi)`` boxes; the state box is the domain of interest.
        reward: g(x, u), an SX scalar expression or a number (default -1: minimum time).
        goal: optional ``(lo, hi)`` box, absorbing: once entered, value 0. It may reach beyond
            the state box (e.g. "position >= 0.6").
        avoid: boxes that are absorbing failures worth ``avoid_value``.
        dt, substeps: continuous time is discretised by ``substeps`` RK4 steps over ``dt``.
        outside_value, avoid_value: the value of leaving the state box and of entering an avoid
            box. ``None`` (default) means "as bad as anything": the lowest reward forever,
            min g / (1 - gamma), fixed once gamma is known.
        name: used in reports and saved files.
        state_names, input_names: axis labels for plots and reports, units included
            (e.g. "position [m]"); by default the symbols' names.

    Raises:
        TypeError: an argument is the wrong kind of object: x or u not ``casadi.SX``,
            dynamics or reward ``casadi.MX`` or not an expression, avoid not a list,
            name not a string.
        ValueError: an argument has a wrong value: a bound that is not finite or not
            ordered, a wrong length or shape, an expression with a free symbol, an
            operation without an interval rule (:class:`certq.inclusion.UnsupportedOperation`),
            dt, substeps, outside_value or avoid_value not a number in range. Each message
            names the argument.
    """

    def __init__(self, x: ca.SX, u: ca.SX, dynamics: object, state_bounds: Sequence,
                 input_bounds: Sequence, reward: object = -1.0, goal: Sequence | None = None,
                 avoid: Sequence[Sequence] = (), dt: float | None = None, substeps: int = 4,
                 name: str = "model", outside_value: float | None = None,
                 avoid_value: float | None = None, state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None) -> None:
        if not isinstance(name, str) or not name:
            raise TypeError(f"name must be a non-empty string, got {name!r}")
        self.name = name
        self.x = _symbols(x, "x")
        self.u = _symbols(u, "u")
        x_ids = _ids(x)
        shared = sorted(name for key, name in _ids(u).items() if key in x_ids)
        if shared:
            raise ValueError(f"x and u share symbols: {', '.join(shared)}")
        self.n, self.m = x.numel(), u.numel()
        self.state_names = _names(state_names, x, "state_names")
        self.input_names = _names(input_names, u, "input_names")
        self.state_bounds = _box(state_bounds, self.n, "state_bounds")
        self.input_bounds = _box(input_bounds, self.m, "input_bounds", strict=False)
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
                or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.substeps = int(substeps)
        if dt is not None and (isinstance(dt, bool) or not isinstance(dt, numbers.Real)
                               or not math.isfinite(dt) or dt <= 0):
            raise ValueError(f"dt must be a positive finite number or None, got {dt!r}")
        self.dt = None if dt is None else float(dt)
        expr = _expression(dynamics, x, u, self.n, "dynamics")
        if self.dt is not None:
            rhs = ca.Function("rhs", [x, u], [expr])
            expr = rk4(rhs, x, u, self.dt, self.substeps)
        self.next_state = expr
        self.reward = _expression(reward, x, u, 1, "reward")
        self.goal = None if goal is None else _box(goal, self.n, "goal", strict=False)
        if avoid is None:
            avoid = ()
        if isinstance(avoid, (str, bytes)) or not isinstance(avoid, (list, tuple)):
            raise TypeError(f"avoid must be a list of (lo, hi) boxes, got {type(avoid).__name__}")
        try:
            self.avoid = [_box(b, self.n, f"avoid[{i}]", strict=False)
                          for i, b in enumerate(avoid)]
        except ValueError as err:
            raise ValueError(f"{err} (avoid is a list of boxes: avoid=[(lo, hi), ...])") from None
        self.outside_value = _optional_value(outside_value, "outside_value")
        self.avoid_value = _optional_value(avoid_value, "avoid_value")
        ident = _identifier(name)
        self.dynamics_function = ca.Function(f"{ident}_f", [x, u], [self.next_state],
                                             ["x", "u"], ["x_next"])
        self.reward_function = ca.Function(f"{ident}_g", [x, u], [self.reward],
                                           ["x", "u"], ["g"])
        check_supported(self.dynamics_function, "dynamics")
        check_supported(self.reward_function, "reward")
        z = ca.vertcat(x, u)
        self._z_reward = ca.Function("gz", [z], [self.reward])

    def __repr__(self) -> str:
        kind = f"continuous, dt={self.dt}, {self.substeps} RK4 substeps" if self.dt else "discrete"
        return f"Model({self.name!r}, n={self.n}, m={self.m}, {kind})"

    # --------------------------------------------------------------- true system
    def step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The true discrete-time map on many points: (N, n), (N, m) -> (N, n)."""
        X, U = self._points(X, U, "step")
        if len(X) == 0:
            return np.empty((0, self.n))
        out = self.dynamics_function(X.T, U.T)
        return np.asarray(out, float).T.reshape(len(X), self.n)

    def reward_at(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """g(x, u) on many points: (N, n), (N, m) -> (N,)."""
        X, U = self._points(X, U, "reward_at")
        if len(X) == 0:
            return np.empty(0)
        out = np.asarray(self.reward_function(X.T, U.T), float).reshape(-1)
        return np.broadcast_to(out, (len(X),)).copy()

    def _points(self, X: np.ndarray, U: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
        """X and U as (N, n) and (N, m) float arrays; one point may be given as 1-D arrays."""
        X = np.atleast_2d(np.asarray(X, float))
        U = np.atleast_2d(np.asarray(U, float))
        if X.ndim != 2 or U.ndim != 2 or X.shape[1] != self.n or U.shape[1] != self.m \
                or len(X) != len(U):
            raise ValueError(f"{what} needs X of shape (N, {self.n}) and U of shape "
                             f"(N, {self.m}), got {X.shape} and {U.shape}")
        return X, U

    def in_goal(self, X: np.ndarray) -> np.ndarray:
        """Which points lie in the (closed) goal box."""
        X = np.atleast_2d(np.asarray(X, float))
        return _in_box(X, self.goal) if self.goal is not None else np.zeros(len(X), bool)

    def in_avoid(self, X: np.ndarray) -> np.ndarray:
        """Which points lie in some (closed) avoid box."""
        X = np.atleast_2d(np.asarray(X, float))
        hit = np.zeros(len(X), bool)
        for b in self.avoid:
            hit |= _in_box(X, b)
        return hit

    def in_domain(self, X: np.ndarray) -> np.ndarray:
        """Which points lie in the closed state box (NaN is outside)."""
        return _in_box(X, self.state_bounds)

    # ------------------------------------------------------- verified inclusion
    @cached_property
    def reward_floor(self) -> float:
        """A lower bound of g over the whole state box x input box (one interval evaluation).

        It fixes the default value of leaving and of avoid boxes, min g / (1 - gamma), as a
        property of the model alone, the same for every grid and method.
        """
        lo = np.concatenate([self.state_bounds[0], self.input_bounds[0]])
        hi = np.concatenate([self.state_bounds[1], self.input_bounds[1]])
        bound = IntervalFunction(self._z_reward, "reward")(list(zip(lo, hi)))[0]
        return float(bound.lo)


def _names(names: Sequence[str] | None, symbols: ca.SX, what: str) -> tuple[str, ...]:
    """Labels, one per symbol: given, or the symbols' own names."""
    if names is None:
        return tuple(str(symbols[k]) for k in range(symbols.numel()))
    if isinstance(names, str) or len(names) != symbols.numel() or \
            not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"{what} must be {symbols.numel()} non-empty strings, got {names!r}")
    return tuple(names)


def _optional_value(v: object, what: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or math.isnan(v) \
            or v == math.inf:
        raise ValueError(f"{what} must be a number (or -inf, or None), got {v!r}")
    return float(v)


def _in_box(X: np.ndarray, box: Box) -> np.ndarray:
    X = np.atleast_2d(np.asarray(X, float))
    return np.all((X >= box[0]) & (X <= box[1]), axis=1)
