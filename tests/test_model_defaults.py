"""What ``certq certify NAME`` does on defaults: every bundled model certifies something, a
model's DEFAULTS fill only what the user left unsaid, and ``--quick`` gives a first look."""

from __future__ import annotations

import inspect
import json
import re
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

import certq
from certq.model import ModelSource, find_model
from certq.model.catalog import SETTINGS
from certq.ui.cli import main
from certq.ui.spec import quick_grid, with_defaults

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
BUNDLED = sorted(p.stem for p in MODELS_DIR.glob("*.py") if not p.name.startswith("_"))

MODEL_FILE = '''
import casadi as ca
import certq

DEFAULTS = {"cells": [30], "input_values": [[-1.0], [1.0]], "gamma": 0.9,
            "options": {"gain": 0.3}}


def build(gain=0.5):
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    return certq.Model(x, u, dynamics=gain * x + 0.2 * u, state_bounds=([-1.0], [1.0]),
                       input_bounds=([-1.0], [1.0]), goal=([-0.1], [0.1]), name="line")
'''


def _source(defaults: dict) -> ModelSource:
    module = ModuleType("fake")
    module.DEFAULTS = defaults
    return ModelSource(module, "the fake model")


def _spec(**given: object) -> dict:
    keys = ("cells", "eta", "inputs", "mu", "input_values", "gamma", "method", "solver",
            "horizon", "objective")
    return {"model": "fake", "options": given.pop("options", {}),
            **{k: given.get(k) for k in keys}}


@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_models_defaults_are_settings_it_accepts(name: str) -> None:
    source = find_model(name)
    model = source.build(**source.options)
    assert set(source.options) <= set(inspect.signature(source.module.build).parameters)
    assert set(source.settings) <= set(SETTINGS)
    assert set(SETTINGS) <= set(inspect.signature(certq.certify).parameters)
    json.dumps(source.defaults)  # recorded in run.json as it stands
    if "cells" in source.settings:
        assert len(source.settings["cells"]) == model.n
    if "input_values" in source.settings:
        values = np.asarray(source.settings["input_values"])
        lo, hi = model.input_bounds
        assert values.shape[1] == model.m and np.all((values >= lo) & (values <= hi))


def test_defaults_fill_only_what_the_user_left_unsaid() -> None:
    source = _source({"cells": [8, 9], "input_values": [[1.0]], "objective": "safety",
                      "gamma": 0.5, "options": {"a": 1, "b": 2}})
    spec = with_defaults(_spec(), source, quick=False)
    assert (spec["cells"], spec["input_values"], spec["objective"], spec["gamma"]) == \
        ([8, 9], [[1.0]], "safety", 0.5)
    assert spec["options"] == {"a": 1, "b": 2} and spec["method"] == "jacobian"
    mine = with_defaults(_spec(eta=[0.1], inputs=[3], gamma=0.9, objective="reach",
                               options={"b": 5}), source, quick=False)
    assert mine["cells"] is None and mine["eta"] == [0.1]  # a grid given in any form wins
    assert mine["input_values"] is None and mine["inputs"] == [3]
    assert (mine["gamma"], mine["objective"], mine["options"]) == (0.9, "reach",
                                                                   {"a": 1, "b": 5})
    plain = with_defaults(_spec(), _source({}), quick=False)
    assert plain["cells"] is None and plain["gamma"] == 0.99 and plain["solver"] == "vi"


def test_quick_halves_the_grid_the_run_would_use() -> None:
    spec = with_defaults(_spec(), _source({"cells": [51, 8, 7]}), quick=True)
    assert quick_grid(spec, [54, 54, 54])["cells"] == [26, 4, 4]
    assert quick_grid(with_defaults(_spec(), _source({}), True), [400, 400])["cells"] == \
        [200, 200]
    assert quick_grid(with_defaults(_spec(cells=[9]), _source({}), True), [400, 400])[
        "cells"] == [5, 5]


@pytest.mark.parametrize("defaults, pattern", [
    ([1, 2], "DEFAULTS must be a dict"),
    ({"cell": [3]}, "unknown keys \\['cell'\\]"),
    ({"options": [1]}, "DEFAULTS\\['options'\\] must be a dict"),
])
def test_malformed_defaults_are_refused_naming_the_model(defaults: object,
                                                         pattern: str) -> None:
    with pytest.raises((TypeError, ValueError), match=pattern):
        _source(defaults).defaults  # noqa: B018


def test_a_model_file_recommends_its_own_settings(tmp_path: Path, capsys) -> None:
    path = tmp_path / "line.py"
    path.write_text(MODEL_FILE)
    out = tmp_path / "a"
    assert main(["certify", str(path), "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["cells"], run["input_values"], run["gamma"], run["options"]) == \
        ([30], [[-1.0], [1.0]], 0.9, {"gain": 0.3})
    out = tmp_path / "b"
    assert main(["certify", str(path), "--cells", "20", "--set", "gain=0.4",
                 "--out", str(out), "--quiet"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert (run["cells"], run["options"]) == ([20], {"gain": 0.4})
    assert main(["simulate", str(out), "--x0", "0.9", "--quiet"]) == 0  # the same model again


def test_models_shows_each_models_defaults(capsys) -> None:
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert "defaults: 800 x 799 cells, inputs 1; 2, objective safety" in out
    assert "defaults: 51 x 51 x 35 cells, 49 input values" in out
    assert "--set steps_per_transition=20" in out
    assert out.count("defaults: ") == len(BUNDLED)


def _certified(summary: str) -> float | None:
    """The share of the state box a summary certifies (reach or safety), None if it says
    nothing outside the goal is."""
    found = re.search(r"(?:shaded cells of reach\.png|winning cells) \(([0-9.]+)% of the state "
                      r"box\)", summary)
    return None if found is None else float(found.group(1))


def _run(name: str, folder: Path, *flags: str) -> str:
    assert main(["certify", name, *flags, "--out", str(folder), "--quiet"]) == 0
    return " ".join((folder / "summary.txt").read_text().split())


@pytest.mark.parametrize("name", BUNDLED)
def test_quick_certifies_something_on_every_bundled_model_or_says_why_not(
        name: str, tmp_path: Path) -> None:
    summary = _run(name, tmp_path / name, "--quick")
    share = _certified(summary)
    if share is None:
        assert re.search(r"no (cell|state outside the goal) is certified .* a finer grid or "
                         r"another input set may certify some", summary), summary
    else:
        assert share > 0, summary
    run = json.loads((tmp_path / name / "run.json").read_text())
    assert run["quick"] is True


@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_the_defaults_of_every_bundled_model_certify_a_share_of_the_box(
        name: str, tmp_path: Path) -> None:
    summary = _run(name, tmp_path / name)
    assert (_certified(summary) or 0) >= 20, summary


def test_quick_refuses_widths(capsys) -> None:
    assert main(["certify", "mountain_car", "--quick", "--eta", "0.1"]) == 2
    assert "--quick halves the cells of a grid" in capsys.readouterr().err


def test_a_macro_models_certificate_counts_steps_of_its_map() -> None:
    source = find_model("van_der_pol")
    model = source.build(steps_per_transition=20)
    cert = certq.certify(model, cells=[100, 100])
    finite = cert.reach_steps[np.isfinite(cert.reach_steps)]
    per_transition = certq.reach_steps(cert.abstraction, cert.solution.controller("low").policy)
    assert np.array_equal(cert.reach_steps, per_transition * 20)
    assert finite.size and np.all(finite % 20 == 0)
    assert "checked every 20 steps" in " ".join(cert.summary().split())
