"""Motor traces with known truth for the estimator's robustness tests.

Two sources of closings:

- :func:`physics_log` runs the project's simulator (``softcontact.sim``) without sensor
  noise (cached), and :func:`sensed` adds the sensor of docs/model.md §2 — so one contact
  simulation serves every noise level and efficiency; sample rate, jitter, lag and clock
  origin go to the simulator.
- :func:`servo_trace` and :func:`ramp_trace` build traces the simulator does not make —
  closings that pause, reverse, hold, stall at the current limit, start mid-motion or only
  open — directly from the model, independently of the simulator: the quasi-static path is
  the free curve θ_a(T_a) (docs/model.md §3) up to the contact torque T_c and the contact
  response after it, of slope K_c at contact (:func:`softcontact.model.kc_first_contact`)
  rising as the finger stiffens (:func:`tests.estimate.conftest.contact_theta`), and the
  sensor is docs/model.md §2 inverted
  (friction current i_f·sgn(φ̇), Gaussian noise, a 1 mA ADC step, 3000 counts per motor
  revolution, an arbitrary motor zero).

Both go through the real signal conditioning (:func:`softcontact.signal.actuation.
actuation_arrays`) into :func:`softcontact.estimate.estimate_finger`, as ``estimate`` does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cache

import numpy as np

from softcontact.config import PipelineConfig, load_pipeline
from softcontact.estimate import EstimatorContext, FingerEstimate, estimate_finger
from softcontact.model import (
    FingerModel,
    actuator_angle,
    kc_first_contact,
    torque_from_actuator_angle,
)
from softcontact.signal.actuation import actuation_arrays
from tests.estimate.conftest import contact_theta, contact_torque, stiffening_rate

CFG = load_pipeline()
MODEL = FingerModel.from_config(CFG.finger)
PHALANX = {1: "MCP", 2: "MCP", 3: "MCP", 4: "MCP", 5: "PIP", 6: "PIP", 7: "DIP"}
ACT = CFG.actuator
R1 = float(MODEL.moment_arm_mm[0])
#: dT_a/di of the nominal actuator, N·mm per A.
GAIN_NOMINAL = (
    ACT.gear_ratio * ACT.efficiency * ACT.torque_constant_mnm_per_a * R1 / (ACT.spool_radius_mm)
)
#: T_a at the servo's current limit while the motor moves, N·mm (26.77 nominal).
TA_LIMIT_NOMINAL = (ACT.current_limit_a - ACT.friction_current_a) * GAIN_NOMINAL


@cache
def context(cfg: PipelineConfig = CFG) -> EstimatorContext:
    """The estimator's context for a pipeline (cached)."""
    return EstimatorContext.from_pipeline(cfg)


def estimate(
    t_s: np.ndarray, current_a: np.ndarray, position_rad: np.ndarray, cfg: PipelineConfig = CFG
) -> FingerEstimate:
    """Ingest's signal conditioning, then the per-finger estimator, as ``estimate`` runs."""
    a = actuation_arrays(t_s, current_a, position_rad, cfg)
    return estimate_finger(
        t_s,
        current_a,
        position_rad,
        a["ta_nmm"],
        a["theta_a_rad"],
        a["direction"],
        ctx=context(cfg),
    )


def with_simulate(cfg: PipelineConfig = CFG, **kw: float) -> PipelineConfig:
    """``cfg`` with ``[simulate]`` settings replaced."""
    return dataclasses.replace(cfg, simulate=dataclasses.replace(cfg.simulate, **kw))


def with_actuator(cfg: PipelineConfig = CFG, **kw: float) -> PipelineConfig:
    """``cfg`` with ``[actuator]`` settings replaced."""
    return dataclasses.replace(cfg, actuator=dataclasses.replace(cfg.actuator, **kw))


@cache
def physics_log(
    link: int | None,
    fraction: float | None = None,
    ta_contact_nmm: float | None = None,
    drive: str = "ramp",
    *,
    radius_mm: float = 10.0,
    sim_cfg: PipelineConfig = CFG,
    **kw,
):
    """The simulator's noise-free, unquantised log of one closing (cached: the contact
    physics is the expensive part, and the sensor noise is added by :func:`sensed`)."""
    from softcontact.sim.commands import simulate_closing

    return simulate_closing(
        sim_cfg,
        link=link,
        fraction=fraction if link else None,
        ta_contact_nmm=ta_contact_nmm if link else None,
        radius_mm=radius_mm if link else None,
        drive=drive,
        seed=0,
        noise_a=0.0,
        quantised=False,
        **kw,
    )


def sensed(
    log, *, noise_a: float = 0.002, seed: int = 0, efficiency: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, current_a, position_rad) of a noise-free simulated log with the sensor of
    docs/model.md §2: Gaussian current noise, the 1 mA ADC step, 3000 counts per motor turn.

    ``efficiency`` is the true gearhead efficiency if it differs from the pipeline's (the
    current the motor needs for the same T_a scales with 1/η).
    """
    rng = np.random.default_rng(seed)
    cur = np.asarray(log.current_a, dtype=float)
    if efficiency is not None:
        cur = cur + log.ta_nmm / GAIN_NOMINAL * (ACT.efficiency / efficiency - 1.0)
    cur = np.round((cur + rng.normal(0.0, noise_a, cur.size)) / 0.001) * 0.001
    q = 2.0 * np.pi / ACT.counts_per_rev
    return log.t_s, cur, np.round(log.position_rad / q) * q


# --------------------------------------------------------------------------------------
# Quasi-static paths and hand-built motion profiles
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Path:
    """Quasi-static θ_a(T_a) of a closing: free curve, then the stiffening contact response.

    ``link`` None: no contact (the free curve throughout).
    """

    link: int | None = None
    fraction: float = 0.5
    ta_contact_nmm: float = 17.0

    @property
    def kc_nmm_per_rad(self) -> float:
        if self.link is None:
            return float("nan")
        c = self.fraction * float(MODEL.link_length_mm[self.link - 1])
        return float(kc_first_contact(MODEL, self.ta_contact_nmm, self.link, c))

    @property
    def stiffening(self) -> float:
        """Relative stiffening per N·mm after contact (:func:`contact_theta`)."""
        return 0.0 if self.link is None else stiffening_rate(self.link)

    @property
    def theta_contact_rad(self) -> float:
        if self.link is None:
            return float("inf")
        return float(actuator_angle(MODEL, self.ta_contact_nmm))

    def theta_of_ta(self, ta_nmm: np.ndarray) -> np.ndarray:
        ta = np.asarray(ta_nmm, dtype=float)
        th = actuator_angle(MODEL, np.maximum(ta, 0.0))
        if self.link is None:
            return th
        rise = contact_theta(
            np.maximum(ta - self.ta_contact_nmm, 0.0), self.kc_nmm_per_rad, self.stiffening
        )
        return np.where(ta > self.ta_contact_nmm, self.theta_contact_rad + rise, th)

    def ta_of_theta(self, theta_a_rad: np.ndarray) -> np.ndarray:
        th = np.asarray(theta_a_rad, dtype=float)
        ta = torque_from_actuator_angle(MODEL, th)
        if self.link is None:
            return ta
        rise = contact_torque(
            np.maximum(th - self.theta_contact_rad, 0.0), self.kc_nmm_per_rad, self.stiffening
        )
        return np.where(th > self.theta_contact_rad, self.ta_contact_nmm + rise, ta)


def piecewise_profile(
    knots: list[tuple[float, float]], fs_hz: float = 1000.0
) -> tuple[np.ndarray, np.ndarray]:
    """Sample a piecewise-linear profile given as (duration_s, end_value) segments from 0.

    Returns ``(t_s, value)``; the value starts at 0 and ramps linearly to each end value
    over each segment's duration (a segment with the same end value is a hold).
    """
    times = np.cumsum([0.0] + [d for d, _ in knots])
    values = np.array([0.0] + [v for _, v in knots])
    t = np.arange(0.0, times[-1] + 0.5 / fs_hz, 1.0 / fs_hz)
    return t, np.interp(t, times, values)


@dataclass(frozen=True)
class Logged:
    """A hand-built log and its truth."""

    t_s: np.ndarray
    current_a: np.ndarray
    position_rad: np.ndarray
    ta_nmm: np.ndarray  # true
    theta_a_rad: np.ndarray  # true
    t_contact_s: float | None
    kc_nmm_per_rad: float | None

    def estimate(self, cfg: PipelineConfig = CFG) -> FingerEstimate:
        return estimate(self.t_s, self.current_a, self.position_rad, cfg)

    def cut(self, start: int = 0, stop: int | None = None) -> Logged:
        sl = slice(start, stop)
        return dataclasses.replace(
            self,
            t_s=self.t_s[sl],
            current_a=self.current_a[sl],
            position_rad=self.position_rad[sl],
            ta_nmm=self.ta_nmm[sl],
            theta_a_rad=self.theta_a_rad[sl],
        )


def sensor_log(
    t_s: np.ndarray,
    ta_nmm: np.ndarray,
    theta_a_rad: np.ndarray,
    friction_sign: np.ndarray,
    *,
    noise_a: float = 0.002,
    seed: int = 0,
    efficiency: float | None = None,
    phi0_rad: float = 123.456,
    t0_s: float = 42.0,
    path: Path | None = None,
) -> Logged:
    """What the controller logs for a true (T_a, θ_a) series (docs/model.md §2 inverted)."""
    rng = np.random.default_rng(seed)
    eta = ACT.efficiency if efficiency is None else efficiency
    gain = ACT.gear_ratio * eta * ACT.torque_constant_mnm_per_a * R1 / ACT.spool_radius_mm
    cur = ta_nmm / gain + ACT.friction_current_a * friction_sign
    cur = cur + rng.normal(0.0, noise_a, cur.size)
    cur = np.round(cur / 0.001) * 0.001
    q = 2.0 * np.pi / ACT.counts_per_rev
    phi = np.round((theta_a_rad * ACT.gear_ratio * R1 / ACT.spool_radius_mm + phi0_rad) / q) * q
    t_c = kc = None
    if path is not None and path.link is not None:
        reached = np.flatnonzero(theta_a_rad >= path.theta_contact_rad)
        if reached.size:
            t_c = float(t_s[reached[0]] + t0_s)
            kc = path.kc_nmm_per_rad
    return Logged(t_s + t0_s, cur, phi, ta_nmm, theta_a_rad, t_c, kc)


def friction_sign_of(velocity: np.ndarray, v_s: float = 0.005) -> np.ndarray:
    """Smooth sign of the motion (0 at rest), as a motor's Coulomb friction sees it."""
    return np.tanh(velocity / v_s)


def servo_trace(
    path: Path,
    knots: list[tuple[float, float]],
    *,
    fs_hz: float = 1000.0,
    ta_limit_nmm: float | None = None,
    hold_friction: str = "zero",
    **sensor,
) -> Logged:
    """A position servo following a piecewise-linear θ_a command (knots in θ_a, rad).

    T_a is the quasi-static torque of ``path`` at θ_a. With ``ta_limit_nmm`` the servo
    stalls where the path needs that torque (the current then stays at the limit).
    ``hold_friction`` says what the current does while the motor stands still: ``zero``
    (the friction term vanishes, the simulator's convention) or ``keep`` (the controller
    keeps the current of the last motion: the static friction holds the difference).
    """
    t, theta = piecewise_profile(knots, fs_hz)
    stalled = np.zeros(t.size, dtype=bool)
    if ta_limit_nmm is not None:
        th_stall = float(path.theta_of_ta(ta_limit_nmm))
        stalled = theta >= th_stall
        theta = np.minimum(theta, th_stall)
    ta = path.ta_of_theta(theta)
    v = np.gradient(theta, t)
    sign = friction_sign_of(v)
    if hold_friction == "keep":
        moving = np.abs(v) > 1e-6
        idx = np.where(moving, np.arange(t.size), 0)
        np.maximum.accumulate(idx, out=idx)
        sign = np.where(moving | (idx > 0), np.sign(v[idx]), 0.0)
    if ta_limit_nmm is not None:
        ta = np.where(stalled, ta_limit_nmm, ta)
        sign = np.where(stalled, 1.0, sign)
    return sensor_log(t, ta, theta, sign, path=path, **sensor)


def ramp_trace(
    path: Path, knots: list[tuple[float, float]], *, fs_hz: float = 1000.0, **sensor
) -> Logged:
    """A current-driven closing: the commanded motor torque follows knots (in T_a, N·mm).

    The motor's Coulomb friction (i_f) makes the finger follow the command through a play:
    it closes while the command exceeds T_a by i_f·gain, opens once it falls i_f·gain below,
    and stands still in between; the logged current is the command.
    """
    t, cmd = piecewise_profile(knots, fs_hz)
    band = GAIN_NOMINAL * ACT.friction_current_a
    ta = np.empty_like(cmd)
    level = 0.0
    for i, c in enumerate(cmd):  # the play operator (sequential by nature; ~10⁴ samples)
        if c - band > level:
            level = c - band
        elif c + band < level:
            level = max(c + band, 0.0)
        ta[i] = level
    theta = path.theta_of_ta(ta)
    # Current = T_a/gain + i_f·s where s = (cmd − T_a)/band ∈ [−1, 1] is the friction's share.
    sign = np.clip((cmd - ta) / band, -1.0, 1.0)
    return sensor_log(t, ta, theta, sign, path=path, **sensor)


def closing_knots(
    theta_end_rad: float, *, speed_rad_s: float = 0.4, rest_s: float = 0.5, hold_s: float = 0.5
) -> list[tuple[float, float]]:
    """Rest, close at a constant speed to ``theta_end_rad``, hold."""
    return [(rest_s, 0.0), (theta_end_rad / speed_rad_s, theta_end_rad), (hold_s, theta_end_rad)]


THETA_23 = float(actuator_angle(MODEL, 23.0))
