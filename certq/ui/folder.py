"""A certificate folder as the command line writes and reads it.

Beside the files of ``Certificate.save``, ``certq certify`` writes ``run.json`` (the run as
asked: model, options, grid, inputs, gamma, method, and the solver that ran) and
``abstraction.npz`` (the relation, the reward bounds and the terminal cells, deflated, with the
abstraction's digest and a fingerprint of the model). ``simulate`` and ``export`` read the
abstraction back instead of rebuilding it, after checking that the model built from
``run.json`` today is the one it was built for and that the arrays hash to the saved digest;
``Solution.load`` then checks the tables against that digest, so a folder is never paired with
the wrong model. A folder without ``abstraction.npz`` (written by an older certq) is rebuilt
from ``run.json``, as before.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

from certq.abstraction import Abstraction, Grid, InputSet, Partition
from certq.model import Model
from certq.solution import Solution
from certq.ui.checks import UserError

RUN_FILE = "run.json"
ABSTRACTION_FILE = "abstraction.npz"
FORMAT = "certq-abstraction"
FORMAT_VERSION = 1
_MASKS = ("goal_inside", "goal_meets", "avoid_inside", "avoid_meets")
_ARRAYS = ("indptr", "indices", "g_low", "g_high")


def model_fingerprint(model: Model) -> str:
    """A hash of what defines the model: its compiled maps and every box and value."""
    h = hashlib.sha256()
    h.update(model.dynamics_function.serialize().encode())
    h.update(model.reward_function.serialize().encode())
    boxes = [model.state_bounds, model.input_bounds, model.disturbance_bounds,
             model.goal if model.goal is not None else (), *model.avoid]
    h.update(repr([[np.asarray(b).tolist() for b in box] for box in boxes]).encode())
    h.update(repr((model.name, model.outside_value, model.avoid_value)).encode())
    return h.hexdigest()[:20]


def save_abstraction(abst: Abstraction, path: Path) -> Path:
    """Write the abstraction's arrays, deflated at level 1 (a few times smaller than the raw
    arrays, written in a fraction of a second), with what reading them back checks."""
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "model": abst.model.name,
            "fingerprint": model_fingerprint(abst.model), "digest": abst.digest,
            "method": abst.method, "lipschitz": abst.lipschitz, "info": abst.info,
            "cells": abst.grid.layout()}
    arrays = {name: getattr(abst, name) for name in _ARRAYS}
    if isinstance(abst.grid, Partition):  # the split tree; the base grid is meta's
        arrays.update({f"partition_{k}": v for k, v in abst.grid.arrays().items()})
    arrays["masks"] = np.packbits(np.stack([getattr(abst, m) for m in _MASKS]), axis=1)
    arrays["meta"] = np.array(json.dumps(meta, default=_json_value))
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, value in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(value), allow_pickle=False)
    return path


def _json_value(value: object) -> object:
    """numpy values as lists and numbers; anything else in ``info`` by its repr."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return repr(value)


def load_abstraction(path: Path, model: Model, spec: dict) -> Abstraction:
    """The abstraction saved at ``path`` for ``model`` and the grid and inputs of ``spec``;
    a UserError when the file is damaged, or the model or the arrays are not the saved ones."""
    try:
        if not zipfile.is_zipfile(path):  # np.load would read it as pickled data
            raise ValueError("not an .npz archive")
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
        if meta.get("format") != FORMAT:
            raise ValueError("not a certq abstraction file")
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise UserError(f"{path} is damaged or not a certq abstraction file ({err}); "
                        f"delete it to rebuild the abstraction from {RUN_FILE}") from None
    if meta["fingerprint"] != model_fingerprint(model):
        raise UserError(f"{path} was built for another version of the model {model.name!r} "
                        f"(its file or options changed since certify); certify it again")
    grid = _cells(model, meta["cells"], arrays, path)
    inputs = InputSet(*model.input_bounds, counts=spec["inputs"], values=spec["input_values"])
    masks = np.unpackbits(arrays["masks"], axis=1, count=grid.size).astype(bool)
    lipschitz = None if meta["lipschitz"] is None else tuple(meta["lipschitz"])
    abst = Abstraction(model=model, grid=grid, inputs=inputs, method=meta["method"],
                       **{name: arrays[name] for name in _ARRAYS},
                       **dict(zip(_MASKS, masks)), lipschitz=lipschitz, info=meta["info"])
    if abst.digest != meta["digest"]:
        raise UserError(f"{path} is damaged: its arrays do not hash to the digest it records; "
                        f"delete it to rebuild the abstraction from {RUN_FILE}")
    return abst


def _cells(model: Model, layout: object, arrays: dict, path: Path) -> Grid | Partition:
    """The grid of a saved layout (its cells per dimension), or the partition of its base grid
    and saved split tree."""
    if not isinstance(layout, dict):
        return Grid(*model.state_bounds, layout)
    base = Grid(*model.state_bounds, layout["base"])
    tree = {k: arrays.pop(f"partition_{k}", None) for k in ("axis", "levels", "index", "child")}
    try:
        if any(v is None for v in tree.values()):
            raise ValueError("its split tree is missing")
        return Partition.from_arrays(base, tree)
    except ValueError as err:
        raise UserError(f"{path} is damaged: {err}; delete it to rebuild the abstraction from "
                        f"{RUN_FILE}") from None


def read_run(folder: Path) -> dict:
    """The run recorded in a certificate folder."""
    run = folder / RUN_FILE
    if not run.is_file():
        raise UserError(f"{folder} is not a certq certificate folder (no {RUN_FILE})")
    try:
        return json.loads(run.read_text())
    except json.JSONDecodeError as err:
        raise UserError(f"{run} is damaged: {err}") from None


def reload(folder: Path, spec: dict, model: Model,
           rebuild: Callable[[Model, dict], Abstraction]) -> tuple[Abstraction, Solution]:
    """The abstraction (saved, or ``rebuild(model, spec)`` for an older folder) and the
    tables of a certificate folder."""
    saved = folder / ABSTRACTION_FILE
    abst = load_abstraction(saved, model, spec) if saved.is_file() else rebuild(model, spec)
    return abst, Solution.load(folder / "tables.npz", abst)

