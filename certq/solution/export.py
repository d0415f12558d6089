"""The refined controller as a casadi.Function, and as C code through CasADi's code generator.

The function reproduces ``Controller.__call__`` exactly: the cell of a state is found by
CasADi's ``low`` on the same float edges as ``Grid.cell_of`` (the interval ``[e_k, e_{k+1})``,
the last one closed), the input of the cell is read from the policy table by a linear
interpolant evaluated at integer knots (which returns the stored value exactly), and states
outside the box give NaN.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np


def controller_function(controller, name: str = "certq_controller") -> ca.Function:
    """A casadi.Function x (n,) -> u (m,) equal to the refined controller."""
    if not name.isidentifier():
        raise ValueError(f"name must be a C identifier, got {name!r}")
    abst = controller.abstraction
    grid = abst.grid
    table = abst.inputs.centres[np.asarray(controller.policy)]  # (n_cells, m)
    x = ca.MX.sym("x", grid.dim)
    flat = ca.MX(0)
    inside = ca.MX(1)
    stride = 1
    for k in reversed(range(grid.dim)):
        flat = flat + stride * ca.low(ca.DM(grid.edges[k]), x[k])
        inside = inside * (x[k] >= grid.lo[k]) * (x[k] <= grid.hi[k])
        stride *= grid.shape[k]
    knots = [np.arange(grid.size, dtype=float)]
    outputs = []
    for j in range(table.shape[1]):
        lookup = ca.interpolant(f"{name}_u{j}", "linear", knots, table[:, j].tolist())
        outputs.append(ca.if_else(inside, lookup(flat), np.nan))
    return ca.Function(name, [x], [ca.vertcat(*outputs)], ["x"], ["u"])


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
