"""Signal conditioning (docs/model.md §2) against independent numbers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from softcontact.errors import InputError
from softcontact.schema import SAMPLES
from softcontact.signal.actuation import (
    actuation_table,
    actuation_torque_nmm,
    actuator_angle_rad,
    lowpass,
    motion_direction,
    rest_motor_position,
    velocity,
)
from tests.ingest.ingest_helpers import cfg

NOMINAL = dict(
    gear_ratio=64.0,
    efficiency=0.7,
    torque_constant_mnm_per_a=2.68,
    friction_current_a=0.027,
    r1_mm=5.0,
    spool_radius_mm=5.0,
)


def test_torque_formula_by_hand():
    # 64 · 0.70 · 2.68 N·mm/A · (0.127 − 0.027) A · 5/5 = 12.0064 N·mm when closing
    ta = actuation_torque_nmm(np.array([0.127, 0.127, 0.127]), np.array([1, 0, -1]), **NOMINAL)
    np.testing.assert_allclose(ta, [12.0064, 64 * 0.7 * 2.68 * 0.127, 64 * 0.7 * 2.68 * 0.154])
    ta2 = actuation_torque_nmm(np.array([0.1]), np.array([0]), **{**NOMINAL, "r1_mm": 10.0})
    np.testing.assert_allclose(ta2, [64 * 0.7 * 2.68 * 0.1 * 2.0])


def test_actuator_angle_by_hand():
    th = actuator_angle_rad(
        np.array([3.0, 67.0]),
        rest_motor_position_rad=3.0,
        gear_ratio=64.0,
        r1_mm=5.0,
        spool_radius_mm=2.5,
    )
    np.testing.assert_allclose(th, [0.0, 0.5])


def test_lowpass_passes_slow_and_removes_fast_without_phase_lag():
    fs = 1000.0
    t = np.arange(4000) / fs
    slow = np.sin(2 * np.pi * 1.0 * t)
    fast = 0.5 * np.sin(2 * np.pi * 200.0 * t)
    y = lowpass(slow + fast, t_s=t, cutoff_hz=25.0, order=2)
    inner = slice(200, -200)
    assert np.max(np.abs(y[inner] - slow[inner])) < 0.005  # zero phase: no lag on the slow part
    np.testing.assert_allclose(lowpass(np.full(100, 2.5), fs_hz=fs, cutoff_hz=25.0), 2.5)


def test_lowpass_non_uniform_sampling_is_resampled():
    from scipy.signal import butter, sosfiltfilt

    rng = np.random.default_rng(1)
    t = np.cumsum(1e-3 * (1 + rng.uniform(-0.3, 0.3, 5000)))  # ±30 % jitter
    inner = slice(300, -300)
    for gap in (0.0, 0.05):  # and a 50 ms gap at sample 2000
        tt = t.copy()
        tt[2000:] += gap
        x = np.sin(2 * np.pi * 2.0 * tt) + 0.3 * np.sin(2 * np.pi * 300.0 * tt)
        err = np.abs(lowpass(x, t_s=tt, cutoff_hz=20.0, order=2) - np.sin(2 * np.pi * 2.0 * tt))
        away = np.abs(np.arange(5000) - 2000) > 150
        assert np.max(err[inner][away[inner]]) < 0.02
        # Better than filtering the samples as if they were uniform.
        sos = butter(2, 20.0, fs=1 / np.median(np.diff(tt)), output="sos")
        naive = np.abs(sosfiltfilt(sos, x) - np.sin(2 * np.pi * 2.0 * tt))
        assert np.max(err[inner]) < 0.7 * np.max(naive[inner])


@pytest.mark.parametrize("n", [1, 2, 3, 5, 12])
def test_lowpass_short_logs(n):
    t = np.arange(n) * 1e-3
    y = lowpass(np.arange(n, dtype=float), t_s=t, cutoff_hz=25.0, order=4)
    assert y.shape == (n,)
    assert np.all(np.isfinite(y))


def test_lowpass_cutoff_above_nyquist_leaves_signal():
    x = np.random.default_rng(0).normal(size=50)
    np.testing.assert_array_equal(lowpass(x, fs_hz=40.0, cutoff_hz=25.0), x)


def test_velocity_of_a_ramp():
    t = np.sort(np.random.default_rng(2).uniform(0, 1, 200))
    np.testing.assert_allclose(velocity(3.0 * t + 1.0, t_s=t), 3.0)


def test_direction_dead_band_and_hysteresis():
    rng = np.random.default_rng(3)
    rest_noise = rng.uniform(-0.019, 0.019, 500)  # inside the dead band: always 0
    assert np.all(motion_direction(rest_noise, rest_velocity_rad_s=0.02) == 0)
    # Starts above 0.02, stays on while above 0.01, ends at or below 0.01.
    v = np.array([0.0, 0.015, 0.025, 0.015, 0.011, 0.009, 0.015, -0.03, -0.015, 0.005])
    d = motion_direction(v, rest_velocity_rad_s=0.02)
    assert d.dtype == np.int8
    np.testing.assert_array_equal(d, [0, 0, 1, 1, 1, 0, 0, -1, -1, 0])
    # A jump straight across the dead band into the other sign's hold zone is not kept.
    np.testing.assert_array_equal(
        motion_direction(np.array([0.03, -0.015]), rest_velocity_rad_s=0.02), [1, 0]
    )


def test_rest_position_window_and_motion_start():
    t = np.arange(1000) * 1e-3
    phi = np.where(t < 0.1, 5.0, 5.0 + (t - 0.1) * 10)
    d = np.where(t < 0.1, 0, 1)
    assert rest_motor_position(phi, t_s=t, direction=d, rest_window_s=0.2) == pytest.approx(5.0)
    assert rest_motor_position(phi, t_s=t, direction=np.ones(1000), rest_window_s=0.2) == 5.0


def test_actuation_table_of_a_closing():
    c = cfg()
    fs = 1000.0
    t = 50.0 + np.arange(3000) / fs
    moving = np.clip(t - 50.5, 0, None)
    phi = 7.0 + 32.0 * moving  # θ̇_a = 32/64 = 0.5 rad/s after 0.5 s
    cur = np.full_like(t, 0.127)
    df = pd.DataFrame(
        {"log_id": "x", "finger": "index", "t_s": t, "current_a": cur, "motor_position_rad": phi}
    )
    out = actuation_table(df, c)
    assert list(out.columns) == [n for n in SAMPLES.names if n != "log_id"]
    assert out["direction"].dtype == np.int8
    rest, move = out[t < 50.4], out[(t > 51.0) & (t < 52.5)]
    assert (rest["direction"] == 0).all()
    assert (move["direction"] == 1).all()
    np.testing.assert_allclose(rest["theta_a_rad"], 0.0, atol=1e-7)  # zero-phase: tiny pre-ring
    np.testing.assert_allclose(
        move["theta_a_rad"], (phi[(t > 51.0) & (t < 52.5)] - 7) / 64, atol=1e-6
    )
    np.testing.assert_allclose(move["theta_a_velocity_rad_s"], 0.5, atol=1e-6)
    np.testing.assert_allclose(move["ta_nmm"], 12.0064, rtol=1e-9)
    np.testing.assert_allclose(rest["ta_nmm"], 64 * 0.7 * 2.68 * 0.127, rtol=1e-9)
    np.testing.assert_array_equal(out["current_a"], cur)  # raw columns kept as given


def test_actuation_table_rejects_bad_input():
    c = cfg()
    df = pd.DataFrame(
        {"t_s": [0.0, 0.0, 1.0], "current_a": [0.1] * 3, "motor_position_rad": [0.0] * 3}
    )
    with pytest.raises(InputError, match="time does not increase"):
        actuation_table(df, c)
    df2 = df.assign(t_s=[0.0, 1.0, 2.0], current_a=[0.1, np.nan, 0.1])
    with pytest.raises(InputError, match="current_a is not finite"):
        actuation_table(df2, c)
