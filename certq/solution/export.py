"""The refined controller as a casadi.Function, and as C code through CasADi's code generator.

The function reproduces ``Controller.__call__`` exactly: the cell of a state is found by
CasADi's ``low`` on the same float edges as ``Grid.cell_of`` (the interval ``[e_k, e_{k+1})``,
the last one closed), the input of the cell is read from the policy table by a linear
interpolant evaluated at integer knots (which returns the stored value exactly), and states
outside the box give NaN. Over a partition, the base cell found so is the root of its split
tree, walked down as ``Partition.cell_of`` walks it: one comparison with the stored middle
edge per split, ``Partition.depth`` of them at most.

A task's controller (:class:`certq.solution.TaskController`) has memory, the automaton's
state: its function is ``(x, q) -> (u, q_next)``, ``q`` the automaton state before reading
``x`` (the automaton's initial state at the first step) and ``q_next`` the one after, to feed
back (an integer id: the function does not check it, the Python controller refuses others).
The labels of ``x`` are the same closed-box comparisons as ``valuation_of``; the
automaton's table and the policy per (cell, automaton state) are read by integer-knot
interpolants too.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from certq.abstraction import Partition


def controller_function(controller, name: str = "certq_controller") -> ca.Function:
    """A casadi.Function equal to the refined controller: x (n,) -> u (m,), or for a task's
    controller (x (n,), q) -> (u (m,), q_next)."""
    if not name.isidentifier():
        raise ValueError(f"name must be a C identifier, got {name!r}")
    if hasattr(controller, "automaton"):
        return _task_function(controller, name)
    abst = controller.abstraction
    x = ca.MX.sym("x", abst.grid.dim)
    flat, inside = _cell(abst.grid, x)
    table = abst.inputs.centres[np.asarray(controller.policy)]  # (n_cells, m)
    outputs = [ca.if_else(inside, _lookup(f"{name}_u{j}", table[:, j], flat), np.nan)
               for j in range(table.shape[1])]
    return ca.Function(name, [x], [ca.vertcat(*outputs)], ["x"], ["u"])


def _cell(cells, x: ca.MX) -> tuple[ca.MX, ca.MX]:
    """The id of x's cell as ``cell_of`` finds it (a grid's flat id, or a partition's leaf),
    and whether x is in the box."""
    if not isinstance(cells, Partition):
        return _grid_cell(cells, x)
    node, inside = _grid_cell(cells.base, x)  # the root of the base cell's split tree
    axis = cells.axis.astype(float)
    child = np.maximum(cells.child, 0).astype(float)
    middle = np.nan_to_num(cells.middle)  # read at internal nodes only; NaN would spread
    for depth in range(cells.depth):
        k = _lookup(f"certq_axis{depth}", axis, node)
        coordinate = sum((k == j) * x[j] for j in range(cells.dim))
        upper = coordinate >= _lookup(f"certq_middle{depth}", middle, node)
        node = ca.if_else(k >= 0, _lookup(f"certq_child{depth}", child, node) + upper, node)
    return _lookup("certq_leaf", cells.leaf_id.astype(float), node), inside


def _grid_cell(grid, x: ca.MX) -> tuple[ca.MX, ca.MX]:
    """The flat id of x's cell as Grid.cell_of finds it, and whether x is in the box."""
    flat, inside, stride = ca.MX(0), ca.MX(1), 1
    for k in reversed(range(grid.dim)):
        flat = flat + stride * ca.low(ca.DM(grid.edges[k]), x[k])
        inside = inside * (x[k] >= grid.lo[k]) * (x[k] <= grid.hi[k])
        stride *= grid.shape[k]
    return flat, inside


def _lookup(name: str, values: np.ndarray, at: ca.MX) -> ca.MX:
    """values[at] for an integer-valued ``at``: a linear interpolant at its integer knots."""
    values = np.asarray(values, float).reshape(-1)
    if values.size == 1:  # an interpolant needs two knots: a constant over [0, 1]
        values = np.repeat(values, 2)
    knots = [np.arange(values.size, dtype=float)]
    return ca.interpolant(name, "linear", knots, values.tolist())(at)


def _task_function(controller, name: str) -> ca.Function:
    """(x, q) -> (u, q_next) of a task's controller (module docstring)."""
    solution, aut = controller.solution, controller.automaton
    abst = solution.abstraction
    x, q = ca.MX.sym("x", abst.grid.dim), ca.MX.sym("q")
    valuation = ca.MX(0)
    for j, label in enumerate(aut.labels):
        outside_all = ca.MX(1)
        for lo, hi in solution.regions[label]:
            inside = ca.MX(1)
            for k in range(abst.grid.dim):
                inside = inside * (x[k] >= lo[k]) * (x[k] <= hi[k])
            outside_all = outside_all * (1 - inside)
        valuation = valuation + (1 << j) * (1 - outside_all)
    q_next = _lookup(f"{name}_delta", aut.delta.reshape(-1), q * aut.delta.shape[1] + valuation)
    flat, inside = _cell(abst.grid, x)
    at = q_next * abst.n_cells + flat
    policy = solution.policy.T.reshape(-1)  # (automaton state, cell) -> input id
    valid = ca.logic_and(inside, _lookup(f"{name}_won", (policy >= 0).astype(float), at))
    table = abst.inputs.centres[np.maximum(policy, 0)]
    outputs = [ca.if_else(valid, _lookup(f"{name}_u{j}", table[:, j], at), np.nan)
               for j in range(table.shape[1])]
    return ca.Function(name, [x, q], [ca.vertcat(*outputs), q_next], ["x", "q"], ["u", "q_next"])


def controller_c_code(controller, directory: str | os.PathLike,
                      name: str = "certq_controller") -> Path:
    """Write ``<name>.c`` (CasADi's generated C, with a header) into ``directory``."""
    fn = controller_function(controller, name)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    gen.add(fn)
    cwd = os.getcwd()
    try:
        os.chdir(directory)
        gen.generate()
    finally:
        os.chdir(cwd)
    return directory / f"{name}.c"


def compile_check(source: str | os.PathLike) -> bool:
    """Compile generated C to an object file with the system compiler; False if none exists."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        return False
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "controller.o"
        result = subprocess.run([cc, "-c", "-O1", str(source), "-o", str(out)],
                                capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"the generated C does not compile:\n{result.stderr}")
    return True
