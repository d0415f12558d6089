"""Stage 5, the solution: two Q-tables over an abstraction, the Bellman operators that say
what they bound, and what reads them (controllers, simulation, export).

It comes before the solvers because it is what every solver returns: the type and its meaning
are defined once here, and the solvers only fill it.

Uses: certq.abstraction, certq.model.
"""

from certq.solution.bellman import Backup, Strategy, Sweep, max_change, solve_kernel
from certq.solution.controllers import CERTIFIED_TOLERANCE, KINDS, Controller, policy
from certq.solution.export import compile_check, controller_c_code, controller_function
from certq.solution.simulation import BatchTrajectory, Trajectory, simulate
from certq.solution.tables import Solution
from certq.solution.tasks import TaskController, TaskSolution

__all__ = ["CERTIFIED_TOLERANCE", "KINDS", "Backup", "BatchTrajectory", "Controller", "Solution",
           "Strategy", "Sweep", "TaskController", "TaskSolution", "Trajectory",
           "compile_check", "controller_c_code", "controller_function", "max_change", "policy",
           "simulate", "solve_kernel"]
