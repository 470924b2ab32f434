"""The finger's lag filter against closed-form solutions of y' = (x − y)/τ."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.signal.dynamics import first_order_lag, first_order_lag_adjoint


def test_zero_tau_is_identity():
    x = np.array([0.0, 1.0, 3.0, 2.0])
    t = np.arange(4.0)
    np.testing.assert_array_equal(first_order_lag(x, t, tau_s=0.0), x)


@pytest.mark.parametrize("rate_hz", [200.0, 1000.0, 5000.0])
def test_ramp_response_is_exact(rate_hz):
    """A ramp x = r·t from rest: y = r·(t − τ(1 − e^{−t/τ})), at any sample rate."""
    tau, r = 0.08, 4.0
    t = np.arange(0.0, 2.0, 1.0 / rate_hz)
    y = first_order_lag(r * t, t, tau_s=tau)
    exact = r * (t - tau * (1.0 - np.exp(-t / tau)))
    np.testing.assert_allclose(y, exact, atol=1e-9)


def test_step_at_a_sample_follows_the_linear_hold():
    """Between samples the input is linear, so a jump at one sample is a steep ramp over one
    interval Δ; at the end of it y = 1 − τ(1 − e^{−Δ/τ})/Δ, then it decays as e^{−t/τ}."""
    tau, dt = 0.05, 0.01
    t = np.arange(0.0, 0.5, dt)
    x = (t >= dt - 1e-12).astype(float)
    y = first_order_lag(x, t, tau_s=tau)
    y1 = 1.0 - tau * (1.0 - np.exp(-dt / tau)) / dt
    assert y[1] == pytest.approx(y1, abs=1e-12)
    np.testing.assert_allclose(1.0 - y[1:], (1.0 - y1) * np.exp(-(t[1:] - dt) / tau), atol=1e-12)


def test_uneven_sampling_matches_the_analytic_ramp():
    """Jittered sample times (the uneven branch, chunked over many time constants) still
    give the exact ramp response."""
    rng = np.random.default_rng(3)
    tau, r = 0.02, 2.5
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, size=20000))
    t -= t[0]
    y = first_order_lag(r * t, t, tau_s=tau)
    exact = r * (t - tau * (1.0 - np.exp(-t / tau)))
    np.testing.assert_allclose(y, exact, atol=1e-9)


def test_sine_gain_and_phase():
    """At steady state a sine comes out with gain 1/√(1 + (ωτ)²) and phase −atan(ωτ)."""
    tau, f = 0.1, 2.0
    w = 2 * np.pi * f
    t = np.arange(0.0, 5.0, 1e-4)
    y = first_order_lag(np.sin(w * t), t, tau_s=tau)
    late = t > 3.0
    gain, phase = 1.0 / np.hypot(1.0, w * tau), -np.arctan(w * tau)
    np.testing.assert_allclose(y[late], gain * np.sin(w * t[late] + phase), atol=1e-6)


def test_lag_adjoint_is_the_transpose_of_the_lag():
    """⟨Lx, w⟩ = ⟨x, Lᵀw⟩ for random x and w (the lag's matrix built column by column from
    unit impulses would be the slow way; the inner-product identity is the definition)."""
    rng = np.random.default_rng(3)
    n, step, tau = 400, 1e-3, 0.03
    t = np.arange(n) * step
    for _ in range(3):
        x = rng.normal(size=n)
        x[0] = 0.0  # the lag starts at rest at x[0]: the affine part vanishes
        w = rng.normal(size=n)
        lhs = float(first_order_lag(x, t, tau_s=tau) @ w)
        rhs = float(x @ first_order_lag_adjoint(w, step_s=step, tau_s=tau))
        assert lhs == pytest.approx(rhs, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("uneven", [False, True])
def test_leading_axes_are_separate_signals(uneven):
    """Three signals lagged at once are each the one-signal lag (the constant-step filter
    and the uneven-step recurrence alike), which the exact ramp above pins."""
    rng = np.random.default_rng(3)
    t = np.arange(400) * 1e-3
    if uneven:
        t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 400))
    x = np.stack([np.sin(7 * t), t**2, rng.normal(size=t.size)])
    together = first_order_lag(x, t, tau_s=0.03)
    for row, alone in zip(together, x, strict=True):
        np.testing.assert_allclose(row, first_order_lag(alone, t, tau_s=0.03), rtol=0, atol=1e-12)
