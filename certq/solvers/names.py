"""The names of the solvers, defined once: what ``solve(solver=...)`` accepts, what learned
tables record as ``Solution.solver``, and the choice a caller offers between the two sound ways
to the tables (``certq.certify``, the CLI)."""

SOLVERS = ("auto", "vi", "game", "strategy")
"""``solve(solver=...)``: ``"vi"`` value iteration; ``"game"`` the two time-to-goal games (one
negative cost on every live pair, default terminal values); ``"strategy"`` value iteration
that jumps to the values of evaluated greedy strategies (:mod:`certq.solvers.strategy`: the
same stopping rule and soundness, far fewer sweeps where gamma is near 1); ``"auto"`` exactly
``iterations`` sweeps of value iteration if given, else the games where they apply, else
strategy iteration (value iteration on the Dask backend). ``Solution.solver`` is then
``"vi"``, ``"game"`` or ``"strategy"``, what actually ran, or ``"safety"`` for the safety games
of ``objective="safety"``."""

OBJECTIVES = ("reach", "safety")
"""``solve(objective=...)`` and ``certify(objective=...)``: ``"reach"`` the tables of the
model's reward, whose goal the ``"low"`` controller reaches from ``Solution.winning``;
``"safety"`` stay in the state box and out of the avoid boxes forever
(:mod:`certq.solvers.safety`), ``Solution.winning`` the cells the ``"safe"`` controller keeps
safe."""

LEARNERS = ("q-learning", "uniform")
"""``Solution.solver`` of learned tables: ``"q-learning"`` by :func:`certq.learn` (Algorithm 3,
two tables, bounds through the residual shift), ``"uniform"`` by :func:`certq.learn_uniform`
(Algorithm 2's baseline: one table of the unsound centre model, it bounds nothing)."""

SOUND_SOLVERS = ("vi", "q-learning")
"""The two ways to sound tables of a sound abstraction, for a caller that offers the choice:
``"vi"`` is :func:`certq.solve` with ``solver="auto"`` (the exact games where they apply, else
strategy iteration), ``"q-learning"`` is :func:`certq.learn`."""
