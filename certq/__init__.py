"""certq: certified Q-learning on symbolic models of continuous nonlinear systems."""

from certq.abstraction import BASELINE_METHODS, METHODS, Abstraction, abstract
from certq.grid import GOAL, OUTSIDE
from certq.model import Model

__all__ = ["BASELINE_METHODS", "GOAL", "METHODS", "OUTSIDE", "Abstraction", "Model", "abstract"]
__version__ = "0.1.0"
