"""Stage 2, verified inclusion: interval evaluation of CasADi SX tapes, rounded outward.

Uses: certq.native (the compiled evaluator). Gives the later stages bounds of an expression
over boxes and product grids, the operations it can bound, and the one-ulp rounding.
"""

from certq.inclusion.evaluate import (SUPPORTED_OPS, Bound, GridBounds, GridTape,
                                      IntervalFunction, UnsupportedOperation, bound_on_grid,
                                      bounds_of, check_supported, differentiable_form, grid_tape,
                                      may_be_undefined, may_jump, op_name, tape_ops)
from certq.inclusion.interval import down, up

__all__ = ["SUPPORTED_OPS", "Bound", "GridBounds", "GridTape", "IntervalFunction",
           "UnsupportedOperation", "bound_on_grid", "bounds_of", "check_supported",
           "differentiable_form", "down", "grid_tape", "may_be_undefined", "may_jump", "op_name",
           "tape_ops", "up"]
