"""Stage 4, the abstraction: the grid, the successor sets of every (cell, input) pair that
contain every real transition, and the reward bounds.

Modules: ``grid`` (cells and input cells), ``relation`` (:class:`Abstraction`, the data, and
the CSR helpers), ``enclosures`` (the sound methods and the reward bounds), ``slab`` (the cells
of one build step), ``successors`` (boxes to cell ids), ``baseline`` (the unsound "centre"
model), ``build`` (:func:`abstract` and the :class:`Builder` both backends run) and
``labels`` (labelled regions decided on cells), ``reverse`` (the relation read
backwards, for the games), ``partition`` (adaptive partitions: base cells split in halves) and
``leaves`` (Sigma_D over a partition's leaves, built anew or after a split).

Uses: certq.inclusion (bounds over the grid), certq.model, certq.native (the successor
search).
"""

from certq.abstraction.baseline import BASELINE_METHODS
from certq.abstraction.build import Builder, abstract
from certq.abstraction.enclosures import METHODS
from certq.abstraction.grid import GOAL, OUTSIDE, Grid, InputSet
from certq.abstraction.labels import CellLabels, label_cells
from certq.abstraction.leaves import abstract_leaves, split_abstraction
from certq.abstraction.partition import Partition
from certq.abstraction.csr import c_relation, concat_ranges, index_type, pair_ids
from certq.abstraction.relation import Abstraction, Piece
from certq.abstraction.reverse import Reverse

__all__ = ["BASELINE_METHODS", "GOAL", "METHODS", "OUTSIDE", "Abstraction", "Builder",
           "CellLabels", "Grid", "InputSet", "Partition", "Piece", "Reverse", "abstract",
           "abstract_leaves", "c_relation",
           "concat_ranges", "index_type", "label_cells", "pair_ids", "split_abstraction"]
