"""Refinement: a state feedback from the tables, through the cell that holds the state.

A controller picks one input cell per state cell and applies its centre (the value itself for
``input_values``). Kinds:

* ``"low"``: argmax_a q_low(s, a), the input with the best guaranteed value;
* ``"high"``: argmax_a q_high(s, a), the most optimistic input;
* ``"certified"``: among the inputs whose q_low is within ``CERTIFIED_TOLERANCE * max(1,
  |best|)`` of the best, the one with the largest q_high. It keeps the guarantee of ``"low"``
  up to that tolerance (which covers the few ulps by which outward rounding or a solver's
  stopping point may separate inputs that are equally good) and breaks the frequent ties of the
  pessimistic table (e.g. every input of a cell that cannot be guaranteed to reach the goal) by
  the optimistic one;
* ``"safe"``, for the tables of the safety games (``solve(objective="safety")``, q_low 0
  exactly on the pairs whose successors all lie in the winning set): the first input with
  q_low == 0, which keeps every state of a winning cell in the winning set whatever the
  disturbances; elsewhere the ``"low"`` choice.

Ties go to the lowest input id.
"""

from __future__ import annotations

import numpy as np

from certq._checks import check_choice
from certq.abstraction import Abstraction

KINDS = ("low", "high", "certified", "safe")
CERTIFIED_TOLERANCE = 1e-9


def policy(q_low: np.ndarray, q_high: np.ndarray, kind: str) -> np.ndarray:
    """Input id per cell, (n_cells,), for one of ``KINDS``."""
    check_choice(kind, "kind", KINDS)
    if kind == "low":
        return np.argmax(q_low, axis=1)
    if kind == "high":
        return np.argmax(q_high, axis=1)
    if kind == "safe":
        safe = q_low == 0
        return np.where(safe.any(axis=1), np.argmax(safe, axis=1), np.argmax(q_low, axis=1))
    best = q_low.max(axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        near = (q_low >= best - CERTIFIED_TOLERANCE * np.maximum(1.0, np.abs(best))) \
            | (q_low == best)
    top = np.where(near, q_high, -np.inf).max(axis=1, keepdims=True)
    return np.argmax(near & (q_high == top), axis=1)


class Controller:
    """A state feedback refined from an abstraction: ``controller(X)`` gives the inputs.

    ``X`` of shape (n,) gives (m,), (N, n) gives (N, m); rows of states outside the state box
    (or NaN) are NaN.
    """

    def __init__(self, abstraction: Abstraction, policy: np.ndarray, kind: str) -> None:
        self.abstraction = abstraction
        self.policy = np.asarray(policy, np.int64)  # (n_cells,) input ids
        self.kind = kind
        if self.policy.shape != (abstraction.n_cells,) or np.any(self.policy < 0) \
                or np.any(self.policy >= abstraction.n_inputs):
            raise ValueError(f"policy must be {abstraction.n_cells} input ids in "
                             f"[0, {abstraction.n_inputs}), got shape {self.policy.shape}")

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, float)
        n = self.abstraction.grid.dim
        if X.ndim not in (1, 2) or X.shape[-1] != n:
            raise ValueError(f"states must have shape ({n},) or (N, {n}), got {X.shape}")
        cells = self.abstraction.cell_of(X.reshape(-1, n))
        U = self.abstraction.inputs.centres[self.policy[np.maximum(cells, 0)]]
        U[cells < 0] = np.nan
        return U[0] if X.ndim == 1 else U

    def __repr__(self) -> str:
        return f"Controller({self.kind!r}, {self.abstraction!r})"
