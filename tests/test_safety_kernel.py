"""``certq/native/safety_kernel.c`` against its numpy twin (certq.solvers.safety): the same
winning and hopeful cells, the same live pairs and the same rounds, on random relations (with
and without a goal) and on SCOTS's DC-DC converter."""

from __future__ import annotations

import numpy as np
import pytest
from test_safety import _random_relation, line_base  # noqa: F401 (a fixture)

import certq
from certq import native
from certq.solvers import safety


def _both(abst):
    compiled = safety.games(abst)
    with native.disabled():
        twin = safety.games(abst)
    return compiled, twin


def _same(compiled, twin) -> None:
    assert len(compiled) == len(twin) == 6
    for a, b in zip(compiled, twin):
        assert np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("goal", [False, True])
def test_compiled_games_equal_numpy_on_random_relations(line_base, seed, goal):  # noqa: F811
    if not native.enabled():
        pytest.skip("no C compiler")
    _same(*_both(_random_relation(line_base, seed, goal)))


def test_compiled_games_equal_numpy_on_dcdc():
    if not native.enabled():
        pytest.skip("no C compiler")
    abst = certq.abstract(certq.load_model("dcdc"), cells=[160, 160],
                          input_values=[[1.0], [2.0]])
    compiled, twin = _both(abst)
    _same(compiled, twin)
    assert compiled[2] > 1 and 0 < compiled[0].sum() < abst.n_cells
