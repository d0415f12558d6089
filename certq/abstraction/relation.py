"""The finite symbolic model Sigma_D as data: the relation, the reward bounds and, for the
games, the relation read backwards (:mod:`certq.abstraction.reverse`).

The relation is an int32 CSR array over the pairs, pair p = cell * n_inputs + input. Two
pseudo-successors are stored after the cells of a pair: ``n_cells`` (OUTSIDE, the successor box
leaves the state box or the map is undefined somewhere on the pair) and ``n_cells + 1`` (GOAL,
part of the successor box lies in the goal beyond the state box). ``successors`` reports them
as :data:`certq.OUTSIDE` and :data:`certq.GOAL`. Treatments of goal, avoid and leaving are
described in docs/abstraction.md; they keep Theorem 3 true.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from certq import native
from certq.abstraction.enclosures import METHODS
from certq.abstraction.reverse import Reverse
from certq.abstraction.grid import GOAL, OUTSIDE, Grid, InputSet
from certq.abstraction.partition import Partition
from certq.model import Model


@dataclass(eq=False)
class Abstraction:
    """Sigma_D: cells, input cells, the transition relation and the reward bounds."""

    model: Model
    grid: Grid | Partition  # the cells: a uniform grid, or the leaves of a partition
    inputs: InputSet
    method: str  # the enclosure (see ``enclosure``); the name saved in files
    indptr: np.ndarray  # (n_cells * n_inputs + 1,), pair p = cell * n_inputs + input
    indices: np.ndarray  # int32 successor ids; n_cells = OUTSIDE, n_cells + 1 = GOAL
    g_low: np.ndarray  # (n_cells, n_inputs)
    g_high: np.ndarray
    goal_inside: np.ndarray  # (n_cells,) cell lies in the goal box
    goal_meets: np.ndarray  # cell meets the goal box
    avoid_inside: np.ndarray  # cell lies in one avoid box
    avoid_meets: np.ndarray  # cell meets some avoid box
    lipschitz: tuple[float, ...] | None = None  # (L_fx, L_fu[, L_fw]) used by "lipschitz"
    build_seconds: float = 0.0
    info: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ sizes
    @property
    def sound(self) -> bool:
        """Whether the successor sets over-approximate the reachable sets (not the baseline)."""
        return self.method in METHODS

    @property
    def enclosure(self) -> str:
        """The enclosure the successor sets were built with, ``abstract(enclosure=...)``;
        stored as ``method``, its name in saved files."""
        return self.method

    @property
    def n_cells(self) -> int:
        return self.grid.size

    @property
    def n_inputs(self) -> int:
        return self.inputs.size

    @property
    def n_pairs(self) -> int:
        return self.n_cells * self.n_inputs

    @property
    def n_transitions(self) -> int:
        """Stored successor entries, pseudo-successors included."""
        return int(self.indices.size)

    @property
    def nbytes(self) -> int:
        """Memory of the stored relation (indptr and indices)."""
        return int(self.indptr.nbytes + self.indices.nbytes)

    @property
    def counts(self) -> np.ndarray:
        """Number of stored successors of each pair, (n_cells, n_inputs)."""
        return np.diff(self.indptr).reshape(self.n_cells, self.n_inputs)

    @property
    def terminal(self) -> np.ndarray:
        """Cells whose every point is terminal (inside the goal or an avoid box)."""
        return self.goal_inside | self.avoid_inside

    @property
    def enabled(self) -> np.ndarray:
        """(n_cells, n_inputs): pairs none of whose successors is OUTSIDE."""
        where = np.flatnonzero(self.indices == self.n_cells)
        pairs = np.searchsorted(self.indptr, where, side="right") - 1
        leaves = np.zeros(self.n_pairs, bool)
        leaves[pairs] = True
        return ~leaves.reshape(self.n_cells, self.n_inputs)

    # ----------------------------------------------------------------- lookup
    def cell_of(self, X: np.ndarray) -> np.ndarray:
        return self.grid.cell_of(X)

    def cell_bounds(self, S: object) -> tuple[np.ndarray, np.ndarray]:
        return self.grid.cell_bounds(S)

    def input_of(self, U: np.ndarray) -> np.ndarray:
        return self.inputs.input_of(U)

    def input_bounds(self, A: object) -> tuple[np.ndarray, np.ndarray]:
        return self.inputs.bounds(A)

    def successors(self, s: int, a: int) -> np.ndarray:
        """Successor cell ids of the pair (s, a); OUTSIDE and GOAL for the pseudo-successors."""
        s, a = int(s), int(a)
        if not (0 <= s < self.n_cells and 0 <= a < self.n_inputs):
            raise IndexError(f"pair ({s}, {a}) outside [0, {self.n_cells}) x [0, {self.n_inputs})")
        p = s * self.n_inputs + a
        out = self.indices[self.indptr[p]:self.indptr[p + 1]].astype(np.int64)
        out[out == self.n_cells] = OUTSIDE
        out[out == self.n_cells + 1] = GOAL
        return out

    @property
    def reward_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.g_low, self.g_high

    @cached_property
    def constant_cost(self) -> tuple[float | None, str]:
        """The reward c < 0 of every non-terminal pair when both bounds are that constant and
        every such pair has successors, the condition the time-to-goal games put on the
        relation (certq.solvers.games adds the discount's); else (None, why not)."""
        live = ~self.terminal
        if not live.any():
            return None, "every cell is terminal"
        dead = self.terminal[:, None]  # masks, not copies of the live rows: cheaper

        def holds(where: np.ndarray) -> bool:
            """Whether a (n_cells, n_inputs) mask holds on every live pair; in place, as at
            1e7 pairs each temporary is fresh memory."""
            where |= dead
            return bool(where.all())

        c = float(self.g_low[np.argmax(live), 0])
        if not (c < 0 and holds(self.g_low == c) and holds(self.g_high == c)):
            return None, ("the reward bounds are not one negative constant on every "
                          "non-terminal pair")
        if not holds((self.indptr[1:] != self.indptr[:-1]).reshape(dead.size, -1)):
            return None, "some non-terminal pair has no successors"
        return c, ""

    def reverse(self) -> Reverse:
        """The relation read backwards (:class:`Reverse`), built on first use with the
        compiled kernel or numpy, whichever :mod:`certq.native` offers then, and kept for
        each. :func:`certq.abstract` builds it with the relation when the games apply
        (:attr:`constant_cost`), as SCOTS's abstraction stores its predecessor lists."""
        kept = self.__dict__.setdefault("_reverse", {})
        key = native.enabled()
        if key not in kept:
            kept[key] = Reverse(self.indptr, self.indices, self.n_cells, self.n_inputs)
        return kept[key]

    @cached_property
    def digest(self) -> str:
        """A hash of everything that defines the abstraction, for matching saved solutions."""
        h = hashlib.sha256()
        for arr in (self.indptr, self.indices, self.g_low, self.g_high, self.goal_inside,
                    self.goal_meets, self.avoid_inside, self.avoid_meets, self.inputs.lo,
                    self.inputs.hi, *self.grid.identity()):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(f"{self.model.name}|{self.method}".encode())
        return h.hexdigest()[:20]

    def __repr__(self) -> str:
        cells = self.grid.shape if isinstance(self.grid, Grid) else self.grid.describe()
        return (f"Abstraction({self.model.name!r}, cells={cells!r}, "
                f"inputs={self.n_inputs}, method={self.method!r}, "
                f"transitions={self.n_transitions}, {self.nbytes / 2**20:.1f} MiB)")


@dataclass(frozen=True)
class Piece:
    """The CSR relation (``indptr`` from 0) and reward bounds of the pairs of a range of rows."""

    indptr: np.ndarray
    indices: np.ndarray
    g_low: np.ndarray  # (cells of the rows, n_inputs)
    g_high: np.ndarray
