"""The path after a DIP-range contact: what the secants read over first contact, per
position and mode, and the long-to-short ratio that tells a sticking contact from a
sliding one (softcontact.estimate.excess, docs/model.md §7).

K_c alone cannot tell a sticking contact at DIP position A from a sliding one at B: both
read the same K_c. The secant's rise after contact can: a sticking contact rolls on the
object and barely stiffens, a sliding one slides outward and stiffens by a fifth over
5 N·mm. The first tests hold the estimator's numbers against the simulator's closings
(their own time stepping and Coulomb friction), measured with numpy's line fit on the
noise-free T_a and θ_a; the last ones check the classifier's use of them.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate import EstimatorContext
from softcontact.estimate.classify import PathRatio, classify_kc
from softcontact.estimate.detect import window_excess
from softcontact.model import kc_first_contact, kc_first_contact_sticking
from softcontact.sim.commands import simulate_closing

CFG = load_pipeline()
EST = CFG.estimate
CTX = EstimatorContext.from_pipeline(CFG)
SHORT, LONG = EST.kc_window_nmm, EST.kc_window_long_nmm


def _closing(fraction, radius, mu, tc):
    return simulate_closing(
        CFG, link=7, fraction=fraction, ta_contact_nmm=tc, radius_mm=radius, drive="servo",
        noise_a=0.0, seed=1, quantised=False, contact_friction=mu,
    )  # fmt: skip


def _secant(log, rise_nmm):
    k0 = int(np.searchsorted(log.t_s, log.truth.t_contact_s))
    ta, th = log.ta_nmm[k0:], log.theta_a_rad[k0:]
    on = ta <= ta[0] + rise_nmm
    return np.polyfit(th[on], ta[on], 1)[0]


@pytest.mark.parametrize(("fraction", "radius", "mu", "tc", "mode"), [
    (0.35, 8.0, 0.0, 15.0, "sliding"), (0.8, 20.0, 0.0, 18.0, "sliding"),
    (0.5, 4.0, 0.6, 18.6, "sticking"), (0.8, 20.0, 0.6, 18.0, "sticking"),
])  # fmt: skip
def test_the_simulators_closings_read_the_excess_and_ratio(fraction, radius, mu, tc, mode):
    """Each closing against its own mode's numbers (the mean over object radii ± 3 SD of
    their spread, + 0.01 for the simulator's time stepping)."""
    log = _closing(fraction, radius, mu, tc)
    assert log.truth.contact_mode == mode
    first = kc_first_contact_sticking if mode == "sticking" else kc_first_contact
    kc0 = float(first(CTX.model, tc, 7, fraction * CTX.model.link_length_mm[6]))
    fr = np.array([fraction])
    short = CTX.dip_excess.short_at(tc, SHORT, fr)
    ratio = CTX.dip_excess.ratio_at(tc, LONG, fr)
    for got, want in [
        (_secant(log, SHORT) / kc0, short),
        (_secant(log, LONG) / _secant(log, SHORT), ratio),
    ]:
        mean, sd = getattr(want, mode)[0], getattr(want, f"{mode}_sd")[0]
        assert abs(got - mean) < 3 * sd + 0.01, (got, mean, sd)


def test_limits_of_the_excess_and_the_ratio():
    """The ratio of the short window to itself is 1; the excess is nearly linear in the
    window (3 N·mm's is twice 1.5's to within 0.01, short of the fingertip, where a
    sliding contact runs off the link); the ratio grows with the window; a sticking contact
    stiffens less than a sliding one."""
    fr = CTX.kc_table.fractions
    e1, e2 = (CTX.dip_excess.short_at(17.0, w, fr[10:80]) for w in (SHORT, 2 * SHORT))
    for mode in ("sliding", "sticking"):
        a, b = getattr(e1, mode), getattr(e2, mode)
        assert np.all(a > 1.0) and np.allclose(b - 1.0, 2.0 * (a - 1.0), atol=0.01)
    one = CTX.dip_excess.ratio_at(17.0, SHORT, fr)
    assert np.allclose(one.sliding, 1.0) and np.allclose(one.sticking, 1.0)
    ratios = [CTX.dip_excess.ratio_at(17.0, w, fr) for w in (2.5, 3.5, LONG)]
    for a, b in itertools.pairwise(ratios):
        assert np.all(b.sliding[10:90] > a.sliding[10:90])
        assert np.all(b.sticking[10:90] > a.sticking[10:90])
    assert np.all(ratios[-1].sticking[10:90] + 0.05 < ratios[-1].sliding[10:90])
    assert CTX.dip_excess.short_at(17.0, SHORT, fr) is not None
    assert CTX.dip_excess.short_at(13.0, SHORT, fr) is not None  # 14 N·mm held down to 12
    assert CTX.dip_excess.short_at(11.0, SHORT, fr) is None  # below the last breakaway (12)


def _classified(kc, ratio_value, ta=18.0, sd=0.01):
    """The classifier on a noise-free DIP-range K_c and a measured ratio (± sd)."""
    excess = window_excess(CTX, ta, SHORT)
    pred = CTX.dip_excess.ratio_at(ta, LONG, CTX.kc_table.fractions)
    ones = np.ones((CTX.model.n_joints, CTX.kc_table.fractions.size))
    slide, stick = ones.copy(), ones.copy()
    slide[-1], stick[-1] = pred.sliding, pred.sticking
    sd_slide, sd_stick = 0.0 * ones + 0.05, 0.0 * ones + 0.05
    sd_slide[-1], sd_stick[-1] = pred.sliding_sd, pred.sticking_sd
    path = PathRatio(
        long_kc=kc * ratio_value, long_kc_sd=0.01 * kc, ratio=ratio_value, ratio_sd=sd,
        sliding=slide, sliding_sd=sd_slide, sticking=stick, sticking_sd=sd_stick,
    )  # fmt: skip
    kw = dict(
        model_rel_uncertainty=EST.model_rel_uncertainty,
        dip_ab_boundary=EST.dip_ab_boundary,
        fractions=CTX.kc_table.fractions,
        friction_hypotheses=CTX.kc_table.at_friction(ta),
        friction_prior=EST.friction_prior,
        **excess,
    )
    return (
        classify_kc(CTX.model, ta, kc, 0.01 * kc, **kw),
        classify_kc(CTX.model, ta, kc, 0.01 * kc, path_ratio=path, **kw),
    )


def test_the_ratio_tells_a_sticking_a_from_a_sliding_b():
    """A K_c that a sliding contact at 0.8 reads (B) is also what a contact sticking
    (μ 0.6) near 0.45 reads (A). Alone it leaves A/B open; with the path's ratio the
    sliding one is B and sliding, the sticking one A and sticking."""
    ta, fr = 18.0, CTX.kc_table.fractions
    j = int(np.argmin(abs(fr - 0.8)))
    e = window_excess(CTX, ta, SHORT)
    kc = float(CTX.kc_table.at(ta)[-1, j] * e["kc_excess"][-1, j])
    pred = CTX.dip_excess.ratio_at(ta, LONG, fr)
    alone, slid = _classified(kc, float(pred.sliding[j]))
    assert 0.1 < alone.p_dip_a < 0.9 or alone.confidence < EST.min_confidence
    assert slid.dip_position == "B" and slid.p_dip_a < 0.1 and slid.p_sticking < 0.1
    # The same K_c read with a sticking contact's ratio: A, sticking.
    _, stuck = _classified(kc, float(np.interp(0.45, fr, pred.sticking)))
    assert stuck.dip_position == "A" and stuck.p_sticking > 0.9
