"""The online trigger's sequential hinge test: T_a rising above the preshaping line T_a(θ_a).

Contact makes dT_a/dθ_a jump (docs/model.md §7) whatever the drive does; the current's noise
enters T_a, while the encoder knows θ_a to a count. So the test is on the raw (unfiltered)
samples, T_a regressed on θ_a: a causal filter's group delay would add straight to the
latency, and the raw current's noise is white, so its model is one number, estimated from
the data.

At a grid point n the reference is the line T_a = a + b·θ_a fitted over up to
``reference_s`` where every joint turned and the motor turned forward throughout; the test
window is what came after it, at most ``window_s``. For every candidate change point k in
the window (a grid point) the excess e = T_a − (a + b·θ_a) after k is regressed on
u = θ_a − θ_a(k) through the origin: the generalised likelihood ratio of a hinge at k with
an unknown slope excess δ against none is z_k²/2,

    z_k = Σ u·e / (σ·√(Σu² + (Σu)²/N + (Σu·(θ_a − θ̄_a))²/S_θθ)),

the last two terms the reference line's own uncertainty (N samples, spread S_θθ). σ² is the
per-sample noise variance of the reference residuals; where they are correlated (coloured
current noise, a current loop's dynamics) it is raised to the long-run variance that their
5-ms block means show (an AR(1) of the blocks). The test passes when max_k z_k exceeds the
threshold of :func:`threshold_z` and the slope excess δ̂ = Σu·e/Σu² at that k is at least
``min_ratio`` − 1 times b (the model's smallest jump is 1.76×: a gentle curvature of a real
free curve is no contact, however long the window that makes it significant).

Every sum comes from prefix sums kept at the grid points, so a test costs a few array
operations over the window's grid points whatever the reference's length.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from softcontact.estimate.fitting import autocorrelation_inflation

__all__ = ["HingeScan", "hinge_colour", "hinge_z", "threshold_z"]

#: Prefix-sum rows: count, Σθ, ΣT, Σθ², ΣθT, ΣT², and θ_a at the grid point itself.
_N, _X, _Y, _XX, _XY, _YY, _X0 = range(7)


def threshold_z(false_alarm_per_s: float, tests_per_s: float) -> float:
    """The one-sided z that the maximum of a scan of ``tests_per_s`` effectively independent
    z-tests a second exceeds ``false_alarm_per_s`` times a second under noise alone
    (Bonferroni over the independent tests)."""
    return NormalDist().inv_cdf(1.0 - false_alarm_per_s / tests_per_s)


def _reference(p: np.ndarray, r0: int, mid: int) -> tuple[float, ...] | None:
    """The reference line over the grid intervals [r0, mid): (θ̄, T̄, b, S_θθ, N, σ²) with
    σ² the white-noise variance of its residuals."""
    n, sx, sy, sxx, sxy, syy = (p[:6, mid] - p[:6, r0]).tolist()
    if n < 8:
        return None
    xm, ym = sx / n, sy / n
    cxx = sxx - sx * xm
    if not cxx > 0:
        return None
    cxy = sxy - sx * ym
    b = cxy / cxx
    rss = syy - sy * ym - b * cxy
    return xm, ym, b, cxx, n, max(rss, 0.0) / (n - 2.0)


def hinge_colour(p: np.ndarray, r0: int, mid: int) -> float:
    """How much the reference residuals' long-run variance exceeds their white-noise one
    (≥ 1): the variance of their grid-interval means, raised by those means' AR(1)
    inflation (coloured noise), over the white per-sample variance."""
    ref = _reference(p, r0, mid)
    if ref is None or mid - r0 < 8:
        return 1.0
    xm, ym, b, _, _, var = ref
    blk = np.diff(p[:3, r0 : mid + 1], axis=1)
    r = (blk[_Y] - blk[_N] * ym - b * (blk[_X] - blk[_N] * xm)) / blk[_N]
    long_run = float(r.var()) * float(blk[_N].mean()) * autocorrelation_inflation(r) ** 2
    return max(1.0, long_run / var) if var > 0 else 1.0


def hinge_z(p: np.ndarray, r0: int, lo: int, hi: int, min_post: int) -> tuple[float, int, float]:
    """The hinge scan at grid point ``hi`` over the prefix sums ``p`` (rows ``_N``..``_X0``,
    one column per grid point): for each candidate k in [lo, hi − min_post] the reference
    line over [r0, k) and its white-noise variance. Returns (max z, its k, the slope excess
    δ̂ there over the reference slope b); (−inf, −1, nan) where there is nothing to test."""
    if hi - min_post < lo or lo - r0 < 4:
        return -math.inf, -1, math.nan
    ks = slice(lo, hi - min_post + 1)
    q = p[:6, ks] - p[:6, r0 : r0 + 1]  # the reference [r0, k): N, Σθ, ΣT, Σθ², ΣθT, ΣT²
    n_ref = q[_N]
    xm, ym = q[_X] / n_ref, q[_Y] / n_ref
    cxx = q[_XX] - q[_X] * xm
    cxy = q[_XY] - q[_X] * ym
    b = cxy / cxx
    var = (q[_YY] - q[_Y] * ym - b * cxy) / (n_ref - 2.0)
    d = p[:5, hi : hi + 1] - p[:5, ks]  # the sums after each candidate: m, Σθ, ΣT, Σθ², ΣθT
    m, sx, sy, sxx, sxy = d
    xk = p[_X0, ks]
    # Σe and Σθ·e of the excess e = T − T̄ − b(θ − θ̄) after k.
    a0 = b * xm - ym
    se = sy + m * a0 - b * sx
    sxe = sxy + sx * a0 - b * sxx
    su = sx - m * xk  # Σu, u = θ − θ_k
    s2 = sxx - xk * (sx + su)  # Σu²
    s1 = sxe - xk * se  # Σu·e
    sux = sxx - xk * sx - xm * su  # Σu·(θ − θ̄)
    # θ_a must have moved after k (u's RMS over a micro-radian; else a rounding residue).
    ok = (s2 > 1e-12 * m) & (var > 0) & (cxx > 0) & (b > 0)
    den = np.where(ok, var * (s2 + su * su / n_ref + sux * sux / cxx), 1.0)
    z = np.where(ok, s1 / np.sqrt(den), -np.inf)
    j = int(np.argmax(z))
    if not math.isfinite(z[j]):
        return -math.inf, -1, math.nan
    return float(z[j]), lo + j, float(s1[j] / s2[j] / b[j])


class HingeScan:
    """Prefix sums of raw (θ_a, T_a) at the grid points of one closing, and where the span
    in which every joint turned and the motor turned forward began."""

    def __init__(self) -> None:
        self.p = np.zeros((7, 256))
        self.size = 0  # grid points stored
        self.index = np.zeros(256, dtype=np.int64)  # their sample indices
        self.clean = 0  # first grid point of the clean span
        self._dirty = False
        self._acc = [0.0] * 6

    def reset(self) -> None:
        self.size = 0
        self.clean = 0
        self._dirty = False
        self._acc = [0.0] * 6

    def add(self, x: float, y: float, ok: bool) -> None:
        """One sample: raw θ_a, raw T_a, whether it lies in the clean span."""
        a = self._acc
        a[0] += 1.0
        a[1] += x
        a[2] += y
        a[3] += x * x
        a[4] += x * y
        a[5] += y * y
        if not ok:
            self._dirty = True

    def mark(self, i: int, x: float) -> None:
        """Sample ``i`` (with raw θ_a ``x``, already added) is a grid point."""
        if self.size >= self.p.shape[1]:
            self.p = np.concatenate([self.p, np.zeros_like(self.p)], axis=1)
            self.index = np.concatenate([self.index, np.zeros_like(self.index)])
        j = self.size
        self.p[:6, j] = self._acc
        self.p[_X0, j] = x
        self.index[j] = i
        self.size = j + 1
        if self._dirty:
            self.clean = j
            self._dirty = False

    def trim(self, keep: int) -> None:
        """Forget all but the last ``keep`` grid points (the prefix sums stay valid)."""
        cut = self.size - keep
        if cut <= 0:
            return
        self.p[:, :keep] = self.p[:, cut : self.size]
        self.index[:keep] = self.index[cut : self.size]
        self.size = keep
        self.clean = max(self.clean - cut, 0)
