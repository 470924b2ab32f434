"""Per-sample causal signal conditioning of one finger's stream (pure Python, no numpy).

The same arithmetic as ingest (:mod:`softcontact.signal.actuation`) with a filter that only
looks back: the ingest low-pass (a Butterworth of ``ingest.filter_order`` at
``ingest.filter_cutoff_hz``) run forward once, in its second-order sections, instead of
forward and backward; the velocity as a backward difference; the motion direction with
ingest's dead band and hysteresis; φ_rest the mean filtered motor angle over the initial
rest (the first ``ingest.rest_window_s``, cut short where motion starts); T_a with the
friction current of the direction of motion. The sample rate the filter needs is the median
step of the first :data:`RATE_SAMPLES` samples; those are filtered once it is known.

One sample costs a few microseconds of plain float arithmetic, so a 1-sample ``update`` stays
cheap, and a chunk goes through the very same code sample by sample: the result never
depends on how the stream was cut into chunks.
"""

from __future__ import annotations

import itertools
import statistics
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, sosfilt_zi

from softcontact.config import PipelineConfig
from softcontact.signal.actuation import torque_gain_nmm_per_a

__all__ = ["RATE_SAMPLES", "CausalState", "Conditioned"]

#: Samples whose median step fixes the sample rate of the causal filter.
RATE_SAMPLES = 16


@dataclass(frozen=True)
class Conditioned:
    """One conditioned sample: filtered θ_a (rad), T_a (N·mm), direction (−1/0/+1)."""

    theta_a_rad: float
    ta_nmm: float
    direction: int


class _Sections:
    """A causal IIR filter in second-order sections (direct form II transposed), started
    at rest on its first input."""

    __slots__ = ("coef", "state", "zi")

    def __init__(self, sos: np.ndarray) -> None:
        self.coef = [tuple(float(v) for v in (s[0], s[1], s[2], s[4], s[5])) for s in sos]
        self.zi = [tuple(float(v) for v in z) for z in sosfilt_zi(sos)]
        self.state: list[list[float]] | None = None

    def __call__(self, x: float) -> float:
        st = self.state
        if st is None:
            st = self.state = [[z0 * x, z1 * x] for z0, z1 in self.zi]
        for (b0, b1, b2, a1, a2), z in zip(self.coef, st, strict=True):
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        return x


class CausalState:
    """The causal conditioning of one finger's stream, one sample at a time."""

    def __init__(self, cfg: PipelineConfig) -> None:
        ing, act = cfg.ingest, cfg.actuator
        r1 = cfg.finger.joints[0].moment_arm_mm
        self._cfg = cfg
        self.theta_per_motor_rad = act.spool_radius_mm / (act.gear_ratio * r1)
        self.gain = torque_gain_nmm_per_a(
            gear_ratio=act.gear_ratio,
            efficiency=act.efficiency,
            torque_constant_mnm_per_a=act.torque_constant_mnm_per_a,
            r1_mm=r1,
            spool_radius_mm=act.spool_radius_mm,
        )
        self.i_close = act.friction_current_a
        self.i_open = act.opening_friction_current_a
        self.v_hi = ing.rest_velocity_rad_s
        self.v_lo = 0.5 * ing.rest_velocity_rad_s
        self.rest_window_s = ing.rest_window_s
        self.step_s = float("nan")
        self._pending: list[tuple[float, float, float]] | None = []
        self._fcur: _Sections | None = None
        self._fpos: _Sections | None = None
        self._prev_t = self._prev_th = float("nan")
        self._dir = 0
        self._t0 = float("nan")
        self._rest_sum = 0.0
        self._rest_n = 0
        self.rest_done = False
        self.phi_rest = 0.0

    def _setup(self, pending: list[tuple[float, float, float]]) -> None:
        """Design the filter once the sample rate is known."""
        ts = [p[0] for p in pending]
        self.step_s = statistics.median(b - a for a, b in itertools.pairwise(ts))
        ing = self._cfg.ingest
        fs = 1.0 / self.step_s
        if ing.filter_cutoff_hz < 0.5 * fs:
            sos = butter(ing.filter_order, ing.filter_cutoff_hz, btype="low", fs=fs, output="sos")
            self._fcur, self._fpos = _Sections(sos), _Sections(sos)

    def step(
        self, t: float, cur: float, phi: float
    ) -> list[tuple[float, float, int, float, float]]:
        """Condition one sample; returns the (θ_a, T_a, direction, raw θ_a, raw T_a) of the
        samples completed by it, in order: none while the first :data:`RATE_SAMPLES` samples
        fix the rate, then all of them at once, then one per sample. The raw pair is the same
        conversion of the unfiltered sample."""
        if self._pending is not None:
            self._pending.append((t, cur, phi))
            if len(self._pending) < RATE_SAMPLES:
                return []
            pending, self._pending = self._pending, None
            self._setup(pending)
            return [self._one(*p) for p in pending]
        return [self._one(t, cur, phi)]

    def _one(self, t: float, cur: float, phi: float) -> tuple[float, float, int, float, float]:
        fc = self._fcur(cur) if self._fcur is not None else cur
        fp = self._fpos(phi) if self._fpos is not None else phi
        k = self.theta_per_motor_rad
        th_geo = fp * k
        d = self._dir
        if self._prev_t == self._prev_t:  # not NaN: a previous sample exists
            v = (th_geo - self._prev_th) / (t - self._prev_t)
            if v > self.v_hi:
                d = 1
            elif v < -self.v_hi:
                d = -1
            elif -self.v_lo <= v <= self.v_lo or d * v < 0:
                d = 0
        else:
            self._t0 = t
        self._prev_t, self._prev_th, self._dir = t, th_geo, d
        if not self.rest_done:
            if (d != 0 or t > self._t0 + self.rest_window_s) and self._rest_n:
                self.rest_done = True
            else:
                self._rest_sum += fp
                self._rest_n += 1
            self.phi_rest = self._rest_sum / self._rest_n
        i_f = self.i_close if d > 0 else self.i_open
        g, r = self.gain, self.phi_rest
        return (fp - r) * k, g * (fc - i_f * d), d, (phi - r) * k, g * (cur - i_f * d)
