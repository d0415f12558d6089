"""Macro steps: one transition of the abstraction is k steps of the map the user wrote.

A map whose step moves a state far less than a cell (the Van der Pol oscillator's Euler step,
tau = 0.01) gives an abstraction in which nearly every pair lists its own cell among its
successors: the pessimistic game can keep a state there forever, and no affordable grid
certifies anything. ``Model(..., steps_per_transition=k)`` abstracts the k-fold composition
instead, written out as one SX expression, so that every enclosure method, the float-error
bound and the reward bounds apply to it unchanged:

* the next state is f applied k times, the input held over the k steps;
* the reward is the sum of the k rewards along the way, so a solver's gamma discounts per
  transition;
* a disturbed model draws a fresh w for each of the k steps: its disturbance column is the k
  columns one after another, over the box repeated k times (one w held over k steps would let
  the certificate miss a disturbance that changes within a transition).

The state box, the goal and the avoid boxes are checked at the transitions' instants only: the
certificate is about the system observed and controlled every k steps, and its times count
model steps (k per transition).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from certq.model.arguments import Box


def repeated(x: ca.SX, u: ca.SX, w: ca.SX, next_state: ca.SX, reward: ca.SX,
             k: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The k-step map, the sum of its k rewards, and its disturbance column (w unchanged when
    the model has none; else k fresh copies of w, the i-th named ``<name>_<i>``)."""
    step = ca.Function("step", [x, u, w], [next_state, reward])
    p = w.numel()
    copies = [w] if p == 0 else [ca.vertcat(*(ca.SX.sym(f"{w[j].name()}_{i}")
                                               for j in range(p))) for i in range(k)]
    z, total = x, ca.SX(0)
    for i in range(k):
        z, g = step(z, u, copies[i if p else 0])
        total = g if i == 0 else total + g
    return z, total, ca.vertcat(*copies) if p else w


def repeated_box(box: Box, k: int) -> Box:
    """The disturbance box of :func:`repeated`'s column: the box once per step."""
    lo, hi = (np.tile(b, k) for b in box)
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def repeated_names(names: tuple[str, ...], k: int) -> tuple[str, ...]:
    """Labels of :func:`repeated`'s column: each name with the step it belongs to."""
    return tuple(f"{name} (step {i + 1})" for i in range(k) for name in names)
