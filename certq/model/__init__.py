"""Stage 3, the model: a system written in CasADi, checked, the bundled catalog, and tasks
written as automata over labelled regions.

Uses: certq.inclusion (a model's tapes must be boundable, and it bounds its own goal and
reward tapes).
"""

from certq.model.automaton import Automaton
from certq.model.catalog import ModelSource, find_model, list_models, load_model
from certq.model.model import Model

__all__ = ["Automaton", "Model", "ModelSource", "find_model", "list_models", "load_model"]
