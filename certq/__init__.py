"""certq: certified Q-learning on symbolic models of continuous nonlinear systems."""

from certq.abstraction import BASELINE_METHODS, METHODS, Abstraction, abstract
from certq.apriori import Discretization, eps_apriori, eps_corrected, paper_bound, \
    select_discretization
from certq.catalog import list_models, load_model
from certq.certificate import Certificate, certify
from certq.grid import GOAL, OUTSIDE
from certq.learn import learn, learn_uniform
from certq.lipschitz import lipschitz_constants
from certq.model import Model
from certq.reach import reach_steps, region_steps
from certq.simulate import simulate
from certq.solution import Solution
from certq.solve import solve

__all__ = [
    "BASELINE_METHODS", "GOAL", "METHODS", "OUTSIDE", "Abstraction", "Certificate",
    "Discretization", "Model", "Solution", "abstract", "certify", "eps_apriori",
    "eps_corrected", "learn", "learn_uniform", "lipschitz_constants", "list_models",
    "load_model", "paper_bound", "reach_steps", "region_steps", "select_discretization",
    "simulate", "solve",
]
__version__ = "0.1.0"
