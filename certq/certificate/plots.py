"""Figures of a certificate: policy maps, the gap map, the reach map and closed-loop runs.

Everything is drawn with matplotlib's Agg backend (no display needed) at ``DPI``. Maps show the
first two state dimensions; for n > 2 they are the slice through the cells that hold the centre
of the state box in the other dimensions, and the title says where. A 1-D state is drawn as a
strip. Goal boxes are outlined in green, avoid boxes in red, and every input id keeps the same
colour in every policy map.
"""

from __future__ import annotations

import os
import re
import textwrap
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from certq.abstraction import Abstraction  # noqa: E402
from certq.certificate.raster import image_grid, plane, slice_ids  # noqa: E402
from certq.model import Model  # noqa: E402
from certq.solution import BatchTrajectory, TaskSolution, Trajectory  # noqa: E402

DPI = 120
_UNREACHED = "#d9d9d9"
TITLE_WIDTH = 60
"""Characters per title line: a longer title is wrapped, not cut at the figure's edges."""

Marked = tuple[np.ndarray, str, str]
"""Cells drawn in one colour instead of their value: (boolean mask per cell, colour, label)."""


def state_labels(model: Model) -> list[str]:
    """Axis names: the model's state names, or x1, x2, ... for CasADi's automatic ones."""
    names = list(model.state_names)
    auto = all(re.fullmatch(r".+_\d+", s) for s in names) and len({s.rsplit("_", 1)[0]
                                                                   for s in names}) == 1
    return [f"x{k + 1}" for k in range(model.n)] if auto else names


def _input_labels(abst: Abstraction) -> list[str]:
    """Each input by its value (input values) or its cell's centre (input cells)."""
    def fmt(v: np.ndarray) -> str:
        return ", ".join(f"{c:.3g}" for c in v)

    return [fmt(c) if abst.inputs.is_finite_set else f"cell at {fmt(c)}"
            for c in abst.inputs.centres]


def _slice(abst: Abstraction) -> tuple[np.ndarray, str]:
    """Cell ids of the drawn plane, shaped (K_y, K_x) for imshow, and its description."""
    ids, others = slice_ids(abst.grid)
    if not others.size:
        return ids, ""
    names = state_labels(abst.model)
    where = ", ".join(f"{names[k + 2]} = {v:.3g}" for k, v in enumerate(others))
    return ids, f" (slice at {where})"


def _frame(ax: plt.Axes, model: Model, curve: bool = False) -> None:
    """Axis labels and limits of the state box, goal and avoid boxes outlined. A 1-D state is
    drawn as a strip (no y axis), or under a curve (``curve``: boxes span the height)."""
    names = state_labels(model)
    lo, hi = model.state_bounds
    ax.set_xlabel(names[0])
    ax.set_xlim(lo[0], hi[0])
    if model.n > 1:
        ax.set_ylabel(names[1])
        ax.set_ylim(lo[1], hi[1])
    elif not curve:
        ax.set_yticks([])
        ax.set_ylim(0, 1)
    beyond = model.goal is not None and bool(np.any(model.goal[0] < lo) or
                                             np.any(model.goal[1] > hi))
    goal = "goal (reaches beyond the box)" if beyond else "goal"
    boxes = ([(model.goal, "#1a9641", goal)] if model.goal is not None else []) + \
        [(b, "#d7191c", "avoid" if i == 0 else None) for i, b in enumerate(model.avoid)]
    for box, colour, label in boxes:
        b_lo = np.maximum(box[0], lo)
        b_hi = np.minimum(box[1], hi)
        y0, y1 = (0.0, 1.0) if model.n == 1 else (b_lo[1], b_hi[1])
        ax.add_patch(Rectangle((b_lo[0], y0), b_hi[0] - b_lo[0], y1 - y0, fill=False,
                               edgecolor=colour, linewidth=2, label=label,
                               transform=ax.get_xaxis_transform() if curve else ax.transData))


def _extent(abst: Abstraction) -> list[float]:
    lo, hi = abst.grid.lo, abst.grid.hi
    return [lo[0], hi[0], 0.0, 1.0] if abst.grid.dim == 1 else [lo[0], hi[0], lo[1], hi[1]]


def _title(ax: plt.Axes, text: str) -> None:
    """The title, wrapped to lines of at most TITLE_WIDTH characters."""
    ax.set_title(textwrap.fill(text, TITLE_WIDTH))


def _note(ax: plt.Axes, text: str | None) -> None:
    """A sentence at the foot of the axes, for a figure that has nothing to show."""
    if text:
        ax.text(0.5, 0.04, textwrap.fill(text, 50), transform=ax.transAxes, ha="center",
                va="bottom", fontsize=11, bbox={"facecolor": "white", "alpha": 0.85})


def _save(fig: plt.Figure, path: str | os.PathLike) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def input_colours(n_inputs: int) -> ListedColormap:
    """One fixed colour per input id (tab10, then tab20, then a sampled viridis)."""
    if n_inputs <= 10:
        colours = plt.get_cmap("tab10").colors[:n_inputs]
    elif n_inputs <= 20:
        colours = plt.get_cmap("tab20").colors[:n_inputs]
    else:
        colours = plt.get_cmap("viridis")(np.linspace(0, 1, n_inputs))
    return ListedColormap(colours)


def plot_policy(abst: Abstraction, policy: np.ndarray, path: str | os.PathLike,
                title: str) -> Path:
    """The input chosen in every cell; cells inside the goal or an avoid box are blank."""
    ids, where = _slice(abst)
    shown = np.where(abst.terminal[ids], np.nan, np.asarray(policy, float)[ids])
    cmap = input_colours(abst.n_inputs)
    norm = BoundaryNorm(np.arange(abst.n_inputs + 1) - 0.5, abst.n_inputs)
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.imshow(shown, origin="lower", extent=_extent(abst), aspect="auto", cmap=cmap,
                   norm=norm, interpolation="nearest")
    bar = fig.colorbar(im, ax=ax, ticks=np.arange(abst.n_inputs))
    labels = _input_labels(abst)
    bar.ax.set_yticklabels(labels if abst.n_inputs <= 24 else [""] * abst.n_inputs)
    bar.set_label("input applied: " + ", ".join(abst.model.input_names))
    _frame(ax, abst.model)
    _title(ax, title + where)
    if abst.model.goal is not None or abst.model.avoid:
        ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_cell_map(abst: Abstraction, values: np.ndarray, path: str | os.PathLike, title: str,
                  label: str, cmap: str = "viridis", unreached: str | None = None,
                  marked: Sequence[Marked] = (), note: str | None = None) -> Path:
    """A value per cell (a curve for a 1-D state); inf cells in light grey, described by
    ``unreached`` in the legend; ``marked`` cells in their own colour with their own label;
    ``note`` written across the map. No colour bar when no cell shows a value."""
    ids, where = _slice(abst)
    shown = np.asarray(values, float)[ids].copy()
    covered = np.zeros(shown.shape, bool)
    masks = []
    for mask, colour, text in marked:
        masks.append((np.asarray(mask, bool)[ids], colour, text))
        covered |= masks[-1][0]
    layers = [(~np.isfinite(shown) & ~covered, _UNREACHED, unreached)] + masks
    shown[covered] = np.nan
    fig, ax = plt.subplots(figsize=(7, 5))
    if abst.grid.dim == 1:
        x = image_grid(abst.grid).centres[0]
        ax.step(x, shown[0], where="mid", color="k", lw=1.2)
        for mask, colour, _ in layers:
            ax.fill_between(x, 0, 1, where=mask[0], step="mid", color=colour,
                            transform=ax.get_xaxis_transform())
        _frame(ax, abst.model, curve=True)
        ax.set_ylabel(label)
    else:
        colours = plt.get_cmap(cmap).with_extremes(bad=_UNREACHED)
        im = ax.imshow(np.ma.masked_invalid(shown), origin="lower", extent=_extent(abst),
                       aspect="auto", cmap=colours, interpolation="nearest")
        if np.isfinite(shown).any():
            fig.colorbar(im, ax=ax).set_label(label)
        for mask, colour, _ in masks:
            ax.imshow(np.where(mask, 1.0, np.nan), origin="lower", extent=_extent(abst),
                      aspect="auto", cmap=ListedColormap([colour]), interpolation="nearest")
        _frame(ax, abst.model)
    handles = ax.get_legend_handles_labels()[0] + [
        Rectangle((0, 0), 0, 0, facecolor=colour, edgecolor="#737373", label=text)
        for mask, colour, text in layers if text is not None and mask.any()]
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize=8)
    _note(ax, note)
    _title(ax, title + where)
    return _save(fig, path)


def plot_trajectories(model: Model, trajectories: Sequence[Trajectory] | BatchTrajectory,
                      path: str | os.PathLike, title: str | None = None,
                      reach: tuple[Abstraction, np.ndarray] | None = None,
                      note: str | None = None) -> Path:
    """Closed-loop runs of the true model in the plane of the first two states (a 1-D state:
    against time). ``reach`` = (abstraction, certified steps) shades the certified cells;
    ``note`` is written across the plot."""
    runs = list(trajectories)
    fig, ax = plt.subplots(figsize=(7, 5))
    if model.n == 1:
        for i, tr in enumerate(runs):
            ax.plot(np.arange(len(tr.states)), tr.states[:, 0], lw=1.2, color=f"C{i % 10}")
        ax.set_xlabel("step")
        ax.set_ylabel(state_labels(model)[0])
        lo, hi = model.state_bounds
        ax.set_ylim(lo[0], hi[0])
    else:
        if reach is not None:
            abst, steps = reach
            # The plane of the runs: certified for some value of the other states.
            shown = plane(abst.grid, np.isfinite(np.asarray(steps)))
            ax.imshow(np.where(shown, 1.0, np.nan), origin="lower", extent=_extent(abst),
                      aspect="auto", cmap=ListedColormap(["#c6dbef"]),
                      interpolation="nearest")
            others = ", ".join(state_labels(model)[2:])
            ax.add_patch(Rectangle((0, 0), 0, 0, facecolor="#c6dbef", edgecolor="#737373",
                                   label="certified to reach the goal"
                                   + (f" (for some {others})" if others else "")))
        _frame(ax, model)
        for i, tr in enumerate(runs):
            c = f"C{i % 10}"
            ax.plot(tr.states[:, 0], tr.states[:, 1], lw=1.2, color=c)
            ax.plot(*tr.states[0, :2], "o", color=c, ms=5)
            ax.plot(*tr.states[-1, :2], "x" if not tr.reached_goal else "*", color=c, ms=8)
        ax.plot([], [], "ko", ms=5, label="start")
        if any(tr.reached_goal for tr in runs):
            ax.plot([], [], "k*", ms=8, label="reached the goal")
        if not all(tr.reached_goal for tr in runs):
            ax.plot([], [], "kx", ms=8, label="end of the run")
        ax.legend(loc="best", fontsize=8, framealpha=0.8)
    _note(ax, note)
    _title(ax, title or f"{model.name}: closed-loop runs on the true model")
    return _save(fig, path)


REGION_COLOURS = ("#ff7f00", "#6a3d9a", "#1f78b4", "#b15928", "#e7298a")
"""The labels' regions, apart from the goal's green and the avoid boxes' red."""
RUN_COLOURS = ("C0", "C9", "C7", "C8")
"""The runs of a task's figure, apart from the regions' colours."""


def plot_task(solution: TaskSolution, path: str | os.PathLike, title: str,
              runs: Sequence[np.ndarray] = ()) -> Path:
    """A task in the plane of the first two states: the cells certified from the automaton's
    initial state (for some value of the other states, in a 3-D model), the labels' regions
    outlined and named, the avoid boxes, and ``runs`` (arrays (T, n) of states)."""
    abst, model = solution.abstraction, solution.abstraction.model
    fig, ax = plt.subplots(figsize=(7, 5.5))
    shown = plane(abst.grid, solution.winning)
    ax.imshow(np.where(shown, 1.0, np.nan), origin="lower", extent=_extent(abst), aspect="auto",
              cmap=ListedColormap(["#c6dbef"]), interpolation="nearest")
    others = ", ".join(state_labels(model)[2:])
    ax.add_patch(Rectangle((0, 0), 0, 0, facecolor="#c6dbef", edgecolor="#737373",
                           label="certified to complete the task"
                           + (f" (for some {others})" if others else "")))
    _frame(ax, model)
    for k, (name, boxes) in enumerate(solution.regions.items()):
        colour = REGION_COLOURS[k % len(REGION_COLOURS)]
        for i, (lo, hi) in enumerate(boxes):
            ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False,
                                   edgecolor=colour, linewidth=2, hatch="//",
                                   label=f"region {name}" if i == 0 else None))
            ax.annotate(name, ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2), ha="center",
                        va="center", fontsize=12, fontweight="bold", color=colour)
    for i, states in enumerate(runs):
        ax.plot(states[:, 0], states[:, 1], lw=1.4, color=RUN_COLOURS[i % len(RUN_COLOURS)])
        ax.plot(*states[0, :2], "ko", ms=5)
        ax.plot(*states[-1, :2], "k*", ms=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8)
    _title(ax, title)
    return _save(fig, path)
