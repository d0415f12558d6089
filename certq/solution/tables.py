"""The two Q-tables of an abstraction, how they were obtained, and what they guarantee."""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from certq._checks import check_instance
from certq._version import VERSION
from certq.abstraction import Abstraction
from certq.solution.bellman import Backup, sound_shift
from certq.solution.controllers import Controller, policy

FORMAT = "certq-solution"
FORMAT_VERSION = 1
_KEYS = {"model", "cells", "state_bounds", "inputs", "method", "digest", "gamma", "solver",
         "iterations", "residual_low", "residual_high", "init", "history"}


@dataclass(eq=False)
class Solution:
    """q_low and q_high over (cell, input) pairs of one abstraction.

    ``residual_low`` / ``residual_high`` are max |q - T q| for each table (exact Bellman
    operators of docs/abstraction.md), or a bound on it: a few ulps for fixed points found by a
    game (derived from its step counts), the last change for value iteration. ``sound_low`` /
    ``sound_high`` move the tables outward by residual / (1 - gamma), which makes them bounds of
    the exact fixed points whatever solver produced them. ``iterations`` counts sweeps
    (``"vi"``, ``"strategy"``), the longest time to the goal (``"game"``), the rounds of the
    safety games (``"safety"``) or table updates (learning).

    The safety games' tables (``solver == "safety"``) hold 0 and the failure value; they are
    exact fixed points of the safety operators (docs/abstraction.md, "Safety"), residuals 0.
    """

    abstraction: Abstraction
    gamma: float
    q_low: np.ndarray  # (n_cells, n_inputs)
    q_high: np.ndarray
    solver: str  # "vi", "strategy", "game", "safety", "q-learning", "uniform"
    iterations: int  # sweeps, or table updates for learning
    residual_low: float
    residual_high: float
    init: float = 0.0
    history: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def sound(self) -> bool:
        """Whether the abstraction over-approximates the system (False for the baseline)."""
        return self.abstraction.sound

    @property
    def v_low(self) -> np.ndarray:
        """max_a q_low(s, a), (n_cells,)."""
        return self.q_low.max(axis=1)

    @property
    def v_high(self) -> np.ndarray:
        return self.q_high.max(axis=1)

    @property
    def objective(self) -> str | None:
        """``"safety"`` for the safety games' tables, else ``"reach"`` if the model has a goal,
        else None (the tables of a reward alone)."""
        if self.solver == "safety":
            return "safety"
        return "reach" if self.abstraction.model.goal is not None else None

    @property
    def winning(self) -> np.ndarray:
        """The cells won by the pessimistic table, boolean (n_cells,): for ``"safety"`` the
        cells the ``"safe"`` controller keeps safe forever, for ``"reach"`` those from which
        the ``"low"`` controller reaches the goal in the abstraction (a finite worst-case time;
        a guarantee for the true system where the abstraction is sound).

        Raises ValueError for tables that do not record it: without a goal, learned tables,
        and value iteration's files saved by certq before it recorded ``winning``.
        """
        if self.objective is None:
            raise ValueError("this solution has no winning cells: the model has no goal and "
                             "the objective is not 'safety'")
        if "winning" in self.history:
            return np.asarray(self.history["winning"], bool)
        if "steps_low" in self.history:
            return np.asarray(self.history["steps_low"]) >= 0
        raise ValueError(f"this solution has no winning cells: solver {self.solver!r} did not "
                         f"record it (certq.reach_steps gives the cells the 'low' controller "
                         f"wins)")

    @cached_property
    def backup(self) -> Backup:
        return Backup(self.abstraction, self.gamma)

    @property
    def sound_low(self) -> np.ndarray:
        """q_low moved down so that it bounds the exact lower fixed point from below."""
        return sound_shift(self.q_low, self.residual_low, self.gamma, "low")

    @property
    def sound_high(self) -> np.ndarray:
        return sound_shift(self.q_high, self.residual_high, self.gamma, "high")

    def controller(self, kind: str = "low") -> Controller:
        """The refined state feedback of one of ``certq.solution.controllers.KINDS``; "low"
        (argmax of q_low) is the one the reach certificate speaks of, "safe" the one the
        safety certificate speaks of (safety tables only)."""
        if kind == "safe" and self.objective != "safety":
            raise ValueError(f"the 'safe' controller needs the tables of objective='safety'; "
                             f"these are of objective {self.objective!r}")
        return Controller(self.abstraction, policy(self.q_low, self.q_high, kind), kind)

    # -------------------------------------------------------------------- files
    def _metadata(self) -> dict:
        abst = self.abstraction
        return {
            "format": FORMAT, "format_version": FORMAT_VERSION, "certq_version": VERSION,
            "model": abst.model.name, "cells": abst.grid.layout(),
            "state_bounds": [abst.grid.lo.tolist(), abst.grid.hi.tolist()],
            "inputs": [abst.inputs.lo.tolist(), abst.inputs.hi.tolist()],
            "method": abst.method, "digest": abst.digest, "gamma": self.gamma,
            "solver": self.solver, "iterations": self.iterations,
            "residual_low": self.residual_low, "residual_high": self.residual_high,
            "init": self.init, "history": sorted(self.history),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the tables, the history and the metadata (JSON) to one ``.npz`` file."""
        arrays = {f"history_{k}": np.asarray(v) for k, v in self.history.items()}
        with open(path, "wb") as fh:
            np.savez(fh, q_low=self.q_low, q_high=self.q_high,
                     meta=np.array(json.dumps(self._metadata())), **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, abst: Abstraction) -> Solution:
        """Read a file written by :meth:`save`, for the abstraction it was computed on.

        Raises ValueError if the file is damaged or not a certq solution, or if the model,
        grid, input set, method or relation of ``abst`` differ from the saved ones.
        """
        check_instance(abst, Abstraction, "abst")
        name = os.fspath(path)
        try:
            with open(path, "rb") as fh:  # np.load reads anything else as pickled data
                if fh.read(4) != b"PK\x03\x04":
                    raise ValueError("not an .npz archive")
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError("not an .npz archive")
            with data:
                arrays = {k: data[k] for k in data.files}
            meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else None
        except FileNotFoundError:
            raise
        except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile, zlib.error) as err:
            raise ValueError(f"{name!r} is damaged or not a certq solution file: {err}") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT \
                or not {"q_low", "q_high"} <= arrays.keys():
            raise ValueError(f"{name!r} is not a certq solution file")
        missing = (_KEYS - meta.keys()) | \
            ({f"history_{k}" for k in meta.get("history", [])} - arrays.keys())
        if missing:
            raise ValueError(f"{name!r} is damaged: missing {', '.join(sorted(missing))}")
        _check_match(meta, abst, name)
        shape = (abst.n_cells, abst.n_inputs)
        if arrays["q_low"].shape != shape or arrays["q_high"].shape != shape:
            raise ValueError(f"{name!r} is damaged: tables of shape "
                             f"{arrays['q_low'].shape}, expected {shape}")
        history = {k: arrays[f"history_{k}"] for k in meta["history"]}
        return cls(abst, meta["gamma"], arrays["q_low"], arrays["q_high"], meta["solver"],
                   meta["iterations"], meta["residual_low"], meta["residual_high"],
                   meta["init"], history)


def _check_match(meta: dict, abst: Abstraction, path: str) -> None:
    """Refuse a saved solution whose abstraction is not ``abst``, saying what differs."""
    checks = [
        ("model", meta["model"], abst.model.name),
        ("grid (cells per dimension)", meta["cells"], abst.grid.layout()),
        ("state bounds", meta["state_bounds"], [abst.grid.lo.tolist(), abst.grid.hi.tolist()]),
        ("input set", meta["inputs"], [abst.inputs.lo.tolist(), abst.inputs.hi.tolist()]),
        ("abstraction method", meta["method"], abst.method),
        ("abstraction digest (transitions or rewards)", meta["digest"], abst.digest),
    ]
    for what, saved, given in checks:
        if saved != given:
            raise ValueError(f"{path!r} does not belong to this abstraction: its {what} is "
                             f"{saved!r}, the abstraction's is {given!r}")
