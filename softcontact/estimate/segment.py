"""Segmentation of one finger's log into closings (rest → closing → opening, repeated).

A closing starts where the actuator angle θ_a (filtered, zero at the initial rest) rises
above ``estimate.closing_start_rad`` and ends only where it falls back below
``estimate.closing_end_rad``: a hysteresis, so that noise, pauses, holds and reversals
between the two thresholds never split a closing. Consecutive closings are cut in the middle
of the rest between them (the open stretch's samples at its lowest θ_a); the first closing
starts at the log's first sample and the last one ends at its last. A log in which no
closing is found, or one, is a single segment: the whole log, as :func:`estimate_finger`
always saw it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["closing_bounds"]


def _hysteresis_state(theta: NDArray[np.float64], start: float, end: float) -> NDArray[np.bool_]:
    """Per sample, whether the finger is in a closing: True above ``start``, False below
    ``end``, and between the two whatever the last sample outside the band said (False
    before any)."""
    n = theta.size
    decided = (theta > start) | (theta < end)
    last = np.where(decided, np.arange(n), -1)
    np.maximum.accumulate(last, out=last)
    state = np.zeros(n, dtype=bool)
    known = last >= 0
    state[known] = theta[last[known]] > start
    return state


def _rest_middle(open_theta: NDArray[np.float64], end_rad: float) -> int:
    """Where to cut an open stretch between two closings: the middle of its samples at the
    lowest θ_a (within a quarter of ``end_rad``), i.e. of the rest, not of the slow ends of
    the opening and closing around it (a current ramp barely moves the finger until the
    joints' preloads are overcome)."""
    low = np.flatnonzero(open_theta <= open_theta.min() + 0.25 * end_rad)
    return int(low[low.size // 2])


def closing_bounds(
    theta_a_rad: NDArray[np.float64], *, start_rad: float, end_rad: float
) -> NDArray[np.int64]:
    """(k, 2) sample ranges ``[first, stop)`` of the k ≥ 1 closings of a time-ordered θ_a.

    The ranges cover the whole log without overlap (module docstring); non-finite θ_a
    counts as open.
    """
    theta = np.nan_to_num(np.asarray(theta_a_rad, dtype=float), nan=-np.inf)
    n = theta.size
    if n == 0:
        return np.array([[0, 0]], dtype=np.int64)
    state = _hysteresis_state(theta, start_rad, end_rad).astype(np.int8)
    edge = np.diff(state)
    rises = np.flatnonzero(edge == 1) + 1  # first sample of each closing
    falls = np.flatnonzero(edge == -1) + 1  # first open sample after each closing
    if state[0]:
        rises = np.r_[0, rises]
    if rises.size <= 1:
        return np.array([[0, n]], dtype=np.int64)
    # The open stretch before closing j (j ≥ 1) runs from the last fall before it to it.
    before = falls[np.searchsorted(falls, rises[1:], side="right") - 1]
    cuts = [_rest_middle(theta[a:b], end_rad) + a for a, b in zip(before, rises[1:], strict=True)]
    edges = np.r_[0, cuts, n].astype(np.int64)
    return np.column_stack([edges[:-1], edges[1:]])
