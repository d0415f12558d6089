"""What a new user reads in a certificate: every number says what it means (a vacuous epsilon is
called so, epsilon where it matters, learning that did not converge, Theorem 6's limit), the
files are standard JSON, and the figures say when nothing is certified."""

from __future__ import annotations

import json
import math
from pathlib import Path

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
import pytest

import certq
from certq.certificate import certify, plots
from certq.certificate.report import NOTHING_CERTIFIED, RUN_STEPS
from lipschitz_models import contraction


def _words(text: str) -> str:
    return " ".join(text.split())


def _strict(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"not standard JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def stuck() -> certq.Model:
    """x' = x: no state outside the goal ever reaches it."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return certq.Model(x, u, x + 0 * u, ([-1.0], [1.0]), ([-1.0], [1.0]),
                       goal=([-0.1], [0.1]), name="stuck")


def drift() -> certq.Model:
    """x' = x + 0.3: every state leaves the box on the right, away from the goal on the left,
    and both tables agree on it."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return certq.Model(x, u, x + 0.3 + 0 * u, ([-1.0], [1.0]), ([-1.0], [1.0]),
                       goal=([-1.0], [-0.9]), name="drift")


@pytest.fixture(scope="module")
def coarse_car() -> certq.Certificate:
    return certify(certq.load_model("mountain_car_gym"), cells=(20, 20))


def test_certificate_json_is_standard_json(coarse_car, tmp_path: Path) -> None:
    coarse_car.save(tmp_path)
    data = _strict((tmp_path / "certificate.json").read_text())
    assert data == coarse_car.to_dict()
    assert data["lipschitz"]["L_fx"] == "inf" and data["epsilon_apriori"] == "inf"
    assert float(data["lipschitz"]["L_fx"]) == math.inf == coarse_car.lipschitz["L_fx"]
    assert "jump" in data["lipschitz"]["reasons"]["L_fx"] and data["apriori_reason"]


def test_epsilon_profile_is_what_the_tables_give(coarse_car) -> None:
    c = coarse_car
    s, a, g = c.solution, c.abstraction, c.gap_profile
    live = ~a.terminal
    assert g.value_range == np.max(s.sound_high[live]) - np.min(s.sound_low[live])
    assert g.vacuous == (c.epsilon >= g.value_range)
    gaps = np.sort(c.gap_map[live])
    assert g.median == gaps[math.ceil(0.5 * (gaps.size - 1))]
    assert g.p95 == gaps[math.ceil(0.95 * (gaps.size - 1))]
    won = live & np.isfinite(c.reach_steps)
    if won.any():
        assert g.winning == np.max((s.sound_high - s.sound_low)[won])
        assert g.winning_cells == won.sum()
    assert c.to_dict()["epsilon_profile"]["median"] == g.median


def test_a_vacuous_epsilon_is_called_so(coarse_car) -> None:
    """20 x 20 cells: the car's epsilon spans the whole range of the values."""
    c = coarse_car
    text = _words(c.summary())
    assert c.gap_profile.vacuous and c.epsilon == c.gap_profile.value_range
    assert "That maximum is vacuous" in text and "in half of the cells" in text


def test_a_useful_epsilon_gives_its_share_of_the_range() -> None:
    c = certify(contraction(), cells=(60,), enclosure="hybrid", gamma=0.9)
    share = c.epsilon / c.gap_profile.value_range
    assert not c.gap_profile.vacuous and c.gap_profile.winning is None  # no goal
    assert f"It is {share:.0%} of the range of the values" in _words(c.summary())


def test_epsilon_over_the_winning_cells() -> None:
    c = certify(certq.load_model("mountain_car_gym"), cells=(120, 120))
    g = c.gap_profile
    assert 0 < g.winning_cells < (~c.abstraction.terminal).sum()
    assert (f"Over the {g.winning_cells:,} live cells certified to reach the goal, the gap is "
            f"at most") in _words(c.summary())


def test_learning_that_did_not_converge_is_a_warning() -> None:
    c = certify(certq.load_model("mountain_car_gym"), cells=(20, 20), solver="q-learning",
                episodes=20, max_steps=20)
    text = _words(c.summary())
    assert "Warning: learning did not converge" in text and "More episodes" in text
    assert c.notes[0].startswith("Warning: learning did not converge")


def test_theorem_6_says_its_limit_is_not_a_bound_on_these_tables() -> None:
    c = certify(contraction(), cells=(60,), enclosure="hybrid", gamma=0.9)
    assert c.lmi["feasible"]
    text = _words(c.summary())
    assert "which is not a bound on these tables (their gap is epsilon = " in text


def test_nothing_certified_outside_the_goal_is_said(tmp_path: Path, monkeypatch) -> None:
    c = certify(drift(), cells=(40,))
    assert not c.certifies_outside_goal
    assert "Reach: no state outside the goal is certified" in _words(c.summary())
    drawn = {}

    def record(name):
        original = getattr(plots, name)

        def wrapper(*args, **kwargs):
            drawn[Path(args[2]).name] = kwargs
            return original(*args, **kwargs)
        monkeypatch.setattr(plots, name, wrapper)

    record("plot_cell_map")
    record("plot_trajectories")
    c.save(tmp_path)
    assert drawn["reach.png"]["note"] == NOTHING_CERTIFIED
    assert drawn["trajectories.png"]["note"].startswith(NOTHING_CERTIFIED)
    (mask, colour, label), = drawn["gap.png"]["marked"]
    live = ~c.abstraction.terminal
    s = c.solution
    agree = np.max(s.q_low, axis=1) == s.q_high[np.arange(len(mask)), np.argmax(s.q_low, axis=1)]
    assert agree[live].sum() > live.sum() / 2  # most cells leave the box with certainty
    np.testing.assert_array_equal(mask, live & agree)
    assert np.all(c.gap_map[mask] < 1e-9)  # black in the colour map: told apart by colour
    assert "never reaches the goal" in label and colour != "black"
    assert c._run_length() == RUN_STEPS


def test_three_dimensional_titles_fit_in_the_figure() -> None:
    fig, ax = plt.subplots(figsize=(7, 5))
    plots._title(ax, "scots_vehicle: certified steps to the goal (53.6% of the box) (slice at "
                     "heading [rad] = 0.1)")
    fig.tight_layout()
    fig.canvas.draw()
    box = ax.title.get_window_extent()
    width = fig.get_size_inches()[0] * fig.dpi
    plt.close(fig)
    assert box.x0 >= 0 and box.x1 <= width


def test_certify_reports_every_phase() -> None:
    labels = []

    def factory(label: str):
        labels.append(label)
        return lambda done, total: None

    certify(stuck(), cells=(20,), progress=factory)
    assert labels == ["abstract", "solve", "lipschitz", "bounds", "reach"]
