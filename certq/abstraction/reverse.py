"""The relation read backwards: for each successor id, the pairs that list it. The games
(certq.solvers.games) run on it backwards from the goal, as SCOTS's synthesis runs on the
predecessor lists its abstraction stores; :meth:`certq.Abstraction.reverse` builds it once per
abstraction. Compiled by ``reverse_kernel.c`` where :mod:`certq.native` finds a compiler, else
by numpy.
"""

from __future__ import annotations

import ctypes

import numpy as np

from certq import native
from certq.abstraction.csr import c_relation, concat_ranges


class Reverse:
    """The relation read backwards, the predecessor pairs of each successor id (cells, then
    OUTSIDE and GOAL), on which the games of certq.solvers.games run backwards from the goal
    (certq.certificate.reach runs them on the relation of a fixed policy, one input per cell).

    Two layouts; ``pending`` counts the successors of each pair in both.

    * ``"entries"``, a CSR: ``pairs[ptr[v]:ptr[v + 1]]`` lists the pairs of successor v in
      increasing order, one per entry of the relation (4 bytes each). Compiled by a counting
      sort where ``reverse_kernel.c`` is compiled (:mod:`certq.native`), else by numpy's sort:
      the same arrays (``pending`` the narrowest of uint8, uint16 and int32 compiled, int64 by
      numpy; ``compiled`` says which).
    * ``"records"`` (compiled only): in ``ptr[v]:ptr[v + 1]``, records (``blocks``, ``masks``)
      of 64 consecutive pairs and a bit per pair that lists v, 12 bytes however many of the 64
      do, and 24 while they are built (in block order, then by node). Repeated successors count
      once in ``pending``.

    By default the kernel takes records when a sample of blocks shows more than
    ``RECORD_ENTRIES`` entries per record: there their 24 bytes cost less than 4 an entry,
    and the games walk fewer steps (SCOTS's vehicle: 7, a cell's 49 inputs share successors).
    Else entries (cart-pole: 2). Both give the same games. Pair ids are int32: at most
    2**31 - 1 pairs.
    """

    RECORD_ENTRIES = 6
    SAMPLE_BLOCKS = 512

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, n_cells: int, n_in: int,
                 layout: str | None = None) -> None:
        n_pairs, n_nodes = indptr.size - 1, n_cells + 2
        if n_pairs > np.iinfo(np.int32).max:
            raise ValueError(f"{n_pairs:,} pairs: the games index pairs with int32")
        self.n_cells, self.n_in, self.n_pairs = n_cells, n_in, n_pairs
        lib = native.kernel("reverse_kernel.c")
        self.compiled = lib is not None
        if layout not in (None, "entries", "records") or (layout == "records" and lib is None):
            raise ValueError(f"layout must be 'entries', 'records' (compiled) or None, "
                             f"got {layout!r}")
        self.ptr = np.empty(n_nodes + 1, np.int64)
        self.pairs: np.ndarray | None = None
        self.blocks: np.ndarray | None = None
        self.masks: np.ndarray | None = None
        if lib is None:
            # Entries of each pair; int64, where np.subtract.at has its fast loop.
            self.pending = np.diff(indptr).astype(np.int64)
            # One sort of (successor, pair) keys; the low bits give the pairs back.
            bits = max(n_pairs - 1, 1).bit_length()
            keys = indices.astype(np.int64) << bits
            keys |= np.repeat(np.arange(n_pairs, dtype=np.int64), self.pending)
            keys.sort()
            self.ptr[:] = np.searchsorted(keys, np.arange(n_nodes + 1, dtype=np.int64) << bits)
            self.pairs = (keys & ((1 << bits) - 1)).astype(np.int32)
            return
        relation = c_relation(indptr, indices)
        n_blocks = -(-n_pairs // 64)
        if layout is None:
            counts = np.zeros(2, np.int64)
            lib.sample(_i64(n_pairs), *relation, _i64(n_nodes),
                       _i64(max(n_blocks // self.SAMPLE_BLOCKS, 1)),
                       _data(np.empty(n_nodes, np.int32)), _data(counts))
            layout = "records" if counts[1] > self.RECORD_ENTRIES * counts[0] else "entries"
        self.pending = np.empty(n_pairs, np.int32)
        if layout == "entries":
            self.pairs = np.empty(indices.size, np.int32)
            lib.entries(_i64(n_pairs), *relation, _i64(n_nodes), _data(self.ptr),
                        _data(np.empty(n_nodes, np.int64)), _data(self.pairs),
                        _data(self.pending))
            self.pending = _narrowest(self.pending)
            return
        # At most one record per entry: the pages past the records are never touched.
        node, bits = np.empty(indices.size, np.int32), np.empty(indices.size, np.uint64)
        ends = np.empty(n_blocks, np.int64)
        lib.records.restype = ctypes.c_int64
        n_records = lib.records(
            _i64(n_pairs), *relation, _i64(n_nodes), _data(np.empty(n_nodes, np.uint64)),
            _data(np.empty(n_nodes + 1, np.int32)), _data(self.ptr), _data(self.pending),
            _data(node), _data(bits), _data(ends))
        self.blocks = np.empty(n_records, np.int32)
        self.masks = np.empty(n_records, np.uint64)
        lib.place(_i64(n_blocks), _i64(n_nodes), _data(self.ptr),
                  _data(np.empty(n_nodes, np.int64)), _data(node), _data(bits), _data(ends),
                  _data(self.blocks), _data(self.masks))
        self.pending = _narrowest(self.pending)

    @property
    def counter_width(self) -> int:
        """Bytes of the compiled games' counters, 1, 2 or 4, those of ``pending``: the
        narrowest that holds every pair's count (half or a quarter of the memory the games
        walk at random)."""
        return self.pending.itemsize

    def of(self, nodes: np.ndarray) -> np.ndarray:
        """Predecessor pairs of a set of nodes, concatenated (with repeats)."""
        lo = self.ptr[nodes]
        return self.pairs[concat_ranges(lo, self.ptr[nodes + 1] - lo)]



def _narrowest(counts: np.ndarray) -> np.ndarray:
    """int32 counts as uint8 or uint16 where they all fit, else as they are."""
    top = int(counts.max(initial=0))
    for dtype in (np.uint8, np.uint16):
        if top <= np.iinfo(dtype).max:
            return counts.astype(dtype)
    return counts


def _data(a: np.ndarray) -> object:
    """A C pointer to a contiguous array (it holds the array through the call)."""
    return a.ctypes


def _i64(n: int) -> ctypes.c_int64:
    return ctypes.c_int64(n)
