"""The white-noise level of a sampled signal, for the estimator's fits and ingest's checks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["noise_sd"]


def noise_sd(y: ArrayLike) -> float:
    """White-noise SD of a smooth signal from its second differences (robust, MAD based):
    a second difference of white noise of SD σ has SD σ·√6, and the signal's own curvature
    barely adds to it at the sample rate. NaN for fewer than 5 samples."""
    y = np.asarray(y, dtype=float)
    if y.size < 5:
        return float("nan")
    d2 = y[2:] - 2.0 * y[1:-1] + y[:-2]
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))
