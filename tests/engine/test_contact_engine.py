"""Physics self-checks of the independent contact engine against facts it was not built from:
docs/model.md's golden free closing (§3) and first-contact stiffness (§5), the exponential
relaxation of a Kelvin–Voigt finger (§8), the series compliance of a penalty contact
(derived in the engine's module doc) and the sticking bound of §9."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from tests.engine.contact_engine import (
    Drive,
    Effects,
    Engine,
    Finger,
    Friction,
    engine_kc,
    place_object,
    run,
    write_corpus,
)

F = Finger.from_pipeline()


def _tangent_kc(engine: Engine, ta: float, d: float = 0.01) -> float:
    """dT_a/dθ_a at first contact: tangents over d and 2d, extrapolated to 0 (Richardson),
    which removes the stiffening that follows contact (docs/model.md §7)."""
    k1 = engine_kc(engine, ta, span=d, step=d)[1]
    k2 = engine_kc(engine, ta, span=2 * d, step=2 * d)[1]
    return 2 * k1 - k2


def _contact_force_rate(engine: Engine, ta: float, d: float = 0.01) -> float:
    """df_n/dT_a (1/mm) just after first contact, quasi-static."""
    fr = Friction.none(F.n)
    th = F.free_static(np.array([ta]))[0]
    th, _, fr, _, c = engine.step(th, 1.0, fr, ta=ta + d, guess=(th, ta + d))
    return float(c.fn[0].sum() / d)


@pytest.mark.parametrize(("ta", "theta_a"), [(16.0, 0.83677), (20.0, 1.56159)])
def test_free_quasi_static_closing_matches_the_golden_values(ta, theta_a):
    th, _ = Engine(F).free_step(np.zeros(F.n), 1e-3, ta=ta)
    assert th @ F.X == pytest.approx(theta_a, abs=5e-6)
    # and through the time stepping of a slow ramp (τ = 0: every sample is an equilibrium)
    tr = run(Engine(F), Drive(rate=4.0, final_ta=23.0))
    k = int(np.argmin(np.abs(tr.ta[: tr.ta.argmax()] - ta)))
    assert tr.ta[k] == pytest.approx(ta, abs=1e-9)
    assert tr.theta_a[k] == pytest.approx(theta_a, abs=5e-6)


def test_a_torque_step_relaxes_with_the_lag_time_constant_in_every_joint():
    tau, dt = 0.1, 1e-4
    f = Finger.from_pipeline(tau=tau)
    eng = Engine(f)
    th = f.free_static(np.array([15.0]))[0]
    end = f.free_static(np.array([18.0]))[0]
    path = []
    for _ in range(3000):  # 0.3 s at 10 kHz
        th, _ = eng.free_step(th, dt, ta=18.0)
        path.append(th)
    dev = (end - np.array(path)) / (end - f.free_static(np.array([15.0]))[0])
    t = dt * np.arange(1, 3001)
    assert np.all(np.abs(end - f.free_static(np.array([15.0]))[0]) > 1e-3)  # all joints turn
    for j in range(f.n):  # each joint: dev = exp(-t/τ) (backward Euler: τ + dt/2)
        slope = np.polyfit(t, np.log(dev[:, j]), 1)[0]
        assert -1.0 / slope == pytest.approx(tau + dt / 2, rel=2e-3)
    assert np.ptp(dev[1500]) < 1e-9  # one relaxation for the whole finger


@pytest.mark.parametrize(
    ("link", "fraction", "golden"), [(7, 0.4, 35.758), (1, 0.4, 9.701), (5, 0.6, 13.692)]
)
def test_frictionless_penalty_kc_approaches_the_golden_kc(link, fraction, golden):
    center = place_object(F, link, fraction, 16.0, 10.0)
    ks = [_tangent_kc(Engine(F, center, 10.0, k_pen=kp), 16.0) for kp in (50.0, 200.0, 1e4)]
    assert ks[0] < ks[1] < ks[2]  # the penalty's compliance only lowers K
    assert ks[2] == pytest.approx(golden, abs=2e-3)


@pytest.mark.parametrize(("link", "fraction"), [(1, 0.4), (4, 0.5), (7, 0.4)])
def test_penalty_lowers_kc_by_its_series_compliance(link, fraction):
    """1/K(k_pen) − 1/K_rigid = (df_n/dT_a)²/k_pen (the engine's module doc)."""
    center = place_object(F, link, fraction, 16.0, 10.0)
    rigid = _tangent_kc(Engine(F, center, 10.0, k_pen=1e6), 16.0)
    for kp in (20.0, 50.0):
        eng = Engine(F, center, 10.0, k_pen=kp)
        deficit = 1.0 / _tangent_kc(eng, 16.0) - 1.0 / rigid
        rate = _contact_force_rate(Engine(F, center, 10.0, k_pen=1e6), 16.0)
        assert deficit == pytest.approx(rate**2 / kp, rel=0.05)


@pytest.mark.parametrize(("link", "fraction"), [(7, 0.4), (7, 0.8), (5, 0.5), (1, 0.4)])
def test_friction_sticks_when_large_and_never_lowers_kc(link, fraction):
    center = place_object(F, link, fraction, 16.0, 10.0)
    kc = {mu: _tangent_kc(Engine(F, center, 10.0, mu=mu), 16.0) for mu in (0.0, 0.3, 5.0)}
    assert kc[0.0] <= kc[0.3] * (1 + 1e-6) <= kc[5.0] * (1 + 2e-6)
    if link > 1:  # the tangential row adds a constraint beyond link 1 (docs/model.md §9)
        assert kc[5.0] > 1.3 * kc[0.0]
    tr = run(Engine(F, center, 10.0, mu=5.0), Drive(final_ta=18.0))
    closing = np.arange(tr.t.size) < np.argmax(tr.ta)
    held = (tr.pen[:, link - 1] > 0) & closing
    assert held.sum() > 100
    assert not tr.slipped[held, link - 1].any()  # μ = 5: never slips while closing


def test_friction_kc_agrees_with_the_model_of_docs_model_9():
    """Two formulations of §9 (the engine's anchor springs, the model's closed form): the
    cone-edge slip and the sticking K_c agree to 0.2 % with stiff springs."""
    from softcontact.model import FingerModel
    from softcontact.model.stiffness import kc_first_contact_friction

    model = FingerModel.from_config(load_pipeline().finger)
    center = place_object(F, 7, 0.8, 16.0, 10.0)
    for mu in (0.3, 5.0):
        eng = Engine(F, center, 10.0, mu=mu, k_pen=1e4, k_tan=1e4)
        ref = float(kc_first_contact_friction(model, 16.0, 7, 0.8 * 22.0, mu))
        assert _tangent_kc(eng, 16.0) == pytest.approx(ref, rel=2e-3)


def test_first_contact_is_where_the_object_was_placed(tmp_path):
    write_corpus(tmp_path, 2, 11, Effects(lag_s=0.05, mu=0.3), workers=1)
    import pandas as pd

    truth = pd.read_csv(tmp_path / "truth.csv")
    hit = truth[truth["contact"]]
    assert len(hit) >= 1
    assert (hit["link"] == hit["planned_link"]).all()
    assert np.allclose(hit["position_fraction"], hit["planned_fraction"], atol=0.01)
    # the lag delays contact: the torque there is above the quasi-static contact torque
    ramp = hit[hit["drive"] == "ramp"]
    assert (ramp["ta_contact_nmm"] > ramp["ta_contact_static_nmm"] + 0.1).all()
    header = (tmp_path / "logs" / "e000.csv").read_text().splitlines()[0]
    assert header == "time_s,current_a,position_rad"
    assert (tmp_path / "calibration" / "free_000.csv").is_file()
    true = load_pipeline(tmp_path / "true_pipeline.toml")
    assert true.finger.lag_time_constant_s == 0.05
