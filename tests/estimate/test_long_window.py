"""The longer K_c window of DIP-range contacts.

The DIP keeps stiffening after contact, so a secant over 3 N·mm reads above the one over
1.5 N·mm by a ratio the estimator takes from its settings (``long_window_excess`` ± its SD).
The first test holds those two numbers against the simulator's quasi-static contact path
(docs/model.md §6), measured here with numpy's own line fit on the noise-free true T_a and
θ_a, not with the estimator's code. The others check what the estimator does with it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate import EstimatorContext, estimate_finger
from softcontact.signal.actuation import actuation_arrays
from softcontact.sim.commands import simulate_closing

CFG = load_pipeline()
EST = CFG.estimate


def _closing(fraction, radius, mu, *, noise_a=0.0, seed=1, tc=17.0):
    return simulate_closing(
        CFG,
        link=7,
        fraction=fraction,
        ta_contact_nmm=tc,
        radius_mm=radius,
        drive="ramp",
        noise_a=noise_a,
        seed=seed,
        quantised=noise_a > 0,
        contact_friction=mu,
    )


def _secant(log, rise_nmm):
    """dT_a/dθ_a over ``rise_nmm`` of torque after the true contact instant (least squares)."""
    k0 = int(np.searchsorted(log.t_s, log.truth.t_contact_s))
    ta, th = log.ta_nmm[k0:], log.theta_a_rad[k0:]
    on = ta <= ta[0] + rise_nmm
    return np.polyfit(th[on], ta[on], 1)[0]


def test_the_long_windows_excess_is_the_models_dip_stiffening():
    """Objects of radius 4–25 mm, both DIP positions, frictionless and μ 0.6: the ratio of
    the two secants has the mean and the spread the settings say."""
    ratios = np.array(
        [
            _secant(log, EST.kc_window_long_nmm) / _secant(log, EST.kc_window_nmm)
            for fraction in (0.35, 0.8)
            for radius in (4.0, 25.0)
            for mu in (0.0, 0.6)
            for log in [_closing(fraction, radius, mu)]
        ]
    )
    assert np.all(ratios > 1.0)  # the DIP stiffens after contact
    assert abs(ratios.mean() - EST.long_window_excess) < EST.long_window_excess_sd
    assert ratios.std() < 1.5 * EST.long_window_excess_sd
    assert np.all(np.abs(ratios - EST.long_window_excess) < 3 * EST.long_window_excess_sd)


def _estimate(log, **settings):
    cfg = CFG.replace(estimate=dataclasses.replace(CFG.estimate, **settings))
    ctx = EstimatorContext.from_pipeline(cfg)
    a = actuation_arrays(log.t_s, log.current_a, log.position_rad, cfg)
    return estimate_finger(
        log.t_s,
        log.current_a,
        log.position_rad,
        a["ta_nmm"],
        a["theta_a_rad"],
        a["direction"],
        ctx=ctx,
    )


def test_without_noise_the_short_window_is_kept():
    """Noise-free, the short window's SD is already below the excess's own: K_c is the
    1.5 N·mm secant exactly, whether the long window is on or off."""
    log = _closing(0.4, 8.0, 0.0)
    on, off = _estimate(log), _estimate(log, kc_window_long_nmm=0.0)
    assert on.kc_measured_nmm_per_rad == off.kc_measured_nmm_per_rad
    assert on.kc_sd_nmm_per_rad == off.kc_sd_nmm_per_rad


def test_in_heavy_noise_the_long_window_shrinks_the_sd_and_stays_honest():
    """8 mA of current noise on DIP contacts: the long window's K_c has a smaller SD, and
    its errors against the noise-free 1.5 N·mm secant are what that SD says (z-scores of
    mean ~0 and SD ~1 over the draws)."""
    z, shrink = [], []
    for seed in range(10):
        fraction = 0.4 if seed % 2 else 0.8
        noisy = _closing(fraction, 8.0, 0.0, noise_a=0.008, seed=seed)
        truth = _secant(_closing(fraction, 8.0, 0.0), EST.kc_window_nmm)
        on, off = _estimate(noisy), _estimate(noisy, kc_window_long_nmm=0.0)
        assert on.contact_detected and off.contact_detected
        shrink.append(off.kc_sd_nmm_per_rad / on.kc_sd_nmm_per_rad)
        z.append((on.kc_measured_nmm_per_rad - truth) / on.kc_sd_nmm_per_rad)
    assert np.median(shrink) > 1.2
    assert abs(np.mean(z)) < 0.7
    assert 0.4 < np.std(z) < 1.5


@pytest.mark.parametrize("off", [0.0, 1.5])
def test_the_long_window_switches_off(off):
    """``kc_window_long_nmm`` at or below ``kc_window_nmm`` switches it off: the result is
    the short window's at any noise."""
    log = _closing(0.8, 8.0, 0.0, noise_a=0.008, seed=3)
    a = _estimate(log, kc_window_long_nmm=off)
    b = _estimate(log, kc_window_long_nmm=off, long_window_excess=1.5)
    assert a.kc_measured_nmm_per_rad == b.kc_measured_nmm_per_rad
