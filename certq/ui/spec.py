"""The run a ``certq certify`` command asks for: flags over a config file over the model's own
defaults over certq's, recorded in ``run.json`` so that ``simulate`` and ``export`` rebuild the
same model.

A bundled model (or a model file) may recommend settings in its ``DEFAULTS``
(:class:`certq.model.ModelSource`): a grid, an input set, an objective, build options. They
fill only what the user left unsaid, and a grid the user gives in any form (``--cells`` or
``--eta``) replaces the recommended grid whole, as an input set in any form replaces the
recommended inputs. ``--quick`` then halves the cells per dimension, for a first look.
"""

from __future__ import annotations

import argparse
import ast
import math
from pathlib import Path
from typing import Sequence

from certq._checks import check_choice
from certq.abstraction import METHODS, Partition
from certq.certificate import DEFAULT_CELLS
from certq.model import ModelSource
from certq.ui.checks import UserError

GLOBAL_DEFAULTS = {"gamma": 0.99, "method": "jacobian", "solver": "vi"}
"""What a run uses where neither the user nor the model says anything (the grid and the
input set are then certify's own defaults)."""

# The run file's keys (kept as they are, for the files already written) and the keywords of
# abstract() and certify() they feed: the file's eta and mu are cell widths.
GRID_KEYWORDS = {"cells": "cells", "eta": "widths", "inputs": "inputs", "mu": "input_widths",
                 "input_values": "input_values"}
_GRID_KEYS, _INPUT_KEYS = ("cells", "eta"), ("inputs", "mu", "input_values")


def parse_options(pairs: Sequence[str]) -> dict:
    """``key=value`` model options; values are Python literals where they parse as one."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.isidentifier():
            raise UserError(f"--set expects key=value, got {pair!r}")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def parse_values(text: str) -> list[list[float]]:
    """Input values as 'a,b;c,d' (points separated by ';', coordinates by ',')."""
    try:
        return [[float(c) for c in point.split(",")] for point in text.split(";") if point.strip()]
    except ValueError:
        raise UserError(f"--input-values expects numbers like '-1;0;1' or '0,1;1,0', "
                        f"got {text!r}") from None


def _config(path: str | None) -> dict:
    if path is None:
        return {}
    import tomllib

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise UserError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"config file {path} is not valid TOML: {err}") from None


def asked(args: argparse.Namespace) -> dict:
    """The flags over the config file; None where neither says anything."""
    conf = _config(args.config)
    flags = {"cells": args.cells, "eta": args.eta, "inputs": args.inputs, "mu": args.mu,
             "input_values": parse_values(args.input_values) if args.input_values else None,
             "gamma": args.gamma, "method": args.method, "solver": args.solver,
             "horizon": args.horizon, "objective": args.objective, "refine": args.refine,
             "start": parse_values(args.start) if args.start else None}
    spec = {"model": args.model if args.model is not None else conf.get("model"),
            "options": {**conf.get("options", {}), **parse_options(args.set)},
            **{key: flag if flag is not None else conf.get(key) for key, flag in flags.items()}}
    if spec["model"] is None:
        raise UserError("name a model (a bundled name or a path to a model file)")
    if spec["method"] is not None:  # a config file's method: named as written
        check_choice(spec["method"], "method", METHODS)
    if Path(spec["model"]).is_file():  # recorded absolute: simulate/export may run elsewhere
        spec["model"] = str(Path(spec["model"]).resolve())
    unknown = set(conf) - set(spec)
    if unknown:
        raise UserError(f"unknown keys in the config file: {', '.join(sorted(unknown))}")
    return spec


def with_defaults(spec: dict, source: ModelSource, quick: bool) -> dict:
    """``spec`` completed by the model's recommended settings, then certq's; ``quick`` halves
    the cells per dimension of the grid that results (an explicit one included)."""
    recommended = source.settings
    out = dict(spec, options={**source.options, **spec["options"]})
    groups = (_GRID_KEYS, _INPUT_KEYS, ("gamma",), ("objective",))
    for keys in groups:
        if all(out.get(key) is None for key in keys):
            out.update({key: recommended[key] for key in keys if key in recommended})
    for key, value in GLOBAL_DEFAULTS.items():
        if out.get(key) is None:
            out[key] = value
    out["quick"] = quick
    return out


def quick_grid(spec: dict, default_cells: list[int]) -> dict:
    """The spec of a ``--quick`` run: every grid axis with half the cells (at least 4) of the
    grid the run would use, ``default_cells`` when it names none."""
    if spec["eta"] is not None:
        raise UserError("--quick halves the cells of a grid: give --cells, not --eta")
    cells = spec["cells"] or default_cells
    if len(cells) == 1:
        cells = cells * len(default_cells)
    return dict(spec, cells=[max(4, math.ceil(c / 2)) for c in cells])


def describe_defaults(defaults: dict) -> str:
    """A model's recommended settings in a few words; certq's own where it names none."""
    cells = defaults.get("cells")
    words = [f"{' x '.join(map(str, cells))} cells" if cells else
             f"about {DEFAULT_CELLS:,} cells"]
    values = defaults.get("input_values")
    if not values:
        words.append("inputs the corners and centre of the input box")
    elif len(values) <= 4:
        words.append(f"inputs {'; '.join(','.join(f'{c:g}' for c in v) for v in values)}")
    else:
        words.append(f"{len(values)} input values")
    if "objective" in defaults:
        words.append(f"objective {defaults['objective']}")
    if "gamma" in defaults:
        words.append(f"gamma {defaults['gamma']}")
    words += [f"--set {key}={value!r}" for key, value in defaults.get("options", {}).items()]
    return ", ".join(words)


def start_box(spec: dict, model) -> tuple[list[float], list[float]] | None:
    """The run's start box (lo, hi), or None; a UserError unless it is two points of the
    model's dimension."""
    start = spec.get("start")
    if start is None:
        return None
    if len(start) != 2 or any(len(p) != model.n for p in start):
        raise UserError(f"--start needs two points (lo;hi) of {model.n} coordinates each for "
                        f"{model.name!r}, got {start}")
    return start[0], start[1]


def grid_args(spec: dict) -> dict:
    """The grid and input keywords of ``abstract`` and ``certify`` a run spec gives."""
    return {word: spec[key] for key, word in GRID_KEYWORDS.items() if spec.get(key) is not None}


def resolved(spec: dict, cert) -> dict:
    """The run with the grid and inputs certify actually used (its defaults filled in), and the
    solver that ran (``Solution.solver``) beside the one asked for."""
    abst, inputs = cert.abstraction, cert.abstraction.inputs
    cells = abst.grid.base if isinstance(abst.grid, Partition) else abst.grid
    return {**spec, "cells": list(cells.shape), "eta": None, "mu": None,
            "inputs": None if inputs.is_finite_set else list(inputs.grid.shape),
            "input_values": inputs.centres.tolist() if inputs.is_finite_set else None,
            "solver": cert.solution.solver, "solver_asked": spec["solver"],
            "objective": cert.solution.objective}
