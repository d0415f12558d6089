"""Stage 2, verified inclusion: interval evaluation of CasADi SX tapes, rounded outward.

Uses: certq.native (the compiled evaluator). Gives the later stages bounds of an expression
over boxes and product grids, the operations it can bound, and the one-ulp rounding.

Inside: the shared rounding (``interval``), the rules by family (``arithmetic``,
``elementary``, ``steps``), the registry of operations (``ops``), the tape reader (``tape``),
the numpy and C evaluators (``evaluate``, ``codegen``), grid bounds (``bounds``), the
bound on a tape's float rounding error (``float_error`` its rules, ``float_bound`` the
walker) and the tape queries and rewrites (``forms``).
"""

from certq.inclusion.bounds import (GridBounds, GridTape, bound_on_grid, bounds_of, grid_inputs,
                                    grid_tape)
from certq.inclusion.evaluate import (Bound, IntervalFunction, UnsupportedOperation,
                                      check_supported)
from certq.inclusion.float_bound import FloatErrorBound
from certq.inclusion.forms import differentiable_form, may_be_undefined, may_jump, tape_ops
from certq.inclusion.interval import down, up
from certq.inclusion.ops import SUPPORTED_OPS, op_name

__all__ = ["SUPPORTED_OPS", "Bound", "FloatErrorBound", "GridBounds", "GridTape",
           "IntervalFunction", "UnsupportedOperation", "bound_on_grid", "bounds_of",
           "check_supported", "differentiable_form", "down", "grid_inputs", "grid_tape",
           "may_be_undefined", "may_jump", "op_name", "tape_ops", "up"]
