"""The value of a tape node, shared by both evaluators: ``(lo, hi, jump, undefined)``."""

from __future__ import annotations

import numpy as np

Value = tuple  # (lo, hi, jump, undefined) of one node
NO = np.zeros((), bool)  # a flag that is never set


def output_value(v: Value) -> Value:
    """An output's value: an undefined point met somewhere makes the bound the whole line."""
    lo, hi, jump, undefined = v
    bad = np.isnan(lo) | np.isnan(hi)
    if bad.any():
        lo, hi = np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)
        undefined = undefined | bad
    return lo, hi, jump, undefined
