"""The soundness mutants: small hand-made bugs that the default test suite must catch.

Each mutant is one or more search/replace patches of the repository's files, applied together
to a fresh copy by ``tests/mutants/run.py``. Every one makes certq unsound by some amount (most
by an ulp: a rounding to nearest where a directed one belongs, a strict comparison where an
edge must count), and none is caught by the compiler. A mutant that changes both twins of a
compiled kernel alike, or code that both twins share, is marked ``twins``: its twins still
agree, so the runner leaves the twin comparisons out of its run and a soundness test has to
catch it. A patch whose search text no longer occurs exactly ``count`` times makes its mutant
"stale": rewrite the patch after the code it mutates.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ENCLOSURES = "certq/abstraction/enclosures.py"
GRID = "certq/abstraction/grid.py"
SEARCH = "certq/abstraction/successors.py"
SEARCH_C = "certq/native/successors.c"
BELLMAN = "certq/solution/bellman.py"
SOLVE_C = "certq/native/solve_kernel.c"
LEARN_C = "certq/native/learn_kernel.c"
LEARN = "certq/solvers/learning_steps.py"
GAMES = "certq/solvers/games.py"
ROUNDING = "certq/certificate/rounding.py"
APRIORI = "certq/certificate/apriori.py"
STABILITY = "certq/certificate/stability.py"
LIPSCHITZ = "certq/certificate/lipschitz.py"

EXACT = "tests/test_rounding_exact.py"
EDGES = "tests/test_successor_edges.py"


@dataclass(frozen=True)
class Patch:
    """Replace ``old`` by ``new`` in the file at ``path``; ``old`` must occur ``count`` times."""

    path: str
    old: str
    new: str
    count: int = 1


@dataclass(frozen=True)
class Mutant:
    """A named bug: its patches, what it breaks, whether both twins change alike, and the test
    files likeliest to catch it (run first; the rest of the suite follows)."""

    name: str
    what: str
    patches: tuple[Patch, ...]
    twins: bool = False
    first: tuple[str, ...] = ()

    @property
    def files(self) -> list[str]:
        return sorted({p.path for p in self.patches})


def _nearest(path: str, old: str, call: str) -> Patch:
    """The first ``call(...)`` of ``old`` dropped: that expression rounded to nearest."""
    start = re.search(rf"\b{call}\(", old).start()
    depth = 0
    for end in range(start + len(call), len(old)):
        depth += {"(": 1, ")": -1}.get(old[end], 0)
        if depth == 0:
            break
    return Patch(path, old, old[:start] + old[start + len(call):end + 1] + old[end + 1:])


_BACKUP_LOW = ("down(self._g_low[pairs] + down(self.gamma * worst))",
               "down(g_low[p] + down(gamma * worst))", "down(r->g_low + down(gamma * worst))")
_BACKUP_HIGH = ("up(self._g_high[pairs] + up(self.gamma * best))",
                "up(g_high[p] + up(gamma * best))", "up(r->g_high + up(gamma * best))")


def _backups(texts: tuple[str, str, str], call: str, inner: bool) -> tuple[Patch, ...]:
    """The outer (or inner) rounding of a Bellman backup dropped in all three twins: numpy's
    Backup, the residual sweep of solve_kernel.c and the target of learn_kernel.c."""
    patches = []
    for path, text in zip((BELLMAN, SOLVE_C, LEARN_C), texts):
        if inner:
            head, _, rest = text.partition(" + ")
            patches.append(Patch(path, text, head + " + " + rest.replace(f"{call}(", "(", 1)))
        else:
            patches.append(_nearest(path, text, call))
    return tuple(patches)


MUTANTS: tuple[Mutant, ...] = (
    # ------------------------------------------------------------- the enclosure path
    Mutant("scaled-sum-nearest", "the mean-value radius sum_j |J_ij| h_j added up to nearest "
           "(issue 20: survived the whole suite once)",
           (_nearest(ENCLOSURES, "total = up(total + np.where(width == 0, 0.0, mag * width))",
                     "up"),), first=(EXACT,)),
    Mutant("row-sum-nearest", "the ball methods' row sums sum_j sup |J_ij| added up to nearest",
           (_nearest(ENCLOSURES, "row = up(row + jac.magnitude(i, j))", "up"),), first=(EXACT,)),
    Mutant("centre-low-nearest", "the lower end f(centre) - r of the mean-value box to nearest",
           (_nearest(ENCLOSURES, "lo_out.append(down(c_lo - radii[i]))", "down"),),
           first=(EXACT,)),
    Mutant("centre-high-nearest", "the upper end f(centre) + r of the mean-value box to nearest",
           (_nearest(ENCLOSURES, "hi_out.append(up(c_hi + radii[i]))", "up"),), first=(EXACT,)),
    Mutant("half-width-nearest", "a cell's half-width from its float centre to nearest: the "
           "mean-value box may miss an edge of the cell",
           (_nearest(GRID, "self.half_widths = [up(np.maximum(c - e[:-1], e[1:] - c))", "up"),),
           first=(EXACT,)),
    Mutant("reward-undefined-bounded", "a reward undefined on a pair keeps finite bounds",
           (Patch(ENCLOSURES, "lo[bad], hi[bad] = -np.inf, np.inf", "pass"),), first=(EXACT,)),
    # ------------------------------------------------------------ the successor search
    Mutant("locate-strict", "successors.c's cell_of counts the edges < key, not <= key: a box "
           "whose bound is an interior edge loses the cell above it (issue 20)",
           (Patch(SEARCH_C, "edges[below] <= x) below++;", "edges[below] < x) below++;"),),
           first=(EDGES,)),
    Mutant("locate-strict-both", "locate-strict in both twins: Grid.index_range searches with "
           "side='left' too",
           (Patch(SEARCH_C, "edges[below] <= x) below++;", "edges[below] < x) below++;"),
            Patch(GRID, 'first = np.searchsorted(e, blo, side="right") - 1',
                  'first = np.searchsorted(e, blo, side="left") - 1'),
            Patch(GRID, 'last = np.searchsorted(e, bhi, side="right") - 1',
                  'last = np.searchsorted(e, bhi, side="left") - 1')),
           twins=True, first=(EDGES,)),
    Mutant("locate-no-walk-down", "cell_of trusts its uniform guess from above: on skewed edges "
           "(or a guess rounded up) a key gets a cell too high",
           (Patch(SEARCH_C, "while (below > 0 && edges[below - 1] > x) below--;", ""),),
           first=(EDGES,)),
    Mutant("point-box-empty", "a box of one point along an axis counts as empty: it loses its "
           "cells", (Patch(SEARCH, "empty |= c_lo > c_hi", "empty |= c_lo >= c_hi"),
                     Patch(SEARCH_C, "empty |= c_lo > c_hi;", "empty |= c_lo >= c_hi;")),
           twins=True, first=(EDGES,)),
    Mutant("goal-face-strict", "a box that touches the goal beyond the state box only at a "
           "face of the goal does not list GOAL",
           (Patch(SEARCH, "meets = (k_lo <= g_hi[k]) & (k_hi >= g_lo[k]) & beyond",
                  "meets = (k_lo < g_hi[k]) & (k_hi > g_lo[k]) & beyond"),
            Patch(SEARCH_C, "int meets = k_lo <= g_hi[k] && k_hi >= g_lo[k] &&",
                  "int meets = k_lo < g_hi[k] && k_hi > g_lo[k] &&")),
           twins=True, first=(EDGES,)),
    Mutant("goal-inside-is-meets", "a box beyond the state box counts as inside the goal when "
           "it only meets it: OUTSIDE is lost",
           (Patch(SEARCH, "inside &= (lo[i] >= g_lo[i]) & (hi[i] <= g_hi[i])",
                  "inside &= (lo[i] <= g_hi[i]) & (hi[i] >= g_lo[i])"),
            Patch(SEARCH_C, "inside = inside && c >= g_lo[i] && d <= g_hi[i];",
                  "inside = inside && c <= g_hi[i] && d >= g_lo[i];")),
           twins=True, first=(EDGES,)),
    Mutant("undefined-stays", "a pair on which the map may be undefined does not list OUTSIDE",
           (Patch(SEARCH, "    leaves |= undefined\n", ""),
            Patch(SEARCH_C, "int leaves = undefined[p] != 0,", "int leaves = 0,")), twins=True),
    # --------------------------------------------------------------- the terminal sets
    Mutant("meets-strict", "a cell that touches the goal or an avoid box only at a face does "
           "not meet it",
           (Patch(GRID, "return np.all((lo <= box[1]) & (hi >= box[0]), axis=-1)",
                  "return np.all((lo < box[1]) & (hi > box[0]), axis=-1)"),),
           twins=True, first=(EDGES,)),
    Mutant("inside-by-top", "a cell whose top corner lies in the goal or an avoid box counts as "
           "inside it (terminal)",
           (Patch(GRID, "return np.all((lo >= box[0]) & (hi <= box[1]), axis=-1)",
                  "return np.all((hi >= box[0]) & (hi <= box[1]), axis=-1)"),),
           twins=True, first=(EDGES,)),
    Mutant("goal-value-inside-only", "a cell that meets the goal but is not inside it gets no "
           "terminal value 0", (Patch(BELLMAN, "goal = abst.goal_meets & ~abst.avoid_inside",
                                      "goal = abst.goal_inside & ~abst.avoid_inside"),),
           twins=True, first=(EDGES,)),
    Mutant("avoid-value-inside-only", "a cell that meets an avoid box but is not inside it "
           "gets no avoid value in q_low",
           (Patch(BELLMAN, "lo_term[abst.avoid_meets] = v_avoid",
                  "lo_term[abst.avoid_inside] = v_avoid"),), twins=True, first=(EDGES,)),
    # ------------------------------------------------------------------- the backups
    Mutant("bellman-low-nearest", "Backup._bellman_low without its outer down() (issue 20)",
           (_nearest(BELLMAN, _BACKUP_LOW[0], "down"),), first=(EXACT,)),
    Mutant("bellman-low-nearest-both", "q_low's backup g + gamma w added to nearest in numpy, "
           "solve_kernel.c and learn_kernel.c", _backups(_BACKUP_LOW, "down", False),
           twins=True, first=(EXACT,)),
    Mutant("residual-sweep-low-nearest", "solve_kernel.c alone backs q_low up to nearest in "
           "the residual sweep (its twin comparison aside, the exact residual test catches it)",
           (_nearest(SOLVE_C, _BACKUP_LOW[1], "down"),), first=(EXACT,)),
    Mutant("bellman-low-product-both", "q_low's gamma * w to nearest in all three twins",
           _backups(_BACKUP_LOW, "down", True), twins=True, first=(EXACT,)),
    Mutant("bellman-high-nearest-both", "q_high's backup added to nearest in all three twins",
           _backups(_BACKUP_HIGH, "up", False), twins=True, first=(EXACT,)),
    Mutant("bellman-high-product-both", "q_high's gamma * w to nearest in all three twins",
           _backups(_BACKUP_HIGH, "up", True), twins=True, first=(EXACT,)),
    Mutant("sweep-worst-is-best", "value iteration backs q_low up with the greatest successor "
           "value, in numpy and solve_kernel.c",
           (Patch(BELLMAN, "worst = np.minimum.reduceat(v_low[abst.indices]",
                  "worst = np.maximum.reduceat(v_low[abst.indices]"),
            Patch(SOLVE_C, "worst = x < worst ? x : worst;", "worst = x > worst ? x : worst;")),
           twins=True),
    Mutant("residual-nearest-both", "the residual max |T q - q| not rounded up, in numpy and "
           "solve_kernel.c",
           (_nearest(BELLMAN, "return float(up(np.max(d))) if d.size else 0.0", "up"),
            _nearest(SOLVE_C, "out[0] = up(m_low);", "up"),
            _nearest(SOLVE_C, "out[1] = up(m_high);", "up")), twins=True, first=(EXACT,)),
    Mutant("residual-one-sided-both", "the residual takes T q - q, not its magnitude: a table "
           "above its backup counts as converged (numpy and solve_kernel.c)",
           (Patch(BELLMAN, "d = np.abs(a - b)", "d = a - b"),
            Patch(SOLVE_C, "const double d = a == b ? 0.0 : fabs(a - b);",
                  "const double d = a == b ? 0.0 : a - b;")), twins=True, first=(EXACT,)),
    Mutant("learn-relax-low-both", "learning's q_low update q + alpha (t - q) added to nearest "
           "(numpy and learn_kernel.c)",
           (_nearest(LEARN, "down(q + down(alpha * down(target - q)))", "down"),
            _nearest(LEARN_C, "down(ql + down(alpha * down(t_low - ql)))", "down")),
           twins=True, first=(EXACT,)),
    Mutant("learn-relax-high-both", "learning's q_high update added to nearest (numpy and "
           "learn_kernel.c)",
           (_nearest(LEARN, "up(q + up(alpha * up(target - q)))", "up"),
            _nearest(LEARN_C, "up(qh + up(alpha * up(t_high - qh)))", "up")),
           twins=True, first=(EXACT,)),
    # ---------------------------------------------------------------------- the games
    Mutant("game-worst-starts-at-meets", "the worst-case game starts from the cells that only "
           "meet the goal",
           (Patch(GAMES, "return layers(rev, abst.goal_inside & ~abst.avoid_meets",
                  "return layers(rev, abst.goal_meets & ~abst.avoid_meets"),),
           twins=True, first=("tests/test_solve.py",)),
    Mutant("game-worst-is-best", "the worst-case game resolves a pair at its first successor",
           (Patch(GAMES, "last=True)", "last=False)"),), twins=True,
           first=("tests/test_solve.py",)),
    Mutant("game-best-from-inside", "the best-case game starts only from the cells inside the "
           "goal", (Patch(GAMES, "at_goal = abst.goal_meets & ~abst.avoid_inside",
                          "at_goal = abst.goal_inside & ~abst.avoid_inside"),), twins=True,
           first=("tests/test_solve.py",)),
    # ------------------------------------------------------------------ the sound shift
    Mutant("shift-margin-nearest", "the margin residual / (1 - gamma) to nearest",
           (_nearest(BELLMAN, "margin = up(np.float64(residual) / down(np.float64(1.0 - gamma)))",
                     "up"),), first=(EXACT,)),
    Mutant("shift-discount-nearest", "1 - gamma of the margin to nearest (inexact below 1/2)",
           (_nearest(BELLMAN, "down(np.float64(1.0 - gamma))", "down"),), first=(EXACT,)),
    Mutant("shift-low-nearest", "sound_low = q - margin to nearest",
           (Patch(BELLMAN, 'return down(q - margin) if side == "low"',
                  'return (q - margin) if side == "low"'),), first=(EXACT,)),
    Mutant("shift-high-nearest", "sound_high = q + margin to nearest",
           (Patch(BELLMAN, 'else up(q + margin)', 'else (q + margin)'),), first=(EXACT,)),
    # ------------------------------------------------------------ the certificates' bounds
    Mutant("mul-up-nearest", "certificate.rounding.mul_up returns the product to nearest",
           (Patch(ROUNDING, "return _up_to(a * b, an * bn, ad * bd)", "return a * b"),),
           first=(EXACT, "tests/test_stability.py")),
    Mutant("add-up-nearest", "certificate.rounding.add_up adds to nearest",
           (Patch(ROUNDING, "total = _up_to(total + t, an * bd + bn * ad, ad * bd)",
                  "total = total + t"),), first=(EXACT, "tests/test_stability.py")),
    Mutant("div-up-nearest", "certificate.rounding.div_up divides to nearest",
           (Patch(ROUNDING, "return _up_to(a / b, an * bd, ad * bn)", "return a / b"),),
           first=(EXACT, "tests/test_stability.py")),
    Mutant("limit-discount-nearest", "the recursion limit's 1 - rho to nearest",
           (_nearest(STABILITY, "float(down(1.0 - rho))", "down"),),
           first=("tests/test_stability.py", EXACT)),
    Mutant("lmi-matrix-nearest", "the recursion matrix M (the LMI's input) with products to "
           "nearest", (Patch(STABILITY, "[[fx, mul_up(la, fx)], [fu, mul_up(la, fu)]]",
                             "[[fx, la * fx], [fu, la * fu]]"),),
           first=("tests/test_stability.py", EXACT)),
    Mutant("apriori-hull-nearest", "the corrected recursion's coefficient Dg + c w added to "
           "nearest", (_nearest(APRIORI, "vals = up(dg + np.where(w == 0, 0.0, c * w))",
                                "up"),), first=(EXACT,)),
    Mutant("apriori-limit-discount-nearest", "the corrected recursion's fixed point divides by "
           "1 - gamma to nearest", (_nearest(APRIORI, "margin = float(down(1.0 - gamma))",
                                             "down"),), first=(EXACT,)),
    Mutant("apriori-spread-nearest", "the spread w1 of a successor set to nearest",
           (_nearest(APRIORI, "w1 = np.maximum(w1, np.where(d1 > 0, up(d1), 0.0))", "up"),),
           first=(EXACT,)),
    Mutant("apriori-between-nearest", "the spread w2 between two successor cells to nearest",
           (_nearest(APRIORI, "w2 = np.maximum(w2, np.where(d2 > 0, up(d2), 0.0))", "up"),),
           first=(EXACT,)),
    Mutant("lipschitz-row-nearest", "the Lipschitz constants' row sums added to nearest",
           (Patch(LIPSCHITZ, "return np.where((a == 0) | (b == 0), total, up(total))",
                  "return total"),), first=(EXACT, "tests/test_lipschitz.py")),
)
"""Every mutant, by name in ``run.py --only``."""

TWIN_TESTS: tuple[str, ...] = (
    "tests/test_successors.py::test_compiled_cells_along_an_axis_are_grid_index_range",
    "tests/test_successors.py::test_compiled_and_numpy_write_the_same_entries",
    "tests/test_successors.py::test_abstraction_is_the_same_with_or_without_compiled_kernels",
    "tests/test_solve.py::test_native_and_numpy_games_are_identical",
    "tests/test_solve.py::test_both_layouts_play_numpys_games",
    "tests/test_solve.py::test_entries_are_the_relation_read_backwards",
    "tests/test_solve.py::test_records_are_the_relation_read_backwards",
    "tests/test_solve.py::test_native_residuals_are_backup_residuals",
    "tests/test_learn.py::test_compiled_step_gives_the_numpy_tables_bit_for_bit",
    "tests/test_learn.py::test_compiled_step_matches_on_terminal_cells_infinities_and_duplicates",
    "tests/test_learn.py::test_compiled_step_gives_the_numpy_uniform_table",
    "tests/test_learn.py::test_compiled_rounding_is_numpy_nextafter_and_its_reductions_are_numpy",
    "tests/test_inclusion.py::test_compiled_agrees_bit_for_bit",
    "tests/test_inclusion.py::test_compiled_agrees_with_operands_that_may_be_nan",
    "tests/test_inclusion.py::test_compiled_random_composition",
    "tests/test_inclusion.py::test_compiled_grid_matches_numpy_slab_by_slab",
)
"""The tests that compare a compiled kernel with its numpy twin (node id prefixes): a
``twins`` mutant runs without them, and a kill by one of them does not count."""
