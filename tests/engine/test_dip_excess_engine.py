"""The DIP's excess over the long K_c window, from softcontact's model, against the
independent engine's own quasi-static paths.

The estimator divides a DIP-range contact's 5 N·mm secant by the excess its model's
contact path gives at the contact's torque (softcontact.estimate.excess). The engine is
other physics (penalty contact, its own continuation, friction with stick and slip), so
this is the check that the excess, and its dependence on the contact torque, is the
finger's and not our simulator's.
"""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate import EstimatorContext
from tests.engine.contact_engine import Engine, Finger, engine_path, place_object

CFG = load_pipeline()
EST = CFG.estimate
CTX = EstimatorContext.from_pipeline(CFG)


def _ratio(tc: float, fraction: float, radius: float, mu: float) -> float:
    """The engine's least-squares secant over the long window over the one over the short."""
    f = Finger.from_pipeline(CFG, tau=0.0)
    eng = Engine(f, place_object(f, 7, fraction, tc, radius), radius, mu=mu)
    tas, ths = engine_path(eng, tc, EST.kc_window_long_nmm + 0.1, step=0.1)

    def secant(rise):
        on = (tas >= tc) & (tas <= tc + rise + 1e-9)
        return np.polyfit(ths[on], tas[on], 1)[0]

    return secant(EST.kc_window_long_nmm) / secant(EST.kc_window_nmm)


@pytest.mark.parametrize("tc", [14.0, 17.0, 20.0])
def test_the_engines_dip_stiffens_as_the_model_says(tc):
    """Frictionless and μ 0.6, both DIP positions, objects of radius 4 and 25 mm: the
    engine's ratio lies within the excess's SD on the mean, and each within 3 SD."""
    excess, sd = CTX.dip_excess.at(tc, EST.kc_window_long_nmm)
    ratios = np.array(
        [
            _ratio(tc, fraction, radius, mu)
            for fraction in (0.35, 0.8)
            for radius in (4.0, 25.0)
            for mu in (0.0, 0.6)
        ]
    )
    assert np.all(ratios > 1.0)
    assert abs(ratios.mean() - excess) < sd, (ratios, excess, sd)
    assert np.all(np.abs(ratios - excess) < 3 * sd), (ratios, excess, sd)
