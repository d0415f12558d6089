"""The certq command line: happy paths, and one clear line with exit code 2 for every mistake."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from certq.ui.cli import main

MODEL_FILE = '''
import casadi as ca
import certq


def build(gain=0.5):
    """A scalar contraction towards 0 with a goal around 0."""
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    return certq.Model(x, u, dynamics=gain * x + 0.2 * u, state_bounds=([-1.0], [1.0]),
                       input_bounds=([-1.0], [1.0]), goal=([-0.1], [0.1]), name="line")
'''


@pytest.fixture(scope="module")
def cert_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cert") / "car"
    code = main(["certify", "mountain_car_gym", "--cells", "60", "60", "--input-values=-1;0;1",
                 "--out", str(out), "--quiet"])
    assert code == 0
    return out


def _error(capsys, argv: list[str], pattern: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("certq: error:"), err
    assert pattern in err[0], err[0]
    assert "Traceback" not in err[0]


def test_certify_writes_the_folder(cert_dir: Path) -> None:
    names = {p.name for p in cert_dir.iterdir()}
    assert {"summary.txt", "certificate.json", "tables.npz", "run.json"} <= names
    assert any(n.endswith(".png") for n in names)
    run = json.loads((cert_dir / "run.json").read_text())
    assert run["cells"] == [60, 60] and run["input_values"] == [[-1.0], [0.0], [1.0]]


def test_simulate_and_export(cert_dir: Path, capsys) -> None:
    assert main(["simulate", str(cert_dir), "--x0", "-0.5", "0"]) == 0
    assert "controller" in capsys.readouterr().out
    assert (cert_dir / "simulation_low.png").exists()
    assert main(["export", str(cert_dir), "--format", "casadi", "--quiet"]) == 0
    assert (cert_dir / "export" / "controller.casadi").exists()
    assert main(["export", str(cert_dir), "--format", "c", "--quiet"]) == 0
    assert (cert_dir / "export" / "certq_controller.c").exists()


def test_model_file_and_options(tmp_path: Path, capsys) -> None:
    path = tmp_path / "line.py"
    path.write_text(MODEL_FILE)
    out = tmp_path / "line_cert"
    assert main(["certify", str(path), "--cells", "40", "--inputs", "4", "--set", "gain=0.4",
                 "--gamma", "0.9", "--out", str(out)]) == 0
    assert "certificate" in capsys.readouterr().out.lower()
    assert json.loads((out / "run.json").read_text())["options"] == {"gain": 0.4}


def test_config_file(tmp_path: Path) -> None:
    conf = tmp_path / "run.toml"
    conf.write_text('model = "mountain_car_gym"\ncells = [40, 40]\ninput_values = [[-1.0], [0.0], '
                    '[1.0]]\ngamma = 0.95\n')
    out = tmp_path / "c"
    assert main(["certify", "--config", str(conf), "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "run.json").read_text())["gamma"] == 0.95


def test_models_lists_every_bundled_model(capsys) -> None:
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in ("mountain_car", "mountain_car_gym", "van_der_pol", "pendulum", "unicycle"):
        assert name in out


@pytest.mark.parametrize("argv, pattern", [
    (["certify", "no_such_model"], "no bundled model named 'no_such_model'"),
    (["certify", "mountain_car", "--gamma", "2"], "gamma"),
    (["certify", "mountain_car", "--gamma", "abc"], "invalid float value"),
    (["certify", "mountain_car", "--cells", "0", "10"], "cells"),
    (["certify", "mountain_car", "--method", "magic"], "method"),
    (["certify", "mountain_car", "--input-values", "a;b"], "--input-values"),
    (["certify", "mountain_car", "--set", "novalue"], "key=value"),
    (["certify", "mountain_car", "--set", "nope=1"], "nope"),
    (["certify", "/no/such/file.py"], "/no/such/file.py"),
    (["certify", "--config", "/no/such.toml"], "config file not found"),
    (["bogus"], "invalid choice"),
    (["simulate", "/no/such/dir", "--x0", "0", "0"], "not a certq certificate folder"),
    (["export", "/no/such/dir", "--format", "rust"], "invalid choice"),
])
def test_errors_are_one_line(capsys, argv: list[str], pattern: str) -> None:
    _error(capsys, argv, pattern)


def test_unreadable_and_unsupported_model_files(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("def build(:\n")
    _error(capsys, ["certify", str(bad)], "bad.py")
    fmod = tmp_path / "fmod.py"
    fmod.write_text(MODEL_FILE.replace("gain * x + 0.2 * u", "ca.fmod(x, 0.5) + 0.2 * u"))
    _error(capsys, ["certify", str(fmod)], "fmod")
    toml = tmp_path / "bad.toml"
    toml.write_text("model = [\n")
    _error(capsys, ["certify", "--config", str(toml)], "not valid TOML")


def test_simulate_checks_the_state_size(cert_dir: Path, capsys) -> None:
    _error(capsys, ["simulate", str(cert_dir), "--x0", "0.1"], "--x0 needs 2 numbers")


def test_damaged_folder(cert_dir: Path, tmp_path: Path, capsys) -> None:
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "run.json").write_text("{not json")
    _error(capsys, ["simulate", str(broken), "--x0", "0", "0"], "damaged")


def test_python_dash_m() -> None:
    done = subprocess.run([sys.executable, "-m", "certq", "models"], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and "mountain_car_gym" in done.stdout


def test_refine_writes_a_folder_that_simulate_and_export_read_back(tmp_path: Path,
                                                                   capsys) -> None:
    out = tmp_path / "refined"
    assert main(["certify", "mountain_car_gym", "--cells", "40", "40", "--refine", "5000",
                 "--start=-0.6,0;-0.4,0", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "certq: refine: round 1: 1,600 leaves" in captured.err
    assert "leaves over 40 x 40" in captured.out and "start box" in captured.out
    run = json.loads((out / "run.json").read_text())
    assert run["refine"] == 5000 and run["cells"] == [40, 40]
    assert run["start"] == [[-0.6, 0.0], [-0.4, 0.0]]
    assert (out / "leaves.png").exists()
    assert main(["simulate", str(out), "--x0", "-0.5", "0", "--quiet"]) == 0
    assert main(["export", str(out), "--format", "c", "--quiet"]) == 0
    # Without the saved abstraction, the folder's run is refined again, to the same tables.
    (out / "abstraction.npz").unlink()
    assert main(["simulate", str(out), "--x0", "-0.5", "0", "--quiet"]) == 0


def test_a_damaged_split_tree_is_refused(tmp_path: Path, capsys) -> None:
    import zipfile

    out = tmp_path / "refined"
    assert main(["certify", "mountain_car_gym", "--cells", "20", "20", "--refine", "900",
                 "--out", str(out), "--quiet"]) == 0
    saved = out / "abstraction.npz"
    with zipfile.ZipFile(saved) as z:
        files = {name: z.read(name) for name in z.namelist()}
    with zipfile.ZipFile(saved, "w") as z:
        for name, data in files.items():
            if name != "partition_child.npy":
                z.writestr(name, data)
    _error(capsys, ["simulate", str(out), "--x0", "-0.5", "0"], "split tree is missing")


@pytest.mark.parametrize("argv, pattern", [
    (["--refine", "10"], "fewer than the 400 cells"),
    (["--start=-0.6,0"], "--start needs two points"),
    (["--start=-0.6;0.1"], "--start needs two points"),
    (["--refine", "1000", "--method", "lipschitz"], "bounded per leaf"),
])
def test_refine_and_start_errors_are_one_line(capsys, argv: list[str], pattern: str) -> None:
    _error(capsys, ["certify", "mountain_car_gym", "--cells", "20", "20", *argv], pattern)
