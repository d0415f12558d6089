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

from certq._checks import check_count
from certq.inclusion import IntervalFunction, check_supported, up
from certq.model.arguments import (Box, avoid_boxes, checked_box, checked_expression, goal_box,
                                   distinct_symbols, disturbance_box, labels, optional_value,
                                   warn_unused)
from certq.model.flow import solve_flow
from certq.model.macro import repeated, repeated_box, repeated_names
from certq.model.validated import validated_map

INTEGRATORS = ("rk4", "validated")
"""``Model(..., dt=..., integrator=...)``: what the guarantees of a continuous-time model are
about, the RK4 map or the ODE's exact solution (:mod:`certq.model.validated`)."""


def _identifier(name: str) -> str:
    """A CasADi Function name made from a model name: letters, digits and single underscores."""
    ident = "_".join(re.findall(r"[A-Za-z0-9]+", name))
    return ident if ident[:1].isalpha() else f"m{ident}"


def rk4(rhs: ca.Function, x: ca.SX, u: ca.SX, dt: float, substeps: int,
        w: ca.SX | None = None) -> ca.SX:
    """Fixed-step RK4 written out in SX, so the result stays a plain tape of elementary ops;
    the input u and the disturbance w (if any) are held constant over the period."""
    h = dt / substeps
    held = (u,) if w is None else (u, w)
    z = x
    for _ in range(substeps):
        k1 = rhs(z, *held)
        k2 = rhs(z + h / 2 * k1, *held)
        k3 = rhs(z + h / 2 * k2, *held)
        k4 = rhs(z + h * k3, *held)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return z


class Model:
    """A discrete-time (or RK4-discretised continuous-time) control system, possibly disturbed.

    Args:
        x, u: ``casadi.SX.sym`` column vectors of state and input symbols.
        dynamics: the next state f(x, u, w) (discrete time), or dx/dt when ``dt`` is given;
            an SX expression of x, u (and w) or a ``casadi.Function`` (x, u[, w]) -> (n,).
        state_bounds, input_bounds: ``(lo, hi)`` boxes; the state box is the domain of interest.
        reward: g(x, u, w), an SX scalar expression or a number (default -1: minimum time).
        goal: optional ``(lo, hi)`` box, absorbing: once entered, value 0. It may reach beyond
            the state box (e.g. "position >= 0.6"), but must meet it (closed boxes).
        avoid: boxes that are absorbing failures worth ``avoid_value``.
        dt, substeps: continuous time is discretised by ``substeps`` RK4 steps over ``dt``,
            the input and the disturbance held constant over the period.
        integrator: with ``dt``, what the guarantees are about. ``"rk4"`` (default): the RK4
            map itself. ``"validated"``: the exact solution phi(dt; x, u, w) of the ODE
            (:mod:`certq.model.validated`): the map is RK4 plus an integration error e, a
            disturbance in [-rho, rho] (:attr:`integration_error`) appended to w, so every
            enclosure holds the solution; the substeps are doubled until rho is small, and
            dynamics that are not smooth are refused. ``step`` (e = 0) stays the RK4 map;
            :meth:`flow` integrates the ODE itself.
        outside_value, avoid_value: the value of leaving the state box and of entering an avoid
            box. ``None`` (default) means "as bad as anything": the lowest reward forever,
            min g / (1 - gamma), fixed once gamma is known.
        name: used in reports and saved files.
        state_names, input_names, disturbance_names: axis labels for plots and reports, units
            included (e.g. "position [m]"); by default the symbols' names.
        w, disturbance_bounds: optional ``casadi.SX.sym`` column of disturbance symbols, distinct
            from x and u, that the dynamics and the reward may use, and the finite box
            ``(lo, hi)`` (lo <= hi; a point box is a known parameter) they range over.
            Adversarial: at every step any w of the box may occur, so every enclosure holds for
            all of them and the tables bound the worst case (q_low) and the best case (q_high).
        steps_per_transition: k >= 1 (default 1). With k > 1 the model's step is k steps of
            the map (the input held), its reward the sum of their k rewards, its disturbance
            column k copies of w (a fresh w each step), and the boxes are checked every k
            steps (:mod:`certq.model.macro`): for a map whose step moves a state far less
            than a cell. ``step``, ``reward_at`` and every later stage see the k-step model.

    Raises:
        TypeError: an argument is the wrong kind of object: x, u or w not ``casadi.SX``,
            dynamics or reward ``casadi.MX`` or not an expression, avoid not a list,
            name not a string.
        ValueError: an argument has a wrong value: a bound that is not finite, not ordered
            or wider than a float can hold, a wrong length or shape, an expression with a free
            symbol, symbols shared between x, u and w, an operation without an interval rule
            (:class:`certq.inclusion.UnsupportedOperation`), dt, substeps, outside_value or
            avoid_value not a number in range, a goal that does not meet the state box.
            Each message names the argument.

    Warns:
        UserWarning: a disturbance symbol that neither the dynamics nor the reward uses.
    """

    def __init__(self, x: ca.SX, u: ca.SX, dynamics: object, state_bounds: Sequence,
                 input_bounds: Sequence, reward: object = -1.0, goal: Sequence | None = None,
                 avoid: Sequence[Sequence] = (), dt: float | None = None, substeps: int = 4,
                 name: str = "model", outside_value: float | None = None,
                 avoid_value: float | None = None, state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None, w: ca.SX | None = None,
                 disturbance_bounds: Sequence | None = None,
                 disturbance_names: Sequence[str] | None = None,
                 steps_per_transition: int = 1, integrator: str = "rk4") -> None:
        if not isinstance(name, str) or not name:
            raise TypeError(f"name must be a non-empty string, got {name!r}")
        self.name = name
        self.x, self.u, self.w = distinct_symbols(x, u, w)
        self.n, self.m, self.p = x.numel(), u.numel(), self.w.numel()
        self.state_names = labels(state_names, x, "state_names")
        self.input_names = labels(input_names, u, "input_names")
        self.disturbance_names = labels(disturbance_names, self.w, "disturbance_names")
        self.state_bounds = checked_box(state_bounds, self.n, "state_bounds")
        self.input_bounds = checked_box(input_bounds, self.m, "input_bounds", strict=False)
        self.disturbance_bounds = disturbance_box(w, disturbance_bounds, self.p)
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) \
                or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.substeps = int(substeps)
        self.steps_per_transition = check_count(steps_per_transition, "steps_per_transition", 1)
        if dt is not None and (isinstance(dt, bool) or not isinstance(dt, numbers.Real)
                               or not math.isfinite(dt) or dt <= 0):
            raise ValueError(f"dt must be a positive finite number or None, got {dt!r}")
        self.dt = None if dt is None else float(dt)
        if integrator not in INTEGRATORS or (integrator != "rk4" and self.dt is None):
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, and "
                             f"'validated' needs dt, got {integrator!r} with dt={dt!r}")
        symbols = (x, u, self.w) if self.p else (x, u)
        expr = checked_expression(dynamics, symbols, self.n, "dynamics")
        reward = checked_expression(reward, symbols, 1, "reward")
        warn_unused(self.w, ca.vertcat(expr, reward))
        self.integrator = None if self.dt is None else integrator
        self.integration_error: np.ndarray | None = None
        self._rhs_function = None if self.dt is None else ca.Function(
            "rhs", [x, u, self.w], [expr], ["x", "u", "w"], ["dxdt"])
        self._user_p = self.p
        if self.integrator == "rk4":
            rhs = ca.Function("rhs", list(symbols), [expr])
            expr = rk4(rhs, x, u, self.dt, self.substeps, self.w if self.p else None)
        elif self.integrator == "validated":
            expr, symbols = self._validated(expr)
        if self.steps_per_transition > 1:
            k = self.steps_per_transition
            expr, reward, self.w = repeated(x, u, self.w, expr, reward, k)
            self.p *= k
            self.disturbance_bounds = repeated_box(self.disturbance_bounds, k)
            self.disturbance_names = repeated_names(self.disturbance_names, k)
            symbols = (x, u, self.w) if self.p else (x, u)
        self.next_state, self.reward = expr, reward
        self.goal = None if goal is None else goal_box(goal, self.state_bounds)
        self.avoid = avoid_boxes(avoid, self.n)
        self.outside_value = optional_value(outside_value, "outside_value")
        self.avoid_value = optional_value(avoid_value, "avoid_value")
        self._functions(symbols)

    def _validated(self, rhs: ca.SX) -> tuple[ca.SX, tuple[ca.SX, ...]]:
        """The validated map (RK4 plus the integration error e), with e appended to w, its box
        [-rho, rho] to the disturbance box and its names to the disturbance names."""
        held = ca.vertcat(self.u, self.w)
        held_box = tuple(np.concatenate([a, b]) for a, b in
                         zip(self.input_bounds, self.disturbance_bounds))
        vm = validated_map(rhs, self.x, held, self.dt, self.substeps, self.state_bounds,
                           held_box, self.steps_per_transition)
        self.substeps, self.integration_error = vm.substeps, vm.radius
        self.w = ca.vertcat(self.w, vm.error)
        self.p += self.n
        self.disturbance_bounds = tuple(np.concatenate([b, s * vm.radius]) for b, s in
                                        zip(self.disturbance_bounds, (-1.0, 1.0)))
        for b in self.disturbance_bounds:
            b.setflags(write=False)
        self.disturbance_names += tuple(f"integration error of {name}"
                                        for name in self.state_names)
        return vm.next_state, (self.x, self.u, self.w)

    def _functions(self, symbols: tuple[ca.SX, ...]) -> None:
        """The float evaluators of f and g, checked for operations without interval rules."""
        ident = _identifier(self.name)
        names = ["x", "u", "w"][:len(symbols)]
        self.dynamics_function = ca.Function(f"{ident}_f", list(symbols), [self.next_state],
                                             names, ["x_next"])
        self.reward_function = ca.Function(f"{ident}_g", list(symbols), [self.reward],
                                           names, ["g"])
        check_supported(self.dynamics_function, "dynamics")
        check_supported(self.reward_function, "reward")
        self._z_reward = ca.Function("gz", [self.input_axis_of_all], [self.reward])

    def __repr__(self) -> str:
        kind = f"continuous, dt={self.dt}, {self.substeps} RK4 substeps" if self.dt else "discrete"
        if self.integrator == "validated":
            kind += ", validated"
        disturbed = f", p={self.p} disturbances" if self.p else ""
        macro = (f", {self.steps_per_transition} steps per transition"
                 if self.steps_per_transition > 1 else "")
        return f"Model({self.name!r}, n={self.n}, m={self.m}{disturbed}, {kind}{macro})"

    # ------------------------------------------------------------------ disturbances
    @property
    def input_axis(self) -> ca.SX:
        """The symbols that the enclosures' last grid axis carries: u, then w."""
        return ca.vertcat(self.u, self.w)

    @property
    def input_axis_of_all(self) -> ca.SX:
        """Every symbol of the model in one column: x, u, then w."""
        return ca.vertcat(self.x, self.u, self.w)

    @cached_property
    def disturbance_centre(self) -> np.ndarray:
        """The centre of the disturbance box, (p,): what ``step`` uses when no w is given."""
        lo, hi = self.disturbance_bounds
        c = lo + (hi - lo) / 2  # within the box; no overflow for a box of finite width
        c.setflags(write=False)
        return c

    @cached_property
    def disturbance_half_widths(self) -> np.ndarray:
        """Half-widths (p,) rounded up, so every w of the box is within them of the centre."""
        lo, hi = self.disturbance_bounds
        c = self.disturbance_centre
        h = np.where(lo == hi, 0.0, up(np.maximum(c - lo, hi - c)))
        h.setflags(write=False)
        return h

    @property
    def integration_error_columns(self) -> np.ndarray:
        """The positions in w of the integration-error symbols of a validated model (the last
        n of each period's columns), empty otherwise."""
        if self.integration_error is None:
            return np.zeros(0, np.int64)
        per = self.p // self.steps_per_transition
        return np.array([i * per + per - self.n + j for i in range(self.steps_per_transition)
                         for j in range(self.n)], np.int64)

    @property
    def disturbance_radius(self) -> float:
        """omega: the largest of :attr:`disturbance_half_widths`, 0 without disturbances."""
        return float(np.max(self.disturbance_half_widths, initial=0.0))

    def with_disturbances(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Input boxes (K, m) with the disturbance box appended: the (K, m + p) boxes of
        :attr:`input_axis`, so that every bound over them holds for every w."""
        lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
        w_lo, w_hi = (np.broadcast_to(b, (len(lo), self.p)) for b in self.disturbance_bounds)
        return np.hstack([lo, w_lo]), np.hstack([hi, w_hi])

    # --------------------------------------------------------------- true system
    def step(self, X: np.ndarray, U: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
        """The true discrete-time map in floating point on many points: (N, n), (N, m) and
        (N, p) disturbances -> (N, n). ``W=None`` takes the centre of the disturbance box (the
        nominal plant); one W of shape (p,) applies to every point."""
        args = self._points(X, U, W, "step")
        if len(args[0]) == 0:
            return np.empty((0, self.n))
        out = self.dynamics_function(*(a.T for a in args))
        return np.asarray(out, float).T.reshape(len(args[0]), self.n)

    def flow(self, X: np.ndarray, U: np.ndarray, W: np.ndarray | None = None,
             rtol: float = 1e-12, atol: float = 1e-12) -> np.ndarray:
        """The ODE's solution over a transition (``steps_per_transition`` periods of dt) on
        many points, by scipy's ``solve_ivp`` (DOP853, :mod:`certq.model.flow`): a tight float
        reference, not an enclosure. X, U and W as in :meth:`step`; the integration-error
        columns of a validated model's W are ignored. NaN where the solver failed."""
        if self.dt is None:
            raise ValueError("flow needs a continuous-time model (dt=...)")
        args = self._points(X, U, W, "flow")
        N, k = len(args[0]), self.steps_per_transition
        W = args[2] if self.p else np.zeros((N, 0))
        held = W.reshape(N, k, -1)[:, :, :self._user_p]
        return solve_flow(self._rhs_function, args[0], args[1], held, self.dt, rtol, atol)

    def reward_at(self, X: np.ndarray, U: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
        """g(x, u, w) in floating point on many points -> (N,); ``W`` as in :meth:`step`."""
        args = self._points(X, U, W, "reward_at")
        if len(args[0]) == 0:
            return np.empty(0)
        out = np.asarray(self.reward_function(*(a.T for a in args)), float).reshape(-1)
        return np.broadcast_to(out, (len(args[0]),)).copy()

    def _points(self, X: np.ndarray, U: np.ndarray, W: np.ndarray | None,
                what: str) -> tuple[np.ndarray, ...]:
        """X, U (and W for a disturbed model) as (N, n), (N, m), (N, p) float arrays; one point
        may be given as 1-D arrays."""
        X = np.atleast_2d(np.asarray(X, float))
        U = np.atleast_2d(np.asarray(U, float))
        if X.ndim != 2 or U.ndim != 2 or X.shape[1] != self.n or U.shape[1] != self.m \
                or len(X) != len(U):
            raise ValueError(f"{what} needs X of shape (N, {self.n}) and U of shape "
                             f"(N, {self.m}), got {X.shape} and {U.shape}")
        if not self.p:
            if W is not None and np.size(W):
                raise ValueError(f"{what}: the model has no disturbances, but W was given")
            return X, U
        W = self.disturbance_centre if W is None else np.asarray(W, float)
        if W.ndim == 1 and W.shape == (self.p,):
            W = np.broadcast_to(W, (len(X), self.p))
        if W.shape != (len(X), self.p):
            raise ValueError(f"{what} needs W of shape ({self.p},) or ({len(X)}, {self.p}), "
                             f"got {W.shape}")
        return X, U, W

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
        """A lower bound of g over the state, input and disturbance boxes (one interval
        evaluation).

        It fixes the default value of leaving and of avoid boxes, min g / (1 - gamma), as a
        property of the model alone, the same for every grid and method.
        """
        lo = np.concatenate([self.state_bounds[0], self.input_bounds[0],
                             self.disturbance_bounds[0]])
        hi = np.concatenate([self.state_bounds[1], self.input_bounds[1],
                             self.disturbance_bounds[1]])
        bound = IntervalFunction(self._z_reward, "reward")(list(zip(lo, hi)))[0]
        return float(bound.lo)


def _in_box(X: np.ndarray, box: Box) -> np.ndarray:
    X = np.atleast_2d(np.asarray(X, float))
    return np.all((X >= box[0]) & (X <= box[1]), axis=1)
