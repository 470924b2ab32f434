"""The estimator's friction-coefficient hypotheses: the tabulated K_c is the model's, and a
K_c measured from a contact with friction is called on the right phalanx and mode."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate.classify import KcTable, classify_kc, model_friction_grid
from softcontact.model import FingerModel, sticking_friction_ratio
from softcontact.model.stiffness import kc_first_contact_friction

MODEL = FingerModel.from_config(load_pipeline().finger)
MUS = (0.0, 0.15, 0.3, 0.45, 0.6)
FR = np.linspace(0.01, 0.99, 99)


@pytest.mark.parametrize("ta", [10.0, 14.0, 16.0, 20.0, 24.0])
def test_friction_grid_is_the_models_kc(ta):
    """The per-torque fast grid equals the model's kc_first_contact_friction point by point,
    and the sticks mask is the model's friction ratio against μ."""
    kc, sticks = model_friction_grid(MODEL, np.array([ta]), FR, MUS)
    for k, mu in enumerate(MUS):
        for j in range(MODEL.n_joints):
            c = FR * MODEL.link_length_mm[j]
            ref = kc_first_contact_friction(MODEL, ta, j + 1, c, mu)
            np.testing.assert_allclose(kc[0, k, j], ref, rtol=1e-10)
            ratio = sticking_friction_ratio(MODEL, ta, j + 1, c)
            np.testing.assert_array_equal(sticks[0, k, j], (ratio <= mu) & (ratio > 0))


def test_frictionless_hypothesis_alone_is_the_sliding_classifier():
    """A single μ = 0 hypothesis gives the sliding-only classifier's call."""
    table = KcTable.build(MODEL, friction_coefficients=(0.0,))
    kc_mu, sticks = table.at_friction(17.0)
    for kc in (9.8, 13.0, 19.0, 40.0, 70.0):
        a = classify_kc(
            MODEL,
            17.0,
            kc,
            0.5,
            model_rel_uncertainty=0.04,
            dip_ab_boundary=0.6,
            friction_hypotheses=(kc_mu, sticks),
        )
        b = classify_kc(
            MODEL,
            17.0,
            kc,
            0.5,
            model_rel_uncertainty=0.04,
            dip_ab_boundary=0.6,
            grid=table.at(17.0),
            modes=("sliding",),
        )
        assert (a.phalanx, a.link, a.fraction, a.dip_position) == (
            b.phalanx,
            b.link,
            b.fraction,
            b.dip_position,
        )
        assert a.confidence == pytest.approx(b.confidence)
        assert a.contact_mode == "sliding"


def test_sticking_dip_contact_is_called_sticking():
    """At 20 N·mm a DIP contact needs a friction ratio of ~0.25: with μ = 0.6 it sticks, and
    its (sticking) K_c is called DIP, sticking, on the right side of the A/B boundary."""
    table = KcTable.build(MODEL, friction_coefficients=MUS)
    c = 0.85 * MODEL.link_length_mm[6]
    kc = float(kc_first_contact_friction(MODEL, 20.0, 7, c, 0.6))
    assert float(sticking_friction_ratio(MODEL, 20.0, 7, c)) < 0.3
    cls = classify_kc(
        MODEL,
        20.0,
        kc,
        0.02 * kc,
        model_rel_uncertainty=0.04,
        dip_ab_boundary=0.6,
        friction_hypotheses=table.at_friction(20.0),
    )
    assert cls.phalanx == "DIP"
    assert cls.contact_mode == "sticking"
    assert cls.p_sticking > 0.5
