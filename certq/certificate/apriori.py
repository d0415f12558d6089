"""A-priori bounds on max (q_high^(k) - q_low^(k)): the paper's Theorem 5 and a corrected one.

* :func:`paper_bound` is Theorem 5 / Corollary 3 as printed: ``L_x^(N) eta + L_u^(N) mu`` with
  the Eq. 20 recursion. Its proof drops the spread of the successor set and the gamma-discounted
  gap of the successors; it fails on simple systems (docs/theory.md, "Theorem 5 erratum").
* :func:`eps_corrected` is the corrected bound of docs/theory.md, computed from an actual
  abstraction (per pair: the reward gap and the spread of its successor cells).
* :func:`eps_apriori` is the same recursion from the model's constants alone, and
  :func:`certq.certificate.discretization.select_discretization` inverts it: the coarsest
  uniform grid meeting a target epsilon.

Both corrected bounds need a Lipschitz value function: a Lipschitz reward in the state, no
terminal cells and no pseudo-successors (no goal, no avoid box, no successor box leaving the
state box). Otherwise they are ``math.inf`` and the reason says why. Every step rounds up
(certq.certificate.rounding), and a margin of a few ulps per sweep covers the outward rounding
of the computed tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from certq._checks import check_gamma, check_horizon, check_instance, check_lipschitz, check_real
from certq.abstraction import Abstraction, Partition
from certq.certificate.lipschitz import lipschitz_constants
from certq.certificate.rounding import add_up, div_up, mul_up
from certq.certificate.stability import lipschitz_recursion, recursion_limit
from certq.inclusion import down, up

_WIDEN = 1.0 + 1e-9
"""Slack on a successor box's width for the rounding of its centre enclosure (a-priori only)."""


def _check_constants(lipschitz: object) -> dict:
    """The dict of certq.lipschitz_constants: its four constants each >= 0 or inf."""
    if not isinstance(lipschitz, dict) or not {"L_fx", "L_fu", "L_gx", "L_gu"} <= set(lipschitz):
        raise ValueError("lipschitz must be a dict with L_fx, L_fu, L_gx, L_gu "
                         "(certq.lipschitz_constants)")
    return {**lipschitz, **check_lipschitz(**{k: lipschitz[k]
                                              for k in ("L_fx", "L_fu", "L_gx", "L_gu")})}


def _disturbance_constants(lipschitz: dict, omega: float) -> tuple[float, float]:
    """L_fw and L_gw of the dict, needed (and checked) only when the disturbances vary."""
    if omega == 0:
        return 0.0, 0.0
    if not {"L_fw", "L_gw"} <= set(lipschitz):
        raise ValueError("omega > 0 needs L_fw and L_gw in lipschitz "
                         "(certq.lipschitz_constants of the disturbed model)")
    c = check_lipschitz(L_fw=lipschitz["L_fw"], L_gw=lipschitz["L_gw"])
    return c["L_fw"], c["L_gw"]


def value_lipschitz(lipschitz: dict, gamma: float, horizon: int | None,
                    L_A: float = 0.0) -> np.ndarray:
    """Upper bounds of L_V^(k), the Lipschitz constant in the state of V^(k) = max_v q^(k).

    Theorem 4 (verified in docs/theory.md): L_V^(k) <= L_x^(k) of Eq. 20, rounded up here.
    Returns k = 0..horizon, or for ``horizon=None`` one entry: the limit, an upper bound of
    every L_V^(k) (the iterates increase to it); inf where the recursion diverges.
    """
    L = _check_constants(lipschitz)
    args = (L["L_fx"], L["L_fu"], L["L_gx"], L["L_gu"], gamma)
    if horizon is None:
        return np.array([recursion_limit(*args, L_A=L_A)[0]])  # rounded up
    return lipschitz_recursion(*args, horizon, L_A=L_A)[:, 0]  # rounded up


def paper_bound(lipschitz: dict, gamma: float, horizon: int | None, eta: float, mu: float,
                L_A: float = 0.0) -> float:
    """Theorem 5 / Corollary 3 as printed: L_x^(N) eta + L_u^(N) mu (the limit for None).

    ``eta`` and ``mu`` are what the caller reads them as: certq passes the cells' largest
    half-widths (the paper's transition relation), and docs/theory.md reports the width
    reading (the proof of Theorem 5), which doubles the number. Not a guarantee. inf when
    Assumption 1 or 2 fails (some constant is inf), or for None when the recursion diverges.
    """
    L = _check_constants(lipschitz)
    gamma = check_gamma(gamma)
    horizon = check_horizon(horizon)
    eta, mu = check_real(eta, "eta", least=0), check_real(mu, "mu", least=0)
    if any(math.isinf(L[k]) for k in ("L_fx", "L_fu", "L_gx", "L_gu")):
        return math.inf
    args = (L["L_fx"], L["L_fu"], L["L_gx"], L["L_gu"], gamma)
    if horizon is None:
        lx, lu = recursion_limit(*args, L_A=L_A)
    else:
        lx, lu = lipschitz_recursion(*args, horizon, L_A=L_A)[-1]
    return add_up(mul_up(float(lx), eta), mul_up(float(lu), mu))


# ------------------------------------------------------------------ per-pair quantities
@dataclass(frozen=True)
class Spread:
    """Per pair, how far apart the successor cells lie (infinity norm), from the CSR."""

    to_any: np.ndarray  # w1: bound on dist(y, s') for y in B(s, a), s' in Delta(s, a)
    between: np.ndarray  # w2: bound on dist(s1, s2) for s1, s2 in Delta(s, a)
    single: np.ndarray  # the successor set is one cell


def successor_spread(abst: Abstraction) -> Spread:
    """w1, w2 and single for every pair with successors (others get 0, 0, False).

    Along axis d the successor indices span [first, last]; a point y of the successor box lies
    in one of these cells (i_y), so its distance to cell i is at most e[i] - e[i_y] (i > i_y) or
    e[i_y + 1] - e[i + 1] (i < i_y): w1 = max(e[last] - e[first], e[last+1] - e[first+1]).
    Two cells i1 < i2 are e[i2] - e[i1 + 1] apart: w2 = max(0, e[last] - e[first + 1]).
    Pseudo-successors are ignored (the corrected bound refuses them).
    """
    counts = np.diff(abst.indptr).astype(np.int64)
    has = counts > 0
    starts = abst.indptr[:-1][has].astype(np.int64)
    real = abst.indices < abst.n_cells
    ids = np.where(real, abst.indices, 0).astype(np.int64)
    if isinstance(abst.grid, Partition):
        return _hull_spread(abst, has, starts, real, ids)
    multi = np.unravel_index(ids, abst.grid.shape)
    to_any = np.zeros(abst.n_pairs)
    between = np.zeros(abst.n_pairs)
    single = np.zeros(abst.n_pairs, bool)
    if not has.any():
        return Spread(to_any, between, single)
    big = np.iinfo(np.int64).max
    single_has = np.ones(starts.size, bool)
    w1 = np.zeros(starts.size)
    w2 = np.zeros(starts.size)
    for d, e in enumerate(abst.grid.edges):
        first = np.minimum.reduceat(np.where(real, multi[d], big), starts)
        last = np.maximum.reduceat(np.where(real, multi[d], -1), starts)
        ok = last >= 0
        first, last = np.where(ok, first, 0), np.where(ok, last, 0)
        single_has &= first == last
        d1 = np.maximum(e[last] - e[first], e[last + 1] - e[first + 1])
        d2 = np.where(last > first, e[last] - e[np.minimum(first + 1, last)], 0.0)
        w1 = np.maximum(w1, np.where(d1 > 0, up(d1), 0.0))
        w2 = np.maximum(w2, np.where(d2 > 0, up(d2), 0.0))
    to_any[has], between[has], single[has] = w1, w2, single_has
    return Spread(to_any, between, single)


def _hull_spread(abst: Abstraction, has: np.ndarray, starts: np.ndarray, real: np.ndarray,
                 ids: np.ndarray) -> Spread:
    """w1, w2 and single over a partition's leaves, whose sizes differ: a point of the
    successor box and the points of every successor leaf lie in the hull [L, H] of those
    leaves, so H - L (rounded up) bounds both distances along each axis."""
    to_any = np.zeros(abst.n_pairs)
    single = np.zeros(abst.n_pairs, bool)
    n_real = np.add.reduceat(real.astype(np.int64), starts) if starts.size else starts
    single[has] = n_real <= 1  # as the grid reads a pair of pseudo-successors only
    if not has.any():
        return Spread(to_any, to_any.copy(), single)
    lo, hi = abst.grid.bounds(np.arange(abst.n_cells))
    width = np.zeros(starts.size)
    for d in range(abst.grid.dim):
        first = np.minimum.reduceat(np.where(real, lo[ids, d], np.inf), starts)
        last = np.maximum.reduceat(np.where(real, hi[ids, d], -np.inf), starts)
        span = np.where(last >= first, last - first, 0.0)
        width = np.maximum(width, np.where(span > 0, up(span), 0.0))
    to_any[has] = width
    return Spread(to_any, to_any.copy(), single)


def _not_applicable(abst: Abstraction) -> list[str]:
    """Why the corrected bound does not apply to this abstraction ([] if it does)."""
    why = []
    if not abst.sound:
        why.append(f"the abstraction (method {abst.method!r}) does not over-approximate the "
                   f"transitions")
    if abst.goal_meets.any() or abst.avoid_meets.any():
        why.append("some cells meet the goal or an avoid box: the value function jumps at a "
                   "terminal set, so it is not Lipschitz")
    pseudo = abst.indices >= abst.n_cells
    if pseudo.any():
        kinds = sorted({"OUTSIDE" if i == abst.n_cells else "GOAL"
                        for i in np.unique(abst.indices[pseudo])})
        why.append(f"{int(pseudo.sum())} successor sets hold {' and '.join(kinds)}: successor "
                   f"boxes reach beyond the state box, where the value jumps to a terminal value "
                   f"(method='hybrid' keeps a clipped map inside its box)")
    live = ~abst.terminal
    if not (np.all(np.isfinite(abst.g_low[live])) and np.all(np.isfinite(abst.g_high[live]))):
        why.append("the reward may be undefined on some cells")
    return why


@dataclass(frozen=True)
class CorrectedBound:
    """The corrected a-priori bound of max (q_high^(k) - q_low^(k)), with its reason if inf."""

    epsilon: float  # the bound at the horizon (its limit for horizon None); inf if it fails
    horizon: int | None
    per_step: np.ndarray = field(repr=False)  # eps_k, k = 0..horizon (one entry for None)
    reason: str = ""  # why it is inf; "" when it applies


def table_bound(g_abs: float, init: float, gamma: float) -> float:
    """|init| + g_abs / (1 - gamma) rounded up: a bound of |q| over every iterate."""
    return add_up(abs(init), div_up(g_abs, float(down(1.0 - gamma))))


def _rounding_margin(g_abs: float, init: float, gamma: float) -> float:
    """Per sweep, what outward rounding may add to a table entry: 4 ulps of max |q|; inf when
    max |q| overflows (its spacing is nan, and a nan margin made the bound 0 or an error)."""
    q_max = table_bound(g_abs, init, gamma)
    if not math.isfinite(q_max):
        return math.inf
    return 4.0 * float(np.spacing(np.float64(q_max)))


def _recursion(gamma: float, L_V: np.ndarray, horizon: int | None, rho: float,
               coeffs: "_Coefficients") -> np.ndarray:
    """eps_k of the corrected recursion (docs/theory.md), or its limit for horizon None.

    e_k  = max_p [Dg + gamma L_V^(k-1) w1] + gamma e_{k-1} + rho      (bounds E_k and F_k)
    G_k <= max( max_single [Dg] + gamma G_{k-1},
                max_multi [Dg + gamma L_V^(k-1) w2] + 2 gamma e_{k-1} ) + 2 rho
    """
    if horizon is None:
        L = float(L_V[0])
        if not math.isfinite(L):
            return np.array([math.inf])
        margin = float(down(1.0 - gamma))  # 1 - gamma rounded down
        e = div_up(add_up(coeffs.best_any(mul_up(gamma, L)), rho), margin)
        single = div_up(add_up(coeffs.single, 2 * rho), margin)
        multi = add_up(coeffs.best_between(mul_up(gamma, L)), mul_up(2 * gamma, e), 2 * rho)
        return np.array([max(single, multi)])
    eps = np.zeros(horizon + 1)
    e = G = 0.0
    for k in range(1, horizon + 1):
        c = mul_up(gamma, float(L_V[k - 1]))
        e_next = add_up(coeffs.best_any(c), mul_up(gamma, e), rho)
        single = add_up(coeffs.single, mul_up(gamma, G), 2 * rho) if coeffs.has_single else 0.0
        multi = add_up(coeffs.best_between(c), mul_up(2 * gamma, e), 2 * rho) \
            if coeffs.has_multi else 0.0
        G = max(single, multi)
        e = e_next
        eps[k] = G
    return eps


@dataclass(frozen=True)
class _Coefficients:
    """max over pairs of Dg + c w, for any c >= 0: the upper hull of the lines (w, Dg)."""

    dg: np.ndarray  # reward gap per pair
    w_any: np.ndarray
    w_between: np.ndarray
    single_mask: np.ndarray

    @property
    def has_single(self) -> bool:
        return bool(self.single_mask.any())

    @property
    def has_multi(self) -> bool:
        return bool((~self.single_mask).any())

    @property
    def single(self) -> float:
        return float(np.max(self.dg[self.single_mask])) if self.has_single else 0.0

    def best_any(self, c: float) -> float:
        return self._best(self.dg, self.w_any, c)

    def best_between(self, c: float) -> float:
        m = ~self.single_mask
        return self._best(self.dg[m], self.w_between[m], c) if m.any() else 0.0

    @staticmethod
    def _best(dg: np.ndarray, w: np.ndarray, c: float) -> float:
        if dg.size == 0:
            return 0.0
        if math.isinf(c):
            return math.inf if np.any(w > 0) else float(np.max(dg))
        with np.errstate(over="ignore"):
            # one up(): dg >= 0 and c w >= 0, so up(dg + fl(c w)) >= dg + c w (_slope_tan's
            # argument in certq.inclusion.float_error)
            vals = up(dg + np.where(w == 0, 0.0, c * w))
        return float(np.max(vals))


def eps_corrected(abst: Abstraction, gamma: float, horizon: int | None, *,
                  lipschitz: dict | None = None, L_A: float = 0.0,
                  init: float = 0.0) -> CorrectedBound:
    """The corrected bound of max_{s,a} (q_high^(N) - q_low^(N)) for this abstraction.

    Sound for every iterate computed by :func:`certq.solve` (``iterations=N`` from ``init``)
    and, for ``horizon=None``, for the fixed points, when the conditions of docs/theory.md hold;
    otherwise ``epsilon`` is inf with the reason. ``lipschitz`` defaults to
    :func:`certq.certificate.lipschitz.lipschitz_constants` of the model (with the
    abstraction's input values); only L_fx and L_gx enter (and L_fu, L_gu through
    ``L_A > 0``).
    """
    check_instance(abst, Abstraction, "abst")
    gamma = check_gamma(gamma)
    horizon = check_horizon(horizon)
    init = check_real(init, "init")
    size = 1 if horizon is None else horizon + 1
    why = _not_applicable(abst)
    if why:
        return CorrectedBound(math.inf, horizon, np.full(size, math.inf), "; ".join(why))
    if lipschitz is None:
        values = abst.inputs.centres if abst.inputs.is_finite_set else None
        lipschitz = lipschitz_constants(abst.model, input_values=values)
    L_V = value_lipschitz(lipschitz, gamma, horizon, L_A)
    if not np.all(np.isfinite(L_V)):
        reasons = lipschitz.get("reasons", {})
        detail = "; ".join(reasons.get(k, "") for k in ("L_fx", "L_gx") if reasons.get(k))
        why = detail or (f"the Lipschitz recursion diverges (gamma L_fx = "
                         f"{gamma * lipschitz['L_fx']:.4g} >= 1) and the horizon is unbounded")
        return CorrectedBound(math.inf, horizon, np.full(size, math.inf), why)
    spread = successor_spread(abst)
    has = np.diff(abst.indptr) > 0
    dg = up(abst.g_high.reshape(-1)[has] - abst.g_low.reshape(-1)[has])
    coeffs = _Coefficients(np.maximum(dg, 0.0), spread.to_any[has], spread.between[has],
                           spread.single[has])
    live = ~abst.terminal
    g_abs = float(max(np.max(np.abs(abst.g_low[live])), np.max(np.abs(abst.g_high[live]))))
    rho = _rounding_margin(g_abs, init, gamma)
    if math.isinf(rho):
        return CorrectedBound(math.inf, horizon, np.full(size, math.inf),
                              "the values max |q| overflow, so no rounding margin is finite")
    eps = _recursion(gamma, L_V, horizon, rho, coeffs)
    return CorrectedBound(float(eps[-1]), horizon, eps)


def eps_apriori(lipschitz: dict, gamma: float, horizon: int | None, eta: float, mu: float,
                *, L_A: float = 0.0, reward_magnitude: float = 0.0, init: float = 0.0,
                omega: float = 0.0) -> float:
    """The corrected bound from the model's constants alone, for cells of half-width <= eta
    (infinity norm), input cells of half-width <= mu (0 for input values) and, for a model
    with disturbances, a disturbance box of half-width <= omega.

    It assumes what eps_corrected measures: per pair, g_high - g_low <= 2 (L_gx eta + L_gu mu
    + L_gw omega) (true of exact reward ranges) and a successor box of half-width <= r = L_fx
    eta + L_fu mu + L_fw omega in every dimension (true of the "jacobian" and "hybrid" methods
    with these constants); and the conditions of the corrected bound (Lipschitz value
    function, an invariant box). Then w1 <= 2 r + 2 eta and w2 <= 2 r. ``reward_magnitude``
    bounds |g| (rounding margin).
    """
    L = _check_constants(lipschitz)
    gamma = check_gamma(gamma)
    horizon = check_horizon(horizon)
    eta, mu = check_real(eta, "eta", least=0), check_real(mu, "mu", least=0)
    omega = check_real(omega, "omega", least=0)
    reward_magnitude = check_real(reward_magnitude, "reward_magnitude", least=0)
    init = check_real(init, "init")
    L_V = value_lipschitz(L, gamma, horizon, L_A)
    if not np.all(np.isfinite(L_V)):
        return math.inf
    L_fw, L_gw = _disturbance_constants(lipschitz, omega)
    dg = mul_up(2.0, add_up(add_up(mul_up(L["L_gx"], eta), mul_up(L["L_gu"], mu)),
                            mul_up(L_gw, omega)))
    r = mul_up(_WIDEN, add_up(add_up(mul_up(L["L_fx"], eta), mul_up(L["L_fu"], mu)),
                              mul_up(L_fw, omega)))
    coeffs = _Coefficients(np.array([dg]), np.array([add_up(mul_up(2.0, r), mul_up(2.0, eta))]),
                           np.array([mul_up(2.0, r)]), np.array([False]))
    rho = _rounding_margin(reward_magnitude, init, gamma)
    return float(_recursion(gamma, L_V, horizon, rho, coeffs)[-1])
