"""The finger's viscoelastic lag as a causal filter on the actuation torque (docs/model.md §8).

A Kelvin–Voigt finger has damping D_j = τ·k_j at every joint, so its equations of motion are

    τ·K·θ̇ = X·T_a − K(θ + θ_0) − (contact and stop reactions).

Wherever the quasi-static map T_a ↦ θ is affine (every joint turning, with or without a
contact that the chain keeps), u = θ + τ·θ̇ is the quasi-static configuration at the
*current* T_a, and θ is u passed through the first-order lag 1/(1 + τ·s). Because the map is
affine, lagging θ is the same as lagging its input: the finger sits, at every instant, on its
quasi-static curve evaluated at the lagged torque

    T̃_a = T_a filtered by 1/(1 + τ·s),     θ_a(t) = θ_a,qs(T̃_a(t)).

This holds across the contact instant too: the contact begins when the lagged finger reaches
the object, which is where T̃_a reaches the quasi-static contact torque, and just after it
θ_a = θ_c + (T̃_a − T̃_c)/K_c. So the rounded corner that damping puts into θ_a(T_a) is a
sharp hinge in θ_a(T̃_a), and the estimator works on T̃_a. Further along the contact the map
is no longer affine (the contact's normal turns with the finger), and the lagged path reads
a few per cent softer than the quasi-static one; the estimator predicts by how much
(docs/model.md §8). The filter needs no
derivative of a measured signal (un-lagging θ_a would differentiate the encoder).

:func:`first_order_lag` integrates the lag exactly for an input that is linear between
samples (a first-order hold), so it is exact at any sample rate and for uneven sampling.

Pure numpy/scipy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["first_order_lag", "first_order_lag_adjoint"]

FloatArray = NDArray[np.float64]

#: Relative spread of the sample intervals below which the fast constant-step filter is used.
_UNIFORM = 1e-6
#: A chunk of the uneven-step recurrence spans at most this many time constants.
_CHUNK_TAUS = 40.0


def first_order_lag(x: ArrayLike, t_s: ArrayLike, *, tau_s: float) -> FloatArray:
    """Causal first-order lag y' = (x − y)/τ of ``x`` sampled at ``t_s``, starting at rest.

    Parameters
    ----------
    x : (..., n) input samples (any unit); leading axes are separate signals at the same times.
    t_s : (n,) strictly increasing sample times, s.
    tau_s : time constant τ, s; 0 returns a copy of ``x``.

    Returns
    -------
    (..., n) the lagged signal, in the unit of ``x``; y[..., 0] = x[..., 0] (the finger at
    rest).

    Notes
    -----
    With the input linear between samples k−1 and k (step Δ), the exact update is
    y_k = a·y_{k−1} + (1 − c)·x_k + (c − a)·x_{k−1}, a = e^{−Δ/τ}, c = τ(1 − a)/Δ.
    """
    xv = np.asarray(x, dtype=np.float64)
    if tau_s <= 0 or xv.shape[-1] < 2:
        return xv.copy()
    t = np.asarray(t_s, dtype=np.float64)
    dt = np.diff(t)
    step = float(np.median(dt))
    if float(np.max(np.abs(dt - step))) <= _UNIFORM * step:
        from scipy.signal import lfilter  # 0.9 s to import: only a lagged finger needs it

        a = float(np.exp(-step / tau_s))
        c = tau_s * (1.0 - a) / step
        y, _ = lfilter([1.0 - c, c - a], [1.0, -a], xv, axis=-1, zi=a * xv[..., :1])
        return np.asarray(y, dtype=np.float64)
    a = np.exp(-dt / tau_s)
    c = tau_s * -np.expm1(-dt / tau_s) / dt
    u = (1.0 - c) * xv[..., 1:] + (c - a) * xv[..., :-1]
    return np.concatenate([xv[..., :1], _linear_recurrence(a, u, xv[..., 0])], axis=-1)


def first_order_lag_adjoint(w: ArrayLike, *, step_s: float, tau_s: float) -> FloatArray:
    """Lᵀw for L the constant-step :func:`first_order_lag` (a linear map of its input, the
    start at rest aside): the same filter run backwards in time.

    Its use: a linear statistic wᵀy of a lagged signal y = Lx whose input carries white noise
    of SD σ has the SD σ·‖Lᵀw‖, whatever the correlation the lag puts between samples.

    Parameters
    ----------
    w : (n,) weights on consecutive samples (zeros where a sample does not take part).
    step_s, tau_s : the sample interval and the time constant τ, s; τ ≤ 0 returns ``w``.
    """
    wv = np.asarray(w, dtype=np.float64)
    if tau_s <= 0 or wv.size < 2:
        return wv.copy()
    from scipy.signal import lfilter

    a = float(np.exp(-step_s / tau_s))
    c = tau_s * (1.0 - a) / step_s
    return np.asarray(lfilter([1.0 - c, c - a], [1.0, -a], wv[::-1])[::-1], dtype=np.float64)


def _linear_recurrence(a: FloatArray, u: FloatArray, y0: FloatArray) -> FloatArray:
    """y_k = a_k·y_{k−1} + u_k for k = 1..n along the last axis of ``u`` (..., n), from
    ``y0`` (...), vectorised in chunks of bounded decay."""
    log_a = np.log(a)
    out = np.empty_like(u)
    start, n = 0, u.shape[-1]
    total = np.cumsum(-log_a)
    y_prev = np.asarray(y0, dtype=np.float64)
    while start < n:
        base = total[start - 1] if start else 0.0
        stop = int(np.searchsorted(total, base + _CHUNK_TAUS, side="right"))
        stop = min(max(stop, start + 1), n)
        # Within a chunk: y_k = A_k·(y_prev + Σ_{j≤k} u_j/A_j), A_k = Π_{j≤k} a_j.
        A = np.exp(-(total[start:stop] - base))
        out[..., start:stop] = A * (y_prev[..., None] + np.cumsum(u[..., start:stop] / A, axis=-1))
        y_prev = out[..., stop - 1]
        start = stop
    return out
