"""Tests of certq.certify and Certificate: defaults on the gym mountain car, the report, the
files, the LMI and paper-bound decisions, argument checks and the renamed keywords."""

from __future__ import annotations

import json
import math
import time
import warnings

import numpy as np
import pytest

import certq
from lipschitz_models import contraction, van_der_pol
from certq.certificate import (DEFAULT_CELLS, Certificate, certify, default_cells,
                               default_input_values, lipschitz_constants, recursion_limit)
from certq.solution.tables import Solution
from certq.solvers.value_iteration import solve

START = ([-0.6, 0.0], [-0.4, 0.0])


@pytest.fixture(scope="module")
def gym() -> tuple[Certificate, float]:
    t0 = time.perf_counter()
    cert = certify(certq.load_model("mountain_car_gym"))
    return cert, time.perf_counter() - t0


def _words(text: str) -> str:
    """The summary with its line wrapping undone."""
    return " ".join(text.split())


def test_gym_defaults_run_fast_and_read_well(gym) -> None:
    cert, seconds = gym
    print(cert.summary())
    text = _words(cert.summary())
    most = int(np.max(cert.reach_steps[np.isfinite(cert.reach_steps)]))
    assert seconds < 90, f"certify took {seconds:.1f} s"
    assert cert.abstraction.grid.shape == (400, 400)
    np.testing.assert_array_equal(cert.abstraction.inputs.centres.reshape(-1), [-1, 0, 1])
    for phrase in ("Value bounds", f"epsilon = {cert.epsilon:.4g}", "Reach: for every state",
                   f"at most {most},",
                   "The a-priori bound does not apply", "terminal set", "L_fx = inf",
                   "Theorem 6 (LMI): not applicable", "-1 per step"):
        assert phrase in text, phrase
    assert cert.epsilon_apriori == math.inf and cert.epsilon_paper == math.inf
    assert cert.lmi["status"] == "not applicable" and cert.lmi["P"] is None
    assert 0.7 < cert.winning_share <= 1.0
    steps = cert.steps_in(*START)
    assert steps < 200  # within gymnasium's time limit
    assert set(cert.timings) == {"abstract", "solve", "lipschitz", "bounds", "reach"}


def test_epsilon_and_gap_map_come_from_the_sound_tables(gym) -> None:
    cert, _ = gym
    sol, a = cert.solution, cert.abstraction
    gap = sol.sound_high - sol.sound_low
    live = ~a.terminal
    assert cert.epsilon == np.max(gap[live])
    pi = np.argmax(sol.q_low, axis=1)
    np.testing.assert_array_equal(cert.gap_map, gap[np.arange(a.n_cells), pi])
    assert np.all(cert.gap_map <= cert.epsilon)


def test_to_dict_is_json_and_round_trips(gym) -> None:
    cert, _ = gym
    d = cert.to_dict()
    text = json.dumps(d)
    assert json.loads(text) == d
    assert d["epsilon"] == cert.epsilon
    assert d["reach"]["max_steps"] == np.max(cert.reach_steps[np.isfinite(cert.reach_steps)])
    assert d["lipschitz"]["L_fx"] == "inf" and "jump" in d["lipschitz"]["reasons"]["L_fx"]
    assert d["abstraction"]["cells"] == [400, 400]


def test_save_writes_every_file(gym, tmp_path) -> None:
    cert, _ = gym
    paths = cert.save(tmp_path / "cert")
    names = {p.name for p in paths}
    assert names == {"summary.txt", "certificate.json", "tables.npz", "maps.npz",
                     "policy_low.png", "policy_high.png", "gap.png", "reach.png",
                     "trajectories.png"}
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0
    assert (tmp_path / "cert" / "summary.txt").read_text().strip() == cert.summary()
    assert json.loads((tmp_path / "cert" / "certificate.json").read_text()) == cert.to_dict()
    back = Solution.load(tmp_path / "cert" / "tables.npz", cert.abstraction)
    np.testing.assert_array_equal(back.q_low, cert.solution.q_low)
    maps = np.load(tmp_path / "cert" / "maps.npz")
    np.testing.assert_array_equal(maps["reach_steps"], cert.reach_steps)
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_lmi_and_paper_bound_on_a_contraction() -> None:
    """gamma L_fx = 0.45: the LMI is feasible; the corrected bound holds, the paper's does not."""
    model = contraction()
    cert = certify(model, cells=(200,), enclosure="hybrid", gamma=0.9, horizon=20)
    L = lipschitz_constants(model, input_values=cert.abstraction.inputs.centres)
    lmi = cert.lmi
    assert lmi["feasible"] is True and lmi["status"] == "optimal"
    P = np.array(lmi["P"])
    assert P.shape == (2, 2) and np.all(np.linalg.eigvalsh(P) > 0)
    assert lmi["spectral_radius"] == pytest.approx(0.9 * L["L_fx"])
    lx, _ = recursion_limit(L["L_fx"], L["L_fu"], L["L_gx"], L["L_gu"], 0.9)
    assert lmi["eps_inf_paper"] == pytest.approx(lx * cert.eta)  # mu = 0: input values
    assert lmi["paper_claimed_limit"] < lmi["eps_inf_paper"]  # Theorem 6's limit is wrong
    exact = solve(cert.abstraction, 0.9, iterations=20)
    assert cert.iterate_gap == np.max(exact.q_high - exact.q_low)
    assert cert.iterate_gap <= cert.epsilon_apriori < math.inf
    assert cert.paper_violated == {"half_width": True, "width": True}
    text = _words(cert.summary())
    assert "paper bound violated" in text and "feasible, spectral radius 0.45" in text
    assert "A-priori bound (corrected Theorem 5" in text
    assert cert.reach_steps is None and "Reach" not in text
    with pytest.raises(ValueError, match="no goal"):
        cert.steps_in([0.0], [0.1])


def test_lmi_infeasible_when_the_recursion_diverges() -> None:
    cert = certify(van_der_pol(), cells=(20, 20), enclosure="hybrid", gamma=0.9, horizon=5)
    assert cert.lmi["feasible"] is False and cert.lmi["spectral_radius"] > 1
    assert "not feasible" in _words(cert.summary())
    assert cert.iterate_gap <= cert.epsilon_apriori < math.inf  # finite horizon: still a bound
    limit = certify(van_der_pol(), cells=(20, 20), enclosure="hybrid", gamma=0.9)
    assert limit.epsilon_apriori == math.inf and "diverges" in limit.apriori_reason


def test_q_learning_tables_are_made_sound() -> None:
    model = contraction()
    learned = certify(model, cells=(50,), enclosure="hybrid", gamma=0.9, solver="q-learning",
                      episodes=300, max_steps=50)
    assert learned.solution.solver == "q-learning"
    exact = solve(learned.abstraction, 0.9, solver="vi", tol=1e-12)
    assert np.all(learned.solution.sound_low <= exact.q_low + 1e-9)
    assert np.all(learned.solution.sound_high >= exact.q_high - 1e-9)
    assert learned.epsilon >= np.max(exact.q_high - exact.q_low) - 1e-9


def test_start_box_is_reported() -> None:
    cert = certify(certq.load_model("mountain_car"), start=START)
    assert cert.start == ([-0.6, 0.0], [-0.4, 0.0])
    assert math.isfinite(cert.start_steps) and cert.start_steps == cert.steps_in(*START)
    assert f"within {cert.start_steps:.4g} steps" in _words(cert.summary())


def test_defaults() -> None:
    assert DEFAULT_CELLS == 160_000 and certq.certificate.DEFAULT_CELLS is DEFAULT_CELLS
    assert default_cells(2) == (400, 400)
    assert default_cells(3) == (54, 54, 54)
    assert default_cells(1) == (160_000,)
    np.testing.assert_array_equal(default_input_values(certq.load_model("mountain_car_gym")),
                                  [[-1.0], [0.0], [1.0]])
    uni = certq.load_model("unicycle")
    v = default_input_values(uni)
    lo, hi = uni.input_bounds
    assert v.shape == (5, 2)
    assert {tuple(r) for r in v} == {(lo[0], lo[1]), (lo[0], hi[1]), (hi[0], lo[1]),
                                     (hi[0], hi[1]), tuple((lo + hi) / 2)}


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"solver": "sarsa"}, ValueError, "solver"),
    ({"enclosure": "centre"}, ValueError, "enclosure"),
    ({"gamma": 1.5}, ValueError, "gamma"),
    ({"gamma": 0}, ValueError, "gamma"),
    ({"horizon": -1}, ValueError, "horizon"),
    ({"horizon": 2.5}, ValueError, "horizon"),
    ({"L_A": -1.0}, ValueError, "L_A"),
    ({"L_A": math.inf}, ValueError, "L_A"),
    ({"start": "origin"}, ValueError, "start"),
])
def test_bad_arguments(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        certify(contraction(), cells=(10,), **kwargs)


def test_model_must_be_a_model() -> None:
    with pytest.raises(TypeError, match="certq.Model"):
        certify("mountain_car_gym")


def test_horizon_zero_certifies_the_initial_tables() -> None:
    """N = 0: the 0-th iterates are both the initial table, so every bound of them is 0."""
    cert = certify(contraction(), cells=(50,), enclosure="hybrid", gamma=0.9, horizon=0)
    assert cert.horizon == 0 and cert.iterate_gap == 0.0
    assert cert.epsilon_apriori == 0.0 and cert.epsilon_paper == 0.0
    assert cert.paper_violated == {"half_width": False, "width": False}
    text = _words(cert.summary())
    assert "horizon N = 0" in text and "over the 0-th iterates is at most 0" in text
    assert "here it holds, the exact 0-th iterate gap is 0" in text


def test_widths_and_input_widths_reach_the_abstraction() -> None:
    """widths / input_widths are the largest cell widths: the box [-1, 1] in cells of width at
    most 0.5 is 4 cells, its input box [-1, 1] in input cells of width at most 1 is 2."""
    cert = certify(contraction(), widths=(0.5,), input_widths=(1.0,), enclosure="hybrid",
                   gamma=0.9)
    a = cert.abstraction
    assert a.grid.shape == (4,) and a.inputs.grid.shape == (2,) and not a.inputs.is_finite_set
    # The certificate's eta and mu stay the paper's half-widths (rounded up).
    assert 0.25 <= cert.eta == pytest.approx(0.25) and 0.5 <= cert.mu == pytest.approx(0.5)


@pytest.mark.parametrize(("old", "new", "value", "others"), [
    ("method", "enclosure", "hybrid", {"cells": (4,)}),
    ("eta", "widths", (0.5,), {"enclosure": "hybrid"}),
    ("mu", "input_widths", (1.0,), {"cells": (4,), "enclosure": "hybrid"}),
])
def test_old_keyword_names_still_work_with_a_warning(old: str, new: str, value: object,
                                                     others: dict) -> None:
    with pytest.warns(DeprecationWarning, match=f"{old}= is deprecated, use {new}="):
        by_old = certify(contraction(), gamma=0.9, **others, **{old: value})
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        by_new = certify(contraction(), gamma=0.9, **others, **{new: value})
    assert by_old.abstraction.digest == by_new.abstraction.digest
    assert by_old.abstraction.method == "hybrid" and by_old.epsilon == by_new.epsilon
    with pytest.raises(TypeError, match=f"give {new}= only"):
        certify(contraction(), gamma=0.9, **others, **{old: value, new: value})


def test_an_error_names_the_keyword_as_given() -> None:
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="^method must be"):
        certify(contraction(), cells=(10,), method="centre")
    with pytest.raises(ValueError, match="^enclosure must be one of .*, got 'centre'"):
        certify(contraction(), cells=(10,), enclosure="centre")
