"""Actuator/sensor model: the inverse of docs/model.md §2, quantisation, clocks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from softcontact.sim import simulate_closing
from softcontact.sim.sensor import SensorModel, motor_angle_rad, motor_current_a, sample_times


def test_current_and_angle_invert_model_md_section_2(cfg):
    s = SensorModel.from_config(cfg)
    rng = np.random.default_rng(0)
    ta = rng.uniform(0, 25, 200)
    sign = rng.choice([-1.0, 0.0, 1.0], 200)
    i = motor_current_a(s, ta, sign)
    # docs/model.md §2, written out: T_a = N·η·k_M·(i − i_f·sgn)·(r_1/r_s)
    ta_back = 64.0 * 0.70 * 2.68 * (i - 0.027 * sign) * (5.0 / 5.0)
    assert ta_back == pytest.approx(ta, abs=1e-12)
    th = rng.uniform(0, 2.5, 200)
    phi = motor_angle_rad(s, th, 123.4)
    # θ_a = ((φ − φ_rest)/N)·(r_s/r_1)
    assert (phi - 123.4) / 64.0 * (5.0 / 5.0) == pytest.approx(th, abs=1e-12)
    assert s.ta_limit_nmm == pytest.approx((0.25 - 0.027) * 64 * 0.7 * 2.68)


def test_spool_radius_enters_both_ways(cfg):
    act = dataclasses.replace(cfg.actuator, spool_radius_mm=4.0)
    s = SensorModel.from_config(cfg.replace(actuator=act))
    i = motor_current_a(s, np.array([10.0]), np.array([0.0]))
    assert i[0] == pytest.approx(10.0 * 4.0 / (5.0 * 64 * 0.7 * 2.68))
    phi = motor_angle_rad(s, np.array([1.0]), 0.0)
    assert phi[0] == pytest.approx(64 * 5.0 / 4.0)


def test_logged_values_are_quantised(cfg):
    log = simulate_closing(cfg, link=None, seed=11)
    step = 2 * np.pi / cfg.actuator.counts_per_rev
    counts = log.position_rad / step
    assert np.abs(counts - np.round(counts)).max() < 1e-6
    ma = log.current_a / cfg.simulate.adc_step_a
    assert np.abs(ma - np.round(ma)).max() < 1e-6


def test_noise_has_the_requested_sd(cfg):
    log = simulate_closing(cfg, link=None, seed=12, noise_a=0.005)
    rest = log.t_s < log.t_s[0] + cfg.simulate.rest_s - 0.01
    assert rest.sum() > 400
    # at rest T_a = 0 and no friction: the current is noise (+ ADC steps of 1 mA)
    assert np.std(log.current_a[rest]) == pytest.approx(np.sqrt(0.005**2 + 0.001**2 / 12), rel=0.1)
    quiet = simulate_closing(cfg, link=None, seed=12, noise_a=0.0)
    assert np.all(quiet.current_a[rest] == 0.0)


def test_friction_current_opposes_motion(cfg):
    log = simulate_closing(cfg, link=None, seed=13, noise_a=0.0, quantised=False)
    i_model = log.ta_nmm / (64 * 0.7 * 2.68)
    moving = np.gradient(log.theta_a_rad, log.t_s) > 0.05
    moving &= np.roll(moving, 1) & np.roll(moving, -1)  # not the start or stop sample
    assert (log.current_a - i_model)[moving] == pytest.approx(0.027, abs=1e-6)
    hold = log.t_s > log.t_s[-1] - 0.2
    assert (log.current_a - i_model)[hold] == pytest.approx(0.0, abs=1e-9)


def test_sample_times_and_origin(cfg):
    rng = np.random.default_rng(1)
    t = sample_times(2.0, 500.0, 2e-4, rng)
    assert t.size == 1001
    assert np.all(np.diff(t) > 0)
    assert np.abs(t - np.arange(1001) / 500.0).max() <= 0.4 / 500 + 1e-12
    a = simulate_closing(cfg, link=None, seed=3, time_origin="epoch")
    assert a.t_s[0] > 1.6e9
    b = simulate_closing(cfg, link=None, seed=3, time_origin=12.5, sample_rate_hz=200.0)
    assert b.t_s[0] == 12.5
    assert np.diff(b.t_s) == pytest.approx(0.005)
