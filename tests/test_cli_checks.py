"""The command line refuses every bad input in one line with exit code 2, before any work (no
abstraction is built: certify, abstract and the folder's reload are replaced by tripwires),
and reads back the abstraction certify saved instead of rebuilding it."""

from __future__ import annotations

import argparse
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import certq.abstraction
import certq.certificate
import certq.ui.cli as cli
from certq.abstraction import Grid
from certq.ui.cli import build_parser, main
from certq.ui.folder import ABSTRACTION_FILE
from certq.ui.phases import Phases

OUTSIDE_GOAL = '''
import casadi as ca
import certq

x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
model = certq.Model(x, u, dynamics=0.5 * x + 0.2 * u, state_bounds=([-1.0], [1.0]),
                    input_bounds=([-1.0], [1.0]), goal=([2.0], [3.0]), name="far")
'''

DRIFT = '''
import casadi as ca
import certq

x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
model = certq.Model(x, u, dynamics=x + 0.3 + u, state_bounds=([-1.0], [1.0]),
                    input_bounds=([0.0], [0.0]), goal=([-1.0], [-0.9]),
                    avoid=[([0.5], [0.7])], name="drift")
'''


@pytest.fixture(scope="module")
def cert_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cert") / "car"
    assert main(["certify", "mountain_car_gym", "--cells", "60", "--input-values=-1;0;1",
                 "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture
def tripwires(monkeypatch) -> None:
    """Any computation fails the test: a bad input must be refused before it."""
    def computed(*args, **kwargs):
        raise AssertionError("computed before the input was checked")

    monkeypatch.setattr(certq.certificate, "certify", computed)
    monkeypatch.setattr(certq.abstraction, "abstract", computed)
    monkeypatch.setattr(cli, "reload", computed)


def _refused(capsys, argv: list[str], pattern: str) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("certq: error:"), err
    assert pattern in err[0], err[0]
    assert "Traceback" not in captured.err and "allow_pickle" not in captured.err
    return err[0]


def test_run_json_and_summary_name_the_solver_that_ran(cert_dir: Path) -> None:
    run = json.loads((cert_dir / "run.json").read_text())
    assert run["solver"] == "game" and run["solver_asked"] == "vi"
    assert "solver 'game'" in (cert_dir / "summary.txt").read_text()
    assert run["cells"] == [60, 60]  # one --cells value: every dimension


def test_bad_outputs_are_refused_before_any_work(cert_dir: Path, tmp_path: Path, capsys,
                                                 tripwires) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for command in (["certify", "mountain_car_gym"], ["export", str(cert_dir)]):
        _refused(capsys, command + ["--out", str(a_file)], "is a file, not a folder")
        _refused(capsys, command + ["--out", "/proc/certq/x"], "cannot write there")
    simulate = ["simulate", str(cert_dir), "--x0", "-0.5", "0"]
    _refused(capsys, simulate + ["--out", "/proc/certq/x.png"], "cannot write there")
    _refused(capsys, simulate + ["--out", str(tmp_path)], "is a folder")
    assert not Path("/proc/certq").exists() and a_file.read_text() == ""


@pytest.mark.parametrize("x0, pattern", [
    (["5", "0"], "lies outside the state box"),
    (["-0.5", "0.5"], "velocity"),
    (["nan", "0"], "finite number"),
    (["0.1"], "--x0 needs 2 numbers"),
])
def test_simulate_refuses_a_start_outside_the_box(cert_dir: Path, capsys, tripwires,
                                                  x0: list[str], pattern: str) -> None:
    _refused(capsys, ["simulate", str(cert_dir), "--x0", *x0], pattern)


def test_simulate_refuses_a_negative_step_count(cert_dir: Path, capsys, tripwires) -> None:
    _refused(capsys, ["simulate", str(cert_dir), "--x0", "-0.5", "0", "--steps", "-1"],
             "--steps")


def test_model_options_name_the_option_and_its_type(capsys, tripwires) -> None:
    _refused(capsys, ["certify", "pendulum", "--set", "max_torque=abc"],
             "max_torque takes a number (its default is 2.0), got a string")
    _refused(capsys, ["certify", "scots_vehicle", "--set", "substeps=2.5"],
             "substeps takes an integer")


def test_a_goal_outside_the_box_is_refused(tmp_path: Path, capsys, tripwires) -> None:
    path = tmp_path / "far.py"
    path.write_text(OUTSIDE_GOAL)
    line = _refused(capsys, ["certify", str(path)], "lies entirely outside the state box")
    assert "[2.0, 3.0]" in line and "[-1.0, 1.0]" in line


def test_certify_names_itself_for_an_unknown_keyword(monkeypatch) -> None:
    def computed(*args, **kwargs):
        raise AssertionError("computed before the keywords were checked")

    monkeypatch.setattr(certq.certificate.pipeline, "abstract", computed)
    model = certq.load_model("mountain_car_gym")
    with pytest.raises(TypeError, match=r"certify\(\) got an unexpected keyword argument "
                                        r"'gama'.*did you mean 'gamma'"):
        certq.certificate.certify(model, gama=0.9)
    with pytest.raises(TypeError, match="'episodes'"):
        certq.certificate.certify(model, episodes=10)  # learn's, not solve's


def test_damaged_files_are_not_a_certq_solution(cert_dir: Path, tmp_path: Path,
                                                capsys) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(cert_dir, broken)
    (broken / "tables.npz").write_bytes(b"\x80\x04garbage, not an archive")
    _refused(capsys, ["export", str(broken)], "not a certq solution")
    (broken / ABSTRACTION_FILE).write_bytes(b"garbage")
    _refused(capsys, ["simulate", str(broken), "--x0", "-0.5", "0"],
             "not a certq abstraction file")


def test_a_changed_model_is_not_paired_with_the_saved_abstraction(cert_dir: Path,
                                                                  tmp_path: Path,
                                                                  capsys) -> None:
    changed = tmp_path / "changed"
    shutil.copytree(cert_dir, changed)
    run = json.loads((changed / "run.json").read_text())
    run["options"] = {"goal_velocity": 0.01}
    (changed / "run.json").write_text(json.dumps(run))
    _refused(capsys, ["export", str(changed)], "another version of the model")


def test_simulate_and_export_read_the_saved_abstraction(cert_dir: Path, tmp_path: Path,
                                                        capsys, monkeypatch) -> None:
    def rebuilt(*args, **kwargs):
        raise AssertionError("the abstraction was rebuilt")

    monkeypatch.setattr(certq.abstraction, "abstract", rebuilt)
    assert main(["simulate", str(cert_dir), "--x0", "-0.5", "0", "--quiet"]) == 0
    assert main(["export", str(cert_dir), "--out", str(tmp_path / "e"), "--quiet"]) == 0
    assert (tmp_path / "e" / "controller.casadi").is_file()
    monkeypatch.undo()
    old = tmp_path / "old"  # a folder of an older certq: rebuilt from run.json
    shutil.copytree(cert_dir, old)
    (old / ABSTRACTION_FILE).unlink()
    assert main(["simulate", str(old), "--x0", "-0.5", "0"]) == 0
    out = capsys.readouterr()
    assert "the low controller" in out.out and "certq: abstract (no abstraction.npz" in out.err


def test_simulate_says_why_a_run_failed(cert_dir: Path, capsys) -> None:
    assert main(["simulate", str(cert_dir), "--x0", "-0.5", "0", "--steps", "3"]) == 0
    out = capsys.readouterr().out
    assert "did not reach the goal within the step limit, 3 steps" in out
    assert "its start cell is not certified to reach the goal" in out  # 60 x 60: too coarse
    certified = cert_dir.parent / "car_fine"
    assert main(["certify", "mountain_car_gym", "--cells", "120", "--input-values=-1;0;1",
                 "--out", str(certified), "--quiet"]) == 0
    steps = np.load(certified / "maps.npz")["reach_steps"]
    slowest = int(np.argmax(np.where(np.isfinite(steps), steps, -1)))
    model = certq.load_model("mountain_car_gym")
    lo, hi = Grid(*model.state_bounds, (120, 120)).cell_bounds(slowest)
    x0 = [str(v) for v in (lo + hi) / 2]
    assert main(["simulate", str(certified), "--x0", *x0, "--steps", "3"]) == 0
    out = capsys.readouterr().out
    assert ("within the step limit, 3 steps (--steps); from its start cell the certificate "
            f"bounds the 'low' controller's steps to the goal by {steps[slowest]:.0f}") in out
    assert main(["simulate", str(certified), "--x0", *x0]) == 0
    out = capsys.readouterr().out  # a certified run reaches the goal, said as the tutorial says
    assert out.startswith(f"From x0 = [{x0[0]}, {x0[1]}] the low controller reached the goal in ")
    assert out.split(" steps; plot: ")[1].strip() == str(certified / "simulation_low.png")


def test_simulate_says_where_a_run_left_the_box_or_met_an_obstacle(tmp_path: Path,
                                                                   capsys) -> None:
    path = tmp_path / "drift.py"
    path.write_text(DRIFT)
    out = tmp_path / "drift"
    assert main(["certify", str(path), "--cells", "20", "--input-values=0", "--out", str(out),
                 "--quiet"]) == 0
    for x0, said in (("0", "entered an avoid box at step 2"),
                     ("0.75", "left the state box at step 1")):
        assert main(["simulate", str(out), "--x0", x0]) == 0
        text = capsys.readouterr().out
        assert said in text and "its start cell is not certified" in text, text


def test_phases_print_one_line_each_off_a_terminal(tmp_path: Path, capsys) -> None:
    assert main(["certify", "mountain_car_gym", "--cells", "30", "--input-values=-1;0;1",
                 "--out", str(tmp_path / "c")]) == 0
    lines = capsys.readouterr().err.splitlines()
    labels = [line.split()[1] for line in lines]
    assert labels == ["abstract", "solve", "lipschitz", "bounds", "reach", "figures", "save"]
    assert all(line.startswith("certq: ") and line.endswith(" s") for line in lines)


def test_phases_draw_bars_on_a_terminal() -> None:
    stream = io.StringIO()
    phases = Phases(stream, terminal=True)
    with phases.phase("figures"):
        pass
    assert "figures [" in stream.getvalue() and "100%" in stream.getvalue()


def _subparser(name: str) -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def test_every_argument_of_simulate_and_export_says_what_it_is_and_its_default() -> None:
    for name in ("simulate", "export"):
        for action in _subparser(name)._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, (name, action.dest)
            if action.default not in (None, False):
                assert f"default {action.default}" in action.help, (name, action.dest)
            elif action.option_strings and not action.required \
                    and not isinstance(action, argparse._StoreTrueAction):
                assert "default" in action.help, (name, action.dest)


def test_the_help_gives_the_default_grid_the_choices_and_the_version(capsys) -> None:
    text = " ".join(_subparser("certify").format_help().split())
    assert "about 160,000 cells" in text and "one value applies to every dimension" in text
    for choice in certq.abstraction.METHODS:
        assert choice in text
    for name in ("auto", "game", "vi", "q-learning"):
        assert repr(name) in text or name in text
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"certq {certq.__version__}"
