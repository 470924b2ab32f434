"""The longer K_c window of DIP-range contacts.

The DIP keeps stiffening after contact, so a secant over 5 N·mm reads above the one over
1.5 N·mm, by an excess that depends on the contact torque. The estimator takes it from the
model's contact path (softcontact.estimate.excess). The first tests hold it against the
simulator's closings (drive, sampling and the simulator's own time stepping), measured
here with numpy's own line fit on the noise-free true T_a and θ_a, not with the
estimator's code, and against limits it must meet. The others check what the estimator
does with it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.estimate import EstimatorContext, estimate_finger
from softcontact.signal.actuation import actuation_arrays
from softcontact.sim.commands import simulate_closing

CFG = load_pipeline()
EST = CFG.estimate
CTX = EstimatorContext.from_pipeline(CFG)


def _closing(fraction, radius, mu, *, noise_a=0.0, seed=1, tc=17.0, drive="ramp"):
    return simulate_closing(
        CFG,
        link=7,
        fraction=fraction,
        ta_contact_nmm=tc,
        radius_mm=radius,
        drive=drive,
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


@pytest.mark.parametrize("tc", [14.0, 17.0, 20.0])
def test_the_excess_is_the_dip_stiffening_of_the_closings(tc):
    """Frictionless servo closings at T_c 14–20 N·mm, both DIP positions, objects of radius
    4–25 mm: the ratio of their 5 N·mm and 1.5 N·mm secants is the model's excess at their
    torque, within its spread (the excess itself moves by 0.07 over that span). With
    friction the contact sticks and the ratio moves by up to ±0.1, which the excess's SD
    carries (``long_window_excess_sd``), so those closings lie within 3 SD on the mean."""
    excess, sd = CTX.dip_excess.at(tc, EST.kc_window_long_nmm)
    spread = math.sqrt(sd**2 - EST.long_window_excess_sd**2)

    def ratios(mu):
        return np.array(
            [
                _secant(log, EST.kc_window_long_nmm) / _secant(log, EST.kc_window_nmm)
                for fraction in (0.35, 0.8)
                for radius in (4.0, 25.0)
                for log in [_closing(fraction, radius, mu, tc=tc, drive="servo")]
            ]
        )

    sliding, sticking = ratios(0.0), ratios(0.6)
    assert np.all(sliding > 1.0) and np.all(sticking > 1.0)  # the DIP stiffens after contact
    assert abs(sliding.mean() - excess) < spread, (sliding, excess, spread)
    assert np.all(np.abs(sliding - excess) < 3 * spread), (sliding, excess, spread)
    assert abs(sticking.mean() - excess) < 3 * sd, (sticking, excess, sd)


def test_the_excess_grows_with_the_window_from_one():
    """Limits: a window of the short one's length has no excess (its SD is the model
    error's share, 0); the excess grows with the window, nearly in proportion."""
    base, full = EST.kc_window_nmm, EST.kc_window_long_nmm
    e0, sd0 = CTX.dip_excess.at(17.0, base)
    assert e0 == pytest.approx(1.0, abs=1e-9) and sd0 == pytest.approx(0.0, abs=1e-9)
    es = [CTX.dip_excess.at(17.0, w)[0] for w in np.linspace(base, full, 5)]
    assert np.all(np.diff(es) > 0)
    mid = CTX.dip_excess.at(17.0, 0.5 * (base + full))[0]
    assert mid == pytest.approx(0.5 * (1.0 + es[-1]), abs=0.02)


def test_the_window_keeps_its_excess_late_in_a_closing():
    """A servo DIP contact met at 20.5 N·mm (6.3 N·mm below the stall), in 8 mA of noise:
    the excess there is 1.12, not the 1.20 of a contact at 17 N·mm, and K_c over the long
    window divided by it is unbiased against the noise-free 1.5 N·mm secant (a fixed 1.20
    read it 8 % low)."""
    ref = _estimate(_closing(0.4, 8.0, 0.0, tc=20.5, drive="servo"), kc_window_long_nmm=0.0)
    ratios = [
        _estimate(
            _closing(0.4, 8.0, 0.0, noise_a=0.008, seed=seed, tc=20.5, drive="servo")
        ).kc_measured_nmm_per_rad
        / ref.kc_measured_nmm_per_rad
        for seed in range(24)
    ]
    assert abs(np.mean(ratios) - 1.0) < 0.035, np.mean(ratios)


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
    b = _estimate(log, kc_window_long_nmm=off, long_window_excess_sd=0.5)
    assert a.kc_measured_nmm_per_rad == b.kc_measured_nmm_per_rad
