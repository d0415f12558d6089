"""Tests of certq.model.catalog: bundled models by name, user models by file, and every refusal."""

from __future__ import annotations

import importlib
import inspect
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from certq.model.catalog import list_models, load_model
from certq.model.model import Model

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
BUNDLED = sorted(p.stem for p in MODELS_DIR.glob("*.py") if not p.name.startswith("_"))

MODEL_FILE = """
import casadi as ca
from certq import Model

def build(gain=0.5, name="user"):
    x = ca.SX.sym("x")
    u = ca.SX.sym("u")
    return Model(x, u, gain * x + u, ([-1.0], [1.0]), ([-0.1], [0.1]), name=name)
"""


def _write(tmp_path: Path, text: str, name: str = "my_model.py") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_the_bundled_models_are_the_expected_ones() -> None:
    assert set(BUNDLED) >= {"mountain_car", "mountain_car_gym", "van_der_pol", "pendulum",
                            "unicycle"}


def test_list_models_lists_every_bundled_model_with_its_docstring_line() -> None:
    listed = list_models()
    assert [name for name, _ in listed] == BUNDLED
    for name, description in listed:
        doc = importlib.import_module(f"certq.models.{name}").__doc__
        assert description == doc.splitlines()[0]
        assert description and "\n" not in description and len(description) <= 99
        assert len(doc.strip().splitlines()) > 2, f"{name} has no detail below its first line"


@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_model_loads_by_name_fast(name: str) -> None:
    start = time.perf_counter()
    model = load_model(name)
    assert time.perf_counter() - start < 0.5
    assert isinstance(model, Model) and model.name == name
    lo, hi = model.state_bounds
    centre = (lo + hi)[None, :] / 2
    u = np.mean(model.input_bounds, axis=0)[None, :]
    assert np.all(np.isfinite(model.step(centre, u))) and np.isfinite(model.reward_at(centre, u))


@pytest.mark.parametrize("name", BUNDLED)
def test_every_build_option_has_a_default_and_is_documented(name: str) -> None:
    build = importlib.import_module(f"certq.models.{name}").build
    params = inspect.signature(build).parameters.values()
    for p in params:
        assert p.kind is p.POSITIONAL_OR_KEYWORD and p.default is not p.empty, p.name
        assert p.name in build.__doc__, f"{name}.build does not document {p.name}"


def test_a_hyphenated_name_finds_the_module() -> None:
    assert load_model("van-der-pol").name == "van_der_pol"


def test_options_reach_the_bundled_build() -> None:
    vdp = load_model("van_der_pol", goal_radius=0.25)
    np.testing.assert_array_equal(vdp.goal[0], [-0.25, -0.25])
    pend = load_model("pendulum", dt=0.1, substeps=2)
    assert (pend.dt, pend.substeps) == (0.1, 2)
    car = load_model("mountain_car_gym", goal_velocity=0.01)
    assert car.goal[0][1] == 0.01


def test_an_unknown_option_propagates_from_build_with_a_note() -> None:
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'") as info:
        load_model("pendulum", colour="red")
    if sys.version_info >= (3, 11):
        assert any("bundled model 'pendulum'" in n for n in info.value.__notes__)


def test_an_unknown_name_lists_close_matches_and_all_names() -> None:
    with pytest.raises(LookupError, match="did you mean mountain_car, mountain_car_gym") as info:
        load_model("mountain_cra")
    for name in BUNDLED:
        assert name in str(info.value)


def test_a_name_without_close_matches_still_lists_all_names() -> None:
    with pytest.raises(LookupError, match="no bundled model named 'zzz'; available: ") as info:
        load_model("zzz")
    assert "did you mean" not in str(info.value)


def test_load_by_path_string_and_pathlike_with_options(tmp_path: Path) -> None:
    path = _write(tmp_path, MODEL_FILE)
    by_str = load_model(str(path))
    by_path = load_model(path, gain=2.0, name="twice")
    assert by_str.name == "user" and by_path.name == "twice"
    np.testing.assert_allclose(by_str.step([[0.5]], [[0.0]]), [[0.25]])
    np.testing.assert_allclose(by_path.step([[0.5]], [[0.0]]), [[1.0]])


def test_a_relative_path_with_a_separator_is_a_path(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "sub").mkdir()
    _write(tmp_path / "sub", MODEL_FILE, "mountain_car")  # a bundled name, but a path
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="ending in .py"):
        load_model("sub/mountain_car")
    _write(tmp_path / "sub", MODEL_FILE, "mountain_car.py")
    assert load_model("sub/mountain_car.py").name == "user"


def test_a_file_with_a_module_level_model(tmp_path: Path) -> None:
    path = _write(tmp_path, MODEL_FILE + "\nmodel = build(gain=0.9, name='fixed')\n"
                  "del build\n")
    assert load_model(path).name == "fixed"
    with pytest.raises(TypeError, match="takes no options .*gain"):
        load_model(path, gain=1.0)


def test_build_is_preferred_to_model(tmp_path: Path) -> None:
    path = _write(tmp_path, MODEL_FILE + "\nmodel = build(name='fixed')\n")
    assert load_model(path, name="built").name == "built"


def test_a_file_may_define_dataclasses(tmp_path: Path) -> None:
    """The module is registered while it executes, as dataclasses need."""
    path = _write(tmp_path, MODEL_FILE + """
from dataclasses import dataclass

@dataclass
class Params:
    gain: float = 0.25

model = build(gain=Params().gain, name="dc")
del build
""")
    assert load_model(path).name == "dc"


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "model.py"
    with pytest.raises(FileNotFoundError, match="no model file") as info:
        load_model(missing)
    assert info.value.filename == str(missing)
    with pytest.raises(FileNotFoundError, match="ghost.py"):
        load_model("ghost.py")


def test_a_file_that_is_not_python_source(tmp_path: Path) -> None:
    path = _write(tmp_path, MODEL_FILE, "model.txt")
    with pytest.raises(ValueError, match="must be a Python file ending in .py"):
        load_model(str(path))


def test_a_file_without_build_or_model(tmp_path: Path) -> None:
    path = _write(tmp_path, "x = 1\n")
    with pytest.raises(ValueError, match=r"defines neither build\(\*\*options\) nor"):
        load_model(path)


def test_build_returning_something_else(tmp_path: Path) -> None:
    path = _write(tmp_path, "def build():\n    return 42\n")
    with pytest.raises(TypeError, match=r"build\(\) returned int, not a certq.Model"):
        load_model(path)


def test_build_that_is_not_callable(tmp_path: Path) -> None:
    path = _write(tmp_path, "build = 'mountain_car'\n")
    with pytest.raises(TypeError, match="build must be a function, got str"):
        load_model(path)


def test_a_module_level_model_of_the_wrong_type(tmp_path: Path) -> None:
    path = _write(tmp_path, "model = 'mountain_car'\n")
    with pytest.raises(TypeError, match="model is a str, not a certq.Model"):
        load_model(path)


def test_an_error_while_loading_the_file_propagates_with_context(tmp_path: Path) -> None:
    path = _write(tmp_path, "import math\nLIMIT = 1 / 0\n")
    with pytest.raises(ZeroDivisionError) as info:
        load_model(path)
    assert any(Path(entry.path) == path.resolve() for entry in info.traceback)
    if sys.version_info >= (3, 11):
        assert info.value.__notes__ == [f"while loading the model file {path}"]
    assert not any(getattr(m, "__file__", None) == str(path.resolve())
                   for m in list(sys.modules.values()))


def test_an_error_inside_build_propagates_with_context(tmp_path: Path) -> None:
    path = _write(tmp_path, MODEL_FILE.replace("([-1.0], [1.0])", "([1.0], [-1.0])"))
    with pytest.raises(ValueError, match="state_bounds: need lo < hi") as info:
        load_model(path, gain=3.0)
    if sys.version_info >= (3, 11):
        assert info.value.__notes__ == [f"while building {path} with options {{'gain': 3.0}}"]


def test_name_or_path_of_the_wrong_type() -> None:
    with pytest.raises(TypeError, match="name_or_path must be a str or os.PathLike, got int"):
        load_model(3)  # type: ignore[arg-type]
