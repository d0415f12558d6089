"""The checks a :class:`~certq.model.model.Model` makes of its arguments on entry: symbols,
boxes, expressions and labels, each refused with a message that names the argument."""

from __future__ import annotations

import math
import numbers
import warnings
from typing import Sequence

import casadi as ca
import numpy as np

Box = tuple[np.ndarray, np.ndarray]


def _symbols(arg: object, what: str) -> ca.SX:
    if not isinstance(arg, ca.SX):
        raise TypeError(f"{what} must be a casadi.SX column of symbols (casadi.SX.sym), "
                        f"got {type(arg).__name__}")
    if arg.size2() != 1 or arg.numel() < 1:
        raise ValueError(f"{what} must be a non-empty column vector, got shape {arg.shape}")
    if not all(arg[i].is_symbolic() for i in range(arg.numel())):
        raise ValueError(f"{what} must hold only plain symbols (casadi.SX.sym), not expressions")
    if len(_ids(arg)) != arg.numel():
        raise ValueError(f"{what} holds the same symbol more than once")
    return arg


def _ids(expr: ca.SX) -> dict[int, str]:
    """The symbols of an expression by identity (CasADi node), with their names.

    Names do not identify symbols: two ``SX.sym("x")`` calls make two different symbols.
    """
    return {s.element_hash(): str(s) for s in ca.symvar(expr)}


def checked_box(arg: object, dim: int, what: str, strict: bool = True) -> Box:
    """A (lo, hi) pair of finite (dim,) arrays with lo < hi (lo <= hi if not strict) whose
    widths hi - lo are finite floats too (a grid over a box as wide as 3e308 has no edges)."""
    if not isinstance(arg, (tuple, list)) or len(arg) != 2:
        raise ValueError(f"{what} must be a pair (lo, hi), got {arg!r}")
    try:
        lo = np.asarray(arg[0], dtype=float).reshape(-1)
        hi = np.asarray(arg[1], dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{what}: lo and hi must be numbers: {err}") from None
    if lo.shape != (dim,) or hi.shape != (dim,):
        raise ValueError(f"{what}: lo and hi must each have {dim} entries, "
                         f"got {lo.size} and {hi.size}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"{what} must be finite, got lo={lo.tolist()}, hi={hi.tolist()}")
    bad = ~(lo < hi) if strict else ~(lo <= hi)
    if np.any(bad):
        j = int(np.argmax(bad))
        rel = "<" if strict else "<="
        raise ValueError(f"{what}: need lo {rel} hi in every dimension, but in dimension {j} "
                         f"lo={lo[j]} and hi={hi[j]}")
    with np.errstate(over="ignore"):
        wide = ~np.isfinite(hi - lo)
    if np.any(wide):
        j = int(np.argmax(wide))
        raise ValueError(f"{what}: the width hi - lo overflows float64 in dimension {j} "
                         f"(lo={lo[j]}, hi={hi[j]}); use a box narrower than 1.7e308")
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def checked_expression(arg: object, symbols: Sequence[ca.SX], rows: int, what: str) -> ca.SX:
    """An SX expression of shape (rows, 1) in the model's symbols (x, u and w if given) only,
    from SX, numbers, a list of either, or a Function of the symbols."""
    names = "(x, u, w)" if len(symbols) == 3 else "(x, u)"
    if isinstance(arg, ca.Function):
        arg = _called(arg, symbols, names, what)
    if isinstance(arg, (list, tuple)):
        try:
            arg = ca.vertcat(*arg)
        except (TypeError, NotImplementedError, RuntimeError):
            raise TypeError(f"{what}: a list must hold numbers or SX expressions, "
                            f"got {arg!r}") from None
    if isinstance(arg, ca.MX):
        raise TypeError(f"{what} is a casadi.MX expression; certq needs SX (build it from "
                        f"casadi.SX.sym symbols, or pass a Function that expands to SX)")
    if isinstance(arg, (int, float, np.floating, np.integer, ca.DM, np.ndarray)):
        try:
            arg = ca.SX(ca.DM(np.asarray(arg, dtype=float).reshape(-1, 1)))
        except (TypeError, ValueError, RuntimeError):
            raise TypeError(f"{what} must be numbers, SX or a Function, got {arg!r}") from None
    if not isinstance(arg, ca.SX):
        raise TypeError(f"{what} must be a casadi.SX expression, a number or a casadi.Function, "
                        f"got {type(arg).__name__}")
    if arg.numel() != rows or min(arg.shape) > 1:
        raise ValueError(f"{what} must have {rows} entr{'y' if rows == 1 else 'ies'}, "
                         f"got shape {arg.shape}")
    arg = ca.reshape(arg, rows, 1)
    allowed = _ids(ca.vertcat(*symbols))
    free = sorted(name for key, name in _ids(arg).items() if key not in allowed)
    if free:
        kinds = "states, inputs nor disturbances" if len(symbols) == 3 else "states nor inputs"
        raise ValueError(f"{what} uses symbols that are neither {kinds}: {', '.join(free)}")
    if arg.is_constant() and not np.all(np.isfinite(np.asarray(ca.DM(arg)))):
        raise ValueError(f"{what} is a constant that is not finite")
    return arg


def _called(fn: ca.Function, symbols: Sequence[ca.SX], names: str, what: str) -> ca.SX:
    """A casadi.Function of the model's symbols, called on them."""
    if fn.n_in() != len(symbols) or fn.n_out() != 1:
        raise ValueError(f"{what}: a casadi.Function must map {names} to one output, "
                         f"it has {fn.n_in()} inputs and {fn.n_out()} outputs")
    if any(fn.numel_in(k) != s.numel() for k, s in enumerate(symbols)):
        raise ValueError(f"{what}: the casadi.Function takes inputs of shapes "
                         f"{', '.join(str(fn.size_in(k)) for k in range(fn.n_in()))}, but "
                         f"{names} have {', '.join(str(s.numel()) for s in symbols)} entries")
    try:
        return fn(*symbols)
    except RuntimeError as err:
        raise ValueError(f"{what}: the casadi.Function cannot be called with {names}: "
                         f"{str(err).splitlines()[-1]}") from None


def distinct_symbols(x: object, u: object, w: object) -> tuple[ca.SX, ca.SX, ca.SX]:
    """x, u and w (an empty column when None), checked to be columns of distinct symbols."""
    x, u = _symbols(x, "x"), _symbols(u, "u")
    w = ca.SX(0, 1) if w is None else _symbols(w, "w")
    for first, second, a, b in (("x", "u", x, u), ("x", "w", x, w), ("u", "w", u, w)):
        ids = _ids(a)
        shared = sorted(name for key, name in _ids(b).items() if key in ids)
        if shared:
            raise ValueError(f"{first} and {second} share symbols: {', '.join(shared)}")
    return x, u, w


def disturbance_box(w: object, bounds: object, p: int) -> Box:
    """The disturbance box: given exactly when w is; empty (0,) arrays without w."""
    if w is None:
        if bounds is not None:
            raise ValueError("disturbance_bounds needs w: the column of disturbance symbols")
        empty = np.zeros(0)
        empty.setflags(write=False)
        return empty, empty
    if bounds is None:
        raise ValueError("w needs disturbance_bounds=(lo, hi): the box the disturbances range "
                         "over")
    return checked_box(bounds, p, "disturbance_bounds", strict=False)


def warn_unused(w: ca.SX, used_in: ca.SX) -> None:
    """Warn about disturbance symbols that no expression uses (a likely slip)."""
    used = _ids(used_in)
    unused = [str(w[k]) for k in range(w.numel()) if w[k].element_hash() not in used]
    if unused:
        warnings.warn(f"w: the disturbances {', '.join(unused)} appear in neither the "
                      f"dynamics nor the reward", UserWarning, stacklevel=3)


def goal_box(goal: object, state_box: Box) -> Box:
    """The goal, a box that may reach beyond the state box but must meet it: a goal with no
    point in the closed state box is a slip (no cell lies in it, and the abstraction could
    only reach it by a jump over the box's face), refused with both boxes named."""
    lo, hi = checked_box(goal, state_box[0].size, "goal", strict=False)
    apart = (lo > state_box[1]) | (hi < state_box[0])
    if np.any(apart):
        j = int(np.argmax(apart))
        raise ValueError(f"goal [{lo.tolist()}, {hi.tolist()}] lies entirely outside the state "
                         f"box [{state_box[0].tolist()}, {state_box[1].tolist()}] (dimension "
                         f"{j}: goal [{lo[j]}, {hi[j]}], box [{state_box[0][j]}, "
                         f"{state_box[1][j]}]); a goal must meet the state box, e.g. reach "
                         f"beyond one of its faces")
    return lo, hi


def avoid_boxes(avoid: object, n: int) -> list[Box]:
    if avoid is None:
        avoid = ()
    if isinstance(avoid, (str, bytes)) or not isinstance(avoid, (list, tuple)):
        raise TypeError(f"avoid must be a list of (lo, hi) boxes, got {type(avoid).__name__}")
    try:
        return [checked_box(b, n, f"avoid[{i}]", strict=False) for i, b in enumerate(avoid)]
    except ValueError as err:
        raise ValueError(f"{err} (avoid is a list of boxes: avoid=[(lo, hi), ...])") from None


def labels(names: Sequence[str] | None, symbols: ca.SX, what: str) -> tuple[str, ...]:
    """Labels, one per symbol: given, or the symbols' own names."""
    if names is None:
        return tuple(str(symbols[k]) for k in range(symbols.numel()))
    if isinstance(names, str) or len(names) != symbols.numel() or \
            not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"{what} must be {symbols.numel()} non-empty strings, got {names!r}")
    return tuple(names)


def optional_value(v: object, what: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or math.isnan(v) \
            or v == math.inf:
        raise ValueError(f"{what} must be a number (or -inf, or None), got {v!r}")
    return float(v)
