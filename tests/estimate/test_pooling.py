"""Learning the friction prior from many contacts: the EM fit against closed forms, the
optimality conditions of its objective and a direct numerical maximisation; the
classifier's per-μ evidence against the mixture it must decompose."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from softcontact.config import load_pipeline
from softcontact.estimate.classify import classify_kc, model_friction_grid
from softcontact.estimate.pooling import fit_friction_prior
from softcontact.model import FingerModel, kc_first_contact_friction

MUS = (0.0, 0.15, 0.3, 0.45, 0.6)
W0 = (2.0, 1.0, 1.0, 1.0, 1.0)
RNG = np.random.default_rng(7)


def _objective(w: np.ndarray, ev: np.ndarray, w0: np.ndarray, alpha: float) -> float:
    """F(w) = Σ_i log Σ_k w_k·L_ik + α·Σ_k w0_k·log w_k."""
    return float(np.log(np.exp(ev) @ w).sum() + alpha * (w0 * np.log(w)).sum())


def test_no_contact_or_no_information_leaves_the_prior():
    w0 = np.array(W0) / sum(W0)
    empty = fit_friction_prior(np.zeros((0, 5)), MUS, W0, 3.0)
    assert empty.contacts == 0
    np.testing.assert_allclose(empty.weights, w0)
    flat = fit_friction_prior(np.full((40, 5), -3.2), MUS, W0, 3.0)
    np.testing.assert_allclose(flat.weights, w0, atol=1e-12)
    assert flat.contacts == 40


def test_decisive_contacts_give_the_closed_form():
    """Every contact possible under μ 0.3 alone: r_i is one-hot, so the maximum is
    w_k = (n·[k = 0.3] + α·w0_k) / (n + α)."""
    n, alpha = 12, 3.0
    ev = np.full((n, 5), -np.inf)
    ev[:, 2] = RNG.normal(0.0, 5.0, n)
    fit = fit_friction_prior(ev, MUS, W0, alpha)
    w0 = np.array(W0) / sum(W0)
    want = alpha * w0 / (n + alpha)
    want[2] += n / (n + alpha)
    np.testing.assert_allclose(fit.weights, want, atol=1e-12)


def test_the_fit_meets_the_optimality_conditions_and_beats_a_direct_maximisation():
    """At the maximum of F on the simplex, ∂F/∂w_k = n + α for every k (the Lagrange
    condition); and a general-purpose optimiser on a softmax parametrisation finds no
    larger F."""
    n, alpha = 30, 3.0
    ev = RNG.normal(0.0, 1.5, (n, 5))
    fit = fit_friction_prior(ev, MUS, W0, alpha)
    w = np.array(fit.weights)
    w0 = np.array(W0) / sum(W0)
    like = np.exp(ev)
    grad = (like / (like @ w)[:, None]).sum(axis=0) + alpha * w0 / w
    np.testing.assert_allclose(grad, n + alpha, rtol=1e-8)
    res = minimize(
        lambda z: -_objective(np.exp(z) / np.exp(z).sum(), ev, w0, alpha),
        np.zeros(5),
        method="Nelder-Mead",
        options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20_000},
    )
    best = np.exp(res.x) / np.exp(res.x).sum()
    assert _objective(w, ev, w0, alpha) >= _objective(best, ev, w0, alpha) - 1e-9
    np.testing.assert_allclose(w, best, atol=1e-4)


def test_invariances():
    """A constant per contact (the evidence's unknown normalisation) changes nothing, nor
    does the order of the contacts or the prior's scale; a μ with no prior weight keeps
    none, and a contact with no finite evidence is left out."""
    ev = RNG.normal(0.0, 2.0, (25, 5))
    base = np.array(fit_friction_prior(ev, MUS, W0, 3.0).weights)
    shifted = fit_friction_prior(ev + RNG.normal(0, 50, (25, 1)), MUS, W0, 3.0).weights
    np.testing.assert_allclose(shifted, base, atol=1e-10)
    perm = fit_friction_prior(ev[::-1], MUS, tuple(10 * w for w in W0), 3.0).weights
    np.testing.assert_allclose(perm, base, atol=1e-10)
    zero = fit_friction_prior(ev, MUS, (2.0, 0.0, 1.0, 1.0, 1.0), 3.0)
    assert zero.weights[1] == 0.0
    nothing = np.vstack([ev, np.full((3, 5), -np.inf)])
    assert fit_friction_prior(nothing, MUS, W0, 3.0).contacts == 25


def test_more_contacts_move_the_prior_further():
    """Contacts that each lean a little to μ 0 move the weight of μ 0 up with their
    number, towards 1 (consistency), and a larger pseudocount holds it nearer w0."""
    lean = np.array([0.3, 0.0, 0.0, 0.0, 0.0])
    got = [fit_friction_prior(np.tile(lean, (n, 1)), MUS, W0, 3.0).weights[0] for n in (3, 30, 300)]
    assert 1 / 3 < got[0] < got[1] < got[2]
    assert got[2] > 0.95
    firm = fit_friction_prior(np.tile(lean, (30, 1)), MUS, W0, 300.0).weights[0]
    assert 1 / 3 < firm < got[1]


def test_bad_prior_is_refused():
    with pytest.raises(ValueError, match="prior weights"):
        fit_friction_prior(np.zeros((2, 5)), MUS, (1.0, 1.0), 3.0)
    with pytest.raises(ValueError, match="prior weights"):
        fit_friction_prior(np.zeros((2, 5)), MUS, W0, 0.0)


MODEL = FingerModel.from_config(load_pipeline().finger)
L7 = float(MODEL.link_length_mm[-1])


def _classify(kc: float, prior: tuple[float, ...]):
    ta, fr = 17.0, np.linspace(0.01, 0.99, 99)
    kc_mu, sticks = model_friction_grid(MODEL, np.array([ta]), fr, MUS)
    return classify_kc(
        MODEL, ta, kc, 0.03 * kc, model_rel_uncertainty=0.03, dip_ab_boundary=0.6,
        fractions=fr, friction_hypotheses=(kc_mu[0], sticks[0]), friction_prior=prior,
    )  # fmt: skip


@pytest.mark.parametrize("fraction", [0.45, 0.62, 0.77])
def test_evidence_decomposes_the_posterior_into_its_friction_hypotheses(fraction):
    """The posterior under any prior w is the mixture of the one-μ posteriors with weights
    w_k·exp(E_k) (Bayes over μ): p(A) and the phalanx probabilities under W0 follow from
    the evidence E and the five classifications with one μ each. The evidence itself does
    not depend on the prior."""
    kc = float(kc_first_contact_friction(MODEL, 17.0, 7, fraction * L7, 0.2))
    mixed = _classify(kc, W0)
    ev = np.array(mixed.friction_log_evidence)
    assert ev.shape == (5,) and np.all(np.isfinite(ev))
    np.testing.assert_allclose(_classify(kc, (1, 1, 1, 1, 1)).friction_log_evidence, ev)
    single = [_classify(kc, tuple(float(i == k) for i in range(5))) for k in range(5)]
    mass = np.array(W0) / sum(W0) * np.exp(ev - ev.max())
    mass /= mass.sum()
    for k, c in enumerate(single):
        assert c.friction_log_evidence[k] == pytest.approx(ev[k], abs=1e-9)
    assert mixed.phalanx == "DIP" and all(c.phalanx == "DIP" for c in single)
    want_a = sum(m * c.p_dip_a for m, c in zip(mass, single, strict=True))
    assert mixed.p_dip_a == pytest.approx(want_a, abs=1e-9)
    for p in ("MCP", "PIP", "DIP"):
        want = sum(m * c.probabilities[p] for m, c in zip(mass, single, strict=True))
        assert mixed.probabilities[p] == pytest.approx(want, abs=1e-9)


def test_a_fit_reads_back_from_its_manifest_record():
    import dataclasses
    import json

    fit = fit_friction_prior(RNG.normal(0.0, 1.0, (6, 5)), MUS, W0, 3.0)
    record = json.loads(json.dumps(dataclasses.asdict(fit)))
    assert type(fit).from_record(record) == fit
    assert type(fit).from_record(None) is None
    assert type(fit).from_record({"weights": [1.0]}) is None
