"""The ``certq`` command line: certify a model, list the bundled ones, simulate and export.

A certificate folder holds ``run.json`` (what was asked: model, options, grid, inputs, gamma,
method, solver) beside the certificate files. ``simulate`` and ``export`` rebuild the
abstraction from it (it is deterministic), and ``Solution.load`` checks the rebuilt digest
against the saved tables, so a folder is never paired with the wrong model.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
from pathlib import Path
from typing import Sequence

from certq._checks import check_choice
from certq.abstraction import METHODS
from certq.solution import KINDS
from certq.solvers import SOUND_SOLVERS

RUN_FILE = "run.json"


class UserError(Exception):
    """A mistake in what the user asked for: reported in one line, without a traceback."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not usage + error
        raise UserError(f"{message} (see '{self.prog} --help')")


def _parse_options(pairs: Sequence[str]) -> dict:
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


def _parse_values(text: str) -> list[list[float]]:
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


def _run_spec(args: argparse.Namespace) -> dict:
    """Merge the config file and the flags (flags win) into the recorded run."""
    conf = _config(args.config)
    spec = {
        "model": args.model if args.model is not None else conf.get("model"),
        "options": {**conf.get("options", {}), **_parse_options(args.set)},
        "cells": args.cells or conf.get("cells"),
        "eta": args.eta or conf.get("eta"),
        "inputs": args.inputs or conf.get("inputs"),
        "mu": args.mu or conf.get("mu"),
        "input_values": _parse_values(args.input_values) if args.input_values
        else conf.get("input_values"),
        "gamma": args.gamma if args.gamma is not None else conf.get("gamma", 0.99),
        "method": args.method or conf.get("method", "jacobian"),
        "solver": args.solver or conf.get("solver", "vi"),
        "horizon": args.horizon if args.horizon is not None else conf.get("horizon"),
    }
    if spec["model"] is None:
        raise UserError("name a model (a bundled name or a path to a model file)")
    check_choice(spec["method"], "method", METHODS)  # a config file's method: named as written
    if Path(spec["model"]).is_file():  # recorded absolute: simulate/export may run elsewhere
        spec["model"] = str(Path(spec["model"]).resolve())
    unknown = set(conf) - set(spec)
    if unknown:
        raise UserError(f"unknown keys in the config file: {', '.join(sorted(unknown))}")
    return spec


# The run file's keys (kept as they are, for the files already written) and the keywords of
# abstract() and certify() they feed: the file's eta and mu are cell widths.
_GRID_KEYWORDS = {"cells": "cells", "eta": "widths", "inputs": "inputs", "mu": "input_widths",
                  "input_values": "input_values"}


def _grid_args(spec: dict) -> dict:
    return {word: spec[key] for key, word in _GRID_KEYWORDS.items() if spec[key] is not None}


def _resolved(spec: dict, abst) -> dict:
    """The run with the grid and inputs certify actually used (its defaults filled in)."""
    inputs = abst.inputs
    return {**spec, "cells": list(abst.grid.shape), "eta": None, "mu": None,
            "inputs": None if inputs.is_finite_set else list(inputs.grid.shape),
            "input_values": inputs.centres.tolist() if inputs.is_finite_set else None}


def _load(spec: dict):
    from certq.model import load_model

    return load_model(spec["model"], **spec["options"])


def _progress(quiet: bool):
    from certq.ui.progress import ProgressBar

    return None if quiet else ProgressBar


def cmd_certify(args: argparse.Namespace) -> int:
    from certq.certificate import certify

    spec = _run_spec(args)
    model = _load(spec)
    out = Path(args.out or Path("certificates") / model.name)
    cert = certify(model, gamma=spec["gamma"], enclosure=spec["method"],
                   solver=spec["solver"], horizon=spec["horizon"],
                   progress=_progress(args.quiet), **_grid_args(spec))
    cert.save(out)
    (out / RUN_FILE).write_text(json.dumps(_resolved(spec, cert.abstraction), indent=2))
    if not args.quiet:
        print(cert.summary())
        print(f"\nCertificate written to {out}/")
    return 0


def _reload(directory: str, quiet: bool):
    """The model, abstraction and solution of a certificate folder."""
    from certq.abstraction import abstract
    from certq.solution import Solution

    folder = Path(directory)
    run = folder / RUN_FILE
    if not run.is_file():
        raise UserError(f"{folder} is not a certq certificate folder (no {RUN_FILE})")
    try:
        spec = json.loads(run.read_text())
    except json.JSONDecodeError as err:
        raise UserError(f"{run} is damaged: {err}") from None
    model = _load(spec)
    bar = _progress(quiet)
    abst = abstract(model, enclosure=spec["method"], progress=bar("abstract") if bar else None,
                    **_grid_args(spec))
    return model, abst, Solution.load(folder / "tables.npz", abst)


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from certq.certificate.plots import plot_trajectories
    from certq.solution import simulate

    model, abst, sol = _reload(args.cert_dir, args.quiet)
    x0 = np.asarray(args.x0, float)
    if x0.size != model.n:
        raise UserError(f"--x0 needs {model.n} numbers for {model.name!r}, got {x0.size}")
    traj = simulate(model, sol.controller(args.kind), x0, steps=args.steps)
    out = Path(args.out or Path(args.cert_dir) / f"simulation_{args.kind}.png")
    plot_trajectories(model, [traj], out, title=f"{model.name}: {args.kind} controller")
    if not args.quiet:
        status = (f"reached the goal in {traj.steps_to_goal} steps" if traj.reached_goal
                  else "did not reach the goal")
        print(f"From x0 = {x0.tolist()} the {args.kind} controller {status}; plot: {out}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from certq.solution import compile_check, controller_c_code, controller_function

    _, _, sol = _reload(args.cert_dir, args.quiet)
    ctrl = sol.controller(args.kind)
    out = Path(args.out or Path(args.cert_dir) / "export")
    out.mkdir(parents=True, exist_ok=True)
    if args.format == "casadi":
        path = out / "controller.casadi"
        controller_function(ctrl).save(str(path))
        msg = f"casadi.Function saved to {path} (load with casadi.Function.load)"
    else:
        path = controller_c_code(ctrl, out)
        compiled = compile_check(path)
        msg = f"C code written to {path}" + (" (compiles)" if compiled else " (no C compiler)")
    if not args.quiet:
        print(msg)
    return 0


def cmd_models(args: argparse.Namespace) -> int:
    from certq.model import list_models

    for name, description in list_models():
        print(f"{name:24s} {description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="certq", description="Certified Q-learning on sound symbolic models.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    c = sub.add_parser("certify", help="abstract, solve and certify a model")
    c.add_argument("model", nargs="?", help="bundled model name or path to a model file")
    c.add_argument("--cells", type=int, nargs="+", help="cells per state dimension")
    c.add_argument("--eta", type=float, nargs="+", help="largest cell widths")
    c.add_argument("--inputs", type=int, nargs="+", help="input cells per input dimension")
    c.add_argument("--mu", type=float, nargs="+", help="largest input cell widths")
    c.add_argument("--input-values", metavar="VALUES",
                   help="finite input set, points split by ';', coordinates by ',': "
                        "--input-values=-1;0;1 (write '=' when it starts with '-')")
    c.add_argument("--gamma", type=float, help="discount in (0, 1), default 0.99")
    c.add_argument("--method", choices=METHODS, help="over-approximation (default jacobian)")
    c.add_argument("--solver", choices=SOUND_SOLVERS, help="default vi")
    c.add_argument("--horizon", type=int, help="finite horizon for the a-priori bounds")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="model option, repeatable")
    c.add_argument("--config", help="TOML file with the same keys (flags win)")
    c.add_argument("--out", help="certificate folder (default certificates/<model>)")
    c.add_argument("--quiet", action="store_true", help="no progress bars, no summary")
    c.set_defaults(func=cmd_certify)

    m = sub.add_parser("models", help="list the bundled models")
    m.set_defaults(func=cmd_models)

    s = sub.add_parser("simulate", help="run the refined controller from a state and plot it")
    s.add_argument("cert_dir")
    s.add_argument("--x0", type=float, nargs="+", required=True, help="initial state")
    s.add_argument("--steps", type=int, default=200)
    s.add_argument("--kind", choices=KINDS, default="low")
    s.add_argument("--out", help="PNG path (default CERT_DIR/simulation_<kind>.png)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_simulate)

    e = sub.add_parser("export", help="export the refined controller")
    e.add_argument("cert_dir")
    e.add_argument("--format", choices=["casadi", "c"], default="casadi")
    e.add_argument("--kind", choices=KINDS, default="low")
    e.add_argument("--out", help="output folder (default CERT_DIR/export)")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=cmd_export)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; user mistakes print one line on stderr and exit with code 2.

    Set CERTQ_DEBUG=1 to see the traceback of a ValueError or TypeError instead.
    """
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UserError as err:
        print(f"certq: error: {err}", file=sys.stderr)
        return 2
    except SyntaxError as err:  # in a user's model file
        print(f"certq: error: {err.filename}:{err.lineno}: {err.msg}", file=sys.stderr)
        return 2
    except (ValueError, TypeError, LookupError, FileNotFoundError, MemoryError,
            PermissionError, IsADirectoryError) as err:
        if os.environ.get("CERTQ_DEBUG"):
            raise
        print(f"certq: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("certq: interrupted", file=sys.stderr)
        return 130


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    msg = text[0] if text else type(err).__name__
    if isinstance(err, KeyError):
        msg = msg.strip("'\"")
    return msg
