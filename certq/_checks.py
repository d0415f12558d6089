"""The argument checks every stage shares, written once so that they agree.

Each check raises a one-line error that names the argument and what it got, before any work
starts, and returns the value in the type the caller computes with. Booleans are refused where
a number is expected: ``True`` is an int to Python, never a count or a discount to a user.
"""

from __future__ import annotations

import inspect
import math
import numbers
import warnings
from typing import Callable, TypeVar

Progress = Callable[..., None]
"""``progress(done, total)``: what long calls report to (``certq.ui.progress.ProgressBar``).

Calls that iterate to a tolerance (value and strategy iteration) count sweeps: ``total`` is
their estimate of the sweeps needed (:class:`ResidualProgress`), not a limit, and a callable
that accepts the keywords ``residual`` and ``tol`` (or ``**info``) also gets the residual so
far and the tolerance it must reach. A callable of two arguments is called with two."""

T = TypeVar("T")


def _is_real(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_gamma(gamma: object, *, allow_one: bool = False) -> float:
    """A discount in (0, 1): the Bellman operators contract only then (Theorem 2). The
    stability recursion and its LMI also speak of gamma = 1 (``allow_one``)."""
    top = "1]" if allow_one else "1)"
    if not _is_real(gamma) or not (0.0 < float(gamma) < 1.0 or (allow_one and gamma == 1)):
        raise ValueError(f"gamma must be a number in (0, {top}, got {gamma!r}")
    return float(gamma)


def check_count(value: object, name: str, least: int = 0) -> int:
    """An integer >= ``least``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
    return int(value)


def check_horizon(horizon: object) -> int | None:
    """None (the fixed point) or a number of Bellman sweeps >= 0."""
    if horizon is None:
        return None
    if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 0:
        raise ValueError(f"horizon must be an integer >= 0 or None, got {horizon!r}")
    return int(horizon)


def check_real(value: object, name: str, *, finite: bool = False, least: float | None = None,
               positive: bool = False) -> float:
    """A real number; optionally finite, >= ``least``, or > 0."""
    ok = _is_real(value) and not math.isnan(value)
    ok = ok and not (finite and not math.isfinite(value))
    ok = ok and not (least is not None and value < least) and not (positive and value <= 0)
    if not ok:
        what = "a positive" if positive else "a"
        what += " finite" if finite else ""
        what += f" number >= {least:g}" if least is not None else " number"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def check_lipschitz(**constants: object) -> dict[str, float]:
    """Lipschitz constants: each a number >= 0 or inf (never nan), as the least float that is
    not below it (an int or Fraction a float cannot hold is a bound, so it rounds up)."""
    for name, value in constants.items():
        if not _is_real(value) or math.isnan(value) or value < 0:
            raise ValueError(f"{name} must be a nonnegative number or inf, got {value!r}")
    return {name: _float_up(value) for name, value in constants.items()}


def _float_up(value: numbers.Real) -> float:
    """The least float >= ``value`` (Python compares a float with an int or Fraction exactly)."""
    try:
        f = float(value)
    except OverflowError:
        return math.inf
    return math.nextafter(f, math.inf) if f < value else f


def check_instance(value: object, kind: type[T], name: str) -> T:
    """``value`` as a ``kind``, or a TypeError that names the public class expected."""
    if not isinstance(value, kind):
        raise TypeError(f"{name} must be a certq.{kind.__name__}, got {type(value).__name__}")
    return value


def check_choice(value: object, name: str, choices: tuple[str, ...], note: str = "") -> str:
    """One of ``choices``; ``note`` follows the list in the message (what they have in common)."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}{note}, got {value!r}")
    return value  # type: ignore[return-value]


def renamed(new_value: object, old_value: object, new: str, old: str, default: object) -> object:
    """A keyword given by its new name, or by its old one with a DeprecationWarning (the old
    name is kept for one release); ``default`` when neither is given, an error for both."""
    if old_value is None:
        return default if new_value is None else new_value
    if new_value is not None:
        raise TypeError(f"give {new}= only: {old}= is its deprecated name")
    warnings.warn(f"{old}= is deprecated, use {new}= (the same values)", DeprecationWarning,
                  stacklevel=3)
    return old_value


def _takes_residual(progress: Callable[..., None]) -> bool:
    """Whether ``progress`` accepts the keywords ``residual`` and ``tol``."""
    try:
        params = inspect.signature(progress).parameters.values()
    except (TypeError, ValueError):  # a builtin without a signature: the two-argument call
        return False
    names = {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    return any(p.kind is p.VAR_KEYWORD for p in params) or {"residual", "tol"} <= names


class ResidualProgress:
    """What a solver that iterates to ``tol`` reports after each sweep: the sweeps done, an
    estimate of the sweeps needed, and (to callables that take them) the residual and ``tol``.

    The estimate extrapolates the decrease of log(residual) per sweep seen so far down to
    log(tol); until the residual has decreased it is one more sweep. A run of a fixed number
    of ``sweeps`` (``iterations=k``, ``tol`` None) reports that number instead. ``finish``
    reports (done, done) once at the end."""

    def __init__(self, progress: Progress | None, tol: float | None,
                 sweeps: int | None = None) -> None:
        self._call = progress
        self._keywords = progress is not None and _takes_residual(progress)
        self.tol = tol
        self._sweeps = sweeps
        self._first: float | None = None

    def sweep(self, done: int, residual: float) -> None:
        """Report sweep ``done`` (1, 2, ...) whose residual is ``residual``."""
        if self._call is None:
            return
        if self._first is None:
            self._first = residual
        total = self._sweeps if self._sweeps is not None else done + self._left(done, residual)
        self._report(done, total, residual)

    def finish(self, done: int, residual: float) -> None:
        if self._call is not None:
            self._report(done, done, residual)

    def _left(self, done: int, residual: float) -> int:
        """Sweeps still needed at the rate log(residual) fell at so far (at least 1)."""
        first = self._first
        if not (math.isfinite(residual) and 0 < residual < first and math.isfinite(first)) \
                or done < 2:
            return 1
        rate = (math.log(first) - math.log(residual)) / (done - 1)
        left = (math.log(residual) - math.log(self.tol)) / rate
        return max(1, math.ceil(left - 1e-9))  # a whole number of sweeps, up to rounding

    def _report(self, done: int, total: int, residual: float) -> None:
        if self._keywords:
            self._call(done, total, residual=residual, tol=self.tol)
        else:
            self._call(done, total)
