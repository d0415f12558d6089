"""The command line's checks of what the user asked, made before any work: the output paths, the
types of model options, the start state of a simulation. Each refusal is a :class:`UserError`,
which the command line prints as one line."""

from __future__ import annotations

import ast
import errno
import os
from importlib import resources
from pathlib import Path

import numpy as np


class UserError(Exception):
    """A mistake in what the user asked for: reported in one line, without a traceback."""


def out_folder(path: Path, flag: str = "--out") -> list[Path]:
    """Make the folder ``path`` (and its parents) and check that a file can be written there;
    returns the folders it created, for :func:`remove_created` if the command fails."""
    if path.exists() and not path.is_dir():
        raise UserError(f"{flag} {path}: is a file, not a folder; give a folder (it is created "
                        f"if needed)")
    created = [p for p in (path, *path.parents) if not p.exists()][::-1]
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".certq-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        remove_created(created)
        raise UserError(f"{flag} {path}: cannot write there "
                        f"({err.strerror or errno.errorcode.get(err.errno, err)})") from None
    return created


def out_file(path: Path, flag: str = "--out") -> list[Path]:
    """Check that the file ``path`` can be written (its folder is made if needed) without
    leaving it behind; returns the folders created, as :func:`out_folder` does."""
    if path.is_dir():
        raise UserError(f"{flag} {path}: is a folder; give the path of a file")
    created = out_folder(path.parent, flag)
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as err:
        remove_created(created)
        raise UserError(f"{flag} {path}: cannot write it ({err.strerror})") from None
    if not existed:
        path.unlink()
    return created


def remove_created(folders: list[Path]) -> None:
    """Remove the folders a check created, deepest first, if they are still empty."""
    for folder in reversed(folders):
        try:
            folder.rmdir()
        except OSError:
            return


def option_defaults(model: str) -> dict[str, object]:
    """The defaults of a model's ``build()`` that are literals, read from its source without
    running it ({} when there is no such function or file)."""
    path = Path(model)
    try:
        if path.suffix == ".py" or os.sep in model or "/" in model:
            source = path.read_text(encoding="utf-8")
        else:
            name = model.replace("-", "_") + ".py"
            source = (resources.files("certq.models") / name).read_text(encoding="utf-8")
        tree = ast.parse(source)
    except (OSError, SyntaxError, ValueError):
        return {}  # loading the model reports it, with its own message
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == "build":
            return _literal_defaults(node.args)
    return {}


def _literal_defaults(args: ast.arguments) -> dict[str, object]:
    positional = args.posonlyargs + args.args
    pairs = list(zip(positional[len(positional) - len(args.defaults):], args.defaults))
    pairs += [(a, d) for a, d in zip(args.kwonlyargs, args.kw_defaults) if d is not None]
    out = {}
    for arg, node in pairs:
        try:
            out[arg.arg] = ast.literal_eval(node)
        except ValueError:
            pass
    return out


def check_option_types(model: str, options: dict[str, object]) -> None:
    """Refuse a ``--set`` value whose kind differs from the default's (a number, a boolean, a
    string, a list), naming the option and the kind expected."""
    defaults = option_defaults(model)
    for key, value in options.items():
        if key not in defaults or defaults[key] is None:
            continue
        wanted = _kind(defaults[key])
        if wanted != _kind(value) and not (wanted == "a number" and _kind(value) == "an integer"):
            raise UserError(f"--set {key}={value!r}: {key} takes {wanted} (its default is "
                            f"{defaults[key]!r}), got {_kind(value)}")


def _kind(value: object) -> str:
    if isinstance(value, bool):
        return "True or False"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    return type(value).__name__


def check_start(x0: list[float], model) -> np.ndarray:
    """``--x0`` as a state of the model: n finite numbers inside the closed state box."""
    x = np.asarray(x0, float)
    if x.size != model.n:
        raise UserError(f"--x0 needs {model.n} numbers for {model.name!r}, got {x.size}")
    if not np.all(np.isfinite(x)):
        raise UserError(f"--x0 {x.tolist()}: every coordinate must be a finite number")
    lo, hi = model.state_bounds
    outside = (x < lo) | (x > hi)
    if outside.any():
        k = int(np.argmax(outside))
        raise UserError(f"--x0 {x.tolist()} lies outside the state box [{lo.tolist()}, "
                        f"{hi.tolist()}] ({model.state_names[k]} = {x[k]:g} is not in "
                        f"[{lo[k]:g}, {hi[k]:g}])")
    return x
