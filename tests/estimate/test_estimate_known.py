"""The estimator on closings with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from tests.estimate.conftest import CFG, make_closing, run

PHALANX = {1: "MCP", 2: "MCP", 3: "MCP", 4: "MCP", 5: "PIP", 6: "PIP", 7: "DIP"}


@pytest.mark.parametrize("drive", ["servo", "ramp"])
@pytest.mark.parametrize(
    ("link", "frac", "tc"),
    [
        (1, 0.5, 16.0),
        (3, 0.6, 17.0),
        (5, 0.6, 16.5),
        (6, 0.5, 18.0),
        (7, 0.4, 17.0),
        (7, 0.8, 19.0),
    ],
)
def test_each_phalanx_is_named(frictionless_ctx, ctx, drive, link, frac, tc):
    """Known answers under the frictionless hypothesis the closings were made with; under
    the default friction prior (μ unknown in 0–0.6) the phalanx is still right and the DIP
    position right or flagged ambiguous, never a confident wrong call."""
    c = make_closing(link, frac, tc, drive=drive, seed=link * 7 + int(tc))
    prior = run(ctx, c)
    assert prior.phalanx == PHALANX[link]
    if link == 7 and prior.dip_position != ("A" if frac < 0.6 else "B"):
        assert prior.status == "ambiguous"
    e = run(frictionless_ctx, c)
    assert e.contact_detected
    assert e.phalanx == PHALANX[link]
    assert e.kc_measured_nmm_per_rad == pytest.approx(c.kc, rel=0.12)
    # the uncertainty is honest: the error is within 4 sigma
    assert abs(e.kc_measured_nmm_per_rad - c.kc) < 4 * e.kc_sd_nmm_per_rad + 0.04 * c.kc
    assert abs(e.t_contact_s - c.t_contact) < 0.05
    assert e.theta_a_contact_rad > 0
    assert e.contact_force_n > 0
    assert 0 <= e.confidence <= 1
    if link == 7:
        assert e.dip_position == ("A" if frac < 0.6 else "B")
    else:
        assert e.dip_position is None


def test_noise_free_kc_matches_model(ctx):
    # On a straight contact path the secant is K_c itself ...
    straight = make_closing(7, 0.4, 17.0, noise_a=0.0, stiffening=0.0)
    assert run(ctx, straight).kc_measured_nmm_per_rad == pytest.approx(straight.kc, rel=0.02)
    # ... and on the stiffening one the position is still found.
    c = make_closing(7, 0.4, 17.0, noise_a=0.0)
    e = run(ctx, c)
    assert e.link == 7
    assert e.position_fraction_lo <= 0.4 <= e.position_fraction_hi
    assert abs(e.t_contact_s - c.t_contact) < 0.005


@pytest.mark.parametrize("drive", ["servo", "ramp"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_no_contact_closing(ctx, drive, seed):
    e = run(ctx, make_closing(None, drive=drive, seed=seed))
    assert not e.contact_detected
    assert e.status == "ok"
    assert e.kc_measured_nmm_per_rad is None
    assert set(e.traces["segment"]) <= {"rest", "preshaping"}


def test_no_motion(ctx):
    c = make_closing(None, seed=4)
    n = 3000
    e = run(
        ctx,
        type(c)(
            c.t[:n],
            c.current[:n] * 0 + 0.001,
            np.full(n, 1.0),
            np.zeros(n),
            np.zeros(n),
            np.zeros(n, dtype=np.int8),
            None,
            None,
        ),
    )
    assert e.status == "no_motion"
    assert not e.contact_detected


def test_cut_off_after_contact_is_too_short(ctx):
    c = make_closing(6, 0.5, 17.0, cut_after_nmm=0.9, seed=5)
    e = run(ctx, c)
    assert e.status == "too_short"
    assert e.kc_measured_nmm_per_rad is None
    assert e.phalanx is None


@pytest.mark.parametrize("eff_true", [0.63, 0.77])  # the pipeline says 0.70: a 10 % error
def test_efficiency_error_cancels_with_self_calibration(ctx, eff_true):
    ratios = []
    for seed in range(6):
        c = make_closing(5, 0.6, 17.0, eff_true=eff_true, seed=seed, stiffening=0.0)
        e = run(ctx, c)
        assert e.phalanx == "PIP"
        ratios.append(e.kc_measured_nmm_per_rad / c.kc)
    # unbiased: without the correction the mean ratio would be 0.70 / eff_true (±10 %)
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.035)


def test_without_self_calibration_the_gain_error_shows(ctx):
    import dataclasses

    from softcontact.estimate import EstimatorContext

    raw = EstimatorContext.from_pipeline(
        CFG.replace(estimate=dataclasses.replace(CFG.estimate, self_calibrate=False))
    )
    ratios = [
        run(raw, c).kc_measured_nmm_per_rad / c.kc
        for c in (
            make_closing(5, 0.6, 17.0, eff_true=0.77, seed=s, stiffening=0.0) for s in range(6)
        )
    ]
    assert np.mean(ratios) == pytest.approx(0.70 / 0.77, abs=0.035)


def test_segments_in_order(ctx):
    c = make_closing(7, 0.8, 18.0, seed=8)
    seg = run(ctx, c).traces["segment"]
    order = {"rest": 0, "preshaping": 1, "contact": 2}
    codes = np.array([order[s] for s in seg])
    first_moving = np.argmax(codes > 0)
    assert np.all(np.diff(codes[first_moving:]) >= 0)
    assert seg[0] == "rest" and seg[-1] == "contact"


def _ctx_with(**settings):
    import dataclasses

    from softcontact.estimate import EstimatorContext

    cfg = CFG.replace(estimate=dataclasses.replace(CFG.estimate, **settings))
    return EstimatorContext.from_pipeline(cfg)


@pytest.mark.parametrize(("link", "frac", "tc"), [(1, 0.5, 16.0), (5, 0.6, 16.5)])
def test_soft_contacts_take_the_longer_window(link, frac, tc):
    """MCP and PIP contacts (K_c below 3.5× the preshaping stiffness) are measured over the
    longer window: the same K_c within the errors and a smaller SD. The slope's own SD
    falls by about (3/1.5)^1.5 ≈ 2.8×; the K_c SD also carries the self-calibration's
    (the preshaping slope's), the same for both windows, so at least 1.3× is asked."""
    c = make_closing(link, frac, tc, drive="servo", seed=11, noise_a=0.005)
    short = run(_ctx_with(kc_window_soft_nmm=1.5), c)
    longer = run(_ctx_with(kc_window_soft_nmm=3.0), c)
    assert short.phalanx == longer.phalanx == PHALANX[link]
    assert longer.kc_sd_nmm_per_rad < short.kc_sd_nmm_per_rad / 1.3
    diff = abs(longer.kc_measured_nmm_per_rad - short.kc_measured_nmm_per_rad)
    assert diff < 2.0 * short.kc_sd_nmm_per_rad + 0.06 * c.kc


def test_dip_contacts_keep_the_papers_window():
    """A DIP contact's K_c (≥ 5× the preshaping stiffness) is not re-measured."""
    c = make_closing(7, 0.6, 17.0, drive="servo", seed=12)
    a = run(_ctx_with(kc_window_soft_nmm=1.5), c)
    b = run(_ctx_with(kc_window_soft_nmm=3.0), c)
    assert a.kc_measured_nmm_per_rad == b.kc_measured_nmm_per_rad


@pytest.mark.parametrize("eff_true", [0.5, 0.95])  # 0.70 in the pipeline: 1.4× and 0.74×
def test_a_preshaping_slope_far_off_the_model_is_not_taken_for_a_gain_error(ctx, eff_true):
    """A g beyond ``max_gain_correction`` (0.2) is a span off the straight free curve, not
    a gain error: K_c keeps the pipeline's gain (ratio 0.70 / eff_true) and says so."""
    ratios = []
    for seed in range(4):
        c = make_closing(5, 0.6, 17.0, eff_true=eff_true, seed=seed, stiffening=0.0)
        e = run(ctx, c)
        assert e.gain_correction == 1.0
        assert "gain not corrected" in e.message
        ratios.append(e.kc_measured_nmm_per_rad / c.kc)
    assert np.mean(ratios) == pytest.approx(0.70 / eff_true, rel=0.035)
