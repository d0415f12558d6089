"""Stage 6, the solvers: the two tables of an abstraction by value iteration, by the
time-to-goal games or the safety games, or learned by interval Q-learning; and the games of
tasks given by automata, on the product.

Uses: certq.solution (the Solution they fill, the Bellman operators), certq.abstraction,
certq.native (the compiled sweeps and learning steps).
"""

from certq.solvers.games import game_cost, policy_steps, steps_value, worst_case
from certq.solvers.learning import kernel_available, learn, learn_uniform
from certq.solvers.names import LEARNERS, OBJECTIVES, SOLVERS, SOUND_SOLVERS
from certq.solvers.product import product_game, reach_stay
from certq.solvers.recurrence import recurrence
from certq.solvers.safety import failure_value
from certq.solvers.value_iteration import solve

__all__ = ["LEARNERS", "OBJECTIVES", "SOLVERS", "SOUND_SOLVERS", "failure_value",
           "game_cost", "kernel_available", "learn", "learn_uniform", "policy_steps",
           "product_game", "reach_stay", "recurrence", "solve", "steps_value", "worst_case"]
