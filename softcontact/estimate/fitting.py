"""Vectorised least-squares kernels of the estimator: lines and continuous hinges.

A *hinge* is a continuous two-segment line, y = a + b·(x − x_k) + c·(x − x_k)·[i > k], with
the break at sample k. :func:`hinge_scan` fits every candidate break of a batch at once from
cumulative sums (O(n + candidates), no Python loop over samples), which makes the
change-point search of :mod:`softcontact.estimate.detect` cheap on long logs.

Pure numpy; arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from softcontact.signal.dynamics import first_order_lag_adjoint
from softcontact.signal.noise import median, noise_sd

__all__ = [
    "HingeFit",
    "KinkFit",
    "LineFit",
    "autocorrelation_inflation",
    "hinge_scan",
    "hinge_scans",
    "kink_fit",
    "line_fit",
    "noise_sd",
    "slope_sd_lagged",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class HingeFit:
    """Per-candidate hinge fits (all arrays of the candidates' shape)."""

    value: FloatArray  # fitted y at the break
    slope_pre: FloatArray
    slope_post: FloatArray
    rss: FloatArray
    n: IntArray
    #: With the residual variance of each fit; None when not asked for (``variances``).
    var_slope_pre: FloatArray | None
    var_slope_post: FloatArray | None


@dataclass(frozen=True)
class LineFit:
    intercept: float  # y at x = x0
    slope: float
    slope_sd: float
    residual_sd: float
    n: int


def _cumsums(x: FloatArray, y: FloatArray) -> FloatArray:
    """(B, 6, n + 1) running sums of 1, x, x², y, x·y, y² from 0 of B series (x, y: (B, n)):
    one stacked accumulate, each row summed in order as a cumsum of it alone; the count exact
    as an arange."""
    b, n = x.shape
    out = np.empty((b, 6, n + 1))
    out[:, :, 0] = 0.0
    out[:, 0, 1:] = np.arange(1, n + 1)
    terms = out[:, 1:, 1:]
    terms[:, 0] = x
    np.multiply(x, x, out=terms[:, 1])
    terms[:, 2] = y
    np.multiply(x, y, out=terms[:, 3])
    np.multiply(y, y, out=terms[:, 4])
    np.cumsum(terms, axis=2, out=terms)
    return out


def hinge_scan(x: FloatArray, y: FloatArray, k: IntArray, lo: IntArray, hi: IntArray) -> HingeFit:
    """Fit a continuous hinge at each candidate break ``k`` over samples ``lo ≤ i < hi``.

    Samples ``lo..k`` form the first segment and ``k+1..hi−1`` the second. ``x`` and ``y``
    are 1-D of equal length; ``k``, ``lo``, ``hi`` integer arrays of one shape. Candidates
    with fewer than 3 samples on either side get ``rss = inf``.
    """
    return hinge_scans([(x, y)], k, lo, hi)[0]


def hinge_scans(
    series: list[tuple[FloatArray, FloatArray]],
    k: IntArray,
    lo: IntArray | None = None,
    hi: IntArray | None = None,
    *,
    variances: bool = True,
) -> list[HingeFit]:
    """:func:`hinge_scan` of several (x, y) series of one length at the same candidates,
    computed together: the same numbers, with one array operation for all series where
    :func:`hinge_scan` would take one each (a few hundred candidates cost more in calls
    than in arithmetic). ``lo`` and ``hi`` None: every candidate's window is the whole
    series. ``variances=False`` leaves the slopes' variances out (None)."""
    xs = np.stack([np.asarray(x, dtype=float) for x, _ in series])
    ys = np.stack([np.asarray(y, dtype=float) for _, y in series])
    # Centre for numerical stability of the cumulative sums (each row's mean is the one of
    # the row alone).
    x0 = xs.mean(axis=1) if xs.shape[1] else np.zeros(len(series))
    y0 = ys.mean(axis=1) if ys.shape[1] else np.zeros(len(series))
    xc = xs - x0[:, None]
    C = _cumsums(xc, ys - y0[:, None])
    k = np.asarray(k, dtype=np.int64)
    # pre: lo..k -> [lo, k+1); post: k+1..hi-1 -> [k+1, hi). Both parts at once:
    # (B, 2, 6, K) for B series.
    at_k = C[:, :, k + 1]
    S = np.empty((len(series), 2, 6, k.size))
    if lo is None and hi is None:
        S[:, 0] = at_k  # the sums from sample 0 are the running sums themselves
        np.subtract(C[:, :, -1:], at_k, out=S[:, 1])
    else:
        lo = np.zeros_like(k) if lo is None else np.asarray(lo, dtype=np.int64)
        hi = np.full_like(k, xs.shape[1]) if hi is None else np.asarray(hi, dtype=np.int64)
        np.subtract(at_k, C[:, :, lo], out=S[:, 0])
        np.subtract(C[:, :, hi], at_k, out=S[:, 1])
    return _hinge_solve(S, xc[:, k][:, None], y0, variances)


def _hinge_solve(S: FloatArray, xk: FloatArray, y0: FloatArray, variances: bool) -> list[HingeFit]:
    """The hinges of :func:`hinge_scans` from the (B, 2, 6, K) sums of 1, x, x², y, x·y, y²
    over each candidate's two parts, x_k the (B, 1, K) breaks, y0 the series' centres."""
    # Sums of d = x − x_k, d², d·y over each part.
    n0, s1, s2, sy, sxy, syy = (S[:, :, j] for j in range(6))
    d1 = s1 - xk * n0
    d2 = s2 - 2.0 * xk * s1 + xk * xk * n0
    dy = sxy - xk * sy
    pn, qn, pd1, qd1, pd2, qd2 = n0[:, 0], n0[:, 1], d1[:, 0], d1[:, 1], d2[:, 0], d2[:, 1]
    py, qy, pdy, qdy, pyy, qyy = sy[:, 0], sy[:, 1], dy[:, 0], dy[:, 1], syy[:, 0], syy[:, 1]
    n = pn + qn
    # Symmetric 3×3 normal equations [[a, b, c], [b, d, e], [c, e, e]] (note A22 = A12 = Σd²
    # over the post part), solved in closed form by cofactors: batched np.linalg is slow for
    # many tiny systems.
    a11, a12, a13 = n, pd1 + qd1, qd1
    a22, a23, a33 = pd2 + qd2, qd2, qd2
    c11 = a22 * a33 - a23 * a23
    c12 = a13 * a23 - a12 * a33
    c13 = a12 * a23 - a13 * a22
    c22 = a11 * a33 - a13 * a13
    c23 = a12 * a13 - a11 * a23
    c33 = a11 * a22 - a12 * a12
    det = a11 * c11 + a12 * c12 + a13 * c13
    ok = (pn >= 3) & (qn >= 3)
    scale = np.maximum(np.abs(a11 * a22 * a33), 1e-300)
    good = ok & (np.abs(det) > 1e-12 * scale)
    inv_det = np.where(good, 1.0 / np.where(good, det, 1.0), 0.0)
    b1, b2, b3 = py + qy, pdy + qdy, qdy
    beta1 = (c11 * b1 + c12 * b2 + c13 * b3) * inv_det
    beta2 = (c12 * b1 + c22 * b2 + c23 * b3) * inv_det
    beta3 = (c13 * b1 + c23 * b2 + c33 * b3) * inv_det
    rss = (pyy + qyy) - (beta1 * b1 + beta2 * b2 + beta3 * b3)
    rss = np.where(good, np.maximum(rss, 0.0), np.inf)
    var_pre = var_post = [None] * S.shape[0]
    if variances:
        s2 = np.where(good, rss / np.maximum(n - 3, 1), np.inf)
        # Var(β2 + β3) = σ² (inv22 + 2 inv23 + inv33); Var(β2) = σ² inv22.
        with np.errstate(invalid="ignore"):
            var_post = np.where(good, s2 * (c22 + 2.0 * c23 + c33) * inv_det, np.inf)
            var_pre = np.where(good, s2 * c22 * inv_det, np.inf)
    slope_post = beta2 + beta3
    counts = n.astype(np.int64)
    return [
        HingeFit(
            value=beta1[b] + y0[b],
            slope_pre=beta2[b],
            slope_post=slope_post[b],
            rss=rss[b],
            n=counts[b],
            var_slope_pre=var_pre[b],
            var_slope_post=var_post[b],
        )
        for b in range(S.shape[0])
    ]


def line_fit(x: FloatArray, y: FloatArray, *, x0: float = 0.0, robust: bool = True) -> LineFit:
    """Least-squares line y = a + s·(x − x0), with one Huber reweighting when ``robust``.

    The slope's SD is the usual (XᵀWX)⁻¹ σ² with σ from the weighted residuals.
    """
    x = np.asarray(x, dtype=float) - x0
    y = np.asarray(y, dtype=float)
    n = x.size
    nan = float("nan")
    if n < 3:
        return LineFit(nan, nan, nan, nan, n)
    w = np.ones(n)
    for it in range(2 if robust else 1):
        sw = float(w.sum()) if it else float(n)  # a sum of n ones is n exactly
        xm = float(w @ x) / sw
        ym = float(w @ y) / sw
        dx = x - xm
        sxx = float(w @ (dx * dx))
        if sxx <= 0:
            return LineFit(ym, nan, nan, nan, n)
        s = float(w @ (dx * (y - ym))) / sxx
        a = ym - s * xm
        r = y - a - s * x
        if it == 0 and robust:
            # Huber weights with the residuals' MAD as scale (residuals of a LS fit have
            # zero mean, so the MAD about zero is enough).
            ar = np.abs(r)
            scale = 1.4826 * median(ar) or float(np.std(r)) or 1e-12
            w = np.minimum(1.0, 1.345 * scale / np.maximum(ar, 1e-300))
    sigma = float(np.sqrt(float(w @ (r * r)) / max(float(w.sum()) - 2.0, 1.0)))
    slope_sd = sigma / np.sqrt(sxx) * autocorrelation_inflation(r)
    return LineFit(float(a), float(s), slope_sd, sigma, n)


def autocorrelation_inflation(r: FloatArray) -> float:
    """Factor by which a least-squares SD computed for white residuals understates the SD
    when the residuals ``r`` (in sample order) are AR(1)-correlated: √((1 + ρ)/(1 − ρ)),
    ρ their lag-1 autocorrelation (clipped to 0.98). Lagged or coloured noise (the finger's
    lag filter, a current loop's own dynamics) makes ρ > 0. A ρ within two standard errors
    (2/√n) of zero is taken as white noise: inflating by it would only add noise."""
    r = np.asarray(r, dtype=float)
    if r.size < 8:
        return 1.0
    rc = r - r.sum() / r.size  # r.mean(), the same number without its call overhead
    den = float(rc @ rc)
    if den <= 0:
        return 1.0
    rho = min(float(rc[1:] @ rc[:-1]) / den, 0.98)
    if rho <= 2.0 / np.sqrt(r.size):
        return 1.0
    return float(np.sqrt((1.0 + rho) / (1.0 - rho)))


def slope_sd_lagged(
    x: FloatArray, idx: IntArray, *, sigma: float, step_s: float, tau_s: float
) -> float:
    """SD of the least-squares slope of y on ``x`` when y is a signal with white noise of SD
    ``sigma`` passed through the first-order lag τ, and the fit uses the samples ``idx``
    (increasing indices into the signal's uniform grid of step ``step_s``).

    The slope is wᵀy with w = (x − x̄)/Sxx; its SD is σ·‖Lᵀw‖ (the lag's adjoint,
    :func:`softcontact.signal.dynamics.first_order_lag_adjoint`), exact for the lag's
    correlation however few correlation times the window spans, where a correlation
    estimated from the fit's own residuals falls short. τ = 0: σ/√Sxx.
    """
    x = np.asarray(x, dtype=float)
    idx = np.asarray(idx, dtype=np.int64)
    if x.size < 3 or not sigma > 0:
        return float("nan")
    dx = x - x.sum() / x.size  # x.mean()
    sxx = float(dx @ dx)
    if sxx <= 0:
        return float("nan")
    if tau_s <= 0:
        return float(sigma / np.sqrt(sxx))
    # The adjoint spreads w backwards in time; 20 τ before the window it is e⁻²⁰ of itself.
    lo = max(int(idx[0]) - int(np.ceil(20.0 * tau_s / step_s)), 0)
    wf = np.zeros(int(idx[-1]) - lo + 1)
    wf[idx - lo] = dx / sxx
    z = first_order_lag_adjoint(wf, step_s=step_s, tau_s=tau_s)
    return float(sigma * np.sqrt(z @ z))


@dataclass(frozen=True)
class KinkFit:
    """A line before x0 joined continuously to a parabola after it (see :func:`kink_fit`)."""

    value: float  # y at x0
    slope_pre: float
    slope_pre_sd: float
    slope_post: float  # tangent slope just after x0
    slope_post_sd: float
    curvature: float  # b of b·(x − x0)² after x0
    residual_sd: float
    n: int


def kink_fit(
    x: FloatArray, y: FloatArray, *, x0: float, robust: bool = True, curved: bool = True
) -> KinkFit:
    """Fit y = a + s·d for d < 0 and y = a + k·d + b·d² for d ≥ 0, d = x − x0.

    The post-contact tangent k is the slope *at* x0, free of the bias a straight line over
    a finite window picks up when the stiffness keeps rising after contact; continuity at
    x0 lets the well-sampled pre-contact line pin the value there. ``curved=False`` drops
    the b term (a continuous two-segment line). Huber-reweighted when ``robust``.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    d = x - x0
    post = d >= 0
    cols = [np.ones_like(d), np.where(post, 0.0, d), np.where(post, d, 0.0)]
    if curved:
        cols.append(np.where(post, d * d, 0.0))
    A = np.column_stack(cols)
    n, p = A.shape
    nan = float("nan")
    if n < p + 3 or post.sum() < p or (~post).sum() < 3:
        return KinkFit(nan, nan, nan, nan, nan, nan, nan, n)
    w = np.ones(n)
    for _ in range(3 if robust else 1):
        sw = np.sqrt(w)
        coef, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        r = y - A @ coef
        if not robust:
            break
        scale = 1.4826 * median(np.abs(r - median(r))) or float(np.std(r)) or 1e-12
        u = np.abs(r) / (1.345 * scale)
        w = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-12))
    sigma2 = float((w * r**2).sum() / max(w.sum() - p, 1.0))
    try:
        cov = sigma2 * np.linalg.inv((A * w[:, None]).T @ A)
    except np.linalg.LinAlgError:
        return KinkFit(nan, nan, nan, nan, nan, nan, nan, n)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0)) * autocorrelation_inflation(r)
    return KinkFit(
        value=float(coef[0]),
        slope_pre=float(coef[1]),
        slope_pre_sd=float(sd[1]),
        slope_post=float(coef[2]),
        slope_post_sd=float(sd[2]),
        curvature=float(coef[3]) if curved else 0.0,
        residual_sd=float(np.sqrt(sigma2)),
        n=n,
    )
