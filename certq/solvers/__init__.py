"""Stage 6, the solvers: the two tables of an abstraction by value iteration, by the
time-to-goal games, or learned by interval Q-learning.

Uses: certq.solution (the Solution they fill, the Bellman operators), certq.abstraction,
certq.native (the compiled sweeps and learning steps).
"""

from certq.solvers.learning import kernel_available, learn, learn_uniform
from certq.solvers.value_iteration import (SOLVERS, Reverse, game_cost, solve, steps_value,
                                           worst_case)

__all__ = ["SOLVERS", "Reverse", "game_cost", "kernel_available", "learn", "learn_uniform",
           "solve", "steps_value", "worst_case"]
