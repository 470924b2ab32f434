"""The cheap causal stiffness-jump detector that triggers the offline steps online.

Contact makes the system stiffness dT_a/dθ_a jump (docs/model.md §7): under a current ramp
the torque keeps rising while the finger slows down, under a position servo the finger keeps
its speed while the torque rises faster. On a grid of sample indices (every ``grid_s``) the
detector compares, in the causally filtered signals, a pre-window of ``pre_window_s`` with
what came after it:

- **the finger slows and keeps moving**: θ_a's speed over the last ``speed_window_s`` is
  below the pre-window's over ``speed_drop`` but above ``min_speed_fraction`` of it (a
  pause, a hold, a stall or a reversal brings it to zero or below instead), and at least
  ``steady`` × its speed over the window before when the finger has a lag (a lagged finger
  creeping to a stop after the drive stopped slows on and on);
- **the torque rises faster at the same speed**: over the last ``post_window_s`` the
  finger keeps its speed, the motor turns forward throughout, and T_a's slope, less ``z``
  standard errors, exceeds ``stiffening`` × the pre-window's, or T_a lies on average
  ``z_departure`` standard errors above the line T_a(θ_a) of up to ``reference_s`` before
  the post-window (a longer reference than the slopes', so that a gentle stiffening is
  seen before the reference slides over it).

Either must hold at every grid point for ``persist_s``; the pre-window must lie where every
joint turns and the motor moves forward throughout. The detector only decides when to look:
the contact instant, K_c and the class come from the offline estimator's steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softcontact.estimate.detect import EstimatorContext
from softcontact.online.buffer import SampleBuffer

__all__ = ["DetectorSettings", "Stiffening"]


@dataclass(frozen=True)
class DetectorSettings:
    """Windows (s) and thresholds of :class:`Stiffening`."""

    grid_s: float = 0.005
    pre_window_s: float = 0.15
    post_window_s: float = 0.1
    speed_window_s: float = 0.01
    persist_s: float = 0.03
    speed_drop: float = 1.4
    #: For a lagged finger (``finger.lag_time_constant_s`` > 0) the slower speed must hold:
    #: at least this fraction of the speed just before (a finger without lag stops at once).
    steady: float = 0.7
    min_speed_fraction: float = 0.025
    stiffening: float = 1.5
    z: float = 3.0
    z_departure: float = 4.0
    #: The longest reference line of the departure test (s).
    reference_s: float = 1.0


def _slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y on x and its standard error."""
    xm = x - x.mean()
    sxx = float(xm @ xm)
    if sxx <= 0:
        return math.nan, math.inf
    ym = y - y.mean()
    b = float(xm @ ym) / sxx
    n = x.size
    rss = float(ym @ ym) - b * b * sxx
    return b, math.sqrt(max(rss, 0.0) / max(n - 2, 1) / sxx)


class Stiffening:
    """The detector of one finger's stream (sample step ``step_s``)."""

    def __init__(
        self, s: DetectorSettings, step_s: float, ctx: EstimatorContext, cutoff_hz: float
    ) -> None:
        """``cutoff_hz``: the causal filter's (the pipeline's ``ingest.filter_cutoff_hz``);
        the filtered signals are correlated, so slope SEs are inflated by √(fs / (2·f_c))."""
        self.s = s
        dt = step_s if step_s > 0 else 1e-3
        self.grid = max(1, round(s.grid_s / dt))
        self.n_pre = max(8, round(s.pre_window_s / dt))
        self.n_post = max(4, round(s.post_window_s / dt))
        self.n_speed = max(3, round(s.speed_window_s / dt))
        self.n_reference = max(self.n_pre, round(s.reference_s / dt))
        self.needed = max(1, math.ceil(s.persist_s / (self.grid * dt)))
        self.inflation = math.sqrt(max(1.0, 1.0 / (dt * 2.0 * cutoff_hz)))
        self.theta_region = ctx.theta_break_rad + 0.03
        self.v_min = 5.0 * ctx.moving_velocity_rad_s
        self.steady = s.steady if ctx.lag_s > 0 else 0.0
        self.start = 0
        self.passed = 0
        #: The last test passed: ``slowing`` or ``stiffening``.
        self.reason = ""

    def reset(self, start: int) -> None:
        """A new closing whose segment starts at sample ``start``."""
        self.start = start
        self.passed = 0

    def onset(self, i: int) -> int:
        """Where the stiffening seen at ``i`` began, roughly (a hint for the refinement)."""
        return i - self.n_post - self.needed * self.grid

    def at(self, buf: SampleBuffer, i: int) -> bool:
        """Whether the detector confirms a stiffening at sample ``i``."""
        if i % self.grid:
            return False
        lo = i + 1 - self.n_pre - self.n_post
        if lo < max(self.start, buf.start):
            return False
        why = self._evaluate(buf, lo, i + 1)
        self.passed = self.passed + 1 if why else 0
        if why:
            self.reason = why
        return self.passed >= self.needed

    def _evaluate(self, buf: SampleBuffer, lo: int, hi: int) -> str:
        """``slowing`` or ``stiffening`` when the grid point passes, else ""."""
        mid = hi - self.n_post
        th_pre = buf.view("th", lo, mid)
        if th_pre[0] < self.theta_region or not (buf.view("dir", lo, mid) == 1).all():
            return ""
        t = buf.view("t", lo, hi)
        t = t - t[-1]
        th, ta = buf.view("th", lo, hi), buf.view("ta", lo, hi)
        n = self.n_pre
        v_pre, _ = _slope(t[:n], th[:n])
        r_pre, se_pre = _slope(t[:n], ta[:n])
        if not (v_pre > self.v_min and r_pre > 0):
            return ""
        s = self.s
        ns = self.n_speed
        v_now, _ = _slope(t[-ns:], th[-ns:])
        if v_pre * s.min_speed_fraction < v_now < v_pre / s.speed_drop:
            # A steady slower speed, not one still decaying (a lagged finger creeping to a
            # stop after the drive stopped).
            if self.steady <= 0:
                return "slowing"
            v_before, _ = _slope(t[-2 * ns : -ns], th[-2 * ns : -ns])
            if v_now >= self.steady * v_before:
                return "slowing"
        v_post, _ = _slope(t[n:], th[n:])
        # The same speed, and the motor turning forward throughout (a standstill changes the
        # friction current, hence T_a, at a fixed θ_a).
        if not v_post > v_pre / s.speed_drop or not (buf.view("dir", mid, hi) == 1).all():
            return ""
        r_post, se_post = _slope(t[n:], ta[n:])
        # The torque's slope after over before, at the speeds measured: both slopes' errors.
        k = s.stiffening * v_post / v_pre
        se = self.inflation * math.hypot(se_post, k * se_pre)
        if r_post - k * r_pre > s.z * se:
            return "stiffening"
        a = self._reference_start(buf, mid)
        th0, ta0 = buf.view("th", a, mid), buf.view("ta", a, mid)
        return "departure" if self._departure(th0, ta0, th[n:], ta[n:]) else ""

    def _reference_start(self, buf: SampleBuffer, mid: int) -> int:
        """The start of the departure test's reference: up to ``reference_s`` before
        ``mid``, where every joint turns and the motor turned forward throughout."""
        a = max(self.start, buf.start, mid - self.n_reference)
        ok = (buf.view("dir", a, mid) == 1) & (buf.view("th", a, mid) >= self.theta_region)
        bad = np.flatnonzero(~ok)
        return a + int(bad[-1]) + 1 if bad.size else a

    def _departure(
        self, th0: np.ndarray, ta0: np.ndarray, th1: np.ndarray, ta1: np.ndarray
    ) -> bool:
        """Whether T_a after the pre-window lies above the pre-window's line T_a(θ_a) on
        average, by ``z`` standard errors (a stiffening too gentle for the slopes to tell
        within ``post_window_s``: an MCP contact under a servo)."""
        b, _ = _slope(th0, ta0)
        if not b > 0:
            return False
        m0, m1 = float(th0.mean()), float(th1.mean())
        resid = ta0 - ta0.mean() - b * (th0 - m0)
        sd = math.sqrt(float(resid @ resid) / max(th0.size - 2, 1))
        sxx = float((th0 - m0) @ (th0 - m0))
        excess = float(ta1.mean()) - float(ta0.mean()) - b * (m1 - m0)
        se = self.inflation * sd * math.sqrt(1 / th1.size + 1 / th0.size + (m1 - m0) ** 2 / sxx)
        return excess > self.s.z_departure * se
