"""Closed-loop runs of the true model (``Model.step``, not the abstraction) under a controller.

``plant="flow"`` runs a continuous-time model on the ODE's solution instead (``Model.flow``:
scipy's DOP853 at tolerances 1e-12), the plant that ``integrator="validated"`` certifies.

Each state is classified as in docs/abstraction.md before an input is applied: in the state box
and an avoid box (stop, ``entered_avoid``), in the goal (stop, ``reached_goal``), outside the
box or not a real point (stop, ``left_box``); otherwise the controller's input is applied,
with the step's disturbance for a disturbed model (the box's centre unless ``disturbance`` says
otherwise). A run also stops after ``steps`` inputs. Many starts run together, vectorised over
the batch.

A task's controller with memory (:class:`certq.solution.TaskController`) reads each state
before its input, from the automaton's initial state at the start; the runs record the
automaton's states (``memory``), and a co-safe task's run stops, ``reached_goal``, when the
automaton accepts (a reach-and-stay or recurrence task's runs go on for ``steps``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np

from certq._checks import check_count, check_instance
from certq.model import Model


@dataclass(frozen=True)
class Trajectory:
    """One closed-loop run of T steps."""

    states: np.ndarray  # (T + 1, n)
    inputs: np.ndarray  # (T, m)
    rewards: np.ndarray  # (T,)
    reached_goal: bool
    steps_to_goal: int | None  # T when the goal was reached
    left_box: bool
    entered_avoid: bool
    disturbances: np.ndarray | None = None  # (T, p) the w of each step
    memory: np.ndarray | None = None  # (T + 1,) a task controller's automaton states


@dataclass(frozen=True)
class BatchTrajectory:
    """N closed-loop runs side by side; entries after a run has stopped are NaN."""

    states: np.ndarray  # (steps + 1, N, n)
    inputs: np.ndarray  # (steps, N, m)
    rewards: np.ndarray  # (steps, N)
    lengths: np.ndarray  # (N,) inputs applied
    reached_goal: np.ndarray  # (N,) bool
    left_box: np.ndarray
    entered_avoid: np.ndarray
    disturbances: np.ndarray | None = None  # (steps, N, p)
    memory: np.ndarray | None = None  # (steps + 1, N) automaton states, -1 once stopped

    @property
    def steps_to_goal(self) -> np.ndarray:
        """(N,) steps to the goal, -1 where it was not reached."""
        return np.where(self.reached_goal, self.lengths, -1)

    @property
    def returns(self) -> np.ndarray:
        """(N,) sum of the rewards of each run."""
        return np.nansum(self.rewards, axis=0)

    def __len__(self) -> int:
        return int(self.lengths.size)

    def __getitem__(self, i: int) -> Trajectory:
        t = int(self.lengths[i])
        reached = bool(self.reached_goal[i])
        return Trajectory(self.states[:t + 1, i].copy(), self.inputs[:t, i].copy(),
                          self.rewards[:t, i].copy(), reached, t if reached else None,
                          bool(self.left_box[i]), bool(self.entered_avoid[i]),
                          None if self.disturbances is None
                          else self.disturbances[:t, i].copy(),
                          None if self.memory is None else self.memory[:t + 1, i].copy())


Disturbance = Union[None, str, np.ndarray, Callable[[int, np.ndarray], np.ndarray]]
"""What ``simulate`` feeds a disturbed model at each step: see :func:`simulate`."""


def simulate(model: Model, controller: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
             steps: int = 200, *, disturbance: Disturbance = None,
             seed: int | None = None, plant: str = "step") -> Trajectory | BatchTrajectory:
    """Run the true model from ``x0`` under ``controller`` (states (N, n) -> inputs (N, m)).

    ``x0`` of shape (n,) gives a :class:`Trajectory`; (N, n) gives a :class:`BatchTrajectory`
    of N runs simulated together (``batch[i]`` is the i-th as a Trajectory).

    For a model with disturbances, ``disturbance`` is ``None`` (the centre of the box: the
    nominal plant), ``"random"`` (uniform in the box, independently per step and run, from
    ``numpy.random.default_rng(seed)``), an array of shape (steps, p) (the same sequence for
    every run) or (steps, N, p), or a strategy ``disturbance(t, states) -> (len(states), p)``.
    Every disturbance must lie in the box; the runs record them.

    ``plant`` is ``"step"`` (default: ``Model.step``, the map in floating point; for a
    continuous-time model the RK4 map) or ``"flow"`` (``Model.flow``: the ODE's solution by a
    tight reference integrator, continuous-time models only; a validated model's
    integration-error disturbances are then ignored).
    """
    check_instance(model, Model, "model")
    steps = check_count(steps, "steps", 0)
    x0 = np.asarray(x0, float)
    if x0.ndim not in (1, 2) or x0.shape[-1] != model.n:
        raise ValueError(f"x0 must have shape ({model.n},) or (N, {model.n}), got {x0.shape}")
    if plant not in ("step", "flow") or (plant == "flow" and model.dt is None):
        raise ValueError(f"plant must be 'step' or 'flow' ('flow' for a model with dt), "
                         f"got {plant!r}")
    nature = _nature(model, disturbance, seed, steps, len(x0.reshape(-1, model.n)))
    batch = _run(model, controller, x0.reshape(-1, model.n), steps, nature,
                 model.step if plant == "step" else model.flow)
    return batch[0] if x0.ndim == 1 else batch


def _nature(model: Model, disturbance: Disturbance, seed: int | None, steps: int,
            runs: int) -> Callable[[int, np.ndarray, np.ndarray], np.ndarray]:
    """The disturbances of step t for the runs ``active`` at states x, checked against the box."""
    lo, hi = model.disturbance_bounds
    if seed is not None and not (isinstance(disturbance, str) and disturbance == "random"):
        raise ValueError("seed is used only with disturbance='random'")
    if model.p == 0:
        if disturbance is not None:
            raise ValueError("disturbance: the model has no disturbances (no w)")
        return lambda t, active, x: np.zeros((len(x), 0))
    if disturbance is None:
        return lambda t, active, x: np.broadcast_to(model.disturbance_centre, (len(x), model.p))
    if isinstance(disturbance, str):
        if disturbance != "random":
            raise ValueError(f"disturbance must be None, 'random', an array or a function, "
                             f"got {disturbance!r}")
        rng = np.random.default_rng(seed)
        return lambda t, active, x: np.minimum(lo + rng.random((len(x), model.p)) * (hi - lo),
                                               hi)
    if callable(disturbance):
        return lambda t, active, x: _in_box(_strategy_output(disturbance(t, x), len(x), model.p,
                                                             t), lo, hi,
                                            f"disturbance(t={t}, states)")
    seq = np.asarray(disturbance, float)
    if seq.shape == (steps, model.p):
        seq = np.broadcast_to(seq[:, None], (steps, runs, model.p))
    if seq.shape != (steps, runs, model.p):
        raise ValueError(f"disturbance must have shape ({steps}, {model.p}) or "
                         f"({steps}, {runs}, {model.p}), got {seq.shape}")
    _in_box(seq.reshape(-1, model.p), lo, hi, "disturbance")
    return lambda t, active, x: seq[t, active]


def _strategy_output(W: object, states: int, p: int, t: int) -> np.ndarray:
    """What a strategy returned, as a (states, p) array: exactly that shape, or refused."""
    W = np.asarray(W, float)
    if W.shape != (states, p) and not (p == 1 and W.shape == (states,)):
        raise ValueError(f"disturbance(t={t}, states) must return shape ({states}, {p}) for "
                         f"{states} states, got {W.shape}")
    return W.reshape(states, p)


def _in_box(W: np.ndarray, lo: np.ndarray, hi: np.ndarray, what: str) -> np.ndarray:
    """W itself, once every row is checked to lie in the disturbance box."""
    bad = ~np.all((W >= lo) & (W <= hi), axis=1)
    if bad.any():
        raise ValueError(f"{what}: {W[bad][0].tolist()} lies outside the disturbance box "
                         f"[{lo.tolist()}, {hi.tolist()}]")
    return W


def _run(model: Model, controller: Callable[[np.ndarray], np.ndarray], X: np.ndarray,
         steps: int, nature: Callable[[int, np.ndarray, np.ndarray], np.ndarray],
         plant: Callable[..., np.ndarray]) -> BatchTrajectory:
    """The closed loops of the starts X side by side, each step by ``plant``."""
    N = len(X)
    automaton = getattr(controller, "automaton", None)
    memory = None if automaton is None else np.full((steps + 1, N), -1, np.int64)
    q = None if automaton is None else np.full(N, automaton.initial, np.int64)
    ends = automaton is not None and controller.solution.objective == "co-safe"
    states = np.full((steps + 1, N, model.n), np.nan)
    inputs = np.full((steps, N, model.m), np.nan)
    disturbances = np.full((steps, N, model.p), np.nan)
    rewards = np.full((steps, N), np.nan)
    lengths = np.zeros(N, np.int64)
    goal = np.zeros(N, bool)
    left = np.zeros(N, bool)
    avoid = np.zeros(N, bool)
    states[0] = X
    active = np.arange(N)
    for t in range(steps + 1):
        x = states[t, active]
        inside = model.in_domain(x)
        hit_avoid = inside & model.in_avoid(x)
        hit_goal = ~hit_avoid & model.in_goal(x)
        out = ~hit_avoid & ~hit_goal & ~inside
        avoid[active[hit_avoid]] = True
        goal[active[hit_goal]] = True
        left[active[out]] = True
        keep = ~(hit_avoid | hit_goal | out)
        active, x = active[keep], x[keep]
        if memory is not None and active.size:  # the automaton reads the state
            u, q[active] = controller(x, q[active])
            memory[t, active] = q[active]
            done = automaton.accepting[q[active]] & ends
            goal[active[done]] = True
            active, x, u = active[~done], x[~done], u[~done]
        if t == steps or active.size == 0:
            break
        if memory is None:
            u = np.asarray(controller(x), float).reshape(len(x), model.m)
        w = nature(t, active, x)
        inputs[t, active] = u
        disturbances[t, active] = w
        rewards[t, active] = model.reward_at(x, u, w if model.p else None)
        states[t + 1, active] = plant(x, u, w if model.p else None)
        lengths[active] += 1
    return BatchTrajectory(states, inputs, rewards, lengths, goal, left, avoid,
                           disturbances if model.p else None, memory)
