"""The ``certq`` command line: certify a model, list the bundled ones, simulate and export.

Every argument is checked before any work (the output paths, the types of model options, the
start state: :mod:`certq.ui.checks`). ``certify`` writes the certificate folder with ``run.json``
and the saved abstraction (:mod:`certq.ui.folder`), which ``simulate`` and ``export`` read back
in a fraction of a second; the tables are checked against it, so a folder is never paired with
the wrong model. Progress: a bar per phase on a terminal, a line per phase otherwise
(:mod:`certq.ui.phases`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from contextlib import nullcontext
from pathlib import Path
from typing import Sequence

from certq._version import VERSION
from certq.abstraction import METHODS
from certq.certificate import DEFAULT_CELLS, default_cells
from certq.model import ModelSource, find_model
from certq.solution import KINDS
from certq.solvers import OBJECTIVES, SOLVERS, SOUND_SOLVERS
from certq.ui.checks import (UserError, check_option_types, check_start, out_file, out_folder,
                             remove_created)
from certq.ui.folder import ABSTRACTION_FILE, RUN_FILE, read_run, reload, save_abstraction
from certq.ui.outcome import certified_steps, outcome
from certq.ui.phases import Phases
from certq.ui.spec import (asked, describe_defaults, grid_args, quick_grid, resolved, start_box,
                           with_defaults)

__all__ = ["RUN_FILE", "UserError", "build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not usage + error
        raise UserError(f"{message} (see '{self.prog} --help')")


def _load(spec: dict, source: ModelSource | None = None):
    """The model of a run spec (from ``source`` when it is found already)."""
    check_option_types(spec["model"], spec["options"])
    return (source or find_model(spec["model"])).build(**spec["options"])


def _phases(quiet: bool) -> Phases | None:
    return None if quiet else Phases()


def _phase(phases: Phases | None, label: str):
    return nullcontext() if phases is None else phases.phase(label)


def cmd_certify(args: argparse.Namespace) -> int:
    from certq.certificate import certify

    spec = asked(args)
    created = out_folder(Path(args.out)) if args.out else []  # before the model is built
    try:
        source = find_model(spec["model"])
        spec = with_defaults(spec, source, args.quick)
        model = _load(spec, source)
        if args.quick:
            spec = quick_grid(spec, default_cells(model.n))
        out = Path(args.out or Path("certificates") / model.name)
        if not args.out:
            created = out_folder(out)
        phases = _phases(args.quiet)
        cert = certify(model, gamma=spec["gamma"], enclosure=spec["method"],
                       solver=spec["solver"], horizon=spec["horizon"], progress=phases,
                       objective=spec["objective"], refine=spec.get("refine"),
                       start=start_box(spec, model), **grid_args(spec))
        with _phase(phases, "figures"):
            cert.save(out)
        with _phase(phases, "save abstraction"):
            save_abstraction(cert.abstraction, out / ABSTRACTION_FILE)
            (out / RUN_FILE).write_text(json.dumps(resolved(spec, cert), indent=2))
    except BaseException:
        remove_created(created)
        raise
    if not args.quiet:
        print(cert.summary())
        if args.quick:
            print(f"\n--quick: {' x '.join(map(str, spec['cells']))} cells, half the grid per "
                  f"dimension; run without --quick for the full grid, which certifies more.")
        print(f"\nCertificate written to {out}/")
    return 0


def _reload(folder: Path, spec: dict, model, phases: Phases | None):
    """The abstraction and tables of a certificate folder: the saved abstraction, or a rebuild
    from run.json for a folder an older certq wrote."""
    from certq.abstraction import abstract
    from certq.refinement import refine

    def rebuild(model, spec):
        if spec.get("refine"):
            return refine(model, spec["cells"], leaves=spec["refine"], gamma=spec["gamma"],
                          start=start_box(spec, model), enclosure=spec["method"],
                          objective=spec["objective"],
                          **{k: v for k, v in grid_args(spec).items() if k != "cells"}
                          ).abstraction
        return abstract(model, enclosure=spec["method"], **grid_args(spec))

    saved = (folder / ABSTRACTION_FILE).is_file()
    with _phase(phases, "load" if saved else f"abstract (no {ABSTRACTION_FILE}: rebuilt)"):
        return reload(folder, spec, model, rebuild)


def cmd_simulate(args: argparse.Namespace) -> int:
    from certq.certificate.plots import plot_trajectories
    from certq.solution import simulate

    folder = Path(args.cert_dir)
    spec = read_run(folder)
    if args.steps < 0:
        raise UserError(f"--steps must be a count >= 0, got {args.steps}")
    model = _load(spec)
    x0 = check_start(args.x0, model)
    out = Path(args.out or folder / f"simulation_{args.kind}.png")
    created = out_file(out)
    try:
        phases = _phases(args.quiet)
        abst, sol = _reload(folder, spec, model, phases)
        traj = simulate(model, sol.controller(args.kind), x0, steps=args.steps)
        with _phase(phases, "figure"):
            plot_trajectories(model, [traj], out, title=f"{model.name}: {args.kind} controller")
    except BaseException:
        remove_created(created)
        raise
    if not args.quiet:
        status = outcome(traj, model, sol.objective, certified_steps(folder, abst, x0))
        print(f"From x0 = {x0.tolist()} the {args.kind} controller {status}; plot: {out}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from certq.solution import compile_check, controller_c_code, controller_function

    folder = Path(args.cert_dir)
    spec = read_run(folder)
    model = _load(spec)
    out = Path(args.out or folder / "export")
    created = out_folder(out)
    try:
        phases = _phases(args.quiet)
        _, sol = _reload(folder, spec, model, phases)
        ctrl = sol.controller(args.kind)
        with _phase(phases, "export"):
            if args.format == "casadi":
                path = out / "controller.casadi"
                controller_function(ctrl).save(str(path))
                msg = f"casadi.Function saved to {path} (load with casadi.Function.load)"
            else:
                path = controller_c_code(ctrl, out)
                compiled = compile_check(path)
                msg = f"C code written to {path}" + (" (compiles)" if compiled
                                                     else " (no C compiler)")
    except BaseException:
        remove_created(created)
        raise
    if not args.quiet:
        print(msg)
    return 0


def cmd_models(args: argparse.Namespace) -> int:
    from certq.model import list_models

    for name, description in list_models():
        print(f"{name:24s} {description}")
        print(f"{'':24s} defaults: {describe_defaults(find_model(name).defaults)}")
    return 0


def _solver_help() -> str:
    ran = ", ".join(repr(name) for name in SOLVERS if name != "auto")
    return (f"one of {', '.join(SOUND_SOLVERS)}. vi (default): certq.solve with solver='auto', "
            f"the exact time-to-goal games where they apply (a reward of one negative "
            f"constant, the default terminal values), value iteration otherwise; q-learning: "
            f"certq.learn. The summary and run.json name what ran: {ran}, or 'q-learning'")


def _cells_help() -> str:
    return (f"cells per state dimension; one value applies to every dimension (default: about "
            f"{DEFAULT_CELLS:,} cells, the same count in every dimension: "
            f"{' x '.join(map(str, default_cells(2)))} in 2-D, "
            f"{' x '.join(map(str, default_cells(3)))} in 3-D)")


def _certify_parser(sub) -> None:
    c = sub.add_parser("certify", help="abstract, solve and certify a model")
    c.add_argument("model", nargs="?", help="bundled model name (certq models) or the path of "
                   "a model file; what it does not set is taken from the model's DEFAULTS "
                   "(certq models shows them), then from certq's")
    c.add_argument("--cells", type=int, nargs="+", metavar="N", help=_cells_help())
    c.add_argument("--eta", type=float, nargs="+", metavar="W",
                   help="largest cell widths instead of --cells (one value: every dimension)")
    c.add_argument("--inputs", type=int, nargs="+", metavar="K",
                   help="input cells per input dimension (default: the input values below)")
    c.add_argument("--mu", type=float, nargs="+", metavar="W",
                   help="largest input cell widths instead of --inputs")
    c.add_argument("--input-values", metavar="VALUES",
                   help="finite input set, points split by ';', coordinates by ',': "
                        "--input-values=-1;0;1 (write '=' when it starts with '-'); default: "
                        "the corners and the centre of the input box")
    c.add_argument("--gamma", type=float, help="discount in (0, 1), default 0.99")
    c.add_argument("--method", choices=METHODS, metavar="METHOD",
                   help=f"over-approximation, one of {', '.join(METHODS)} (default jacobian)")
    c.add_argument("--solver", choices=SOUND_SOLVERS, help=_solver_help())
    c.add_argument("--horizon", type=int, help="finite horizon N for the a-priori bounds "
                   "(default: none, the bounds of the fixed points)")
    c.add_argument("--objective", choices=OBJECTIVES,
                   help="reach: the tables of the model's reward and the goal (the default when "
                        "the model has a goal); safety: the cells kept in the state box and out "
                        "of the avoid boxes forever (the model's default may say safety)")
    c.add_argument("--refine", type=int, metavar="N",
                   help="refine the grid adaptively up to N leaf cells, where the guarantee "
                        "needs it: the closed loop's paths from --start, or else the winning "
                        "set's boundary (one progress line per round)")
    c.add_argument("--start", metavar="LO;HI",
                   help="a box of start states whose certified steps are reported (and which "
                        "--refine improves): two points split by ';', coordinates by ',': "
                        "--start=-0.6,0;-0.4,0")
    c.add_argument("--quick", action="store_true",
                   help="half the cells per dimension of the grid the run would use: a first "
                        "look in a fraction of the time, certifying less")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="option of the model's build(), repeatable; a Python literal (1.5, "
                        "True, [1, 2]) or else a string")
    c.add_argument("--config", help="TOML file with the same keys (flags win)")
    c.add_argument("--out", help="certificate folder, created if needed (default "
                                 "certificates/<model>)")
    c.add_argument("--quiet", action="store_true", help="no progress, no summary")
    c.set_defaults(func=cmd_certify)


def _reader_parsers(sub) -> None:
    folder = "a certificate folder written by certq certify"
    kinds = ", ".join(KINDS)
    kind = (f"controller, one of {kinds} (default low: argmax q_low, the one the reach "
            f"certificate speaks of; safe needs a safety certificate)")
    s = sub.add_parser("simulate", help="run the refined controller from a state and plot it")
    s.add_argument("cert_dir", help=folder)
    s.add_argument("--x0", type=float, nargs="+", required=True, metavar="X",
                   help="initial state, one number per state dimension, inside the state box "
                        "(required)")
    s.add_argument("--steps", type=int, default=200, help="inputs applied at most (default 200)")
    s.add_argument("--kind", choices=KINDS, default="low", metavar="KIND", help=kind)
    s.add_argument("--out", help="PNG path (default CERT_DIR/simulation_<kind>.png)")
    s.add_argument("--quiet", action="store_true", help="no progress, no message")
    s.set_defaults(func=cmd_simulate)

    e = sub.add_parser("export", help="export the refined controller")
    e.add_argument("cert_dir", help=folder)
    e.add_argument("--format", choices=["casadi", "c"], default="casadi",
                   help="casadi: controller.casadi, a saved casadi.Function; c: "
                        "certq_controller.c and .h, compiled once as a check when a C "
                        "compiler is found (default casadi)")
    e.add_argument("--kind", choices=KINDS, default="low", metavar="KIND", help=kind)
    e.add_argument("--out", help="output folder, created if needed (default CERT_DIR/export)")
    e.add_argument("--quiet", action="store_true", help="no progress, no message")
    e.set_defaults(func=cmd_export)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="certq", description="Certified Q-learning on sound symbolic models.")
    p.add_argument("--version", action="version", version=f"certq {VERSION}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _certify_parser(sub)
    m = sub.add_parser("models", help="list the bundled models")
    m.set_defaults(func=cmd_models)
    _reader_parsers(sub)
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
    except (ValueError, TypeError, LookupError, MemoryError, OSError) as err:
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
