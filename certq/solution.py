"""The two Q-tables of an abstraction, how they were obtained, and what they guarantee."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from certq.abstraction import Abstraction
from certq.bellman import Backup, sound_shift


@dataclass(eq=False)
class Solution:
    """q_low and q_high over (cell, input) pairs of one abstraction.

    ``residual_low`` / ``residual_high`` are max |q - T q| for each table (exact Bellman
    operators of docs/abstraction.md); they are 0 for exact iterates and fixed points found by a
    game. ``sound_low`` / ``sound_high`` move the tables outward by residual / (1 - gamma), which
    makes them bounds of the exact fixed points whatever solver produced them.
    """

    abstraction: Abstraction
    gamma: float
    q_low: np.ndarray  # (n_cells, n_inputs)
    q_high: np.ndarray
    solver: str  # "vi", "game", "q-learning", "uniform"
    iterations: int  # sweeps, or table updates for learning
    residual_low: float
    residual_high: float
    init: float = 0.0
    history: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def v_low(self) -> np.ndarray:
        """max_a q_low(s, a), (n_cells,)."""
        return self.q_low.max(axis=1)

    @property
    def v_high(self) -> np.ndarray:
        return self.q_high.max(axis=1)

    @cached_property
    def backup(self) -> Backup:
        return Backup(self.abstraction, self.gamma)

    @property
    def sound_low(self) -> np.ndarray:
        """q_low moved down so that it bounds the exact lower fixed point from below."""
        return sound_shift(self.q_low, self.residual_low, self.gamma, "low")

    @property
    def sound_high(self) -> np.ndarray:
        return sound_shift(self.q_high, self.residual_high, self.gamma, "high")
