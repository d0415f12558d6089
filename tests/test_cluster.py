"""The Dask backend on a local cluster of two worker processes: the same tables as in memory."""

from __future__ import annotations

import multiprocessing
import resource
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import certq
from certq.abstraction import Builder

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
WORKER_MEMORY = 384 * 2**20
"""memory_limit of each worker: the over-memory build's result is larger."""
VALUES = [[-1.0], [0.0], [1.0]]
TABLES = ("indptr", "indices", "g_low", "g_high", "goal_inside", "goal_meets", "avoid_inside",
          "avoid_meets")


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0", memory_limit=WORKER_MEMORY) as cluster, \
            distributed.Client(cluster) as c:
        yield c


def assert_same_abstraction(a: certq.Abstraction, b: certq.Abstraction) -> None:
    for name in TABLES:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    assert a.digest == b.digest


def assert_same_solution(a: certq.Solution, b: certq.Solution) -> None:
    assert np.array_equal(a.q_low, b.q_low) and np.array_equal(a.q_high, b.q_high)
    assert (a.solver, a.iterations, a.residual_low, a.residual_high) == \
        (b.solver, b.iterations, b.residual_low, b.residual_high)
    assert a.history.keys() == b.history.keys()
    for key in a.history:
        assert np.array_equal(a.history[key], b.history[key]), key


def _peak_rss() -> int:
    """Peak resident memory of the calling process's own address space, in bytes: VmHWM, not
    ru_maxrss, which a spawned worker inherits from the (large) test process across exec."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


# ---------------------------------------------------------------------------------- build
@pytest.mark.parametrize("name, kwargs, chunks", [
    ("mountain_car", dict(cells=(400, 400), input_values=VALUES), 8),
    ("mountain_car", dict(cells=(200, 200), input_values=VALUES, enclosure="local-lipschitz"), 2),
    ("mountain_car", dict(cells=(600, 60), inputs=2, enclosure="lipschitz"), 2),
    ("scots_vehicle", dict(cells=(20, 20, 14), enclosure="interval"), 5),
], ids=["car-jacobian", "car-local-lipschitz", "car-lipschitz-input-cells", "vehicle-3d"])
def test_dask_build_gives_the_numpy_tables(client, name: str, kwargs: dict, chunks: int) -> None:
    """Chunks of slabs built on two workers and joined: every table equal, dtype included."""
    model = certq.load_model(name)
    if name == "scots_vehicle":
        from certq.models.scots_vehicle import INPUT_VALUES
        kwargs = dict(kwargs, input_values=INPUT_VALUES)
    calls = []
    on_cluster = certq.abstract(model, **kwargs, backend="dask", client=client,
                                progress=lambda done, total: calls.append((done, total)))
    assert_same_abstraction(on_cluster, certq.abstract(model, **kwargs))
    assert len(calls) == chunks  # one call per chunk received, so it was cut as expected
    assert calls[-1] == (on_cluster.n_pairs, on_cluster.n_pairs)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


def test_without_a_client_a_local_cluster_runs_for_the_call_and_is_closed() -> None:
    model = certq.load_model("mountain_car")
    before = set(multiprocessing.active_children())
    built = certq.abstract(model, cells=(30, 20), input_values=VALUES, backend="dask")
    assert_same_abstraction(built, certq.abstract(model, cells=(30, 20), input_values=VALUES))
    assert set(multiprocessing.active_children()) <= before  # its worker processes are gone


def test_a_build_larger_than_any_worker_memory_limit_finishes(client) -> None:
    """The relation alone is larger than each worker's memory_limit; no worker came near it,
    none was restarted, and the client holds the whole abstraction."""
    workers = set(client.nthreads())
    limits = {w["memory_limit"] for w in client.scheduler_info(n_workers=-1)["workers"].values()}
    assert limits == {WORKER_MEMORY}
    model = certq.load_model("mountain_car")
    abst = certq.abstract(model, cells=(680, 680), input_values=VALUES, enclosure="lipschitz",
                          backend="dask", client=client)
    peaks = client.run(_peak_rss)
    print(f"relation {abst.nbytes / 2**20:.0f} MiB ({abst.n_transitions:,} transitions), "
          f"worker memory_limit {WORKER_MEMORY / 2**20:.0f} MiB, worker peak RSS "
          f"{', '.join(f'{p / 2**20:.0f}' for p in peaks.values())} MiB")
    assert abst.nbytes > WORKER_MEMORY
    assert set(peaks) == workers
    assert max(peaks.values()) < WORKER_MEMORY
    # The rows at both ends, built in this process by the numpy backend's code.
    builder = Builder(model, abst.grid, abst.inputs, "lipschitz",
                      (*abst.lipschitz, 0.0, abst.info["eta"], abst.info["mu"],
                       abst.info["omega"]))
    rows, row_cells = abst.grid.shape[0], builder.row_cells
    for start, stop in ((0, 3), (rows - 3, rows)):
        piece = builder.rows(start, stop, abst.terminal[start * row_cells:stop * row_cells])
        pairs = slice(start * row_cells * abst.n_inputs, stop * row_cells * abst.n_inputs + 1)
        entries = slice(abst.indptr[pairs.start], abst.indptr[pairs.stop - 1])
        assert np.array_equal(abst.indptr[pairs] - abst.indptr[pairs.start], piece.indptr)
        assert np.array_equal(abst.indices[entries], piece.indices)
        assert np.array_equal(abst.g_low[start * row_cells:stop * row_cells], piece.g_low)


def test_a_relation_over_memory_limit_is_refused(client) -> None:
    model = certq.load_model("mountain_car")
    full = certq.abstract(model, cells=(400, 400), input_values=VALUES)
    with pytest.raises(MemoryError, match="would store at least .* over the limit"):
        certq.abstract(model, cells=(400, 400), input_values=VALUES, backend="dask",
                       client=client, memory_limit=full.nbytes // 4)
    exact = certq.abstract(model, cells=(400, 400), input_values=VALUES, backend="dask",
                           client=client, memory_limit=full.nbytes)
    assert exact.digest == full.digest


# ---------------------------------------------------------------------------------- solve
@pytest.fixture(scope="module")
def car() -> certq.Abstraction:
    return certq.abstract(certq.load_model("mountain_car"), cells=(40, 40), input_values=VALUES)


def test_dask_value_iteration_gives_the_in_memory_iterates(client, car) -> None:
    """To the stopping rule, residuals and history, sweep for sweep (auto means vi here)."""
    calls, ours = [], []
    memory = certq.solve(car, 0.8, tol=1e-6, solver="vi", progress=lambda *c: calls.append(c))
    on_cluster = certq.solve(car, 0.8, tol=1e-6, backend="dask", client=client,
                             progress=lambda *c: ours.append(c))
    assert_same_solution(on_cluster, memory)
    assert ours == calls
    assert 10 < memory.iterations < 200


def test_dask_iterations_are_the_kth_iterates_on_a_3d_model(client) -> None:
    from certq.models.scots_vehicle import INPUT_VALUES

    abst = certq.abstract(certq.load_model("scots_vehicle"), cells=(16, 16, 8),
                          input_values=INPUT_VALUES[::4])
    for k in (0, 1, 12):
        assert_same_solution(
            certq.solve(abst, 0.95, iterations=k, init=-3.0, backend="dask", client=client),
            certq.solve(abst, 0.95, iterations=k, init=-3.0))


def test_dask_value_iteration_warns_at_max_iterations_like_in_memory(client, car) -> None:
    with pytest.warns(RuntimeWarning, match="max_iterations=3") as ours:
        on_cluster = certq.solve(car, 0.9, max_iterations=3, backend="dask", client=client)
    with pytest.warns(RuntimeWarning) as theirs:
        memory = certq.solve(car, 0.9, max_iterations=3, solver="vi")
    assert str(ours[0].message) == str(theirs[0].message)
    assert_same_solution(on_cluster, memory)


def test_a_hand_built_model_whose_terminal_block_has_no_successors(client) -> None:
    """A model built here travels to the workers too; the block of goal rows has an empty
    halo."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    drift = certq.Model(x, u, ca.vertcat(x[0] + 0.05 * u[0], 0.9 * x[1]),
                        state_bounds=([0.0, 0.0], [1.0, 1.0]), input_bounds=([-1.0], [1.0]),
                        goal=([0.5, 0.0], [1.0, 1.0]), name="drift")
    abst = certq.abstract(drift, cells=(20, 10), input_values=VALUES, backend="dask",
                          client=client)
    assert_same_abstraction(abst, certq.abstract(drift, cells=(20, 10), input_values=VALUES))
    assert abst.counts[abst.n_cells // 2:].sum() == 0
    assert_same_solution(certq.solve(abst, 0.9, backend="dask", client=client),
                         certq.solve(abst, 0.9, solver="vi"))


# --------------------------------------------------------------------------------- errors
def test_bad_backends_and_clients_are_refused(client, car) -> None:
    model = car.model
    for call in (lambda **kw: certq.abstract(model, cells=(4, 4), input_values=VALUES, **kw),
                 lambda **kw: certq.solve(car, 0.9, **kw)):
        with pytest.raises(ValueError, match="backend must be one of numpy, dask"):
            call(backend="spark")
        with pytest.raises(TypeError, match="client must be a distributed.Client"):
            call(backend="dask", client="tcp://127.0.0.1:8786")
        with pytest.raises(ValueError, match="client= is only used by backend='dask'"):
            call(client=client)
    with pytest.raises(ValueError, match="solver='game' needs backend='numpy'"):
        certq.solve(car, 0.9, solver="game", backend="dask", client=client)
    with pytest.raises(ValueError, match="enclosure='centre' is built in memory only"):
        certq.abstract(model, cells=(4, 4), input_values=VALUES, enclosure="centre",
                       backend="dask", client=client)


def test_without_dask_certq_imports_and_the_backend_names_the_extra() -> None:
    code = ("import sys\n"
            "sys.modules['distributed'] = sys.modules['dask'] = None\n"
            "import certq\n"
            "model = certq.load_model('mountain_car')\n"
            "car = certq.abstract(model, cells=(4, 4), input_values=[[0.0]])\n"
            "try:\n"
            "    certq.abstract(model, cells=(4, 4), input_values=[[0.0]], backend='dask')\n"
            "except ImportError as err:\n"
            "    print(err)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=True)
    assert "pip install 'certq[dask]'" in out.stdout, out.stderr
