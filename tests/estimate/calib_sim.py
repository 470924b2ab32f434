"""Free closings with known truth for the calibration tests, independent of softcontact.sim.

Per-joint Kelvin–Voigt dynamics τ·θ̇_j = max(0, X_j·T_a/k_j − θ_j0) − θ_j stepped exactly
(exponential, torque held over each 0.1 ms step), θ_a = Σ X_j θ_j. Drives: a current (torque)
ramp up / hold / ramp down, or a constant-speed position servo (close / hold / open part way /
hold), where T_a follows from inverting one step of the same recursion. The sensor: current
T_a/G + i_f·sgn(motion) (per direction) with Gaussian noise and 1 mA ADC steps, encoder counts,
an arbitrary position zero; written as CSV ``time_s,current_a,position_rad``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

from softcontact.config import load_pipeline

CFG = load_pipeline()
J = CFG.finger.joints
R = np.array([j.moment_arm_mm for j in J])
X = R / R[0]
K_NOM = np.array([j.stiffness for j in J])
TH0_NOM = np.array([j.preload_rad for j in J])
ELASTIC = [n for n, j in enumerate(J) if j.kind == "elastic"]
NAMES = [J[n].name for n in ELASTIC]
ACT = CFG.actuator
FINE_DT = 1e-4
V_SIGN = 1e-3  # |θ̇_a| (rad/s) above which the motor slides (kinetic friction)


@dataclass
class Truth:
    eta: float = ACT.efficiency
    i_fc: float = ACT.friction_current_a
    i_fo: float = ACT.friction_current_a
    tau: float = 0.0
    k_scale: dict = field(default_factory=dict)  # elastic joint name -> factor on k
    th0_scale: dict = field(default_factory=dict)  # elastic joint name -> factor on θ0

    def k(self) -> np.ndarray:
        return np.array([K_NOM[n] * self.k_scale.get(J[n].name, 1.0) for n in range(len(J))])

    def th0(self) -> np.ndarray:
        return np.array([TH0_NOM[n] * self.th0_scale.get(J[n].name, 1.0) for n in range(len(J))])

    def gain(self) -> float:
        r = R[0] / ACT.spool_radius_mm
        return ACT.gear_ratio * self.eta * ACT.torque_constant_mnm_per_a * r


def _static(truth: Truth, ta: np.ndarray) -> np.ndarray:
    """(n, joints) static targets max(0, X T/k − θ0)."""
    return np.maximum(0.0, X * ta[:, None] / truth.k() - truth.th0())


def _lag(u: np.ndarray, tau: float) -> np.ndarray:
    if tau <= 0:
        return u
    a = np.exp(-FINE_DT / tau)
    return lfilter([1.0 - a], [1.0, -a], u, axis=0, zi=(a * u[:1]))[0]


def _current_drive(truth, rate, peak, hold, rest):
    t_up = peak / rate
    t = np.arange(0.0, rest + 2 * t_up + hold + rest, FINE_DT)
    s = t - rest
    ta = np.clip(np.minimum(s * rate, peak - (s - t_up - hold) * rate), 0.0, peak)
    th_j = _lag(_static(truth, ta), truth.tau)
    return t, ta, th_j @ X


def _servo_drive(truth, speed, theta_top, hold, rest, back):
    t_c = theta_top / speed
    t_o = back * theta_top / speed
    t = np.arange(0.0, rest + t_c + hold + t_o + hold, FINE_DT)
    s = t - rest
    th = np.clip(s * speed, 0.0, theta_top)
    th = np.where(s > t_c + hold, theta_top - np.minimum(s - t_c - hold, t_o) * speed, th)
    grid = np.linspace(0.0, 120.0, 24001)
    curve = _static(truth, grid) @ X
    a = np.exp(-FINE_DT / truth.tau) if truth.tau > 0 else 0.0
    target = (th[1:] - a * th[:-1]) / (1.0 - a)
    ta = np.interp(np.concatenate([[0.0], target]), curve, grid)
    # ta[n] acts over the step n-1 -> n, so the recursion reproduces th (unless slack)
    return t, ta, _lag(_static(truth, ta), truth.tau) @ X


def simulate_free(
    path: Path,
    truth: Truth,
    *,
    drive: str = "ramp",
    rate: float = 4.0,
    peak: float = 23.0,
    speed: float = 0.4,
    hold: float = 1.5,
    rest: float = 0.5,
    opening: bool = True,
    back: float = 0.5,
    noise_a: float = 0.002,
    fs: float = 1000.0,
    seed: int = 0,
    contact_at: float | None = None,
) -> Path:
    """Write one free closing as CSV; returns ``path``."""
    rng = np.random.default_rng(seed)
    if drive == "ramp":
        t, ta, th = _current_drive(truth, rate, peak, hold, rest)
        if not opening:
            keep = t <= rest + peak / rate + hold
            t, ta, th = t[keep], ta[keep], th[keep]
    else:
        top = float((_static(truth, np.array([peak])) @ X)[0])
        t, ta, th = _servo_drive(truth, speed, top, hold, rest, back if opening else 0.0)
    if contact_at is not None:  # a rigid stop: beyond it θ_a grows 3× slower with torque
        th_c = float(np.interp(contact_at, ta[: ta.argmax()], th[: ta.argmax()]))
        th = np.where(th > th_c, th_c + (th - th_c) / 3.0, th)
    step = round(1.0 / (fs * FINE_DT))
    t, ta, th = t[::step], ta[::step], th[::step]
    v = np.gradient(th, t)
    sgn = np.where(v > V_SIGN, 1.0, np.where(v < -V_SIGN, -1.0, 0.0))
    fr = np.where(sgn > 0, truth.i_fc, truth.i_fo) * sgn
    cur = ta / truth.gain() + fr + rng.normal(0.0, noise_a, t.size)
    cur = np.round(cur / 0.001) * 0.001
    q = 2 * np.pi / ACT.counts_per_rev
    phi = np.round((th * ACT.gear_ratio * R[0] / ACT.spool_radius_mm + 7.123) / q) * q
    lines = ["time_s,current_a,position_rad"]
    lines += [f"{a:.6f},{b:.6f},{c:.8f}" for a, b, c in zip(t + 12.5, cur, phi, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path
