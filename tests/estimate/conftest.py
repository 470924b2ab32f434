"""Synthetic closings with known answers for the estimator's tests.

Deliberately independent of softcontact.sim and softcontact.ingest: the quasi-static path is
the free curve up to contact and the contact response after it (slope K_c from
docs/model.md's closed form, written out here, rising as the finger stiffens after contact:
:func:`contact_theta`), the sensor model is docs/model.md §2 inverted, and "ingest" is a
plain Butterworth filter. Exact truth, cheap to make.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from softcontact.config import PHALANGES, load_pipeline

CFG = load_pipeline()
J = CFG.finger.joints
R = np.array([j.moment_arm_mm for j in J])
K = np.array([j.stiffness for j in J])
TH0 = np.array([j.preload_rad for j in J])
L = np.array([j.link_length_mm for j in J])
X = R / R[0]
A = CFG.actuator
GAIN = A.gear_ratio * A.efficiency * A.torque_constant_mnm_per_a * (R[0] / A.spool_radius_mm)


def free_theta_a(ta):
    ta = np.asarray(ta, dtype=float)[..., None]
    return np.maximum(0.0, X * ta / K - TH0) @ X


def kc_closed_form(ta, link, frac):
    th = np.maximum(0.0, X * ta / K - TH0)
    al = np.cumsum(th)
    i = link - 1
    c = frac * L[i]
    G = np.array(
        [
            c + sum(L[j] * np.cos(al[i] - al[j]) for j in range(k, i)) if k <= i else 0.0
            for k in range(len(J))
        ]
    )
    C = np.where((X * ta / K > TH0) | (TH0 == 0), 1.0 / K, 0.0)
    return 1.0 / (X @ (C * X) - (X @ (C * G)) ** 2 / (G @ (C * G)))


def stiffening_rate(link):
    """The relative rise of the contact stiffness per N·mm after first contact on ``link``:
    the pipeline's per-phalanx setting, which tests/estimate/test_kc_stiffening.py holds
    against the simulator's quasi-static path and the independent contact engine."""
    return CFG.estimate.kc_stiffening_per_nmm[PHALANGES.index(J[link - 1].phalanx)]


def contact_theta(d_ta, kc, a):
    """θ_a gained over a torque rise ``d_ta`` after contact when the tangent stiffness rises
    as kc·(1 + 2a·d_ta): ∫ dT/K = ln(1 + 2a·d_ta)/(2a·kc). A secant over a window W then
    reads about kc·(1 + a·W), as on the real path (a = 0: the straight line)."""
    d_ta = np.asarray(d_ta, dtype=float)
    return d_ta / kc if a == 0 else np.log1p(2 * a * d_ta) / (2 * a * kc)


def contact_torque(d_theta, kc, a):
    """The inverse of :func:`contact_theta`: the torque rise over ``d_theta`` after contact."""
    d_theta = np.asarray(d_theta, dtype=float)
    return d_theta * kc if a == 0 else np.expm1(2 * a * kc * d_theta) / (2 * a)


@dataclass
class Closing:
    t: np.ndarray
    current: np.ndarray
    phi: np.ndarray
    ta: np.ndarray
    theta: np.ndarray
    direction: np.ndarray
    t_contact: float | None
    kc: float | None


def make_closing(
    link=None,
    frac=0.5,
    tc=17.0,
    *,
    drive="servo",
    noise_a=0.002,
    seed=0,
    fs=1000.0,
    eff_true=None,
    end_ta=23.0,
    cut_after_nmm=None,
    reopen=False,
    stiffening=None,
):
    rng = np.random.default_rng(seed)
    eta = A.efficiency if eff_true is None else eff_true
    T = np.linspace(0.0, end_ta, 40001)
    th = free_theta_a(T)
    kc = None
    if link is not None:
        kc = kc_closed_form(tc, link, frac)
        thc = float(free_theta_a(tc))
        a = stiffening_rate(link) if stiffening is None else stiffening
        rise = contact_theta(np.maximum(T - tc, 0.0), kc, a)
        th = np.where(tc < T, thc + rise, th)
    if drive == "ramp":
        rate = 4.0
        t = np.arange(0.0, 0.5 + end_ta / rate + 0.5, 1.0 / fs)
        Tt = np.clip((t - 0.5) * rate, 0.0, end_ta)
        tht = np.interp(Tt, T, th)
    else:
        speed = 0.4
        t = np.arange(0.0, 0.5 + th[-1] / speed + 0.5, 1.0 / fs)
        tht = np.clip((t - 0.5) * speed, 0.0, th[-1])
        Tt = np.interp(tht, th, T)
    if reopen:  # close, then open back along the free curve at the same speed
        back = tht[::-1]
        t = np.concatenate([t, t[-1] + np.arange(1, back.size + 1) / fs])
        tht = np.concatenate([tht, back])
        Tt = np.concatenate([Tt, np.interp(back, th, T)])
    t_contact = None
    if link is not None:
        t_contact = float(t[np.argmax(Tt > tc)])
    if cut_after_nmm is not None:
        keep = Tt <= tc + cut_after_nmm
        keep[: np.argmax(keep)] = True
        t, Tt, tht = t[keep], Tt[keep], tht[keep]
    vel = np.gradient(tht, t)
    sgn = np.where(vel > 1e-4, 1.0, np.where(vel < -1e-4, -1.0, 0.0))
    g_true = A.gear_ratio * eta * A.torque_constant_mnm_per_a * (R[0] / A.spool_radius_mm)
    cur = Tt / g_true + A.friction_current_a * sgn + rng.normal(0.0, noise_a, t.size)
    cur = np.round(cur / 0.001) * 0.001
    q = 2 * np.pi / A.counts_per_rev
    phi = np.round((tht * A.gear_ratio * R[0] / A.spool_radius_mm + 2.345) / q) * q
    sos = butter(2, 25.0, fs=fs, output="sos")
    cf, pf = sosfiltfilt(sos, cur), sosfiltfilt(sos, phi)
    theta = (pf - pf[:200].mean()) / A.gear_ratio * A.spool_radius_mm / R[0]
    v = np.gradient(theta, t)
    d = np.where(v > 0.02, 1, np.where(v < -0.02, -1, 0)).astype(np.int8)
    ta = GAIN * (cf - A.friction_current_a * d)
    return Closing(t, cur, phi, ta, theta, d, t_contact, kc)


@pytest.fixture(scope="session")
def ctx():
    from softcontact.estimate import EstimatorContext

    return EstimatorContext.from_pipeline(CFG)


@pytest.fixture(scope="session")
def frictionless_ctx():
    """The estimator weighing only the paper's frictionless contact (the closings these
    tests build are frictionless: the known answer is then exact)."""
    import dataclasses

    from softcontact.estimate import EstimatorContext

    settings = dataclasses.replace(CFG.estimate, friction_coefficients=(0.0,))
    return EstimatorContext.from_pipeline(CFG.replace(estimate=settings))


def run(ctx, c: Closing):
    from softcontact.estimate import estimate_finger

    return estimate_finger(c.t, c.current, c.phi, c.ta, c.theta, c.direction, ctx=ctx)
