"""The finger's lag from a hold's creep: θ_a relaxing at constant T_a after a current ramp.

A current drive that ramps T_a up and then holds it leaves a Kelvin–Voigt finger (every
joint k_j(θ_j − θ_j0) + τ·k_j·θ̇_j = X_j·T_a, docs/model.md §8) creeping on after the ramp's
end t_e. At the top of a closing every joint turns and the free curve is straight, so θ_a
rises at a constant speed v during the ramp, and after t_e, with every joint relaxing with
the same τ, whatever its spring and preload:

    θ_a(t) = θ_e + v·(t − t_e)                        t ≤ t_e
    θ_a(t) = θ_e + v·τ·(1 − exp(−(t − t_e)/τ))        t ≥ t_e

continuous with its speed at t_e (the creep starts at the speed the ramp left, and its size
is v·τ). The encoder measures this to a count, with none of the current's noise, so the
creep names τ where the fit of the whole free path cannot separate it from the
breakaways' scatter and the current noise; and the zero-phase filter leaves a curve without
a corner as it is.

Pure functions on arrays: no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softcontact.estimate.fitting import autocorrelation_inflation

__all__ = ["CreepFit", "creep_lag"]

FloatArray = NDArray[np.float64]

#: The span before the end of the forward motion searched for the ramp's speed (s).
RAMP_LOOK_S = 2.0
#: The ramp's end is sought this far (s) either side of where the speed starts to fall,
#: and the ramp itself fitted over this span (s) before it.
END_SEARCH_S = 0.2
RAMP_FIT_S = 0.5
#: The candidates' spacing (s), refined to single samples around the best.
END_STRIDE_S = 0.02
#: The fewest samples of ramp and of creep fitted.
MIN_SAMPLES = 8
#: τ (s) searched from one sample step to this.
TAU_MAX_S = 2.0
#: A creep is a lag's when τ is over this many of its SDs and the forward motion goes on
#: for at least this many lags after the ramp's end.
SIGNIFICANCE_Z = 3.0
HOLD_LAGS = 2.0
#: A τ within this many sample steps is the corner of a finger that stops dead (a servo's
#: hold, an undamped finger), which the fit rounds to its shortest τ.
CORNER_STEPS = 1.5
#: A model floor of this fraction of τ is added to the fit's own SD (a real finger's joints
#: do not relax quite alike).
TAU_MODEL_REL_SD = 0.05


@dataclass(frozen=True)
class CreepFit:
    """τ (s) from one hold's creep, its SD, the ramp's end (sample) and speed (rad/s), and
    the samples fitted."""

    tau_s: float
    sd_s: float
    end_index: int
    speed_rad_s: float
    n: int


def _ramp_end_guess(t: FloatArray, velocity: FloatArray, i1: int) -> int | None:
    """Where the creep begins, roughly: the last sample before ``i1`` at 0.9 of the ramp's
    speed (the largest over the last :data:`RAMP_LOOK_S`); None where the finger was not
    moving forward at a steady speed before it."""
    lo = int(np.searchsorted(t, t[i1 - 1] - RAMP_LOOK_S)) if i1 else 0
    if i1 - lo < 2 * MIN_SAMPLES:
        return None
    v = velocity[lo:i1]
    v_ramp = float(np.max(v))
    if not v_ramp > 0:
        return None
    fast = np.flatnonzero(v >= 0.9 * v_ramp)
    return lo + int(fast[-1])


def _design(s: FloatArray, tau: float) -> FloatArray:
    """The model's columns for (θ_e, v) at times s = t − t_e."""
    post = tau * -np.expm1(-np.maximum(s, 0.0) / tau)
    return np.column_stack([np.ones_like(s), np.where(s <= 0, s, post)])


def _fit(s: FloatArray, y: FloatArray, tau: float) -> tuple[float, FloatArray, FloatArray]:
    """RSS, (θ_e, v) and residuals of the ramp-and-creep model at τ (linear least squares)."""
    a = _design(s, tau)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    return float(r @ r), coef, r


def _rss(s: FloatArray, y: FloatArray, tau: float) -> float:
    return _fit(s, y, tau)[0]


def _golden(f, a: float, b: float, iters: int = 40) -> float:
    """The minimum of a unimodal f on [a, b] by golden section."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(iters):
        c, d = b - g * (b - a), a + g * (b - a)
        if f(c) < f(d):
            b = d
        else:
            a = c
    return 0.5 * (a + b)


def _best_tau(s: FloatArray, y: FloatArray, step: float) -> tuple[float, float]:
    """(τ, RSS) of least RSS at this ramp end: a log grid, then golden section within the
    bracket of its best point."""
    grid = np.geomspace(step, TAU_MAX_S, 40)
    rss = [_rss(s, y, g) for g in grid]
    j = int(np.argmin(rss))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    tau = _golden(lambda x: _rss(s, y, x), float(a), float(b))
    return tau, _rss(s, y, tau)


def _forward_end(direction: NDArray, i_top: int) -> int:
    """The end (exclusive) of the last forward motion before ``i_top``: the finger may stop
    (its creep below the rest speed) before it starts to open."""
    fwd = np.flatnonzero(direction[:i_top] == 1)
    return int(fwd[-1]) + 1 if fwd.size else 0


def _best_end(
    t: FloatArray, theta: FloatArray, i1: int, ends: range, step: float
) -> tuple[float, int, int, float] | None:
    """(RSS, ramp end, first sample, τ) of the best fit over the candidate ramp ends."""
    best = None
    for k in ends:
        j0 = int(np.searchsorted(t, t[k] - RAMP_FIT_S))
        if k - j0 < MIN_SAMPLES:
            continue
        tau, rss = _best_tau(t[j0:i1] - t[k], theta[j0:i1], step)
        if best is None or rss < best[0]:
            best = (rss, k, j0, tau)
    return best


def creep_lag(
    t: FloatArray, theta: FloatArray, velocity: FloatArray, direction: NDArray, i_top: int
) -> CreepFit | None:
    """τ from the ramp and the creep before sample ``i_top`` (the largest θ_a, where the
    finger starts to open): the ramp-and-creep model (module doc) fitted to θ_a over
    :data:`RAMP_FIT_S` of ramp and the creep while the finger moves forward, its end
    sought around where the speed starts to fall. None without a creep that is a lag's:
    too few samples either side, τ not above :data:`SIGNIFICANCE_Z` of its SD or within
    :data:`CORNER_STEPS` samples (a servo's hold stops the encoder dead), or a forward
    motion after the ramp's end shorter than
    :data:`HOLD_LAGS` lags (a drive that opens at once stops a lagged finger after
    τ·ln(1 + r/r_open) of it, 0.4 τ at twice the closing rate)."""
    i1 = _forward_end(direction, i_top)
    guess = _ramp_end_guess(t, velocity, i1)
    if guess is None:
        return None
    step = float(np.median(np.diff(t)))
    lo_e = max(int(np.searchsorted(t, t[guess] - END_SEARCH_S)), MIN_SAMPLES)
    hi_e = min(int(np.searchsorted(t, t[guess] + END_SEARCH_S)), i1 - MIN_SAMPLES)
    stride = max(1, round(END_STRIDE_S / step))
    best = _best_end(t, theta, i1, range(lo_e, hi_e + 1, stride), step)
    if best is None:
        return None
    near = range(max(best[1] - stride, lo_e), min(best[1] + stride, hi_e) + 1)
    rss, k, j0, tau = _best_end(t, theta, i1, near, step)
    s, y = t[j0:i1] - t[k], theta[j0:i1]
    _, (_, v), resid = _fit(s, y, tau)
    if not (v > 0 and float(s[-1]) >= HOLD_LAGS * tau and tau > CORNER_STEPS * step):
        return None
    h = 1e-3 * tau
    curv = (_rss(s, y, tau + h) - 2.0 * rss + _rss(s, y, tau - h)) / (h * h)
    if not curv > 0:
        return None
    var = 2.0 * rss / max(s.size - 3, 1) / curv * autocorrelation_inflation(resid) ** 2
    if not math.sqrt(var) * SIGNIFICANCE_Z < tau:
        return None
    sd = math.hypot(math.sqrt(var), TAU_MODEL_REL_SD * tau)
    return CreepFit(tau, sd, k, float(v), s.size)
