"""What a damped finger does after contact, in the independent engine and in our simulator.

docs/model.md §8: a Kelvin–Voigt finger (damping τ·k_j at every joint) sits on its
quasi-static curve at the lagged torque T̃_a wherever the quasi-static map is affine. Before
contact that is exact. After a contact it is not: the contact's normal turns with the
finger (the geometric stiffness that makes a DIP path stiffen, §7), and the damped finger
meets that turn at its own lagged configuration. Its path in (θ_a, T̃_a) is then softer
than the quasi-static one, by more the longer the lag and the faster the drive.

The engine (penalty contact, backward Euler) and softcontact.sim.dynamics (incremental
potential, exact constraints) are two formulations of the same physics. Their agreement
here is what says that the deficit belongs to the damped finger and not to either code.
The estimator predicts it from its model's quasi-static paths and the closing's own
torques (docs/model.md §8: softcontact.estimate.detect.lag_slopes and
softcontact.estimate.excess); the last test holds that prediction to the engine.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate import EstimatorContext
from softcontact.estimate.detect import ForwardMotion, lag_slopes
from softcontact.estimate.excess import lag_factor
from softcontact.model import FingerModel
from softcontact.signal.dynamics import first_order_lag
from softcontact.sim.contact import place_object as sim_place
from softcontact.sim.contact import trace_contact
from softcontact.sim.dynamics import DriveProfile, simulate_dynamics
from tests.engine.contact_engine import Drive, Engine, Finger, engine_path, first_contact, run
from tests.engine.contact_engine import place_object as engine_place

CFG = load_pipeline()
MODEL = FingerModel.from_config(CFG.finger)
#: A last-link contact at the middle of the link, T_c 17 N·mm, an object of 15 mm.
FRACTION, TC, RADIUS = 0.5, 17.0, 15.0
#: The K_c window's stretch of T̃_a after contact whose slope is compared (N·mm). It
#: starts past contact: the current steps there in a servo, and a sampled step puts an
#: offset (not a slope) into T̃_a.
LO, HI = 0.2, 1.5
FS = 1000.0


def _slope(ta_lag: np.ndarray, theta_a: np.ndarray, after: np.ndarray) -> float:
    """Least-squares dT̃_a/dθ_a over T̃_a in TC + [LO, HI] on the closing's samples ``after``
    contact (up to the peak of T̃_a: not the opening)."""
    closing = np.arange(ta_lag.size) <= int(np.argmax(ta_lag))
    on = after & closing & (ta_lag >= TC + LO) & (ta_lag <= TC + HI)
    return float(np.polyfit(theta_a[on], ta_lag[on], 1)[0])


@functools.cache
def _engine_closing(tau: float, speed: float, drive: str = "servo"):
    """The engine's closing (``drive``; a servo at ``speed`` rad/s) with lag ``tau`` at
    1 kHz: the engine, its trace and the instant of contact (kept: the tests share them)."""
    f = Finger.from_pipeline(CFG, tau=tau)
    eng = Engine(f, engine_place(f, 7, FRACTION, TC, RADIUS), RADIUS)
    top = float(f.free_static(np.array([23.0]))[0] @ f.X)
    tr = run(eng, Drive(kind=drive, speed=speed, theta_top=top, hold_s=0.1), FS)
    return eng, tr, first_contact(tr, f, 0.0)["t"]


def _engine_slope(tau: float, speed: float) -> float:
    """The engine's servo closing at ``speed`` (rad/s) with lag ``tau``, at 1 kHz."""
    _, tr, t_c = _engine_closing(tau, speed)
    lagged = first_order_lag(tr.ta, tr.t, tau_s=tau)
    return _slope(lagged, tr.theta_a, tr.t >= t_c)


def _sim_slope(tau: float, speed: float) -> float:
    """softcontact.sim.dynamics on the same closing, read at 1 kHz as a log would be."""
    obj = sim_place(MODEL, link=7, fraction=FRACTION, ta_contact_nmm=TC, radius_mm=RADIUS)
    prof = DriveProfile(
        drive="servo", rest_s=0.5, hold_s=0.1, t_end_s=6.0, speed_rad_s=speed,
        theta_target_rad=2.0,
    )  # fmt: skip
    p = simulate_dynamics(MODEL, obj, prof, tau_s=tau)
    t = np.arange(0.0, p.t_s[-1], 1.0 / FS)
    ta, theta_a = np.interp(t, p.t_s, p.ta_nmm), np.interp(t, p.t_s, p.theta_a_rad)
    return _slope(first_order_lag(ta, t, tau_s=tau), theta_a, t >= p.t_contact_s)


def _quasi_static_slope() -> float:
    """The same stretch of the quasi-static path (no lag)."""
    obj = sim_place(MODEL, link=7, fraction=FRACTION, ta_contact_nmm=TC, radius_mm=RADIUS)
    path = trace_contact(MODEL, obj, link=7, ta_start_nmm=TC, ta_end_nmm=TC + HI + 0.1)
    ta = np.linspace(TC + LO, TC + HI, 40)
    return float(np.polyfit(np.interp(ta, path.ta_nmm, path.theta_a_rad), ta, 1)[0])


@pytest.fixture(scope="module")
def quasi_static() -> float:
    return _quasi_static_slope()


@pytest.mark.parametrize(("tau", "speed"), [(0.08, 0.4), (0.2, 0.4)])
def test_after_contact_the_damped_finger_is_softer_in_both_formulations(quasi_static, tau, speed):
    """A servo closing at 0.4 rad/s with τ 80 or 200 ms: the engine's slope is 1.5–6 %
    below the quasi-static one, and our simulator's is the engine's to 1 %."""
    engine, sim = _engine_slope(tau, speed), _sim_slope(tau, speed)
    deficit = 1.0 - engine / quasi_static
    assert 0.015 < deficit < 0.06, (engine, quasi_static)
    assert abs(sim / engine - 1.0) < 0.01, (sim, engine)


def test_the_deficit_vanishes_with_the_lag(quasi_static):
    """τ 20 ms loses less than τ 80 ms, and the undamped engine none (to 0.5 %)."""
    short, long_ = (1.0 - _engine_slope(tau, 0.4) / quasi_static for tau in (0.02, 0.08))
    assert 0.0 < short < long_, (short, long_)
    assert abs(_engine_slope(0.0, 0.4) / quasi_static - 1.0) < 0.005


@pytest.mark.parametrize(
    ("tau", "drive", "window"),
    [(0.08, "servo", 1.5), (0.2, "servo", 1.5), (0.2, "ramp", 1.5), (0.08, "servo", 5.0)],
)
def test_the_estimators_lag_factor_is_the_engines_deficit(tau, drive, window):
    """The estimator's prediction of what the lag makes a K_c window read (its model's
    lag coefficients at the contact, with the lag slopes of the engine's own noiseless
    torques over the window) against the engine's least-squares secant over its
    quasi-static one: within 30 % of the deficit and 1 % of K_c."""
    eng, tr, t_c = _engine_closing(tau, 0.4, drive)
    lagged = first_order_lag(tr.ta, tr.t, tau_s=tau)
    closing = slice(0, int(np.argmax(lagged)) + 1)
    k = int(np.searchsorted(tr.t, t_c))
    theta, tl = tr.theta_a[closing], lagged[closing]
    on = (np.arange(tl.size) >= k) & (tl <= tl[k] + window)
    dynamic = float(np.polyfit(theta[on], tl[on], 1)[0])
    ta, th = engine_path(eng, TC, window + 0.1)
    q = (ta >= TC) & (ta <= TC + window)
    actual = dynamic / float(np.polyfit(th[q], ta[q], 1)[0])
    fm = ForwardMotion(
        idx=np.arange(tl.size), thraw=theta, thf=theta, tt=tr.t[closing], tf=tl, traw=tl,
        t_move=tr.t[closing], env=np.maximum.accumulate(tl), r0=0, tq=tr.ta[closing],
    )  # fmt: skip
    finger = dataclasses.replace(CFG.finger, lag_time_constant_s=tau)
    ctx = EstimatorContext.from_pipeline(dataclasses.replace(CFG, finger=finger))
    coefficients = ctx.dip_excess.lag_at(TC, np.array([FRACTION])).sliding
    predicted = float(lag_factor(coefficients, lag_slopes(ctx, fm, k, window, dynamic))[0])
    assert actual < 0.99, actual
    assert abs(predicted - actual) < min(0.3 * (1.0 - actual), 0.01), (predicted, actual)
