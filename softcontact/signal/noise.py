"""The white-noise level of a sampled signal, for the estimator's fits and ingest's checks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["median", "noise_sd"]


def median(a: ArrayLike, *, few_values: bool = False) -> float:
    """``float(np.median(a))`` of a 1-d array, the same number at a fraction of the call's
    overhead (NaN if any value is NaN). The estimator takes a dozen medians of short arrays
    per closing.

    One partition at the middle, the cheapest numpy offers (several kth at once cost
    several times one): NaN sorts last, so any NaN lands in the upper part, and for an
    even count the lower middle value is the largest of the lower part.

    ``few_values``: the values take a handful of distinct values, as a fixed-rate log's
    time steps do (two, in float time stamps). numpy's partition degrades on those to
    many times a sort's cost (0.71 ms against 0.03 ms on the 5229 steps of a 1 kHz
    closing, 4685 of one value and 544 of the other), so a full sort orders them instead:
    the same middle values."""
    a = np.asarray(a, dtype=float).ravel()
    n = a.size
    if n == 0:
        return float(np.median(a))  # numpy's warning and NaN
    h = n // 2
    part = np.sort(a) if few_values else np.partition(a, h)
    if np.isnan(part[h:].max()):
        return float("nan")
    return float(part[h]) if n % 2 else float((part[:h].max() + part[h]) / 2.0)


def noise_sd(y: ArrayLike) -> float:
    """White-noise SD of a smooth signal from its second differences (robust, MAD based):
    a second difference of white noise of SD σ has SD σ·√6, and the signal's own curvature
    barely adds to it at the sample rate. NaN for fewer than 5 samples."""
    y = np.asarray(y, dtype=float)
    if y.size < 5:
        return float("nan")
    d2 = y[2:] - 2.0 * y[1:-1] + y[:-2]
    return float(1.4826 * median(np.abs(d2 - median(d2))) / np.sqrt(6.0))
