"""The cheap causal stiffness-jump detector that triggers the offline steps online.

Contact makes the system stiffness dT_a/dθ_a jump (docs/model.md §7): under a current ramp
the torque keeps rising while the finger slows down, under a position servo the finger keeps
its speed while the torque rises faster. On a grid of sample indices (every ``grid_s``) two
tests run:

- **slowing** (the encoder: a current ramp), on the raw encoder angle (it knows θ_a to a
  count; a causal filter would delay it): the speed over the last ``speed_window_s`` (or
  half the finger's lag, if longer) is below the ``pre_window_s`` before's over
  ``speed_drop`` but above ``min_speed_fraction`` of it (a pause, a hold, a stall or a
  reversal brings it to zero or below instead), and at least ``steady`` × its speed over
  the window before when the finger has a lag (a lagged finger creeping to a stop after the
  drive stopped slows on and on); it must hold for ``persist_s``, the pre-window (ending
  ``post_window_s`` before) lie where every joint turns and the motor turn forward
  throughout;
- **hinge** (the current: any drive, a position servo's only sign): the sequential
  likelihood-ratio test of :mod:`softcontact.online.hinge` on the raw samples, T_a rising
  above the line T_a(θ_a) of up to ``reference_s`` before, its threshold set by the
  false-alarm rate ``false_alarm_per_s`` under the noise the reference shows; it must hold
  at ``hinge_persist`` successive grid points.

The detector only decides when to look: the contact instant, K_c and the class come from the
offline estimator's steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softcontact.estimate.detect import EstimatorContext
from softcontact.online.buffer import SampleBuffer
from softcontact.online.hinge import HingeScan, hinge_colour, hinge_z, threshold_z

__all__ = ["DetectorSettings", "Stiffening"]


@dataclass(frozen=True)
class DetectorSettings:
    """Windows (s) and thresholds of :class:`Stiffening`."""

    grid_s: float = 0.005
    pre_window_s: float = 0.15
    #: The slowing test's pre-window ends this long before the grid point.
    post_window_s: float = 0.1
    speed_window_s: float = 0.01
    persist_s: float = 0.02
    speed_drop: float = 1.4
    #: For a lagged finger (``finger.lag_time_constant_s`` > 0) the slower speed must hold:
    #: at least this fraction of the speed just before (a finger without lag stops at once).
    steady: float = 0.7
    min_speed_fraction: float = 0.025
    #: The hinge test's longest reference line (s) and its shortest.
    reference_s: float = 2.0
    reference_min_s: float = 0.15
    #: The longest span after the reference a hinge is sought in (s): longer than the
    #: weakest contact (MCP, 1.76×) takes to become significant in 5 mA of noise.
    hinge_window_s: float = 0.4
    #: The shortest span after a candidate change point (s).
    hinge_min_post_s: float = 0.02
    #: False alarms per second of closing tested, under noise alone.
    false_alarm_per_s: float = 1e-3
    #: Effectively independent tests per second of the scan (its maximum under white noise
    #: exceeds z as often as this many independent z-tests would; measured, docs/online.md).
    tests_per_s: float = 1000.0
    #: The slope after over before the hinge must be at least this (model: ≥ 1.76).
    hinge_min_ratio: float = 1.3
    #: Successive grid points the hinge test must pass at.
    hinge_persist: int = 2


def _slope(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of y on x and its standard error."""
    n = x.size
    # x.sum() / n is x.mean() to the bit (the same sum and division), without its overhead:
    # the detector takes four slopes a grid point.
    xm = x - x.sum() / n
    sxx = float(xm @ xm)
    if sxx <= 0:
        return math.nan, math.inf
    ym = y - y.sum() / n
    b = float(xm @ ym) / sxx
    rss = float(ym @ ym) - b * b * sxx
    return b, math.sqrt(max(rss, 0.0) / max(n - 2, 1) / sxx)


class Stiffening:
    """The detector of one finger's stream (sample step ``step_s``)."""

    def __init__(self, s: DetectorSettings, step_s: float, ctx: EstimatorContext) -> None:
        self.s = s
        dt = step_s if step_s > 0 else 1e-3
        self.grid = max(1, round(s.grid_s / dt))
        self.n_pre = max(8, round(s.pre_window_s / dt))
        self.n_post = max(4, round(s.post_window_s / dt))
        # A lagged finger creeping to a stop slows by e^(−w/τ) over a window w: at least half
        # its lag, so that the creep fails ``steady`` (e^(−1/2) < 0.7) whatever the lag.
        self.n_speed = max(3, round(max(s.speed_window_s, 0.5 * ctx.lag_s) / dt))
        self.needed = max(1, math.ceil(s.persist_s / (self.grid * dt)))
        g = self.grid * dt  # the grid step (s)
        self.ref_max = max(2, round(s.reference_s / g))
        self.ref_min = max(2, round(s.reference_min_s / g))
        self.window = max(1, round(s.hinge_window_s / g))
        self.min_post = max(1, round(s.hinge_min_post_s / g))
        self.z = threshold_z(s.false_alarm_per_s, s.tests_per_s)
        self.theta_region = ctx.theta_break_rad + 0.03
        self.v_min = 5.0 * ctx.moving_velocity_rad_s
        self.theta_per_motor = ctx.theta_per_motor_rad
        self.steady = s.steady if ctx.lag_s > 0 else 0.0
        self.hinge = HingeScan()
        self.start = 0
        self.passed = self.hinge_passed = 0
        self._onset = 0
        #: The last test passed: ``slowing`` or ``hinge``.
        self.reason = ""

    def reset(self, start: int) -> None:
        """A new closing whose segment starts at sample ``start``."""
        self.start = start
        self.passed = self.hinge_passed = 0
        self.hinge.reset()

    def onset(self, i: int) -> int:
        """Where the stiffening seen at ``i`` began, roughly (a hint for the refinement)."""
        if self.reason == "hinge":
            return self._onset
        # The slowing began within the speed window before the first grid point that passed.
        return i - (self.needed - 1) * self.grid - self.n_speed

    def at(
        self, buf: SampleBuffer, i: int, th: float, th_raw: float, ta_raw: float, d: int
    ) -> bool:
        """Whether the detector confirms a stiffening at sample ``i`` (filtered θ_a ``th``,
        raw θ_a and T_a, direction ``d``)."""
        h = self.hinge
        h.add(th_raw, ta_raw, d == 1 and th >= self.theta_region)
        if i % self.grid:
            return False
        h.mark(i, th_raw)
        if h.size > 4 * (self.ref_max + self.window):
            h.trim(2 * (self.ref_max + self.window))
        if self._hinge():
            self.reason = "hinge"
            return True
        lo = i + 1 - self.n_pre - self.n_post
        if lo < max(self.start, buf.start):
            return False
        ok = self._slowing(buf, lo, i + 1)
        self.passed = self.passed + 1 if ok else 0
        if ok:
            self.reason = "slowing"
        return self.passed >= self.needed

    def _hinge(self) -> bool:
        """The hinge test at the grid point just marked, held for ``hinge_persist``."""
        h = self.hinge
        hi = h.size - 1
        r0 = max(h.clean, hi - self.window - self.ref_max)
        mid = max(hi - self.window, r0 + self.ref_min)  # the first candidate
        ok = False
        if hi - mid >= self.min_post:
            z, k, excess = hinge_z(h.p, r0, mid, hi, self.min_post)
            ok = z >= self.z and excess >= self.s.hinge_min_ratio - 1.0
            # Coloured noise only lowers z: checked where white noise would pass.
            ok = ok and z / math.sqrt(hinge_colour(h.p, r0, mid)) >= self.z
            if ok:
                self._onset = int(h.index[k])
        self.hinge_passed = self.hinge_passed + 1 if ok else 0
        return self.hinge_passed >= self.s.hinge_persist

    def _slowing(self, buf: SampleBuffer, lo: int, hi: int) -> bool:
        """θ_a slows to a steady lower speed after a pre-window of forward motion."""
        mid = hi - self.n_post
        th_pre = buf.view("th", lo, mid)
        if th_pre[0] < self.theta_region or not (buf.view("dir", lo, mid) == 1).all():
            return False
        t = buf.view("t", lo, hi)
        t = t - t[-1]
        # The raw encoder: it knows θ_a to a count, and the causal filter would delay it.
        th = buf.view("phi", lo, hi) * self.theta_per_motor
        n = self.n_pre
        v_pre, _ = _slope(t[:n], th[:n])
        r_pre, _ = _slope(t[:n], buf.view("ta", lo, lo + n))
        if not (v_pre > self.v_min and r_pre > 0):
            return False
        s = self.s
        ns = self.n_speed
        v_now, _ = _slope(t[-ns:], th[-ns:])
        if not v_pre * s.min_speed_fraction < v_now < v_pre / s.speed_drop:
            return False
        # A steady slower speed, not one still decaying (a lagged finger creeping to a stop
        # after the drive stopped).
        if self.steady <= 0:
            return True
        v_before, _ = _slope(t[-2 * ns : -ns], th[-2 * ns : -ns])
        return v_now >= self.steady * v_before
