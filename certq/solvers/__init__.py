"""Stage 6, the solvers: the two tables of an abstraction by value iteration, by the
time-to-goal games, or learned by interval Q-learning.

Uses: certq.solution (the Solution they fill, the Bellman operators), certq.abstraction,
certq.native (the compiled sweeps and learning steps).
"""

from certq.solvers.games import Reverse, game_cost, steps_value, worst_case
from certq.solvers.learning import kernel_available, learn, learn_uniform
from certq.solvers.names import LEARNERS, SOLVERS, SOUND_SOLVERS
from certq.solvers.value_iteration import solve

__all__ = ["LEARNERS", "SOLVERS", "SOUND_SOLVERS", "Reverse", "game_cost", "kernel_available",
           "learn", "learn_uniform", "solve", "steps_value", "worst_case"]
