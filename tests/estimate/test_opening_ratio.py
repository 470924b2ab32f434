"""The opening ratio's model side: each friction hypothesis's prediction, checked against a
second formulation, and how the classifier weighs a measured ratio."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.errors import ModelError
from softcontact.estimate.classify import (
    OpeningRatio,
    classify_kc,
    model_friction_grid,
    model_opening_ratio_grid,
)
from softcontact.model import FingerModel, kc_first_contact_friction, sticking_friction_ratio

MODEL = FingerModel.from_config(load_pipeline().finger)
L7 = float(MODEL.link_length_mm[-1])
MUS = (0.0, 0.15, 0.3, 0.45, 0.6)
FR = np.linspace(0.1, 0.9, 9)


def test_prediction_is_the_reversed_friction_over_the_forward_one():
    """Slipping points: K_c(−μ)/K_c(+μ) of ``kc_first_contact_friction`` (the per-point
    formulation, from the sticking rates and the cone's edge); elsewhere 1."""
    ta = np.array([14.0, 17.0, 20.0])
    grid = model_opening_ratio_grid(MODEL, ta, FR, MUS)
    for i, t in enumerate(ta):
        need = sticking_friction_ratio(MODEL, t, 7, FR * L7)
        for k, mu in enumerate(MUS):
            ahead = kc_first_contact_friction(MODEL, t, 7, FR * L7, mu)
            back = kc_first_contact_friction(MODEL, t, 7, FR * L7, -mu)
            want = np.where((need > mu) & (mu > 0), back / ahead, 1.0)
            np.testing.assert_allclose(grid[i, k, 6], want, rtol=1e-9)


def test_prediction_limits():
    """μ 0 reads 1 everywhere; a slipping contact opens softer (< 1), more so with more
    friction; where a μ holds the contact, 1."""
    grid = model_opening_ratio_grid(MODEL, np.array([15.0]), FR, MUS)[0]
    assert np.all(grid[0] == 1.0)
    slipping = grid[1:, 6]
    assert np.all(slipping < 1.0)
    assert np.all(np.diff(slipping, axis=0) < 0)
    _, sticks = model_friction_grid(MODEL, np.array([21.0]), FR, (0.6,))
    held = model_opening_ratio_grid(MODEL, np.array([21.0]), FR, (0.6,))[0, 0]
    assert np.all(held[sticks[0, 0]] == 1.0)


def _call(kc: float, ratio: float | None) -> float:
    """p(A | DIP) of a DIP-range K_c at T_c 17 under the default friction list."""
    ta, fr = 17.0, np.linspace(0.01, 0.99, 99)
    kc_mu, sticks = model_friction_grid(MODEL, np.array([ta]), fr, MUS)
    opening = None
    if ratio is not None:
        pred = model_opening_ratio_grid(MODEL, np.array([ta]), fr, MUS)[0]
        opening = OpeningRatio(ratio, 0.03, pred, 0.06)
    c = classify_kc(
        MODEL, ta, kc, 0.02 * kc, model_rel_uncertainty=0.03, dip_ab_boundary=0.6,
        fractions=fr, friction_hypotheses=(kc_mu[0], sticks[0]),
        friction_prior=(2, 1, 1, 1, 1), opening=opening,
    )  # fmt: skip
    assert c.phalanx == "DIP"
    return float(c.p_dip_a)


def test_the_opening_tells_slipping_at_a_from_frictionless_at_b():
    """K_c 57 N·mm/rad at T_c 17 is a frictionless contact at 0.77 or one slipping with
    μ 0.6 near 0.4 (K_c 59 there). Without the opening the call is open; an opening at
    0.55 (what μ 0.6 predicts at 0.4) names A; one at 1 leans to B (a contact sticking
    at A retraces its path too, and a slipping one may stick again: A keeps a share)."""
    kc = float(kc_first_contact_friction(MODEL, 17.0, 7, 0.77 * L7, 0.0))
    alone, slipped, retraced = _call(kc, None), _call(kc, 0.55), _call(kc, 1.0)
    assert slipped > 0.9 > alone
    assert retraced < alone
    assert retraced < 0.3


def test_opening_shape_must_match_the_hypotheses():
    fr = np.linspace(0.01, 0.99, 99)
    kc_mu, sticks = model_friction_grid(MODEL, np.array([17.0]), fr, MUS)
    bad = OpeningRatio(1.0, 0.03, np.ones((2, 7, 99)), 0.06)
    with pytest.raises(ModelError, match=r"opening\.predicted"):
        classify_kc(
            MODEL, 17.0, 60.0, 1.0, model_rel_uncertainty=0.03, dip_ab_boundary=0.6,
            fractions=fr, friction_hypotheses=(kc_mu[0], sticks[0]), opening=bad,
        )  # fmt: skip
