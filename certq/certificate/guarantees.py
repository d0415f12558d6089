"""The numbers certify reports, one function per guarantee: the a-posteriori gap, the exact
N-th iterate gap, the Theorem 6 LMI with the limits it speaks of, and the reach certificate.

The a-priori bounds (certq.certificate.apriori) and the Lipschitz constants
(certq.certificate.lipschitz) are computed where they are defined; these functions turn an
abstraction and its tables into what the certificate states.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from certq.abstraction import Abstraction
from certq.certificate.reach import reach_steps, region_steps
from certq.certificate.stability import recursion_limit, recursion_matrix, solve_lmi
from certq.solution import Solution, policy as refine
from certq.solvers import solve


def half_widths(abst: Abstraction) -> tuple[float, float]:
    """(eta, mu): the largest cell and input cell half-widths, as the paper's ball uses them."""
    hw = abst.inputs.half_widths
    return (float(max(np.max(h) for h in abst.grid.half_widths)),
            float(np.max(hw)) if hw.size else 0.0)


def _pair_gap(high: np.ndarray, low: np.ndarray) -> np.ndarray:
    """high - low per pair, 0 where both are the same infinity."""
    with np.errstate(invalid="ignore"):
        gap = high - low
    return np.where(high == low, 0.0, gap)


def _live_max(gap: np.ndarray, abst: Abstraction) -> float:
    """The largest gap over the pairs of non-terminal cells (0 if there are none)."""
    live = ~abst.terminal
    return float(np.max(gap[live])) if live.any() else 0.0


class Posterior(NamedTuple):
    """Theorem 3, a posteriori: the gap of the sound tables."""

    epsilon: float  # max (sound_high - sound_low) over the live pairs
    gap_map: np.ndarray  # (n_cells,) that gap at the low controller's input
    low_policy: np.ndarray  # (n_cells,) the low controller's input ids


def posterior(abst: Abstraction, sol: Solution) -> Posterior:
    """epsilon and the gap map of the sound tables, and the policy both speak of."""
    gap = _pair_gap(sol.sound_high, sol.sound_low)
    low_policy = refine(sol.q_low, sol.q_high, "low")
    return Posterior(_live_max(gap, abst), gap[np.arange(abst.n_cells), low_policy],
                     low_policy)


class GapProfile(NamedTuple):
    """What epsilon, a maximum over every pair, means beside it: the range of the values, and
    the gap where the controller works."""

    value_range: float  # max sound_high - min sound_low over the live pairs: any bound's width
    vacuous: bool  # epsilon >= value_range: epsilon says nothing the range does not
    winning: float | None  # the largest gap over the pairs of the live winning cells
    winning_cells: int  # how many live cells are winning (0: winning is None)
    median: float  # of the gap map over the live cells (the higher middle value)
    p95: float  # its 95th percentile (the next value up)


def gap_profile(abst: Abstraction, sol: Solution, post: Posterior,
                winning: np.ndarray | None) -> GapProfile:
    """The range of the sound tables over the live pairs, whether epsilon spans it, and the gap
    over the winning cells (None: none given or none won) and per live cell."""
    live = ~abst.terminal
    if not live.any():
        return GapProfile(0.0, False, None, 0, 0.0, 0.0)
    with np.errstate(invalid="ignore"):
        value_range = float(np.max(sol.sound_high[live]) - np.min(sol.sound_low[live]))
    gap = _pair_gap(sol.sound_high, sol.sound_low)
    won = live if winning is None else live & winning
    won_max = float(np.max(gap[won])) if winning is not None and won.any() else None
    median, p95 = (float(q) for q in np.quantile(post.gap_map[live], [0.5, 0.95],
                                                 method="higher"))
    return GapProfile(value_range, bool(post.epsilon >= value_range), won_max,
                      int(won.sum()) if won_max is not None else 0, median, p95)


def iterate_gap(abst: Abstraction, sol: Solution, gamma: float,
                horizon: int | None) -> float | None:
    """max (q_high^(N) - q_low^(N)) of the exact N-th iterates from the tables' start; None
    without a horizon."""
    if horizon is None:
        return None
    it = solve(abst, gamma, iterations=horizon, solver="vi", init=sol.init)
    return _live_max(_pair_gap(it.q_high, it.q_low), abst)


def lmi_check(L: dict, gamma: float, L_A: float, eta: float, mu: float) -> dict:
    """Theorem 6 on the recursion's actual matrix, and the limits it speaks of."""
    fx, fu, gx, gu = L["L_fx"], L["L_fu"], L["L_gx"], L["L_gu"]
    claimed = float(np.float64(gx) * eta + (0.0 if mu == 0 else gu * mu))
    if not (math.isfinite(fx) and math.isfinite(fu)):
        return {"status": "not applicable", "feasible": False, "P": None,
                "spectral_radius": math.inf, "eps_inf_paper": math.inf,
                "paper_claimed_limit": claimed,
                "message": "the dynamics are not Lipschitz (L_fx or L_fu is inf)"}
    res = solve_lmi(recursion_matrix(fx, fu, L_A), gamma)
    lx, lu = recursion_limit(fx, fu, gx, gu, gamma, L_A=L_A)
    eps_inf = lx * eta + (0.0 if mu == 0 else lu * mu)
    return {"status": res.status, "feasible": bool(res.feasible),
            "P": None if res.P is None else np.asarray(res.P).tolist(),
            "spectral_radius": float(res.spectral_radius), "eps_inf_paper": float(eps_inf),
            "paper_claimed_limit": claimed, "message": res.message}


class Reach(NamedTuple):
    """The reach certificate of the low controller (all None / 0 without a goal)."""

    steps: np.ndarray | None  # (n_cells,) certified steps of the model's map to the goal
    winning_share: float  # the share of the state box's volume where that is finite
    start_steps: float | None  # the most steps from the start box, if one is given


def reach(abst: Abstraction, low_policy: np.ndarray, start: tuple | None) -> Reach:
    """Certified steps to the goal per cell and from the start box (certq.certificate.reach),
    counted in steps of the model's map: a macro model's transition is ``steps_per_transition``
    of them."""
    if abst.model.goal is None:
        return Reach(None, 0.0, None)
    steps = reach_steps(abst, low_policy) * abst.model.steps_per_transition
    start_steps = None if start is None else region_steps(abst, steps, *start)
    return Reach(steps, abst.grid.share(np.isfinite(steps)), start_steps)
