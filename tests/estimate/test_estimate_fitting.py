"""The estimator's numerical kernels against plain least squares and the model tables."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.estimate.classify import KcTable, classify_kc, model_kc_grid
from softcontact.estimate.fitting import (
    hinge_scan,
    hinge_scans,
    line_fit,
    noise_sd,
    slope_sd_lagged,
)
from softcontact.model import FingerModel
from tests.estimate.conftest import CFG, kc_closed_form

MODEL = FingerModel.from_config(CFG.finger)


def test_hinge_scan_equals_lstsq():
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0, 2, 400))
    y = np.where(x < 1, 2 * x, 2 + 5 * (x - 1)) + rng.normal(0, 0.1, x.size)
    k = np.array([50, 149, 200, 390])
    lo = np.array([0, 10, 100, 0])
    hi = np.array([300, 250, 290, 400])
    f = hinge_scan(x, y, k, lo, hi)
    for j in range(k.size):
        idx = np.arange(lo[j], hi[j])
        d = x[idx] - x[k[j]]
        X = np.c_[np.ones(idx.size), d, d * (idx > k[j])]
        b, res, *_ = np.linalg.lstsq(X, y[idx], rcond=None)
        cov = np.linalg.inv(X.T @ X) * res[0] / (idx.size - 3)
        assert f.value[j] == pytest.approx(b[0], rel=1e-9, abs=1e-12)
        assert f.slope_pre[j] == pytest.approx(b[1], rel=1e-9)
        assert f.slope_post[j] == pytest.approx(b[1] + b[2], rel=1e-9)
        assert f.rss[j] == pytest.approx(res[0], rel=1e-7)
        assert f.var_slope_post[j] == pytest.approx(cov[1, 1] + 2 * cov[1, 2] + cov[2, 2], rel=1e-7)
        assert f.var_slope_pre[j] == pytest.approx(cov[1, 1], rel=1e-7)


def test_hinge_scans_of_several_series_are_each_series_alone():
    """Batched series, the whole-series window (no lo, hi) and the fits without variances
    give each series' own hinge_scan, number for number."""
    rng = np.random.default_rng(1)
    x = np.sort(rng.uniform(0, 2, 300))
    series = [(x, 3 * x + rng.normal(0, 0.1, x.size)), (rng.normal(0, 1, x.size), x)]
    k = np.array([3, 40, 150, 296])
    whole = hinge_scans(series, k)
    lean = hinge_scans(series, k, variances=False)
    for (sx, sy), f, g in zip(series, whole, lean, strict=True):
        alone = hinge_scan(sx, sy, k, np.zeros_like(k), np.full_like(k, x.size))
        for name in ("value", "slope_pre", "slope_post", "rss", "var_slope_pre"):
            np.testing.assert_array_equal(getattr(f, name), getattr(alone, name))
        for name in ("value", "slope_pre", "slope_post", "rss"):
            np.testing.assert_array_equal(getattr(g, name), getattr(alone, name))
        assert g.var_slope_pre is None and g.var_slope_post is None


def test_hinge_scan_finds_the_break():
    x = np.linspace(0, 2, 501)
    y = np.where(x < 0.8, 5.5 * x, 5.5 * 0.8 + 12 * (x - 0.8))
    k = np.arange(10, 490)
    f = hinge_scan(x, y, k, np.zeros_like(k), np.full_like(k, x.size))
    best = int(k[np.argmin(f.rss)])
    assert x[best] == pytest.approx(0.8, abs=0.005)
    assert f.slope_pre[np.argmin(f.rss)] == pytest.approx(5.5, rel=1e-6)
    assert f.slope_post[np.argmin(f.rss)] == pytest.approx(12.0, rel=1e-6)


def test_hinge_scan_rejects_one_sided_candidates():
    x = np.linspace(0, 1, 50)
    f = hinge_scan(x, x, np.array([0, 1, 48]), np.array([0, 0, 0]), np.array([50, 50, 50]))
    assert np.all(np.isinf(f.rss))


def test_line_fit_is_robust_to_outliers():
    rng = np.random.default_rng(1)
    x = np.linspace(0, 0.2, 300)
    y = 3.0 + 40.0 * x + rng.normal(0, 0.2, x.size)
    y[::25] += 15.0  # spikes
    f = line_fit(x, y)
    assert f.slope == pytest.approx(40.0, rel=0.03)
    plain = line_fit(x, y, robust=False)
    assert abs(plain.slope - 40) > abs(f.slope - 40)


def test_noise_sd_of_white_noise():
    rng = np.random.default_rng(2)
    y = np.linspace(0, 5, 20000) + rng.normal(0, 0.3, 20000)
    assert noise_sd(y) == pytest.approx(0.3, rel=0.05)


def test_kc_table_matches_closed_form():
    table = KcTable.build(MODEL)
    for ta, link, frac in [(16.0, 7, 0.4), (18.5, 5, 0.2), (20.02, 6, 0.71), (14.3, 2, 0.5)]:
        fi = int(np.argmin(np.abs(table.fractions - frac)))
        got = table.at(ta)[link - 1, fi]
        assert got == pytest.approx(kc_closed_form(ta, link, table.fractions[fi]), rel=2e-3)


def test_kc_table_blends_rows_and_takes_the_nearest_where_one_is_not_finite():
    grid = np.array([0.0, 1.0, 2.0])
    kc = np.array([[[1.0, 2.0]], [[3.0, np.inf]], [[5.0, 6.0]]])
    table = KcTable(ta_nmm=grid, kc=kc, fractions=np.array([0.25, 0.75]))
    np.testing.assert_array_equal(table.at(0.25)[0], [1.5, 2.0])  # inf 1/4 away: nearest
    np.testing.assert_array_equal(table.at(0.75)[0], [2.5, np.inf])
    np.testing.assert_array_equal(table.at(1.5)[0], [4.0, 6.0])
    finite = KcTable(ta_nmm=grid, kc=np.nan_to_num(kc, posinf=4.0), fractions=table.fractions)
    np.testing.assert_array_equal(finite.at(0.75)[0], [2.5, 3.5])
    np.testing.assert_array_equal(finite.at(-3.0)[0], [1.0, 2.0])  # clamped to the grid
    np.testing.assert_array_equal(finite.at(9.0)[0], [5.0, 6.0])


@pytest.mark.parametrize(
    ("link", "frac", "ta", "phalanx"),
    [
        (1, 0.5, 16, "MCP"),
        (3, 0.5, 18, "MCP"),
        (5, 0.7, 17, "PIP"),
        (6, 0.5, 17, "PIP"),
        (7, 0.4, 16, "DIP"),
        (7, 0.8, 20, "DIP"),
    ],
)
def test_model_value_classifies_to_its_own_phalanx(link, frac, ta, phalanx):
    kc = kc_closed_form(ta, link, frac)
    c = classify_kc(MODEL, ta, kc, 0.02 * kc, model_rel_uncertainty=0.01, dip_ab_boundary=0.6)
    assert c.phalanx == phalanx
    assert c.confidence > 0.8
    assert sum(c.probabilities.values()) == pytest.approx(1.0)
    if phalanx != "MCP":
        assert c.link == link
        assert c.fraction_lo - 0.02 <= frac <= c.fraction_hi + 0.02
    if phalanx == "DIP":
        assert c.dip_position == ("A" if frac < 0.6 else "B")


def test_contact_next_to_the_pip_joint_is_less_certain():
    # docs/model.md §5: link 5 near its joint approaches the MCP values
    def conf(link, frac):
        kc = kc_closed_form(16.0, link, frac)
        return classify_kc(
            MODEL, 16.0, kc, 0.03 * kc, model_rel_uncertainty=0.04, dip_ab_boundary=0.6
        ).confidence

    assert conf(5, 0.03) < 0.9
    assert conf(5, 0.03) < conf(5, 0.5) - 0.1


def test_dip_and_pip_overlap_at_high_torque_is_ambiguous():
    # docs/model.md §5: above ~22 N·mm the DIP values fall again and overlap the PIP ones
    kc = kc_closed_form(23.0, 7, 0.05)
    c = classify_kc(MODEL, 23.0, kc, 0.03 * kc, model_rel_uncertainty=0.04, dip_ab_boundary=0.6)
    assert c.overlap
    assert c.confidence < 0.8


def test_far_outside_every_range_is_flagged():
    c = classify_kc(MODEL, 16.0, 500.0, 5.0, model_rel_uncertainty=0.04, dip_ab_boundary=0.6)
    assert c.out_of_range


def test_model_grid_shape():
    fr = np.array([0.2, 0.4])
    g = model_kc_grid(MODEL, 16.0, fr)
    assert g.shape == (7, 2)
    assert g[6, 0] == pytest.approx(28.012, abs=1e-3)


@pytest.mark.parametrize("tau_s", [0.0, 0.02, 0.2])
def test_slope_sd_through_the_lag_matches_monte_carlo(tau_s):
    """The SD of a fitted slope when white noise went through the lag τ, against 1500 noise
    draws fitted with numpy's polyfit: within the Monte-Carlo error (~2 %), however short
    the window is against τ (0.4 s at 1 kHz; τ = 0.2 s leaves two lag times)."""
    from softcontact.signal.dynamics import first_order_lag

    rng = np.random.default_rng(11)
    n, step = 2600, 1e-3
    t = np.arange(n) * step
    idx = np.arange(2000, 2400)
    x = np.linspace(0.0, 0.05, idx.size) ** 1.1
    slopes = [
        np.polyfit(x, first_order_lag(rng.normal(0.0, 0.7, n), t, tau_s=tau_s)[idx], 1)[0]
        for _ in range(1500)
    ]
    sd = slope_sd_lagged(x, idx, sigma=0.7, step_s=step, tau_s=tau_s)
    assert sd == pytest.approx(float(np.std(slopes)), rel=0.06)
