"""certq: certified Q-learning on symbolic models of continuous nonlinear systems."""

from certq.abstraction import BASELINE_METHODS, METHODS, Abstraction, abstract
from certq.catalog import list_models, load_model
from certq.grid import GOAL, OUTSIDE
from certq.model import Model

__all__ = ["BASELINE_METHODS", "GOAL", "METHODS", "OUTSIDE", "Abstraction", "Model", "abstract", "list_models", "load_model"]
__version__ = "0.1.0"
