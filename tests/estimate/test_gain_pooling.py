"""The gain correction pooled over a finger's closings (docs/model.md §9.4): the
random-effects fit against closed forms, a numerical Bayes posterior and simulated spreads;
the rescaling of a classification's basis against its invariants; and a run of the real
estimate command with and without pooling."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from softcontact.estimate.commands import run_estimate
from softcontact.estimate.detect import ClassifyBasis, OpeningMeasure, PathShape, regained
from softcontact.estimate.pooling import GAIN_OUTLIER_Z, GainFit, fit_run_gain
from tests.estimate.conftest import CFG
from tests.estimate.test_estimate_command import _ingested

RNG = np.random.default_rng(11)


def test_one_closing_keeps_its_own_gain():
    fit = fit_run_gain([1.07], [0.03])
    assert fit.gains == (1.07,) and fit.sds == pytest.approx((0.03,))
    assert fit.tau == 0.0 and fit.closings == 1 and fit.outliers == 0


def test_equal_closings_share_one_gain_with_the_sd_of_a_mean():
    fit = fit_run_gain([0.96] * 25, [0.04] * 25)
    assert fit.tau == 0.0 and fit.mean == pytest.approx(0.96)
    assert fit.mean_sd == pytest.approx(0.04 / 5.0)
    np.testing.assert_allclose(fit.gains, 0.96)
    np.testing.assert_allclose(fit.sds, 0.008)


def test_one_true_gain_in_noise_is_found_and_given_to_every_closing():
    s = RNG.uniform(0.01, 0.05, 2000)
    g = 0.97 + s * RNG.standard_normal(s.size)
    fit = fit_run_gain(g, s)
    assert abs(fit.mean - 0.97) < 3.0 * fit.mean_sd
    assert fit.tau < 0.003  # the DL estimate of a zero spread: zero or nearly
    np.testing.assert_allclose(fit.gains, fit.mean, atol=3e-4)


def test_a_true_spread_is_measured_and_precise_closings_keep_their_own():
    true = 1.0 + 0.05 * RNG.standard_normal(3000)
    s = np.full(true.size, 0.01)
    g = true + s * RNG.standard_normal(true.size)
    fit = fit_run_gain(g, s)
    assert fit.tau == pytest.approx(0.05, rel=0.06)
    # B = τ²/(τ² + s²) ≈ 0.96: each closing moves a twenty-fifth of the way to the mean.
    b = fit.tau**2 / (fit.tau**2 + 0.01**2)
    np.testing.assert_allclose(np.array(fit.gains) - fit.mean, b * (g - fit.mean), atol=1e-12)
    # The pooled gains are closer to the true ones than the measured ones are.
    assert np.mean((np.array(fit.gains) - true) ** 2) < np.mean((g - true) ** 2)


def test_the_posterior_is_the_normal_normal_bayes_posterior():
    """With μ known to a negligible V (many closings), closing i's posterior mean and SD
    are those of p(g | g_i) ∝ N(g; μ, τ²)·N(g_i; g, s_i²), integrated on a grid."""
    true = 1.0 + 0.03 * RNG.standard_normal(20000)
    s = RNG.uniform(0.01, 0.06, true.size)
    g = true + s * RNG.standard_normal(true.size)
    fit = fit_run_gain(g, s)
    grid = np.linspace(0.7, 1.3, 60001)
    for i in (0, 1, 2, 3):
        dens = np.exp(-0.5 * ((grid - fit.mean) / fit.tau) ** 2 - 0.5 * ((g[i] - grid) / s[i]) ** 2)
        mean = np.sum(grid * dens) / np.sum(dens)
        sd = math.sqrt(np.sum((grid - mean) ** 2 * dens) / np.sum(dens))
        assert fit.gains[i] == pytest.approx(mean, abs=1e-6)
        assert fit.sds[i] == pytest.approx(sd, rel=1e-3)


def test_an_outlier_moves_neither_the_mean_nor_the_spread():
    g = np.r_[1.0 + 0.01 * RNG.standard_normal(30), 1.3]
    s = np.full(31, 0.01)
    fit = fit_run_gain(g, s)
    clean = fit_run_gain(g[:30], s[:30])
    assert fit.outliers == 1 and fit.closings == 30
    assert fit.mean == pytest.approx(clean.mean) and fit.tau == pytest.approx(clean.tau)
    # It takes the others' gain like every closing (what it measured is not the gain).
    z = (1.3 - fit.mean) / math.sqrt(0.01**2 + fit.tau**2 + fit.mean_sd**2)
    assert z > GAIN_OUTLIER_Z
    assert fit.gains[-1] == pytest.approx(
        fit.mean + fit.tau**2 / (fit.tau**2 + 1e-4) * 0.3, abs=1e-2
    )


def test_invariances():
    g = 1.0 + 0.03 * RNG.standard_normal(40)
    s = RNG.uniform(0.01, 0.04, 40)
    fit = fit_run_gain(g, s)
    order = RNG.permutation(40)
    shuffled = fit_run_gain(g[order], s[order])
    np.testing.assert_allclose(shuffled.gains, np.array(fit.gains)[order], rtol=1e-12)
    scaled = fit_run_gain(2.0 * g, 2.0 * s)  # a gain in other units
    assert scaled.mean == pytest.approx(2.0 * fit.mean) and scaled.tau == pytest.approx(
        2.0 * fit.tau
    )
    np.testing.assert_allclose(scaled.gains, 2.0 * np.array(fit.gains), rtol=1e-12)


@pytest.mark.parametrize(
    ("g", "s"),
    [([], []), ([1.0, np.nan], [0.1, 0.1]), ([1.0, 1.0], [0.1, 0.0]), ([1.0], [0.1, 0.2])],
)
def test_bad_input_is_refused(g, s):
    with pytest.raises(ValueError, match="one finite gain"):
        fit_run_gain(g, s)


def test_a_fit_reads_back_from_its_manifest_record():
    fit = fit_run_gain(np.r_[1.0 + 0.01 * RNG.standard_normal(10), 1.5], np.full(11, 0.01))
    back = GainFit.from_record(json.loads(json.dumps(fit.record())))
    assert back is not None and back.describe() == fit.describe()
    assert "1 left out" in fit.describe()
    assert GainFit.from_record({"closings": 3}) is None and GainFit.from_record([1]) is None


# --------------------------------------------------------------------------------------
# The basis rescaled to another gain
# --------------------------------------------------------------------------------------

BASIS = ClassifyBasis(
    theta_c_rad=1.3,
    kc_nmm_per_rad=60.0,
    kc_sd_nmm_per_rad=3.0,
    d_ta_nmm=1.5,
    window_nmm=1.5,
    shape=PathShape(5.0, 70.0, 2.5, 1.17, 0.04),
    opening=OpeningMeasure(0.8, 0.05, 40, 40, 1.6),
    status="ok",
    message="",
    gain=1.04,
    gain_sd=0.03,
)


def test_the_own_gain_gives_the_basis_back():
    same = regained(BASIS, BASIS.gain, BASIS.gain_sd)
    assert same.kc_nmm_per_rad == pytest.approx(60.0)
    assert same.kc_sd_nmm_per_rad == pytest.approx(3.0)
    assert same.shape.kc_sd_nmm_per_rad == pytest.approx(2.5)
    assert same.d_ta_nmm == pytest.approx(1.5) and same.opening.rise_nmm == pytest.approx(1.6)


def test_the_raw_slopes_and_rises_are_what_they_were():
    new = regained(BASIS, 0.97, 0.004)
    assert new.kc_nmm_per_rad * 0.97 == pytest.approx(60.0 * 1.04)
    assert new.shape.kc_nmm_per_rad * 0.97 == pytest.approx(70.0 * 1.04)
    assert new.d_ta_nmm * 0.97 == pytest.approx(1.5 * 1.04)
    assert new.opening.rise_nmm * 0.97 == pytest.approx(1.6 * 1.04)
    # The ratios (path shape, opening) do not depend on the gain.
    assert new.shape.ratio == BASIS.shape.ratio and new.opening.ratio == BASIS.opening.ratio
    assert (new.gain, new.gain_sd) == (0.97, 0.004)


def test_the_own_gains_variance_gives_way_to_the_new_ones():
    """σ² = σ_rest² + (K_c·s/g)²: with an exact new gain only σ_rest is left, scaled."""
    exact = regained(BASIS, 1.0, 0.0)
    rest = math.sqrt(3.0**2 - (60.0 * 0.03 / 1.04) ** 2)
    assert exact.kc_sd_nmm_per_rad == pytest.approx(rest * 1.04)
    again = regained(exact, 0.95, 0.01)
    direct = regained(BASIS, 0.95, 0.01)
    assert again.kc_nmm_per_rad == pytest.approx(direct.kc_nmm_per_rad)
    assert again.kc_sd_nmm_per_rad == pytest.approx(direct.kc_sd_nmm_per_rad)
    assert again.shape.kc_sd_nmm_per_rad == pytest.approx(direct.shape.kc_sd_nmm_per_rad)


# --------------------------------------------------------------------------------------
# The estimate command
# --------------------------------------------------------------------------------------

NOISY = {
    f"c{k}": dict(link=link, frac=frac, tc=tc, seed=40 + k, noise_a=0.006, eff_true=0.66)
    for k, (link, frac, tc) in enumerate(
        [(7, 0.45, 17.0), (7, 0.7, 18.0), (6, 0.5, 17.0), (7, 0.3, 16.0), (5, 0.6, 17.5),
         (7, 0.8, 18.5), (6, 0.3, 16.5), (7, 0.55, 17.0)]
    )
}  # fmt: skip


def test_a_run_pools_its_gain_and_keeps_every_raw_slope(tmp_path):
    """The closings of a motor whose efficiency is 6 % below the pipeline's, in 6 mA of
    current noise: pooled, every closing is corrected by nearly one gain, near the true
    ratio, recorded and printed; each K_c × its gain is the raw slope the unpooled run
    measured; unpooled, each closing keeps its own, and they scatter."""
    ing = _ingested(tmp_path / "ing", cases=NOISY, bad=())
    pooled = run_estimate(ing, CFG, tmp_path / "pooled")
    off = dataclasses.replace(CFG.estimate, gain_from_run=False)
    alone = run_estimate(ing, dataclasses.replace(CFG, estimate=off), tmp_path / "alone")
    a = pd.read_parquet(tmp_path / "pooled" / "contacts.parquet").set_index("log_id")
    b = pd.read_parquet(tmp_path / "alone" / "contacts.parquet").set_index("log_id")
    rec = json.loads((tmp_path / "pooled" / "manifest.json").read_text())["run_gain"]["index"]
    assert rec["closings"] + rec["outliers"] == len(NOISY) and "index: gain" in pooled.text
    assert "index: gain" in run_estimate(ing, CFG, tmp_path / "pooled").text  # up to date
    assert json.loads((tmp_path / "alone" / "manifest.json").read_text())["run_gain"] == {}
    assert "index: gain" not in alone.text
    # T_a is the pipeline's η times the motor torque, the finger feels the true η's.
    true_ratio = CFG.actuator.efficiency / 0.66
    assert abs(rec["mean"] - true_ratio) < 3.0 * rec["mean_sd"] + 0.01
    assert a.gain_correction.std() < 0.5 * b.gain_correction.std()
    np.testing.assert_allclose(
        a.kc_measured_nmm_per_rad * a.gain_correction,
        b.kc_measured_nmm_per_rad * b.gain_correction,
        rtol=1e-9,
    )
    np.testing.assert_allclose(
        a.ta_contact_nmm * a.gain_correction, b.ta_contact_nmm * b.gain_correction, rtol=1e-9
    )
    # The SD falls where the own gain's share of it was large.
    assert (a.kc_sd_nmm_per_rad < b.kc_sd_nmm_per_rad).sum() >= len(NOISY) // 2


def test_one_closing_given_the_runs_gain_is_classified_as_the_run_did(tmp_path):
    """The gain a run recorded, handed to the estimator context (as the online estimator
    and ``watch --prior-from`` do): each closing estimated alone gives the run's row."""
    from softcontact.estimate.commands import _context, estimate_table
    from softcontact.io.partitions import read_partition

    ing = _ingested(tmp_path / "ing", cases=NOISY, bad=())
    cfg = dataclasses.replace(
        CFG, estimate=dataclasses.replace(CFG.estimate, friction_prior_from_run=False)
    )
    run_estimate(ing, cfg, tmp_path / "run")
    table = pq.read_table(tmp_path / "run" / "contacts.parquet").to_pylist()
    rows = {r["log_id"]: r for r in table}
    rec = json.loads((tmp_path / "run" / "manifest.json").read_text())["run_gain"]["index"]
    ctx = dataclasses.replace(_context(cfg), run_gain=GainFit.from_record(rec))
    for log_id in NOISY:
        alone = estimate_table(read_partition(ing / "samples", log_id), ctx).row()
        row = rows[log_id]
        for col in ("gain_correction", "kc_measured_nmm_per_rad", "kc_sd_nmm_per_rad",
                    "ta_contact_nmm", "position_fraction", "p_dip_a", "confidence"):  # fmt: skip
            if alone[col] is None or row[col] is None:
                assert alone[col] is None and row[col] is None, col
            else:
                assert alone[col] == pytest.approx(row[col], rel=1e-9, abs=1e-12), col
        assert (alone["phalanx"], alone["dip_position"], alone["status"]) == (
            row["phalanx"], row["dip_position"], row["status"],
        )  # fmt: skip


def test_what_a_run_learned_is_handed_on_and_nothing_learned_is_an_error(tmp_path):
    """``learned_from`` (``watch --prior-from``): a run that pooled its gains but learned no
    friction prior hands on the gains and leaves the pipeline's prior; a run that learned
    neither is refused with one line naming the folder."""
    from softcontact.errors import InputError
    from softcontact.estimate.commands import learned_from

    ing = _ingested(tmp_path / "ing", cases=dict(list(NOISY.items())[:3]), bad=())
    est = dataclasses.replace(CFG.estimate, friction_prior_from_run=False)
    run_estimate(ing, dataclasses.replace(CFG, estimate=est), tmp_path / "gains")
    cfg, gains = learned_from(CFG, tmp_path / "gains")
    assert cfg.estimate.friction_prior == CFG.estimate.friction_prior
    assert set(gains) == {"index"} and gains["index"].closings + gains["index"].outliers == 3
    nothing = dataclasses.replace(est, gain_from_run=False)
    run_estimate(ing, dataclasses.replace(CFG, estimate=nothing), tmp_path / "none")
    with pytest.raises(InputError, match="learned no friction prior and no gain") as exc:
        learned_from(CFG, tmp_path / "none")
    assert str(tmp_path / "none") in str(exc.value) and "\n" not in str(exc.value)
