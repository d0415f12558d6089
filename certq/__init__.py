"""certq: certified Q-learning on symbolic models of continuous nonlinear systems."""

from certq import backends  # noqa: F401  (registers the optional backends by name)
from certq._version import VERSION
from certq.abstraction import (BASELINE_METHODS, GOAL, METHODS, OUTSIDE, Abstraction, Partition,
                               abstract, abstract_leaves, label_cells, split_abstraction)
from certq.certificate import (Certificate, Discretization, certify, eps_apriori, eps_corrected,
                               lipschitz_constants, paper_bound, reach_steps, region_steps,
                               select_discretization)
from certq.model import Automaton, Model, find_model, list_models, load_model
from certq.refinement import Refinement, refine
from certq.solution import Solution, simulate
from certq.solvers import learn, learn_uniform, product_game, reach_stay, recurrence, solve

__all__ = [
    "BASELINE_METHODS", "GOAL", "METHODS", "OUTSIDE", "Abstraction", "Automaton", "Certificate",
    "Discretization", "Model", "Partition", "Refinement", "Solution", "abstract",
    "abstract_leaves", "certify", "eps_apriori", "eps_corrected", "find_model", "label_cells",
    "learn", "learn_uniform", "lipschitz_constants", "list_models", "load_model",
    "paper_bound", "product_game", "reach_stay", "reach_steps", "recurrence", "refine",
    "region_steps", "select_discretization", "simulate", "solve", "split_abstraction",
]
__version__ = VERSION
