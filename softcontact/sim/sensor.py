"""Actuator and sensor model: what the servo controller logs (the inverse of docs/model.md §2).

The motor (torque constant k_M in mN·m/A = N·mm/A) drives the tendon spool of radius r_s
through a gearhead of ratio N and efficiency η; the actuator is referred to the MCP pulley of
radius r_1 (T_a = T·r_1, θ_a = l / r_1). So, with a friction current i_f opposing the motor's
motion,

    i = T_a·r_s / (r_1·N·η·k_M) + i_f·sgn(φ̇),        φ = θ_a·N·(r_1/r_s) + φ_0,

which docs/model.md §2 inverts as T_a = N·η·k_M·(i − i_f·sgn φ̇)·(r_1/r_s) and
θ_a = ((φ − φ_rest)/N)·(r_s/r_1). The sign is the drive's smooth friction sign (0 at rest).
The logged current adds Gaussian noise and is quantised to the ADC step; the logged angle is
quantised to the position sensor's counts per motor revolution, with an arbitrary zero φ_0.
Sample times are uniform at the sample rate plus optional Gaussian jitter (clipped so the
order never changes), on an arbitrary clock origin.

Every constant comes from the pipeline file (``[actuator]``, ``[simulate]``). Pure numpy
with an explicit ``numpy.random.Generator``; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softcontact.signal.actuation import torque_gain_nmm_per_a

if TYPE_CHECKING:  # pragma: no cover
    from softcontact.config import PipelineConfig

__all__ = [
    "SensorModel",
    "motor_angle_rad",
    "motor_current_a",
    "ou_noise",
    "quantise",
    "sample_times",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorModel:
    """Constants of the actuator and its sensors.

    Attributes
    ----------
    gear_ratio : N.
    efficiency : η.
    torque_constant_nmm_per_a : k_M in N·mm/A (numerically mN·m/A).
    friction_current_a : i_f, A.
    spool_radius_mm : r_s.
    pulley_radius_mm : r_1, the first joint's moment arm.
    counts_per_rev : position sensor counts per motor revolution.
    current_noise_a : SD of the Gaussian current noise, A.
    adc_step_a : current quantisation step, A (0: none).
    current_limit_a : servo current limit, A.
    friction_current_opening_a : i_f while the motor turns backward (opening), A (None:
        ``friction_current_a``).
    coloured_noise_a : SD of an Ornstein–Uhlenbeck (AR(1)) current noise, A (0: none).
    coloured_noise_time_s : its correlation time, s.
    """

    gear_ratio: float
    efficiency: float
    torque_constant_nmm_per_a: float
    friction_current_a: float
    spool_radius_mm: float
    pulley_radius_mm: float
    counts_per_rev: float
    current_noise_a: float
    adc_step_a: float
    current_limit_a: float
    friction_current_opening_a: float | None = None
    coloured_noise_a: float = 0.0
    coloured_noise_time_s: float = 0.05

    @classmethod
    def from_config(cls, cfg: PipelineConfig, *, noise_a: float | None = None) -> SensorModel:
        """The pipeline's actuator and ``[simulate]`` sensor settings; ``noise_a`` overrides
        the current noise SD (A). ``simulate.counts_per_rev`` > 0 overrides the encoder's."""
        a = cfg.actuator
        sim = cfg.simulate
        return cls(
            gear_ratio=a.gear_ratio,
            efficiency=a.efficiency,
            torque_constant_nmm_per_a=a.torque_constant_mnm_per_a,
            friction_current_a=a.friction_current_a,
            spool_radius_mm=a.spool_radius_mm,
            pulley_radius_mm=cfg.finger.joints[0].moment_arm_mm,
            counts_per_rev=sim.counts_per_rev if sim.counts_per_rev > 0 else a.counts_per_rev,
            current_noise_a=cfg.simulate.current_noise_a if noise_a is None else float(noise_a),
            adc_step_a=cfg.simulate.adc_step_a,
            current_limit_a=a.current_limit_a,
            friction_current_opening_a=a.opening_friction_current_a,
            coloured_noise_a=sim.coloured_noise_a,
            coloured_noise_time_s=sim.coloured_noise_time_s,
        )

    @property
    def torque_per_amp_nmm(self) -> float:
        """dT_a/di = N·η·k_M·r_1/r_s, N·mm per A."""
        return torque_gain_nmm_per_a(
            gear_ratio=self.gear_ratio,
            efficiency=self.efficiency,
            torque_constant_mnm_per_a=self.torque_constant_nmm_per_a,
            r1_mm=self.pulley_radius_mm,
            spool_radius_mm=self.spool_radius_mm,
        )

    @property
    def motor_per_actuator(self) -> float:
        """dφ/dθ_a = N·r_1/r_s."""
        return self.gear_ratio * self.pulley_radius_mm / self.spool_radius_mm

    @property
    def ta_limit_nmm(self) -> float:
        """T_a at the current limit while the motor moves (friction takes i_f), N·mm."""
        return (self.current_limit_a - self.friction_current_a) * self.torque_per_amp_nmm

    @property
    def position_step_rad(self) -> float:
        """Motor angle per sensor count, rad."""
        return 2.0 * np.pi / self.counts_per_rev

    def log(
        self,
        ta_nmm: ArrayLike,
        theta_a_rad: ArrayLike,
        friction_sign: ArrayLike,
        *,
        phi0_rad: float,
        rng: np.random.Generator,
        quantised: bool = True,
        t_s: ArrayLike | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Logged (current_a, position_rad) of a drive series: noise, ADC steps, counts.

        The coloured noise needs the sample times ``t_s`` (s)."""
        i = motor_current_a(self, ta_nmm, friction_sign)
        ta = np.asarray(ta_nmm, dtype=float)
        if self.current_noise_a > 0:
            i = i + rng.normal(0.0, self.current_noise_a, size=ta.shape)
        if self.coloured_noise_a > 0 and t_s is not None:
            i = i + ou_noise(t_s, self.coloured_noise_a, self.coloured_noise_time_s, rng)
        phi = motor_angle_rad(self, theta_a_rad, phi0_rad)
        if quantised:
            i = quantise(i, self.adc_step_a)
            phi = quantise(phi, self.position_step_rad)
        return i, phi


def motor_current_a(model: SensorModel, ta_nmm: ArrayLike, friction_sign: ArrayLike) -> FloatArray:
    """Motor current (A) for actuation torque T_a (N·mm) and the friction sign (−1..1)."""
    ta = np.asarray(ta_nmm, dtype=float)
    sg = np.asarray(friction_sign, dtype=float)
    i_open = (
        model.friction_current_a
        if model.friction_current_opening_a is None
        else model.friction_current_opening_a
    )
    return ta / model.torque_per_amp_nmm + np.where(
        sg >= 0, model.friction_current_a * sg, i_open * sg
    )


def ou_noise(
    t_s: ArrayLike, sd_a: float, corr_time_s: float, rng: np.random.Generator
) -> FloatArray:
    """(k,) stationary Ornstein–Uhlenbeck noise of SD ``sd_a`` (A) and correlation time
    ``corr_time_s`` (s) at the sample times ``t_s``: x_{k+1} = a·x_k + sd·√(1−a²)·N(0, 1),
    a = exp(−Δt/τ_c) (an AR(1) process for uniform samples)."""
    t = np.asarray(t_s, dtype=float)
    e = rng.standard_normal(t.size)
    if corr_time_s <= 0:
        return sd_a * e
    a = np.exp(-np.diff(t) / corr_time_s)
    x = np.empty(t.size)
    x[0] = sd_a * e[0]
    b = sd_a * np.sqrt(1.0 - a * a)
    for k in range(1, t.size):
        x[k] = a[k - 1] * x[k - 1] + b[k - 1] * e[k]
    return x


def motor_angle_rad(model: SensorModel, theta_a_rad: ArrayLike, phi0_rad: float) -> FloatArray:
    """Motor shaft angle φ = θ_a·N·r_1/r_s + φ_0 (rad)."""
    return np.asarray(theta_a_rad, dtype=float) * model.motor_per_actuator + phi0_rad


def quantise(x: ArrayLike, step: float) -> FloatArray:
    """Round to the nearest multiple of ``step`` (no change for step 0)."""
    a = np.asarray(x, dtype=float)
    if step <= 0:
        return a.copy()
    return np.round(a / step) * step


def sample_times(
    duration_s: float, rate_hz: float, jitter_s: float, rng: np.random.Generator
) -> FloatArray:
    """(k,) sample times from 0 over ``duration_s`` at ``rate_hz`` plus Gaussian jitter (s).

    The jitter is clipped to ±0.4 sample periods so the samples stay in order; the first
    sample is at 0.
    """
    n = int(np.floor(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    if jitter_s > 0 and n > 1:
        dt = 1.0 / rate_hz
        j = np.clip(rng.normal(0.0, jitter_s, size=n), -0.4 * dt, 0.4 * dt)
        j[0] = 0.0
        t = t + j
    return t
