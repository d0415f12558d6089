"""Tasks written as deterministic finite automata over labelled regions of the state space.

An :class:`Automaton` reads, at every instant, which labels hold at the current state (a
*valuation*: one bit per label) and moves to the state its transition table names. A run of
the system is accepted when the automaton reaches an accepting state (a co-safe task: "visit A,
then B, never touching C"). Guards are propositional formulas over the labels, written as
strings: label names, ``!`` (not), ``&`` (and), ``|`` (or), parentheses, ``true`` and
``false``. The table is checked on every valuation when the automaton is made: from each state
exactly one guard must hold, so the automaton is deterministic and complete, and a mistake is
reported with the state and the valuation it concerns.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

_TOKEN = re.compile(r"\s*(?:([A-Za-z_][A-Za-z0-9_]*)|(.))")
MAX_LABELS = 16
"""Valuations are tabulated, 2^labels of them."""


class Automaton:
    """A deterministic finite automaton over the valuations of ``labels``.

    Args:
        states: the automaton's state names.
        initial: the state before the first reading.
        accepting: the states where the task is done (reaching one ends the task).
        transitions: ``{(state, guard): next_state}`` or an iterable of ``(state, guard,
            next_state)``; a guard is a formula over the labels (module docstring).
        labels: the label names, in valuation bit order (default: those the guards name,
            sorted).

    Attributes: ``states``, ``initial`` (an index), ``accepting`` (bool per state),
    ``labels``, and ``delta``: an int array (states, 2^labels), the next state of each state
    and valuation; bit ``j`` of a valuation says whether ``labels[j]`` holds.
    """

    def __init__(self, states: Sequence[str], initial: str, accepting: Iterable[str],
                 transitions: Mapping | Iterable, labels: Sequence[str] | None = None) -> None:
        self.states = _names(states, "states")
        index = {name: k for k, name in enumerate(self.states)}
        self.initial = _lookup(index, initial, "initial")
        self.accepting = np.zeros(len(self.states), bool)
        for name in accepting:
            self.accepting[_lookup(index, name, "accepting")] = True
        rows = list(transitions.items()) if isinstance(transitions, Mapping) else \
            [((t[0], t[1]), t[2]) for t in transitions]
        parsed = [(_lookup(index, q, "a transition's state"), _parse(guard),
                   _lookup(index, nxt, "a transition's next state"), guard)
                  for (q, guard), nxt in rows]
        named = sorted({name for _, tree, _, _ in parsed for name in _label_names(tree)})
        self.labels = _names(labels, "labels") if labels is not None else tuple(named)
        missing = set(named) - set(self.labels)
        if missing:
            raise ValueError(f"guards name labels not in labels: {sorted(missing)}")
        if len(self.labels) > MAX_LABELS:
            raise ValueError(f"at most {MAX_LABELS} labels, got {len(self.labels)}")
        self.delta = self._table(parsed)

    def _table(self, parsed: list) -> np.ndarray:
        """delta (states, valuations), checking that exactly one guard holds each time."""
        valuations = np.arange(1 << len(self.labels))
        bits = {name: (valuations >> j) & 1 == 1 for j, name in enumerate(self.labels)}
        delta = np.full((len(self.states), valuations.size), -1, np.int64)
        first_guard: dict[int, str] = {}
        for q, tree, nxt, text in parsed:
            holds = _evaluate(tree, bits, valuations.size)
            clash = holds & (delta[q] >= 0) & (delta[q] != nxt)
            if clash.any():
                raise ValueError(f"not deterministic: from {self.states[q]!r} the guards "
                                 f"{first_guard[q]!r} and {text!r} both hold on "
                                 f"{self._describe(int(np.argmax(clash)))}")
            delta[q, holds] = nxt
            first_guard.setdefault(q, text)
        gaps = np.argwhere(delta < 0)
        if gaps.size:
            q, v = gaps[0]
            raise ValueError(f"not complete: from {self.states[q]!r} no guard holds on "
                             f"{self._describe(int(v))}")
        return delta

    def _describe(self, valuation: int) -> str:
        held = [name for j, name in enumerate(self.labels) if valuation >> j & 1]
        return "{" + ", ".join(held) + "}" if held else "the empty valuation (no label holds)"

    def step(self, q: np.ndarray, valuations: np.ndarray) -> np.ndarray:
        """The next automaton states of states ``q`` reading ``valuations`` (arrays alike)."""
        return self.delta[np.asarray(q), np.asarray(valuations)]

    def __repr__(self) -> str:
        accepting = [s for s, a in zip(self.states, self.accepting) if a]
        return (f"Automaton(states={list(self.states)}, initial={self.states[self.initial]!r}, "
                f"accepting={accepting}, labels={list(self.labels)})")

    @classmethod
    def sequence(cls, targets: Sequence[str], avoid: Sequence[str] = ()) -> Automaton:
        """Visit ``targets`` in order, never where a label of ``avoid`` holds.

        States ``"0"``..``"n"`` count the targets visited (``"n"`` accepting, absorbing) and
        ``"failed"`` is the sink an avoid label leads to. A reading can advance by one target
        only, so two targets met at one instant count as one."""
        targets, avoid = _targets(targets, avoid)
        bad = " | ".join(avoid) if avoid else "false"
        rows = []
        for i, target in enumerate(targets):
            rows += [(str(i), bad, "failed"),
                     (str(i), f"!({bad}) & {target}", str(i + 1)),
                     (str(i), f"!({bad}) & !{target}", str(i))]
        done = str(len(targets))
        rows += [(done, "true", done), ("failed", "true", "failed")]
        states = [str(i) for i in range(len(targets) + 1)] + ["failed"]
        return cls(states, "0", [done], rows, labels=list(dict.fromkeys([*targets, *avoid])))

    @classmethod
    def patrol(cls, targets: Sequence[str], avoid: Sequence[str] = ()) -> Automaton:
        """Visit ``targets`` in order, again and again, never where a label of ``avoid``
        holds: a recurrence task (``certq.recurrence``). States ``"seek i"`` wait for target
        i; reading the last target leads to ``"lap"``, the accepting state, which then waits
        for the first target again; ``"failed"`` is the sink."""
        targets, avoid = _targets(targets, avoid)
        bad = " | ".join(avoid) if avoid else "false"
        n = len(targets)
        after = [f"seek {i + 1}" for i in range(n - 1)] + ["lap"]
        rows = [("failed", "true", "failed")]
        for state, i in [(f"seek {i}", i) for i in range(n)] + [("lap", 0)]:
            rows += [(state, bad, "failed"),
                     (state, f"!({bad}) & {targets[i]}", after[i]),
                     (state, f"!({bad}) & !{targets[i]}", "seek 0" if state == "lap" else state)]
        states = [f"seek {i}" for i in range(n)] + ["lap", "failed"]
        return cls(states, "seek 0", ["lap"], rows,
                   labels=list(dict.fromkeys([*targets, *avoid])))

    @classmethod
    def reach_any(cls, targets: Sequence[str], avoid: Sequence[str] = ()) -> Automaton:
        """Reach a state where some label of ``targets`` holds, never where one of ``avoid``
        does (states ``"start"``, ``"done"``, ``"failed"``)."""
        targets, avoid = _targets(targets, avoid)
        good, bad = " | ".join(targets), " | ".join(avoid) if avoid else "false"
        rows = [("start", bad, "failed"), ("start", f"!({bad}) & ({good})", "done"),
                ("start", f"!({bad}) & !({good})", "start"), ("done", "true", "done"),
                ("failed", "true", "failed")]
        return cls(["start", "done", "failed"], "start", ["done"], rows,
                   labels=list(dict.fromkeys([*targets, *avoid])))


def _targets(targets: Sequence[str], avoid: Sequence[str]) -> tuple[tuple, tuple]:
    """The builders' label lists, checked: names, at least one target, none also avoided (a
    target may repeat: "A, then B, then A again")."""
    targets = tuple(targets) if not isinstance(targets, str) else (targets,)
    avoid = tuple(avoid) if not isinstance(avoid, str) else (avoid,)
    _names(tuple(dict.fromkeys(targets)), "targets")
    if avoid:
        _names(avoid, "avoid")
    if set(targets) & set(avoid):
        raise ValueError(f"a label cannot be both a target and avoided: "
                         f"{sorted(set(targets) & set(avoid))}")
    return targets, avoid


def _names(names: Sequence[str] | None, what: str) -> tuple[str, ...]:
    if isinstance(names, str) or names is None:
        raise TypeError(f"{what} must be a sequence of names, got {names!r}")
    out = tuple(names)
    if not out or not all(isinstance(n, str) and n for n in out) or len(set(out)) != len(out):
        raise ValueError(f"{what} must be distinct non-empty strings, got {list(out)}")
    return out


def _lookup(index: dict[str, int], name: object, what: str) -> int:
    if name not in index:
        raise ValueError(f"{what} {name!r} is not a state; the states are {list(index)}")
    return index[name]


# A guard's tree: ("label", name) | ("const", bool) | ("not", t) | ("and", a, b) | ("or", a, b)
def _parse(text: object) -> tuple:
    """The tree of a guard, by recursive descent (or < and < not < atom)."""
    if not isinstance(text, str):
        raise TypeError(f"a guard must be a string, got {text!r}")
    tokens = [name or sym for name, sym in _TOKEN.findall(text) if (name or sym).strip()]
    pos = 0

    def peek() -> str | None:
        return tokens[pos] if pos < len(tokens) else None

    def take() -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise ValueError(f"guard {text!r} ends too early")
        pos += 1
        return tokens[pos - 1]

    def binary(op: str, sub) -> tuple:
        tree = sub()
        while peek() == op:
            take()
            tree = ("or" if op == "|" else "and", tree, sub())
        return tree

    def atom() -> tuple:
        tok = take()
        if tok == "!":
            return ("not", atom())
        if tok == "(":
            tree = binary("|", lambda: binary("&", atom))
            if take() != ")":
                raise ValueError(f"guard {text!r}: a parenthesis is not closed")
            return tree
        if tok in ("true", "false"):
            return ("const", tok == "true")
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", tok):
            return ("label", tok)
        raise ValueError(f"guard {text!r}: unexpected {tok!r}")

    tree = binary("|", lambda: binary("&", atom))
    if pos != len(tokens):
        raise ValueError(f"guard {text!r}: unexpected {tokens[pos]!r}")
    return tree


def _label_names(tree: tuple) -> set[str]:
    if tree[0] == "label":
        return {tree[1]}
    if tree[0] == "const":
        return set()
    return set().union(*(_label_names(t) for t in tree[1:]))


def _evaluate(tree: tuple, bits: dict[str, np.ndarray], size: int) -> np.ndarray:
    """Whether the guard holds, on every valuation at once."""
    kind = tree[0]
    if kind == "label":
        return bits[tree[1]]
    if kind == "const":
        return np.full(size, tree[1])
    if kind == "not":
        return ~_evaluate(tree[1], bits, size)
    a, b = _evaluate(tree[1], bits, size), _evaluate(tree[2], bits, size)
    return a & b if kind == "and" else a | b
