"""classify_kc under the sliding and sticking contact hypotheses, and the KcTable's grids."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.config import load_pipeline
from softcontact.errors import ModelError
from softcontact.estimate.classify import KcTable, classify_kc, model_sticking_grid
from softcontact.model import (
    FingerModel,
    kc_first_contact,
    kc_first_contact_sticking,
    sticking_friction_ratio,
)

MODEL = FingerModel.from_config(load_pipeline().finger)
TABLE = KcTable.build(MODEL)
KW = {"model_rel_uncertainty": 0.04, "dip_ab_boundary": 0.6}


def _kc(kind: str, ta: float, link: int, frac: float) -> float:
    f = kc_first_contact_sticking if kind == "sticking" else kc_first_contact
    return float(f(MODEL, ta, link, frac * MODEL.link_length_mm[link - 1]))


# --------------------------------------------------------------------------------------
# The table's sticking grid
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("ta", "link", "frac"), [(16.0, 7, 0.4), (18.5, 5, 0.2), (20.0, 6, 0.71), (14.3, 2, 0.5)]
)
def test_sticking_table_matches_model(ta, link, frac) -> None:
    fi = int(np.argmin(np.abs(TABLE.fractions - frac)))
    c = TABLE.fractions[fi] * MODEL.link_length_mm[link - 1]
    kc, ratio = TABLE.at_sticking(ta)
    assert kc[link - 1, fi] == pytest.approx(
        float(kc_first_contact_sticking(MODEL, ta, link, c)), rel=2e-3
    )
    assert ratio[link - 1, fi] == pytest.approx(
        float(sticking_friction_ratio(MODEL, ta, link, c)), rel=2e-3
    )


def test_fast_sticking_grid_equals_model_closed_form() -> None:
    ta = np.array([3.0, 11.0, 12.5, 16.0, 20.0, 27.0, 38.0])
    fr = np.linspace(0.01, 0.99, 25)
    kc, ratio = model_sticking_grid(MODEL, ta, fr)
    for j in range(MODEL.n_joints):
        c = fr[None, :] * MODEL.link_length_mm[j]
        np.testing.assert_allclose(
            kc[:, j], kc_first_contact_sticking(MODEL, ta[:, None], j + 1, c), rtol=1e-9
        )
        ref = sticking_friction_ratio(MODEL, ta[:, None], j + 1, c)
        np.testing.assert_array_equal(np.isinf(ratio[:, j]), np.isinf(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(ratio[:, j][fin], ref[fin], rtol=1e-8, atol=1e-12)
    one, _ = model_sticking_grid(MODEL, 16.0, fr)
    assert one.shape == (7, 25)
    np.testing.assert_array_equal(one, kc[3])


def test_table_without_sticking_grid_says_so() -> None:
    bare = KcTable(TABLE.ta_nmm, TABLE.kc, TABLE.fractions)
    np.testing.assert_array_equal(bare.at(16.0), TABLE.at(16.0))
    with pytest.raises(ModelError):
        bare.at_sticking(16.0)


# --------------------------------------------------------------------------------------
# Mode calls
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(("ta", "link", "frac"), [(16.0, 7, 0.4), (16.0, 7, 0.8), (17.0, 7, 0.6)])
def test_sticking_dip_value_is_called_sticking_dip(ta, link, frac) -> None:
    kc = _kc("sticking", ta, link, frac)
    g, r = TABLE.at_sticking(ta)
    c = classify_kc(
        MODEL, ta, kc, 0.03 * kc, **KW, fractions=TABLE.fractions, grid=TABLE.at(ta),
        grid_sticking=g, friction_ratio=r,
    )  # fmt: skip
    assert c.phalanx == "DIP"
    assert c.contact_mode == "sticking"
    assert c.p_sticking > 0.9
    assert c.link == 7
    assert c.fraction_lo - 0.03 <= frac <= c.fraction_hi + 0.03
    assert c.kc_model_nmm_per_rad == pytest.approx(kc, rel=0.05)


@pytest.mark.parametrize(("ta", "link", "frac"), [(16.0, 5, 0.5), (16.0, 6, 0.5), (20.0, 6, 0.5)])
def test_sticking_pip_value_is_sticking_pip_but_honestly_unsure(ta, link, frac) -> None:
    # Sticking PIP values sit next to the sliding DIP ones near the DIP joint: the call is
    # sticking PIP, flagged as an overlap with a confidence near one half.
    kc = _kc("sticking", ta, link, frac)
    c = classify_kc(MODEL, ta, kc, 0.03 * kc, **KW)
    assert c.phalanx == "PIP"
    assert c.contact_mode == "sticking"
    assert c.p_sticking > 0.7
    assert c.overlap
    assert c.confidence < 0.7


@pytest.mark.parametrize(("ta", "link", "frac"), [(16.0, 5, 0.5), (16.0, 6, 0.5), (16.0, 7, 0.4)])
def test_sliding_value_is_called_sliding(ta, link, frac) -> None:
    kc = _kc("sliding", ta, link, frac)
    c = classify_kc(MODEL, ta, kc, 0.03 * kc, **KW)
    assert c.phalanx == MODEL.phalanx[link - 1]
    assert c.contact_mode == "sliding"
    assert c.p_sticking < 0.1
    assert c.link == link
    assert c.confidence > 0.9


def test_modes_disagreeing_on_the_phalanx_lower_the_confidence() -> None:
    # A sliding contact at the DIP joint (K_c 28) is also a sticking contact near the end
    # of link 6: the phalanx probabilities are marginals over modes and show it.
    kc = _kc("sliding", 16.0, 7, 0.2)
    both = classify_kc(MODEL, 16.0, kc, 0.03 * kc, **KW)
    alone = classify_kc(MODEL, 16.0, kc, 0.03 * kc, **KW, modes=("sliding",))
    assert alone.phalanx == "DIP"
    assert alone.confidence > 0.95
    assert both.probabilities["PIP"] > 0.2
    assert both.probabilities["DIP"] > 0.1
    assert both.overlap
    assert both.confidence < 0.6


def test_friction_limit_drops_sticking_points() -> None:
    # At 16 N·mm sticking on the PIP links needs |df_t/df_n| ≥ 1.4: with μ ≤ 1 the sticking
    # PIP hypothesis is impossible and the K_c 28 contact is DIP again, sliding.
    kc = _kc("sliding", 16.0, 7, 0.2)
    c = classify_kc(MODEL, 16.0, kc, 0.03 * kc, **KW, max_friction_coefficient=1.0)
    assert c.phalanx == "DIP"
    assert c.contact_mode == "sliding"
    assert c.p_sticking < 1e-6
    assert not c.overlap
    # μ = 0 leaves only sticking points that need no friction (link 1, where sticking and
    # sliding are the same K_c): a DIP value gets no sticking probability
    c0 = classify_kc(MODEL, 16.0, kc, 0.03 * kc, **KW, max_friction_coefficient=0.0)
    assert c0.p_sticking == pytest.approx(0.0, abs=1e-12)
    assert c0.phalanx == "DIP"


def test_link1_is_the_same_under_both_modes() -> None:
    kc = _kc("sliding", 16.0, 1, 0.5)
    assert kc == pytest.approx(_kc("sticking", 16.0, 1, 0.5), rel=1e-12)
    c = classify_kc(MODEL, 16.0, kc, 0.01 * kc, model_rel_uncertainty=0.005, dip_ab_boundary=0.6)
    assert c.phalanx == "MCP"


def test_sticking_prior_zero_is_sliding_alone() -> None:
    for ta, kc in [(16.0, 13.1), (16.0, 35.7), (20.0, 60.0)]:
        a = classify_kc(MODEL, ta, kc, 0.03 * kc, **KW, sticking_prior=0.0)
        b = classify_kc(MODEL, ta, kc, 0.03 * kc, **KW, modes=("sliding",))
        assert a.p_sticking == 0.0
        assert (a.phalanx, a.link, a.fraction) == (b.phalanx, b.link, b.fraction)
        for p in ("MCP", "PIP", "DIP"):
            assert a.probabilities[p] == pytest.approx(b.probabilities[p], abs=1e-12)


def test_sticking_only_and_bad_modes() -> None:
    kc = _kc("sticking", 16.0, 7, 0.5)
    c = classify_kc(MODEL, 16.0, kc, 0.03 * kc, **KW, modes=("sticking",))
    assert c.contact_mode == "sticking"
    assert c.p_sticking == pytest.approx(1.0)
    assert c.phalanx == "DIP"
    with pytest.raises(ModelError):
        classify_kc(MODEL, 16.0, kc, 1.0, **KW, modes=("rolling",))
    with pytest.raises(ModelError):
        classify_kc(MODEL, 16.0, kc, 1.0, **KW, modes=("sticking",), max_friction_coefficient=-1)


# --------------------------------------------------------------------------------------
# modes=("sliding",) is the frictionless classifier as it was
# --------------------------------------------------------------------------------------

# (T_a, K_c, σ, ρ) -> the previous classifier's outputs, recorded from it before the modes
# were added: phalanx, link, fraction, lo, hi, model K_c, p(MCP, PIP, DIP), confidence,
# DIP position, p(A), out of range, overlap. The fraction and model K_c were those of the
# most likely point; they are now the posterior median's on that point's link
# (test_the_fraction_is_the_posterior_median_on_its_link).
OLD = {
    (16.0, 10.05, 0.3, 0.04): ("MCP", 3, 0.37, 0.01, 0.99, 10.034256929234257,
        (0.9613417021189565, 0.03865829788104346, 1.1526806932237271e-38),
        0.9613417021189565, None, None, False, False),
    (16.0, 13.1, 0.4, 0.04): ("PIP", 5, 0.49, 0.28, 0.74, 13.070657594756652,
        (7.586546871142305e-06, 0.999992413453129, 2.6159021984448394e-20),
        0.999992413453129, None, None, False, False),
    (17.3, 19.0, 0.5, 0.02): ("PIP", 6, 0.47000000000000003, 0.24000000000000002, 0.74,
        18.986895975679236, (2.6684020238389454e-57, 0.9999999997794098,
        2.2059022022955023e-10), 0.9999999997794098, None, None, False, False),
    (16.0, 35.7, 1.0, 0.04): ("DIP", 7, 0.4, 0.32, 0.48000000000000004, 35.7578093097811,
        (1.6510781720469917e-120, 4.3735798321272844e-30, 1.0), 1.0, "A",
        0.9999951873173145, False, False),
    (20.0, 90.0, 3.0, 0.04): ("DIP", 7, 0.77, 0.6900000000000001, 0.86, 89.64017918197925,
        (7.834689639861589e-151, 1.522250390120812e-100, 1.0), 1.0, "B",
        5.012989162597938e-06, False, False),
    (23.0, 30.0, 0.9, 0.04): ("DIP", 7, 0.15000000000000002, 0.11, 0.19, 30.112351820740088,
        (1.696594700507243e-86, 0.004128856482252559, 0.9958711435177474),
        0.9958711435177474, "A", 1.0, False, False),
    (16.0, 500.0, 5.0, 0.04): ("DIP", 7, 0.99, 0.99, 0.99, 67.50215712638732,
        (0.0, 0.0, 1.0), 1.0, "B", 0.0, True, False),
    (18.2, 12.0, 1.5, 0.04): ("MCP", 4, 0.99, 0.01, 0.99, 10.297851427891755,
        (0.5967240586782949, 0.4032759413211145, 5.906391092580444e-13),
        0.3574723420348739, None, None, False, True),
}  # fmt: skip


#: MCP at 10.05 ± 0.3 with ρ = 4 %: the PIP range starts 0.35 above, inside the total SD 0.5.
NEAR_OVERLAP_NOW = {(16.0, 10.05, 0.3, 0.04)}


@pytest.mark.parametrize("key", sorted(OLD))
@pytest.mark.parametrize("from_table", [True, False])
def test_sliding_only_reproduces_the_previous_classifier(key, from_table) -> None:
    ta, kc, sd, rho = key
    extra = {"fractions": TABLE.fractions, "grid": TABLE.at(ta)} if from_table else {}
    c = classify_kc(
        MODEL, ta, kc, sd, model_rel_uncertainty=rho, dip_ab_boundary=0.6,
        modes=("sliding",), **extra,
    )  # fmt: skip
    ph, link, _frac, _lo, _hi, _kc_model, probs, conf, dip, p_a, out, ovl = OLD[key]
    got = (c.phalanx, c.link, c.out_of_range)
    assert got == (ph, link, out)
    assert c.kc_model_nmm_per_rad == pytest.approx(_kc("sliding", ta, link, c.fraction), 1e-9)
    if key in NEAR_OVERLAP_NOW:
        # One deliberate change since the recording: another phalanx's range within the
        # total (fit and model) standard error now counts as near-overlap.
        assert (c.dip_position, c.p_dip_a, c.overlap) == (dip, p_a, True)
        assert c.confidence <= conf
    else:
        assert (c.dip_position, c.p_dip_a, c.overlap) == (dip, p_a, ovl)
        assert c.confidence == pytest.approx(conf, rel=1e-12)
    for p, v in zip(("MCP", "PIP", "DIP"), probs, strict=True):
        assert c.probabilities[p] == pytest.approx(v, rel=1e-12, abs=1e-300)
    assert (c.contact_mode, c.p_sticking) == ("sliding", 0.0)


def _quantiles_on_link(
    ta: float, kc: float, sd: float, rho: float, link: int
) -> tuple[float, float, float]:
    """The posterior median and 2.5 % and 97.5 % quantiles of the fraction on ``link`` of a
    frictionless K_c measurement, computed from the model point by point: a Gaussian
    likelihood of the total SD (fit and model in quadrature) under a prior uniform along
    the link."""
    fr = TABLE.fractions
    model = np.array([_kc("sliding", ta, link, f) for f in fr])
    total = np.sqrt(sd**2 + (rho * model) ** 2)
    log_like = -0.5 * ((kc - model) / total) ** 2 - np.log(total)
    like = np.exp(log_like - log_like.max())  # K_c far out of range: no underflow to 0
    cdf = np.cumsum(like) / like.sum()
    return tuple(float(fr[np.argmax(cdf >= q - 1e-12)]) for q in (0.5, 0.025, 0.975))


@pytest.mark.parametrize("key", sorted(OLD))
def test_the_fraction_is_the_posterior_median_on_its_link(key) -> None:
    """The reported fraction is the median of the posterior on the reported link (the link
    of the most likely point), not that point itself, and lo..hi its central 95 %."""
    ta, kc, sd, rho = key
    c = classify_kc(
        MODEL, ta, kc, sd, model_rel_uncertainty=rho, dip_ab_boundary=0.6, modes=("sliding",)
    )
    median, lo, hi = _quantiles_on_link(ta, kc, sd, rho, c.link)
    assert (c.fraction, c.fraction_lo, c.fraction_hi) == pytest.approx((median, lo, hi), abs=1e-12)


@pytest.mark.parametrize("ta", [14.0, 17.0, 20.0])
def test_the_dip_fraction_and_position_never_disagree(ta) -> None:
    """Under the friction hypotheses, which spread a DIP contact over several places, the
    reported fraction lies at or past the A/B boundary exactly when the call is B, for
    every K_c across the last link's range, and each side is reached."""
    table = KcTable.build(MODEL, friction_coefficients=(0.0, 0.15, 0.3, 0.45, 0.6))
    hyp = table.at_friction(ta)
    kcs = np.linspace(np.nanmin(hyp[0][:, 6]), np.nanmax(hyp[0][:, 6]), 60)
    calls = []
    for kc in kcs:
        c = classify_kc(
            MODEL, ta, float(kc), 0.03 * kc, **KW, friction_hypotheses=hyp, kc_error_dof=5.0
        )
        if c.phalanx == "DIP":
            assert (c.fraction >= 0.6) == (c.dip_position == "B"), (kc, c)
            assert c.fraction_lo <= c.fraction <= c.fraction_hi
            calls.append(c.dip_position)
    assert {"A", "B"} <= set(calls)
