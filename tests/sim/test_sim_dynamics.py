"""The damped finger and the contact friction, against independent facts (docs/model.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from softcontact.model import (
    absolute_angles,
    actuator_angle,
    joint_positions,
    kc_first_contact,
)
from softcontact.model.stiffness import kc_first_contact_sticking, sticking_friction_ratio
from softcontact.sim.contact import palmar_gaps, place_object, trace_contact
from softcontact.sim.dynamics import DriveProfile, simulate_dynamics
from softcontact.sim.sensor import ou_noise


def _ramp(final=23.0, rate=4.0, rest=0.5, hold=0.3):
    return DriveProfile("ramp", rest, hold, rest + final / rate + hold, rate, final)


def test_tau_zero_steps_reproduce_the_quasi_static_path(model):
    ta_c = 17.0
    obj = place_object(model, link=5, fraction=0.5, ta_contact_nmm=ta_c, radius_mm=8.0)
    p = simulate_dynamics(model, obj, _ramp(final=20.0), tau_s=0.0)
    qs = trace_contact(model, obj, link=5, ta_start_nmm=ta_c, ta_end_nmm=20.0)
    after = p.ta_nmm > ta_c
    assert after.sum() > 100
    assert p.ta_contact_nmm == pytest.approx(ta_c, abs=1e-6)
    th_qs = np.interp(p.ta_nmm[after], qs.ta_nmm, qs.theta_a_rad)
    assert np.abs(p.theta_a_rad[after] - th_qs).max() < 2e-5


def test_free_joints_follow_the_analytic_first_order_lag(model):
    """Ramp r from rest: a joint released at t_b follows c·r·(s − τ(1 − e^{−s/τ})), s = t − t_b,
    c = X_j/k_j; an elastic joint stays on its stop until X_j·T_a = k_j·θ_j0."""
    tau, r, rest = 0.05, 4.0, 0.5
    p = simulate_dynamics(model, None, _ramp(rate=r, rest=rest), tau_s=tau)
    X, K, th0 = model.transmission, model.stiffness_nmm_per_rad, model.preload_rad
    t_b = rest + K * th0 / X / r
    t_end = rest + 23.0 / r
    for j in range(model.n_joints):
        sel = p.t_s < t_end
        s = np.maximum(p.t_s[sel] - t_b[j], 0.0)
        exact = X[j] / K[j] * r * (s - tau * (1.0 - np.exp(-s / tau)))
        assert p.theta_rad[sel, j] == pytest.approx(exact, abs=1e-9)
    assert p.theta_rad[:, model.elastic].min() >= 0.0


def test_contact_starts_when_the_lagged_finger_touches(model):
    tau, ta_c = 0.04, 17.0
    obj = place_object(model, link=7, fraction=0.8, ta_contact_nmm=ta_c, radius_mm=6.0)
    p = simulate_dynamics(model, obj, _ramp(final=19.0), tau_s=tau)
    k = int(np.searchsorted(p.t_s, p.t_contact_s))
    gap = palmar_gaps(model, p.theta_rad[k], obj)[0]
    assert abs(gap.min()) < 1e-9
    assert p.contact_link == 7
    before = palmar_gaps(model, p.theta_rad[:k], obj)[0]
    assert before.min() > 0.0
    # all joints released long before: the lagged shape is the static one τ earlier
    t_qs = 0.5 + ta_c / 4.0
    assert p.t_contact_s == pytest.approx(t_qs + tau, abs=2e-4)
    assert p.ta_contact_nmm == pytest.approx(ta_c + 4.0 * tau, abs=1e-3)
    assert p.contact_fraction == pytest.approx(0.8, abs=1e-4)


@pytest.mark.parametrize("rate", [4.0, 0.5])
def test_slow_ramp_after_contact_approaches_the_quasi_static_path(model, rate):
    """T_a − T_qs(θ_a) is the viscous torque, ≈ rate·τ once the transient has died."""
    tau, ta_c = 0.05, 17.0
    obj = place_object(model, link=5, fraction=0.5, ta_contact_nmm=ta_c, radius_mm=8.0)
    final = ta_c + 12 * rate * tau + 0.3
    prof = DriveProfile("ramp", 0.5, 0.0, 0.5 + final / rate, rate, final)
    p = simulate_dynamics(model, obj, prof, tau_s=tau)
    qs = trace_contact(model, obj, link=5, ta_start_nmm=ta_c, ta_end_nmm=final + 0.1)
    late = (p.t_s > p.t_contact_s + 8 * tau) & (p.t_s < prof.t_end_s - 0.01)
    assert late.sum() > 50
    excess = p.ta_nmm[late] - np.interp(p.theta_a_rad[late], qs.theta_a_rad, qs.ta_nmm)
    assert excess == pytest.approx(rate * tau, rel=0.1)


def _material_point(model, theta, link, c):
    a = absolute_angles(theta)[link - 1]
    P = joint_positions(model, theta)[link - 1]
    u = np.array([np.sin(a), np.cos(a)])
    nv = np.array([np.cos(a), -np.sin(a)])
    return P + c * u + model.half_thickness_mm * nv


def test_sticking_edge_contact_does_not_move_on_the_object(model):
    """R = 0 (an edge): with μ large the finger's material point stays on the edge."""
    link, frac, ta_c = 7, 0.8, 17.0
    obj = place_object(model, link=link, fraction=frac, ta_contact_nmm=ta_c, radius_mm=0.0)
    p = simulate_dynamics(model, obj, _ramp(final=19.0), tau_s=0.0, mu=10.0)
    assert p.contact_mode == "sticking"
    c = frac * model.link_length_mm[link - 1]
    on = p.in_contact[:, link - 1]
    pts = np.array([_material_point(model, th, link, c) for th in p.theta_rad[on]])
    assert np.abs(pts - np.asarray(obj.center_mm)).max() < 1e-6


def _pinned_theta_a(model, obj, link, c, ta, guess):
    """Independent: minimise spring energy − actuator work with the material point pinned."""
    K, X, th0 = model.stiffness_nmm_per_rad, model.transmission, model.preload_rad
    q0 = _material_point(model, guess, link, c)
    cons = [{"type": "eq", "fun": lambda th: _material_point(model, th, link, c) - q0}]
    bounds = [(0.0, None) if e else (None, None) for e in model.elastic]
    res = minimize(
        lambda th: 0.5 * np.sum(K * (th + th0) ** 2) - ta * X @ th,
        guess,
        method="SLSQP",
        bounds=bounds,
        constraints=cons,
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.status in (0, 8)
    return float(X @ res.x)


@pytest.mark.parametrize(("link", "frac", "radius"), [(5, 0.5, 8.0), (7, 0.8, 6.0), (3, 0.5, 25.0)])
def test_sticking_slope_is_the_sticking_kc(model, link, frac, radius):
    ta_c, dta = 17.0, 0.2
    obj = place_object(model, link=link, fraction=frac, ta_contact_nmm=ta_c, radius_mm=radius)
    p = simulate_dynamics(model, obj, _ramp(final=ta_c + 0.5), tau_s=0.0, mu=20.0)
    assert p.contact_mode == "sticking"
    c = frac * model.link_length_mm[link - 1]
    k0 = int(np.searchsorted(p.t_s, p.t_contact_s))
    th0 = p.theta_rad[k0]
    th_a = np.interp(ta_c + dta, p.ta_nmm[k0:], p.theta_a_rad[k0:])
    mine = dta / (th_a - p.theta_a_contact_rad)
    ref = dta / (
        _pinned_theta_a(model, obj, link, c, ta_c + dta, th0) - float(actuator_angle(model, ta_c))
    )
    assert mine == pytest.approx(ref, rel=2e-3)
    # the first step's secant against the model's sticking K_c
    k1 = k0 + 1
    slope = (p.ta_nmm[k1] - p.ta_nmm[k0]) / (p.theta_a_rad[k1] - p.theta_a_rad[k0])
    assert slope == pytest.approx(float(kc_first_contact_sticking(model, ta_c, link, c)), rel=2e-3)
    assert slope > float(kc_first_contact(model, ta_c, link, c))


def test_rolling_contact_keeps_the_material_point_still(model):
    """R > 0: sticking means rolling without slip, s − R·α of the link stays constant."""
    link, frac, R = 5, 0.5, 8.0
    obj = place_object(model, link=link, fraction=frac, ta_contact_nmm=17.0, radius_mm=R)
    p = simulate_dynamics(model, obj, _ramp(final=19.0), tau_s=0.02, mu=20.0)
    on = p.sticking[:, link - 1]
    assert on.sum() > 100
    s = palmar_gaps(model, p.theta_rad[on], obj)[2][:, link - 1]
    h = s - R * absolute_angles(p.theta_rad[on])[:, link - 1]
    assert np.ptp(h) < 1e-8
    assert np.ptp(s) > 1e-3  # the contact point itself rolls along the link


@pytest.mark.parametrize(("link", "frac"), [(5, 0.5), (7, 0.8)])
def test_first_contact_mode_follows_the_friction_ratio(model, link, frac):
    ta_c = 17.0
    c = frac * model.link_length_mm[link - 1]
    ratio = float(sticking_friction_ratio(model, ta_c, link, c))
    obj = place_object(model, link=link, fraction=frac, ta_contact_nmm=ta_c, radius_mm=8.0)
    modes = [
        simulate_dynamics(model, obj, _ramp(final=ta_c + 0.1), tau_s=0.0, mu=mu).contact_mode
        for mu in (0.9 * ratio, 1.1 * ratio)
    ]
    assert modes == ["sliding", "sticking"]


def test_ou_noise_sd_and_correlation():
    rng = np.random.default_rng(0)
    t = np.arange(200_000) * 1e-3
    x = ou_noise(t, 0.003, 0.02, rng)
    assert np.std(x) == pytest.approx(0.003, rel=0.05)
    r1 = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert r1 == pytest.approx(np.exp(-1e-3 / 0.02), abs=0.01)
