"""Stage 7, refinement: adaptive partitions grown where the guarantee needs them. Each round
solves the abstraction over the current leaves, picks the leaves to split by the rule of
``rules`` (the closed loop's paths from a start region, or the winning set's boundary; largest
gap first; balanced along the flow on a tube) and rebuilds only what the split changes
(``loop``).

Uses: certq.abstraction (the partition, its abstraction and the rebuild after a split),
certq.solvers (the solve of each round), certq.solution (the controller's inputs).
"""

from certq.refinement.loop import Refinement, Round, refine

__all__ = ["Refinement", "Round", "refine"]
