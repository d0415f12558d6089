"""The Dask backend: build an abstraction in chunks on a cluster, and solve it block by block.

``certq.abstract(..., backend="dask")`` and ``certq.solve(..., backend="dask")`` call this
module; ``client=`` is any ``distributed.Client``, and without one a local cluster of
``LOCAL_WORKERS`` single-threaded worker processes runs for the call and is closed after it.

* **Build.** A chunk is a whole number of the in-memory build's slabs of rows along axis 0.
  Each worker builds its chunks with :meth:`certq.abstraction.build.Builder.rows`, the code
  the numpy backend runs on all rows at once, so every number comes from the same arrays. The
  client fetches each piece as soon as it is done, so a worker holds only the chunk it builds
  and pieces not fetched yet; it writes the reward bounds in place at once, refuses a relation
  over ``memory_limit`` as soon as the pieces received exceed it, and joins the relation's
  pieces into one :class:`certq.Abstraction`, identical to the numpy backend's.
* **Solve.** Value iteration over blocks of rows. Each block lives on one worker as a
  :class:`certq.solution.bellman.Backup` of its rows, whose successor ids are renumbered into
  its halo: the range of cells its successors reach, which a bounded reach keeps near the
  block's own rows. A sweep backs up every block with ``Backup.targets`` from the successor
  values of the previous iterate, which the worker fetches from the blocks that hold its halo;
  only the largest change of each block comes back to the client. The iterates, the stopping
  rule and the residuals are those of ``solve(abst, gamma, solver="vi")``.

Models travel to the workers by pickle inside CasADi's pickle context
(``casadi.global_pickle_context``), the only way SX expressions pickle; this works for any
:class:`certq.Model`, bundled or user-built.
"""

from __future__ import annotations

import math
import pickle
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator

import casadi as ca
import numpy as np

try:
    import distributed
except ImportError as err:
    raise ImportError("backend='dask' needs dask and distributed: pip install 'certq[dask]'") \
        from err

from certq._checks import Progress, ResidualProgress
from certq.abstraction import Abstraction, Builder, Grid, Piece, index_type
from certq.solution import Backup, Solution, max_change

LOCAL_WORKERS = 2
"""Worker processes of the local cluster started when no client is given."""
CHUNK_PAIRS = 1 << 16
"""Pairs a build chunk aims at: its piece and temporaries stay far below a worker's memory."""
BLOCK_BYTES = 1 << 26
"""Relation bytes a solve block aims at (at least one block per worker)."""
AHEAD = 4
"""Sweeps of value iteration in flight at once."""


def check_client(client: object) -> None:
    """``client`` must be a ``distributed.Client`` or None (a local cluster)."""
    if client is not None and not isinstance(client, distributed.Client):
        raise TypeError(f"client must be a distributed.Client or None, got "
                        f"{type(client).__name__}")


@contextmanager
def _session(client: distributed.Client | None) -> Iterator[distributed.Client]:
    """The given client, or one of a local cluster that is closed on exit."""
    if client is not None:
        yield client
        return
    with distributed.LocalCluster(n_workers=LOCAL_WORKERS, threads_per_worker=1,
                                  processes=True, dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as local:
        yield local


def _workers(client: distributed.Client) -> list[str]:
    client.wait_for_workers(1)
    return sorted(client.nthreads())


class _Portable:
    """A value that pickles inside CasADi's pickle context, so that dask can send, move and
    spill objects that hold a model (SX expressions pickle nowhere else)."""

    def __init__(self, value: object) -> None:
        self.value = value

    def __reduce__(self) -> tuple:
        with ca.global_pickle_context():
            return _unpickle, (pickle.dumps(self.value),)


def _unpickle(data: bytes) -> _Portable:
    with ca.global_unpickle_context():
        return _Portable(pickle.loads(data))


def _cuts(n: int, parts: int) -> np.ndarray:
    """Boundaries of at most ``parts`` near-equal ranges covering [0, n)."""
    return np.unique(np.linspace(0, n, min(parts, n) + 1).round().astype(np.int64))


# --------------------------------------------------------------------------------- build
def _build_chunk(job: _Portable, start: int, stop: int, terminal: np.ndarray) -> Piece:
    return job.value.rows(start, stop, terminal)


def build(builder: Builder, terminal: np.ndarray, limit: int,
          client: distributed.Client | None, progress: Progress | None) -> Piece:
    """The relation and reward bounds of every row, built in chunks on the cluster
    (``client`` already checked by :func:`check_client`, through ``certq.abstract``)."""
    rows, per_slab, row_cells = builder.grid.shape[0], builder.rows_per_slab, builder.row_cells
    n_in = builder.inputs.size
    g_low, g_high = np.empty((builder.grid.size, n_in)), np.empty((builder.grid.size, n_in))
    with _session(client) as cl:
        parts = max(2 * len(_workers(cl)), math.ceil(builder.grid.size * n_in / CHUNK_PAIRS))
        bounds = np.minimum(_cuts(math.ceil(rows / per_slab), parts) * per_slab, rows).tolist()
        job = cl.scatter(_Portable(builder), broadcast=True, hash=False)
        pending = {}
        for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            fut = cl.submit(_build_chunk, job, a, b, terminal[a * row_cells:b * row_cells],
                            pure=False)
            pending[fut.key] = (i, fut)
        relations: list = [None] * len(pending)
        received = done = 0
        try:
            for fut in distributed.as_completed([f for _, f in pending.values()]):
                i, _ = pending.pop(fut.key)
                piece = fut.result()
                cells = slice(bounds[i] * row_cells, bounds[i + 1] * row_cells)
                g_low[cells], g_high[cells] = piece.g_low, piece.g_high
                relations[i] = (piece.indptr, piece.indices)
                received += piece.indices.size
                builder.check_memory(received, limit, complete=not pending)
                done += piece.g_low.size
                if progress is not None:
                    progress(done, g_low.size)
        except BaseException:
            cl.cancel([f for _, f in pending.values()])
            raise
    return Piece(*_concatenate(relations, g_low.size), g_low, g_high)


def _concatenate(relations: list, n_pairs: int) -> tuple[np.ndarray, np.ndarray]:
    """The CSR pieces (indptr, indices) of consecutive rows as one; each is dropped once
    copied."""
    total = sum(r[1].size for r in relations)
    indptr = np.zeros(n_pairs + 1, index_type(total))
    indices = np.empty(total, np.int32)
    pair = entry = 0
    for i in range(len(relations)):
        (local, ids), relations[i] = relations[i], None
        out = indptr[pair + 1:pair + local.size]
        out[:] = local[1:]
        out += entry
        indices[entry:entry + ids.size] = ids
        pair, entry = pair + local.size - 1, entry + ids.size
    return indptr, indices


# --------------------------------------------------------------------------------- solve
@dataclass(frozen=True)
class _Block:
    """Block ``index``: cells [c0, c1) (whole rows), the halo [lo, hi) of cells its successors
    reach, and where the halo's values are: (block j, first, last) in j's own cell ids."""

    index: int
    cells: tuple[int, int]
    halo: tuple[int, int]
    sources: tuple[tuple[int, int, int], ...] = ()


def _cut_block(abst: Abstraction, index: int, start: int, stop: int
               ) -> tuple[Abstraction, _Block]:
    """The abstraction of rows [start, stop) with successor ids renumbered into their halo:
    cell c is c - lo, OUTSIDE and GOAL follow the halo. Backup needs nothing else."""
    row = abst.n_cells // abst.grid.shape[0]
    c0, c1 = start * row, stop * row
    p0, p1 = c0 * abst.n_inputs, c1 * abst.n_inputs
    succ = abst.indices[abst.indptr[p0]:abst.indptr[p1]]
    cells = succ < abst.n_cells
    lo, hi = (int(succ[cells].min()), int(succ[cells].max()) + 1) if cells.any() else (0, 0)
    local = np.where(cells, succ - lo, succ - abst.n_cells + (hi - lo)).astype(np.int32)
    g = abst.grid
    grid = Grid(np.r_[g.edges[0][start], g.lo[1:]], np.r_[g.edges[0][stop], g.hi[1:]],
                (stop - start, *g.shape[1:]))
    part = Abstraction(
        model=abst.model, grid=grid, inputs=abst.inputs, method=abst.method,
        indptr=abst.indptr[p0:p1 + 1] - abst.indptr[p0], indices=local,
        g_low=abst.g_low[c0:c1], g_high=abst.g_high[c0:c1], goal_inside=abst.goal_inside[c0:c1],
        goal_meets=abst.goal_meets[c0:c1], avoid_inside=abst.avoid_inside[c0:c1],
        avoid_meets=abst.avoid_meets[c0:c1])
    return part, _Block(index, (c0, c1), (lo, hi))


def _with_sources(blocks: list[_Block]) -> list[_Block]:
    """Each block with the slices of the blocks whose cells its halo covers, in cell order."""
    out = []
    for b in blocks:
        lo, hi = b.halo
        sources = tuple((o.index, max(lo, o.cells[0]) - o.cells[0], min(hi, o.cells[1]) -
                         o.cells[0]) for o in blocks if o.cells[0] < hi and lo < o.cells[1])
        out.append(_Block(b.index, b.cells, b.halo, sources))
    return out


def _block_backup(part: _Portable, gamma: float) -> _Portable:
    return _Portable(Backup(part.value, gamma))


def _initial(backup: _Portable, init: float) -> tuple[np.ndarray, np.ndarray]:
    return backup.value.initial(init)


def _halo(backup: _Portable, tables: tuple, first: int, last: int):
    """Successor values of the block's cells [first, last), then OUTSIDE and GOAL."""
    return backup.value.values(tables[0][first:last], tables[1][first:last])


def _sweep(backup: _Portable, block: _Block, tables: tuple, *halos: tuple):
    """One backup of every pair of the block from the successor values of its halo: its own
    cells' from its tables, the others' as ``_halo`` sent them (in the order of the sources).

    ``Backup.sweep`` reads the tables it is given only through ``Backup.values``, the max over
    their columns, at the successor ids; so the halo's values as a one-column table over the
    halo's cells are exactly what it needs.
    """
    backup = backup.value
    sent = iter(halos)
    parts = [backup.values(tables[0][a:b], tables[1][a:b]) if j == block.index else next(sent)
             for j, a, b in block.sources]
    v_low = np.concatenate([np.empty(0)] + [p[0][:-2] for p in parts])  # cells only
    v_high = np.concatenate([np.empty(0)] + [p[1][:-2] for p in parts])
    return backup.sweep(v_low[:, None], v_high[:, None])


def _change(new: tuple, old: tuple) -> tuple[float, float]:
    return max_change(new[0], old[0]), max_change(new[1], old[1])


@dataclass(frozen=True)
class _Placement:
    """The cluster's client and each block's home worker, where its tables are."""

    client: distributed.Client
    homes: list[list[str]]

    def on_home(self, i: int, fn: Callable, *args: object) -> distributed.Future:
        """Block i's tasks run where its tables are (a preference: any worker can)."""
        return self.client.submit(fn, *args, workers=self.homes[i], allow_other_workers=True,
                                  pure=False)


def solve(abst: Abstraction, gamma: float, *, tol: float, iterations: int | None,
          init: float, max_iterations: int, solver: str, progress: Progress | None,
          client: distributed.Client | None) -> Solution:
    """``solve(abst, gamma, solver="vi", ...)`` over blocks of rows on the cluster.

    Arguments are those of :func:`certq.solve`, already checked (``client`` by
    :func:`check_client`); :func:`certq.solve` warns when ``max_iterations`` stops it short.
    The max_change of a table is the max of its blocks' (rounding up is monotone), so every
    decision and every number is the in-memory value iteration's.
    """
    if solver in ("game", "strategy"):
        raise ValueError(f"backend='dask' runs value iteration; solver={solver!r} needs "
                         f"backend='numpy'")
    stop_tol, limit = (-math.inf, iterations) if iterations is not None else (tol,
                                                                              max_iterations)
    with _session(client) as cl:
        place, backups, blocks = _place_blocks(abst, gamma, cl)
        states = [place.on_home(i, _initial, bk, init) for i, bk in enumerate(backups)]
        report = ResidualProgress(progress, tol) if iterations is None else \
            ResidualProgress(progress, None, iterations)
        tables, changes = _iterate(place, backups, blocks, states, stop_tol, limit, report)
    k = len(changes) - 1
    report.finish(k, float(changes[k].max()))
    return _solution(abst, gamma, tables, changes, init)


def _place_blocks(abst: Abstraction, gamma: float, cl: distributed.Client
                  ) -> tuple[_Placement, list[distributed.Future], list[_Block]]:
    """Cut the abstraction into blocks of rows (at least one per worker) and build each
    block's Backup on its home worker."""
    workers = _workers(cl)
    bounds = _cuts(abst.grid.shape[0],
                   max(len(workers), math.ceil(abst.nbytes / BLOCK_BYTES))).tolist()
    place = _Placement(cl, [[workers[i % len(workers)]] for i in range(len(bounds) - 1)])
    backups, blocks = [], []
    for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        part, block = _cut_block(abst, i, a, b)
        backups.append(place.on_home(i, _block_backup,
                                     cl.scatter(_Portable(part), workers=place.homes[i],
                                                hash=False),
                                     gamma))
        blocks.append(block)
    return place, backups, _with_sources(blocks)


def _iterate(place: _Placement, backups: list[distributed.Future], blocks: list[_Block],
             states: list[distributed.Future], stop_tol: float, limit: int,
             report: ResidualProgress) -> tuple[list, list[np.ndarray]]:
    """Sweep until a change is within ``stop_tol`` or ``limit`` sweeps are done: the tables
    of the last iterate, per block, and the largest change (low, high) of every sweep."""
    # Sweeps are submitted up to AHEAD before their changes are known: the iterates do not
    # depend on when the loop stops, so this only hides the round trips to the client.
    ahead: deque = deque()
    changes: list[np.ndarray] = []
    while True:
        while len(ahead) < AHEAD and len(changes) + len(ahead) <= limit:
            new = [place.on_home(i, _sweep, backups[i], blk, states[i],
                                 *[place.on_home(j, _halo, backups[j], states[j], a, b)
                                   for j, a, b in blk.sources if j != i])
                   for i, blk in enumerate(blocks)]
            ahead.append((states, [place.on_home(i, _change, n, s)
                                   for i, (n, s) in enumerate(zip(new, states))]))
            states = new
        current, change = ahead.popleft()
        changes.append(np.max(place.client.gather(change), axis=0))
        k = len(changes) - 1
        if changes[k].max() <= stop_tol or k == limit:
            break
        report.sweep(k + 1, float(changes[k].max()))
    return place.client.gather(current), changes


def _solution(abst: Abstraction, gamma: float, tables: list, changes: list[np.ndarray],
              init: float) -> Solution:
    """The Solution of the last iterate, the blocks' tables joined in row order."""
    k = len(changes) - 1
    history = np.array(changes).reshape(-1, 2)
    return Solution(abst, gamma, np.concatenate([t[0] for t in tables]),
                    np.concatenate([t[1] for t in tables]), "vi", k, float(history[k, 0]),
                    float(history[k, 1]), init,
                    {"change_low": history[:k, 0].copy(), "change_high": history[:k, 1].copy()})
