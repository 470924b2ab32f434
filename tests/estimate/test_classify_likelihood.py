"""The Student-t likelihood of a measured K_c (docs/model.md §7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from softcontact.config import load_pipeline
from softcontact.estimate.classify import classify_kc, log_likelihood
from softcontact.model import FingerModel, kc_first_contact

MODEL = FingerModel.from_config(load_pipeline().finger)
KW = {"model_rel_uncertainty": 0.04, "dip_ab_boundary": 0.6, "modes": ("sliding",)}


@pytest.mark.parametrize("dof", [1.0, 3.0, 5.0, 30.0])
def test_t_kernel_is_scipys_density_up_to_a_constant(dof) -> None:
    # The posterior weighs hypotheses of different SD, so the −log(sd) term must be right
    # too: compare against scipy's t density with that scale, over z and sd together.
    rng = np.random.default_rng(1)
    z, sd = rng.normal(0.0, 3.0, 50), rng.uniform(0.2, 5.0, 50)
    ours = log_likelihood(z, sd, dof)
    ref = stats.t.logpdf(z * sd, dof, loc=0.0, scale=sd)
    assert np.ptp(ours - ref) == pytest.approx(0.0, abs=1e-10)


def test_infinite_dof_is_the_gaussian() -> None:
    z, sd = np.linspace(-6, 6, 25), np.linspace(0.5, 3.0, 25)
    ref = stats.norm.logpdf(z * sd, loc=0.0, scale=sd)
    assert np.ptp(log_likelihood(z, sd, math.inf) - ref) == pytest.approx(0.0, abs=1e-10)
    # and a large ν tends to it: (ν+1)/2·log(1 + z²/ν) = z²/2 + (z² − z⁴/2)/(2ν) + O(ν⁻²)
    big = log_likelihood(z, sd, 1e6) - ref
    assert np.ptp(big) < 1.1 * (6.0**4 / 2 + 6.0**2) / (2 * 1e6)


def _between_mcp_and_pip(ta: float, n_sd: float) -> tuple[float, float]:
    """A K_c ``n_sd`` total SDs above the top of the MCP range at ``ta`` (its fit SD 8 %)."""
    top = float(np.max(kc_first_contact(MODEL, ta, 4, np.linspace(0.01, 0.99, 99) * 10.0)))
    rel = 0.08
    total = math.hypot(rel, KW["model_rel_uncertainty"])
    kc = top * (1.0 + n_sd * total)
    return kc, rel * kc


def test_a_kc_three_sds_past_the_mcp_range_is_not_a_confident_pip_call() -> None:
    kc, sd = _between_mcp_and_pip(16.0, 3.0)
    pip = kc_first_contact(MODEL, 16.0, 5, np.linspace(0.01, 0.99, 99) * 13.0)
    assert pip.min() < kc < pip.max()  # a PIP contact fits it exactly
    gauss = classify_kc(MODEL, 16.0, kc, sd, **KW)
    heavy = classify_kc(MODEL, 16.0, kc, sd, **KW, kc_error_dof=5.0)
    assert gauss.phalanx == heavy.phalanx == "PIP"
    # At 3 SD a t with ν = 5 has a density 3.9× the Gaussian's (scipy: t.pdf(3, 5) /
    # norm.pdf(3)); the MCP hypotheses sit 3 SD and more away, the PIP ones at 0, so the
    # MCP's posterior odds grow by a factor of that order and the PIP call loses its margin.
    assert gauss.confidence > 0.9
    assert heavy.confidence < 0.85
    ratio = heavy.probabilities["MCP"] / gauss.probabilities["MCP"]
    assert 2.0 < ratio < stats.t.pdf(3.0, 5) / stats.norm.pdf(3.0)


def test_a_kc_inside_a_range_keeps_its_call() -> None:
    # Heavier tails must not blur clear calls: a DIP value well inside the DIP range.
    kc = float(kc_first_contact(MODEL, 16.0, 7, 0.8 * 22.0))
    c = classify_kc(MODEL, 16.0, kc, 0.03 * kc, **KW, kc_error_dof=5.0)
    assert c.phalanx == "DIP"
    assert c.confidence > 0.99
    assert c.dip_position == "B"
