"""A sticking and a sliding contact's path after contact, from softcontact's model (the
rolling and the frictionless continuation, ``trace_single_contact``), against the
independent engine's own quasi-static paths (penalty contact, tangential anchor springs,
its own Newton continuation).

The estimator weighs each contact hypothesis with what the model says its secants read
after contact: over the K_c window (the excess over the first-contact K_c) and over the
long window (its ratio to the short one). A sticking contact's secants barely rise, a
sliding one's rise by a fifth over 5 N·mm: that is how the estimator tells a sticking
contact at A from a sliding one at B. These tests hold both to the engine.
"""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate import EstimatorContext
from softcontact.model import FingerModel, kc_first_contact, kc_first_contact_sticking
from softcontact.sim.contact import place_object as model_place_object
from softcontact.sim.contact import trace_single_contact
from tests.engine.contact_engine import Engine, Finger, engine_path, place_object

CFG = load_pipeline()
EST = CFG.estimate
MODEL = FingerModel.from_config(CFG.finger)
CTX = EstimatorContext.from_pipeline(CFG)
SHORT, LONG = EST.kc_window_nmm, EST.kc_window_long_nmm

#: (fraction, radius mm, T_c N·mm, μ): μ 0.6 holds these DIP contacts (the engine's anchor
#: never moves over the long window), μ 0 lets them slide.
CASES = [
    (0.25, 17.0, 18.4, 0.6),
    (0.51, 4.0, 18.6, 0.6),
    (0.76, 17.0, 18.6, 0.6),
    (0.3, 20.0, 15.0, 0.0),
    (0.5, 10.0, 17.0, 0.0),
    (0.8, 17.0, 18.7, 0.0),
]


def _secant(ta, th, tc, rise):
    on = (ta >= tc - 1e-9) & (ta <= tc + rise + 1e-9)
    return np.polyfit(th[on], ta[on], 1)[0]


def _engine(fraction, radius, tc, mu):
    """The engine's secants over the two windows and its tangent at contact."""
    f = Finger.from_pipeline(CFG, tau=0.0)
    eng = Engine(f, place_object(f, 7, fraction, tc, radius), radius, mu=mu)
    ta, th = engine_path(eng, tc, LONG + 0.1, step=0.05)
    tangent = 0.05 / (th[2] - th[1])
    return _secant(ta, th, tc, SHORT), _secant(ta, th, tc, LONG), tangent


def _model(fraction, radius, tc, sticking):
    obj = model_place_object(MODEL, link=7, fraction=fraction, ta_contact_nmm=tc, radius_mm=radius)
    p = trace_single_contact(
        MODEL, obj, link=7, ta_start_nmm=tc, ta_end_nmm=tc + LONG + 0.1, sticking=sticking,
        step_nmm=0.05,
    )  # fmt: skip
    first = kc_first_contact_sticking if sticking else kc_first_contact
    kc0 = float(first(MODEL, tc, 7, fraction * MODEL.link_length_mm[6]))
    ta, th = p.ta_nmm, p.theta_a_rad
    return _secant(ta, th, tc, SHORT), _secant(ta, th, tc, LONG), kc0


@pytest.mark.parametrize(("fraction", "radius", "tc", "mu"), CASES)
def test_the_models_path_is_the_engines(fraction, radius, tc, mu):
    """Same contact, same finger: the model's excess over its own first-contact K_c and its
    long-to-short ratio are the engine's to 0.005 (the engine's penalty spring and
    anchors are 100 N/mm, not rigid)."""
    e_short, e_long, e_tan = _engine(fraction, radius, tc, mu)
    m_short, m_long, m_tan = _model(fraction, radius, tc, sticking=mu > 0)
    assert e_tan == pytest.approx(m_tan, rel=0.005)
    assert e_short / e_tan == pytest.approx(m_short / m_tan, abs=0.005)
    assert e_long / e_short == pytest.approx(m_long / m_short, abs=0.005)


@pytest.mark.parametrize(("fraction", "radius", "tc", "mu"), CASES)
def test_the_estimators_excess_and_ratio_hold_the_engines(fraction, radius, tc, mu):
    """The estimator's per-position excess and ratio (the mean over object radii, not this
    contact's radius) hold the engine's within 3 SD of their spread, each mode its own;
    and the other mode's ratio lies more than 3 SD (both spreads) away."""
    e_short, e_long, e_tan = _engine(fraction, radius, tc, mu)
    fr = np.array([fraction])
    short = CTX.dip_excess.short_at(tc, SHORT, fr)
    ratio = CTX.dip_excess.ratio_at(tc, LONG, fr)
    mode = "sticking" if mu > 0 else "sliding"
    other = "sliding" if mu > 0 else "sticking"
    mean, sd = getattr(short, mode)[0], getattr(short, f"{mode}_sd")[0]
    assert abs(e_short / e_tan - mean) < 3 * sd + 0.005, (e_short / e_tan, mean, sd)
    mean, sd = getattr(ratio, mode)[0], getattr(ratio, f"{mode}_sd")[0]
    assert abs(e_long / e_short - mean) < 3 * sd + 0.005, (e_long / e_short, mean, sd)
    apart = abs(e_long / e_short - getattr(ratio, other)[0])
    assert apart > 3 * np.hypot(sd, getattr(ratio, f"{other}_sd")[0]), (apart, ratio)
