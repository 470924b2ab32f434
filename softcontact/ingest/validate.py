"""Checks every log passes after reading, whatever its format: one finger's samples at a time.

* NaN/inf (or empty) time, current or position: the row is dropped and reported (partial).
* A value beyond any physical range — |current| over :data:`CURRENT_LIMIT_FACTOR` times the
  actuator's current limit, |motor position| over :data:`MAX_ABS_POSITION_RAD`, |time| over
  :data:`MAX_ABS_TIME_S` — is not a measurement: the row is dropped and reported (partial).
* Fewer than ``ingest.min_samples`` samples left: the finger fails.
* Time not strictly increasing — a duplicate or a step backwards: the finger fails (the order
  of the samples cannot be trusted; nothing is re-sorted behind the user's back).
* A gap between consecutive samples over ``ingest.max_gap_s``: the finger fails.

Failures raise :class:`~softcontact.errors.ReaderError` with a one-line message naming the
row or message (``source_index`` of the backend) and the fault.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from softcontact.errors import ReaderError

__all__ = [
    "CURRENT_LIMIT_FACTOR",
    "MAX_ABS_POSITION_RAD",
    "MAX_ABS_TIME_S",
    "CleanSamples",
    "validate_finger",
]

#: A current beyond this many times ``actuator.current_limit_a`` is not a measurement.
CURRENT_LIMIT_FACTOR = 100.0
#: A motor position beyond this (rad; 1.6·10⁸ revolutions) is beyond any plausible travel.
MAX_ABS_POSITION_RAD = 1e9
#: A time beyond this (s; 3000 years from the clock's origin) is not a clock reading.
MAX_ABS_TIME_S = 1e11


@dataclass(frozen=True)
class CleanSamples:
    """One finger's samples that passed :func:`validate_finger`."""

    t_s: np.ndarray
    current_a: np.ndarray
    motor_position_rad: np.ndarray
    #: Rows dropped for non-finite values, as ``"<where>: <what>"`` phrases.
    problems: tuple[str, ...]
    #: The median interval between samples (s); None for a single sample. Computed once
    #: here (a partition of the whole log) for the filter and the rate.
    median_step_s: float | None = None


def _all_usable(cols: tuple[np.ndarray, ...], limits: tuple[float, ...]) -> bool:
    """Whether every value is finite and within its limit, from each column's minimum and
    maximum (a NaN propagates into both): two reductions per column and no mask, the whole
    cost of validating a clean log."""
    for a, lim in zip(cols, limits, strict=True):
        if len(a):
            lo, hi = float(a.min()), float(a.max())
            if not (-lim <= lo and hi <= lim and math.isfinite(lo) and math.isfinite(hi)):
                return False
    return True


def _usable_rows(
    cols: tuple[np.ndarray, ...],
    limits: tuple[float, ...],
    where: Callable[[], np.ndarray],
    unit: str,
) -> tuple[np.ndarray | None, list[str]]:
    """Rows whose time, current and position are finite and within their physical limits
    (None: all of them), and one phrase per kind of dropped value (naming its first row and
    the count)."""
    if _all_usable(cols, limits):
        return None, []
    finite = [np.isfinite(a) for a in cols]
    # Two comparisons, not |a|: no float temporary the size of the column (NaN: False).
    plausible = [(a <= lim) & (a >= -lim) for a, lim in zip(cols, limits, strict=True)]
    good = np.logical_and.reduce([*finite, *plausible])
    problems: list[str] = []
    names, units = ("time", "current", "position"), ("s", "A", "rad")
    for name, ok, fine, lim, u in zip(names, finite, plausible, limits, units, strict=True):
        for bad, what in (
            (~ok, "is empty, NaN or inf"),
            (ok & ~fine, f"is beyond any physical range (|{name}| > {lim:g} {u})"),
        ):
            if bad.any():
                k = int(bad.sum())
                first = int(where()[np.argmax(bad)])
                tail = f" ({k} {unit}s)" if k > 1 else ""
                problems.append(f"{unit} {first}: {name} {what}; dropped{tail}")
    return good, problems


def validate_finger(
    t_s: np.ndarray,
    current_a: np.ndarray,
    motor_position_rad: np.ndarray,
    source_index: np.ndarray | Callable[[], np.ndarray],
    *,
    unit: str,
    min_samples: int,
    max_gap_s: float,
    max_abs_current_a: float = np.inf,
) -> CleanSamples:
    """Check and clean one finger's samples.

    Parameters
    ----------
    t_s, current_a, motor_position_rad : numpy.ndarray of float64, shape (n,)
        As read (s, A, rad).
    source_index : numpy.ndarray of int64, shape (n,), or a callable returning one
        Line or message number of each sample, for messages (a callable is only evaluated
        when a message needs it).
    unit : str
        ``"line"`` or ``"message"``.
    min_samples : int
        Fewest samples accepted.
    max_gap_s : float
        Largest interval between samples accepted (s).
    max_abs_current_a : float
        Largest |current| that is a measurement (A); beyond it the row is dropped.

    Returns
    -------
    CleanSamples

    Raises
    ------
    ReaderError
        Too few samples, time not strictly increasing, or a gap too large. The message has
        no file name (the caller adds it).
    """
    t = np.asarray(t_s, dtype=np.float64)
    cur = np.asarray(current_a, dtype=np.float64)
    pos = np.asarray(motor_position_rad, dtype=np.float64)
    cache: list[np.ndarray] = []

    def where(mask_or_none: np.ndarray | None = None) -> np.ndarray:
        if not cache:
            cache.append(np.asarray(source_index() if callable(source_index) else source_index))
        return cache[0] if mask_or_none is None else cache[0][mask_or_none]

    limits = (MAX_ABS_TIME_S, max_abs_current_a, MAX_ABS_POSITION_RAD)
    good, problems = _usable_rows((t, cur, pos), limits, where, unit)
    if good is not None:
        t, cur, pos = t[good], cur[good], pos[good]
        cache[0] = where(good)
    n = len(t)
    if n < min_samples:
        extra = " after dropping non-finite values" if problems else ""
        raise ReaderError(f"only {n} samples{extra} (ingest.min_samples = {min_samples})")
    dt = np.diff(t)
    if len(dt) and not dt.min() > 0:
        k = int(np.argmax(dt <= 0)) + 1
        at = f"{unit} {int(where()[k])}"
        if dt[k - 1] == 0:
            raise ReaderError(f"{at}: duplicate time {t[k]:.9g} s (same as the sample before)")
        raise ReaderError(f"{at}: time goes backwards ({t[k]:.9g} s after {t[k - 1]:.9g} s)")
    if len(dt) and dt.max() > max_gap_s:
        k = int(np.argmax(dt > max_gap_s)) + 1
        raise ReaderError(
            f"{unit} {int(where()[k])}: gap of {dt[k - 1]:.6g} s before this sample "
            f"(ingest.max_gap_s = {max_gap_s:g})"
        )
    step = float(np.median(dt, overwrite_input=True)) if len(dt) else None  # dt is ours
    return CleanSamples(t, cur, pos, tuple(problems), step)
