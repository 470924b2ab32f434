"""The lag from a hold's creep (softcontact.estimate.creep) against the closed form of a
first-order lag's response to a ramp and a hold, and the drives that have no creep."""

from __future__ import annotations

import numpy as np
import pytest

from softcontact.estimate.creep import CreepFit, creep_lag

V = 0.75  # θ_a speed at the top of a current ramp (rad/s)
T_END = 6.0  # the ramp's end (s)


def _lagged(t: np.ndarray, tau: float, t_open: float, open_rate: float = 2.0) -> np.ndarray:
    """θ_a of a first-order lag (τ) whose static angle rises at V until T_END, holds until
    ``t_open`` and falls at ``open_rate`` × V after: the lag's exact response, stepped in
    closed form between the breaks (the static angle piecewise linear)."""

    def static(x):
        up = V * np.minimum(x, T_END)
        return up - open_rate * V * np.maximum(x - t_open, 0.0)

    if tau == 0:
        return static(t)
    theta = np.empty_like(t)
    y = 0.0
    theta[0] = 0.0
    for i in range(1, t.size):
        h = t[i] - t[i - 1]
        a, b = static(t[i - 1]), static(t[i])
        slope = (b - a) / h
        e = np.exp(-h / tau)
        # y' = (u − y)/τ with u linear over the step: exact.
        y = b - slope * tau + (y - a + slope * tau) * e
        theta[i] = y
    return theta


def _log(tau: float, fs: float = 200.0, t_open: float = 6.5, counts: float = 1e-5):
    t = np.arange(0.0, 8.0, 1.0 / fs)
    theta = np.round(_lagged(t, tau, t_open) / counts) * counts
    vel = np.gradient(theta, t)
    direction = np.where(vel > 2e-3, 1, np.where(vel < -2e-3, -1, 0))
    return t, theta, vel, direction, int(np.argmax(theta))


@pytest.mark.parametrize("tau", [0.02, 0.08, 0.2])
@pytest.mark.parametrize("fs", [200.0, 1000.0])
def test_the_creep_gives_the_lag_of_the_closed_form(tau, fs):
    fit = creep_lag(*_log(tau, fs))
    assert isinstance(fit, CreepFit) and fit.sd_s <= 0.25 * tau
    assert fit.tau_s == pytest.approx(tau, rel=0.01)
    assert abs(fit.tau_s - tau) <= fit.sd_s
    assert fit.speed_rad_s == pytest.approx(V, rel=0.01)


def test_a_finger_that_stops_dead_has_no_creep():
    """No lag, or a servo's hold: the encoder stops at the ramp's end."""
    assert creep_lag(*_log(0.0)) is None


def test_an_opening_without_a_hold_is_no_creep():
    """Opening at twice the rate as the ramp ends: the lagged finger moves on for only
    τ·ln(1.5) ≈ 0.4 τ, and that is not the lag's free creep."""
    assert creep_lag(*_log(0.08, t_open=T_END)) is None


def test_a_hold_shorter_than_two_lags_is_not_used():
    assert creep_lag(*_log(0.2, t_open=T_END + 0.3)) is None
