"""Strategy iteration: the fixed points of both tables in a few dozen sweeps, whatever gamma.

Value iteration gains a factor gamma per sweep at best: a cell whose worst (or best) successor
is itself, or a cycle of cells, converges no faster. With both players' choices fixed (the
controller's input, and nature's successor for ``q_low``; one choice of input and successor for
``q_high``, both players maximising), every cell has one successor, and the values of that
strategy follow a path into a cycle or a terminal value: :func:`evaluate` sums them, cycles
included, in about log2(horizon) rounds of pointer doubling, not the horizon's sweeps.

:func:`solve_strategy` runs value iteration on the cells' values v (max over inputs) in which,
every ``EVALUATE_EVERY`` sweeps, the greedy strategies of the backed-up tables
(``Backup.step(greedy=True)``, in the same pass) are evaluated and their worth w backed up
once; a table takes the values of T w where w moved less in that backup than v did in its
sweep. Between evaluations the sweeps are value iteration's, so the change falls at least as
value iteration's does on those sweeps. Where the values move by at most tol / gamma in a
sweep, the tables q = T v are made and their residual max |q - T q| measured by one
outward-rounded sweep, value iteration's rule: they are returned when it is within ``tol``,
with it as their residual. The tables are then exactly as sound as value iteration's
(``Solution.sound_low`` and ``sound_high`` shift them by residual / (1 - gamma));
docs/theory.md, section 13, says why they converge and why so fast.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np

from certq._checks import Progress, ResidualProgress
from certq.solution import Backup, Solution, Sweep, solve_kernel

EVALUATE_EVERY = 5
"""Sweeps between two evaluations of the greedy strategies (measured on the bundled models:
docs/benchmarks.md, "Solving")."""


def evaluate(value: np.ndarray, nxt: np.ndarray, gamma: float) -> np.ndarray:
    """The worth of every node of a strategy: node i is worth ``value[i] + gamma * (worth of
    nxt[i])``, or ``value[i]`` where ``nxt[i] < 0``, computed by pointer doubling (round r adds
    gamma^(2^r) times the value of the node 2^r steps ahead) until gamma^(2^r) underflows to 0.
    By ``solve_kernel.c``'s ``evaluate`` where it is compiled, else in numpy: the same
    operations in the same order, the same result bit for bit."""
    value = np.array(value, float)
    nxt = np.array(nxt, np.int32)
    lib = solve_kernel()
    if lib is not None:
        n = value.size
        lib.evaluate.restype = ctypes.c_int64
        lib.evaluate(ctypes.c_int64(n), ctypes.c_double(gamma), value.ctypes, nxt.ctypes,
                     np.empty(2 * n).ctypes, np.empty(2 * n).ctypes, np.empty(n, np.int64).ctypes)
        return value
    live = np.flatnonzero(nxt >= 0)
    mu = gamma
    with np.errstate(invalid="ignore", over="ignore"):
        while mu >= 2.0 ** -64 and live.size:
            ahead = nxt[live]
            value[live] = value[live] + mu * value[ahead]
            nxt[live] = nxt[ahead]
            live = live[nxt[live] >= 0]
            mu *= mu
    return value


def _jump(backup: Backup, done: Sweep, v: tuple, change: list[float],
          live: tuple[bool, bool]) -> tuple[tuple, list[bool], list[float]]:
    """The values of the strategies a sweep reported (of the tables still ``live``), backed up
    once, where they are better: (the values, which tables took them, their changes). A table
    takes them where the strategy's worth w moved less in that backup than the values the
    sweep started from did in theirs."""
    gamma, s = backup.gamma, done.strategy
    worth = (evaluate(s.value_low, s.next_low, gamma) if live[0] else v[0],
             evaluate(s.value_high, s.next_high, gamma) if live[1] else v[1])
    made = backup.step(*worth, tables=False, values=True, sides=live)
    take = [on and r < c for on, r, c in zip(live, made.moved, change)]
    return ((made.v_low if take[0] else v[0], made.v_high if take[1] else v[1]), take,
            [r if t else c for r, t, c in zip(made.moved, take, change)])


def _tables(backup: Backup, v: tuple) -> tuple[Sweep, tuple[float, float]]:
    """The tables T v and their residual, max |T q - q| of q = T v from one more sweep."""
    q = backup.step(*v, values=True)
    return q, backup.step(q.v_low, q.v_high, q.q_low, q.q_high, tables=False).change


def solve_strategy(backup: Backup, init: float, tol: float, limit: int,
                   progress: Progress | None) -> Solution:
    """Both tables to ``tol`` by value iteration with evaluated greedy strategies (see the
    module docstring), from ``Backup.initial(init)``; at most ``limit`` sweeps.

    The sweeps carry values only (no tables to write or compare), of the tables whose values
    still move by more than tol / gamma in a sweep (``live``); when none does, the tables
    q = T v are made and their residual measured by one more sweep, and returned if it is
    within ``tol`` (else the tables above it go on)."""
    abst, gamma = backup.abstraction, backup.gamma
    report = ResidualProgress(progress, tol)
    v = backup.values(*backup.initial(init))
    changes, jumps, sweeps, live = [], [], 0, (True, True)
    while True:
        greedy = (len(changes) + 1) % EVALUATE_EVERY == 0 and sweeps + 4 <= limit
        done = backup.step(*v, tables=False, values=True, greedy=greedy, sides=live)
        sweeps += 1
        last = changes[-1] if changes else [math.inf, math.inf]
        change = [m if on else c for on, m, c in zip(live, done.moved, last)]
        v = (done.v_low if live[0] else v[0], done.v_high if live[1] else v[1])
        if greedy:
            v, take, change = _jump(backup, done, v, change, live)
            sweeps += 1
            if any(take):
                jumps.append(len(changes))
        changes.append(change)
        report.sweep(len(changes), max(change))
        live = (live[0] and change[0] > tol / gamma, live[1] and change[1] > tol / gamma)
        if not any(live) or sweeps + 3 > limit:
            q, residual = _tables(backup, v)
            sweeps += 2
            if max(residual) <= tol or sweeps + 3 > limit:
                break
            live = (residual[0] > tol, residual[1] > tol)
    report.finish(len(changes), max(residual))
    history = np.array(changes).reshape(-1, 2)
    return Solution(abst, gamma, q.q_low, q.q_high, "strategy", sweeps, residual[0],
                    residual[1], init,
                    {"change_low": history[:, 0].copy(), "change_high": history[:, 1].copy(),
                     "jumps": np.array(jumps, np.int64)})
