"""Stage 4, the abstraction: the grid, the successor sets of every (cell, input) pair that
contain every real transition, and the reward bounds.

Uses: certq.inclusion (bounds over the grid), certq.model, certq.native (the successor
search).
"""

from certq.abstraction.build import (BASELINE_METHODS, METHODS, Abstraction, Builder, Piece,
                                     abstract, concat_ranges, index_type)
from certq.abstraction.grid import GOAL, OUTSIDE, Grid, InputSet

__all__ = ["BASELINE_METHODS", "GOAL", "METHODS", "OUTSIDE", "Abstraction", "Builder", "Grid",
           "InputSet", "Piece", "abstract", "concat_ranges", "index_type"]
