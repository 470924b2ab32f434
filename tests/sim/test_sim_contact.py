"""Contact simulation (docs/model.md §6): first-contact slope = K_c, f ≥ 0, equilibrium."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import minimize

from softcontact.errors import ModelError
from softcontact.model import actuator_angle, contact_force, kc_first_contact
from softcontact.sim import simulate_closing
from softcontact.sim.contact import palmar_gaps, place_object, trace_contact

# Written here from docs/model.md §2, independently of softcontact.sim.sensor.
N, ETA, KM, IF, RS, R1 = 64.0, 0.70, 2.68, 0.027, 5.0, 5.0

CASES = [(1, 0.5), (2, 0.5), (3, 0.5), (4, 0.5), (5, 0.5), (6, 0.5), (7, 0.4), (7, 0.8)]


def _actuation(log, rest_window_s=0.2, v_rest=0.02):
    """T_a and θ_a from a log's current and motor angle (docs/model.md §2)."""
    t, i, phi = log.t_s, log.current_a, log.position_rad
    phi_rest = phi[t < t[0] + rest_window_s].mean()
    theta_a = (phi - phi_rest) / N * (RS / R1)
    v = np.gradient(theta_a, t)
    sgn = np.where(np.abs(v) > v_rest, np.sign(v), 0.0)
    ta = N * ETA * KM * (i - IF * sgn) * (R1 / RS)
    return ta, theta_a


def _short(cfg, final):
    return cfg.replace(simulate=dataclasses.replace(cfg.simulate, final_ta_nmm=final))


@pytest.mark.parametrize(("link", "fraction"), CASES)
def test_log_slope_after_contact_is_kc(cfg, model, link, fraction):
    ta_c = 17.0
    log = simulate_closing(
        _short(cfg, ta_c + 1.0),
        link=link,
        fraction=fraction,
        ta_contact_nmm=ta_c,
        radius_mm=8.0,
        drive="ramp",
        noise_a=0.0,
        seed=1,
        quantised=False,
    )
    ta, th = _actuation(log)
    window = (log.t_s > log.truth.t_contact_s + 0.002) & (ta <= ta_c + 0.2) & (ta > ta_c)
    assert window.sum() > 20
    slope = np.polyfit(th[window], ta[window], 1)[0]
    kc = float(kc_first_contact(model, ta_c, link, fraction * model.link_length_mm[link - 1]))
    assert slope == pytest.approx(kc, rel=0.02)
    assert log.truth.kc_model_nmm_per_rad == pytest.approx(kc, rel=1e-12)


@pytest.mark.parametrize(("link", "fraction"), [(1, 0.5), (5, 0.5), (7, 0.4), (7, 0.8)])
def test_quantisation_leaves_the_slope(cfg, model, link, fraction):
    """ADC steps and position counts on (noise off): over a 1 N·mm fit window the slope is
    the unquantised one within 1.5 %."""
    ta_c = 16.0
    slopes = []
    for quantised in (True, False):
        log = simulate_closing(
            _short(cfg, ta_c + 2.0),
            link=link,
            fraction=fraction,
            ta_contact_nmm=ta_c,
            radius_mm=8.0,
            drive="servo",
            noise_a=0.0,
            seed=2,
            quantised=quantised,
        )
        ta, th = _actuation(log)
        th_c = float(actuator_angle(model, ta_c))
        kc = float(kc_first_contact(model, ta_c, link, fraction * model.link_length_mm[link - 1]))
        window = (th > th_c + 0.002) & (th < th_c + 1.0 / kc)
        slopes.append(np.polyfit(th[window], ta[window], 1)[0])
    assert slopes[0] == pytest.approx(slopes[1], rel=0.015)


@pytest.mark.parametrize(("link", "fraction"), CASES)
def test_path_slope_at_contact_is_kc(model, link, fraction):
    ta_c = 16.0
    obj = place_object(model, link=link, fraction=fraction, ta_contact_nmm=ta_c, radius_mm=5.0)
    p = trace_contact(
        model, obj, link=link, ta_start_nmm=ta_c, ta_end_nmm=ta_c + 0.05, step_nmm=0.01
    )
    slope = (p.ta_nmm[1] - p.ta_nmm[0]) / (p.theta_a_rad[1] - p.theta_a_rad[0])
    kc = float(kc_first_contact(model, ta_c, link, fraction * model.link_length_mm[link - 1]))
    assert slope == pytest.approx(kc, rel=0.005)


@pytest.mark.parametrize(
    ("link", "fraction", "radius"), [(4, 0.5, 25.0), (6, 0.5, 25.0), (3, 0.5, 25.0), (7, 0.6, 3.0)]
)
def test_force_never_negative_and_equilibrium(model, link, fraction, radius):
    ta_c = 16.0
    obj = place_object(model, link=link, fraction=fraction, ta_contact_nmm=ta_c, radius_mm=radius)
    p = trace_contact(model, obj, link=link, ta_start_nmm=ta_c, ta_end_nmm=24.0)
    assert p.ta_nmm[-1] == pytest.approx(24.0)
    assert np.all(p.force_n[p.in_contact] >= -1e-9)
    assert np.all(p.force_n[~p.in_contact] == 0.0)
    assert p.residual.max() < 1e-8
    gaps = palmar_gaps(model, p.theta_rad, obj)[0]
    assert gaps.min() > -1e-7  # no link inside the object
    assert np.all(np.diff(p.theta_a_rad) > 0)
    # elastic joints never below their stop
    assert p.theta_rad[:, model.elastic].min() >= -1e-9
    # with one contact inside a link, the force is Eq. 12's
    single = np.flatnonzero(p.in_contact.sum(axis=1) == 1)[::25]
    for k in single:
        m = int(np.flatnonzero(p.in_contact[k])[0])
        s = p.tangent_mm[k, m]
        if 0.0 < s < model.link_length_mm[m]:
            f12 = float(contact_force(model, p.theta_rad[k], p.ta_nmm[k], m + 1, s))
            assert f12 == pytest.approx(p.force_n[k, m], rel=1e-6, abs=1e-9)


def test_equilibrium_is_the_constrained_energy_minimum(model):
    """An independent solver (SLSQP on spring energy minus actuator work) agrees."""
    ta_c, link = 16.0, 5
    obj = place_object(model, link=link, fraction=0.5, ta_contact_nmm=ta_c, radius_mm=10.0)
    p = trace_contact(model, obj, link=link, ta_start_nmm=ta_c, ta_end_nmm=20.0)
    K, X, th0 = model.stiffness_nmm_per_rad, model.transmission, model.preload_rad
    for ta in (17.0, 19.0, 20.0):
        k = int(np.argmin(np.abs(p.ta_nmm - ta)))
        ta = p.ta_nmm[k]

        def energy(th, ta=ta):
            return 0.5 * np.sum(K * (th + th0) ** 2) - ta * X @ th

        cons = [{"type": "ineq", "fun": lambda th: palmar_gaps(model, th, obj)[0]}]
        bounds = [(0.0, None) if e else (None, None) for e in model.elastic]
        res = minimize(
            energy,
            p.theta_rad[k] + 0.02,
            method="SLSQP",
            bounds=bounds,
            constraints=cons,
            options={"ftol": 1e-12, "maxiter": 500},
        )
        # status 8 is SLSQP giving up on its line search at machine precision
        assert res.status in (0, 8)
        assert res.x == pytest.approx(p.theta_rad[k], abs=2e-4)
        # its multiplier of link 5's gap is the contact force
        assert res.multipliers[link - 1] == pytest.approx(p.force_n[k, link - 1], rel=2e-3)


@pytest.mark.parametrize("drive", ["ramp", "servo"])
def test_no_contact_follows_free_curve(cfg, model, drive):
    log = simulate_closing(cfg, link=None, drive=drive, noise_a=0.0, seed=3, quantised=False)
    ta, th = _actuation(log)
    moving = np.abs(np.gradient(th, log.t_s)) > 0.02
    moving &= np.roll(moving, 1) & np.roll(moving, -1)  # not at the start or stop sample
    assert moving.sum() > 1000
    assert np.abs(actuator_angle(model, ta[moving]) - th[moving]).max() < 1e-6
    assert not log.truth.contact
    assert np.isnan(log.truth.t_contact_s)


def test_contact_log_follows_free_curve_before_contact(cfg, model):
    log = simulate_closing(
        cfg,
        link=7,
        fraction=0.8,
        ta_contact_nmm=18.0,
        radius_mm=6.0,
        drive="ramp",
        noise_a=0.0,
        seed=4,
        quantised=False,
    )
    ta, th = _actuation(log)
    before = (log.t_s < log.truth.t_contact_s) & (np.gradient(th, log.t_s) > 0.02)
    assert np.abs(actuator_angle(model, ta[before]) - th[before]).max() < 1e-6
    after = (log.t_s > log.truth.t_contact_s + 0.1) & (np.gradient(th, log.t_s) > 0.02)
    assert np.all(actuator_angle(model, ta[after]) - th[after] > 1e-3)  # lags the free curve
    assert log.truth.ta_contact_nmm == pytest.approx(18.0, abs=1e-6)
    assert log.truth.theta_a_contact_rad == pytest.approx(float(actuator_angle(model, 18.0)))
    assert log.truth.dip_position == "B"
    assert log.truth.phalanx == "DIP"


def test_servo_stalls_at_current_limit(cfg, model):
    log = simulate_closing(
        cfg,
        link=2,
        fraction=0.5,
        ta_contact_nmm=15.0,
        radius_mm=5.0,
        drive="servo",
        noise_a=0.0,
        seed=5,
        quantised=False,
    )
    assert log.truth.stalled
    limit = cfg.actuator.current_limit_a
    assert log.current_a.max() == pytest.approx(limit, abs=1e-9)
    assert np.all(log.current_a <= limit + 1e-9)
    end = log.t_s > log.t_s[-1] - cfg.simulate.hold_s / 2
    assert np.ptp(log.position_rad[end]) == 0.0  # stalled


def test_lag_makes_theta_a_trail(cfg, model):
    log0 = simulate_closing(cfg, link=None, noise_a=0.0, seed=6, quantised=False, lag_s=0.0)
    log1 = simulate_closing(cfg, link=None, noise_a=0.0, seed=6, quantised=False, lag_s=0.05)
    k = np.searchsorted(log0.t_s, log0.t_s[0] + 4.0)
    assert log1.ta_nmm[k] == pytest.approx(log0.ta_nmm[k])
    lag = log0.theta_a_rad[k] - log1.theta_a_rad[k]
    # first-order lag behind a ramp: rate·lag·dθ/dT_a, dθ/dT_a = 1/5.52 at these torques
    assert lag == pytest.approx(4.0 * 0.05 / 5.5202, rel=0.02)


@pytest.mark.parametrize(
    ("link", "fraction", "radius", "what"),
    [
        (5, 0.0, 5.0, "hidden"),
        (1, 0.3, 60.0, "palm"),
        (1, 0.5, 200.0, "touch"),
        (9, 0.5, 5.0, "range"),
    ],
)
def test_infeasible_contacts_are_refused(model, link, fraction, radius, what):
    with pytest.raises(ModelError):
        place_object(model, link=link, fraction=fraction, ta_contact_nmm=16.0, radius_mm=radius)
