"""The finger's stiffening after first contact, against two formulations of the physics.

A K_c secant over a window W after contact reads above the first-contact K_c of the model's
tables, because the finger keeps stiffening as the contact force grows. The estimator
takes that rise as (1 + a·W) per phalanx (``estimate.kc_stiffening_per_nmm``, ± its SD;
docs/model.md §7). Here the settings are held against the simulator's quasi-static contact
path (docs/model.md §6: constrained energy minimisation, least-squares secant) and against
the independent time-stepping contact engine (penalty contact, endpoint secant over its
first-step tangent) — neither is the estimator's code.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from softcontact.config import PHALANGES, load_pipeline
from softcontact.errors import ModelError
from softcontact.model import FingerModel
from softcontact.model.stiffness import kc_first_contact
from softcontact.sim.contact import place_object, trace_contact
from tests.engine import contact_engine as ce

CFG = load_pipeline()
MODEL = FingerModel.from_config(CFG.finger)
F = ce.Finger.from_pipeline(CFG)
TC = 17.0
GRID = list(
    itertools.product(range(1, MODEL.n_joints + 1), (0.2, 0.4, 0.6, 0.8), (5.0, 12.0, 22.0))
)


def _quasi_static(link: int, fraction: float, radius: float, w: float) -> float | None:
    try:
        obj = place_object(MODEL, link=link, fraction=fraction, ta_contact_nmm=TC, radius_mm=radius)
        path = trace_contact(MODEL, obj, link=link, ta_start_nmm=TC, ta_end_nmm=TC + w + 0.1)
    except ModelError:
        return None
    ta = np.linspace(TC, TC + w, 151)
    secant = np.polyfit(np.interp(ta, path.ta_nmm, path.theta_a_rad), ta, 1)[0]
    return secant / float(
        kc_first_contact(MODEL, TC, link, fraction * MODEL.link_length_mm[link - 1])
    )


def _engine(link: int, fraction: float, radius: float, w: float) -> float | None:
    center = ce.place_object(F, link, fraction, TC, radius)
    if center is None:
        return None
    secant, tangent = ce.engine_kc(ce.Engine(F, center, radius), TC, span=w)
    return secant / tangent


@pytest.mark.parametrize("w", [1.5, 3.0])
@pytest.mark.parametrize("source", [_quasi_static, _engine], ids=["quasi-static", "engine"])
@pytest.mark.parametrize("phalanx", PHALANGES)
def test_the_stiffening_setting_is_the_physics(phalanx, source, w):
    k = PHALANGES.index(phalanx)
    a, sd = CFG.estimate.kc_stiffening_per_nmm[k], CFG.estimate.kc_stiffening_sd_per_nmm[k]
    links = [j + 1 for j, p in enumerate(MODEL.phalanx) if p == phalanx]
    found = [source(link, f, r, w) for link, f, r in GRID if link in links]
    excess = np.array([e for e in found if e is not None])
    assert excess.size >= 4
    expected = 1.0 + a * w
    # the setting's centre within its SD of the physics' median ...
    assert abs(np.median(excess) - expected) <= sd * w, (np.median(excess), expected)
    # ... and its SD covering most of the spread (a contact moving onto the next link
    # stiffens far more: the tail beyond)
    assert np.mean(np.abs(excess - expected) <= 2.5 * sd * w + 0.01) >= 0.75, excess.round(3)
