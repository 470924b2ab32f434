"""``simulate`` effects: friction and finger spread, true pipeline, calibration closings."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import load_pipeline
from softcontact.model import FingerModel, kc_first_contact
from softcontact.sim import simulate_closing
from softcontact.sim.commands import run_simulate


@pytest.fixture(scope="module")
def fast(cfg):
    return cfg.replace(simulate=dataclasses.replace(cfg.simulate, sample_rate_hz=200.0))


@pytest.fixture(scope="module")
def spread_run(tmp_path_factory, fast):
    out = tmp_path_factory.mktemp("fx") / "out"
    run_simulate(
        fast,
        out,
        n=4,
        seed=11,
        fmt="csv",
        noise_ma=None,
        fingers=1,
        friction_spread=0.5,
        finger_spread=0.1,
        lag_s=0.02,
        calibration_logs=2,
    )
    return out


def test_friction_spread_in_truth(spread_run, cfg):
    t = pd.read_csv(spread_run / "truth.csv")
    i_f = cfg.actuator.friction_current_a
    assert t.friction_current_a.between(0.5 * i_f, 1.5 * i_f).all()
    assert t.friction_current_a.nunique() == len(t)
    assert (t.lag_s == 0.02).all()


def test_true_pipeline_loads_and_is_the_labelled_finger(spread_run, cfg):
    true = load_pipeline(spread_run / "true_pipeline.toml")
    k_nom = np.array([j.stiffness for j in cfg.finger.joints])
    k_true = np.array([j.stiffness for j in true.finger.joints])
    assert np.all(np.abs(k_true / k_nom - 1) <= 0.1) and np.any(k_true != k_nom)
    p_nom = np.array([j.preload_rad for j in cfg.finger.joints])
    p_true = np.array([j.preload_rad for j in true.finger.joints])
    el = p_nom > 0
    assert np.all(np.abs(p_true[el] / p_nom[el] - 1) <= 0.1)
    assert true.finger.lag_time_constant_s == 0.02
    assert true.actuator == cfg.actuator
    model = FingerModel.from_config(true.finger)
    t = pd.read_csv(spread_run / "truth.csv")
    for _, r in t[t.contact].iterrows():
        c = r.position_fraction * model.link_length_mm[int(r.link) - 1]
        kc = float(kc_first_contact(model, r.ta_contact_static_nmm, int(r.link), c))
        assert r.kc_model_nmm_per_rad == pytest.approx(kc, rel=1e-9)


def test_calibration_closings_open_back_to_rest(spread_run, fast):
    cal = spread_run / "calibration"
    t = pd.read_csv(cal / "truth.csv")
    assert list(t.drive) == ["ramp", "servo"] and (~t.contact).all() and t.opening.all()
    for name in ("free_000", "free_001"):
        d = pd.read_csv(cal / f"{name}.csv", comment="#")
        phi = d.position_rad.to_numpy()
        span = phi.max() - phi[0]
        assert span > 50.0  # rad at the motor: the finger closed
        assert abs(phi[-1] - phi[0]) < 0.01 * span  # and opened back to rest


def test_same_seed_same_bytes_with_effects(tmp_path, fast):
    def digest(out):
        h = hashlib.sha256()
        for p in sorted(out.rglob("*")):
            if p.is_file():
                h.update(p.read_bytes())
        return h.hexdigest()

    kw = dict(n=2, fmt="mixed", noise_ma=None, fingers=1, friction_spread=0.3)
    a, b = tmp_path / "a", tmp_path / "b"
    run_simulate(fast, a, seed=5, contact_friction=1.0, coloured_noise_a=0.002, **kw)
    run_simulate(fast, b, seed=5, contact_friction=1.0, coloured_noise_a=0.002, **kw)
    assert digest(a) == digest(b)


def test_counts_per_rev_and_coloured_noise(cfg):
    log = simulate_closing(cfg, link=None, seed=2, counts_per_rev=100.0, noise_a=0.0)
    counts = log.position_rad / (2 * np.pi / 100.0)
    assert np.abs(counts - np.round(counts)).max() < 1e-6
    assert log.truth.counts_per_rev == 100.0
    noisy = simulate_closing(
        cfg, link=None, seed=2, noise_a=0.0, coloured_noise_a=0.004, quantised=False
    )
    rest = noisy.t_s < noisy.t_s[0] + 0.45
    resid = noisy.current_a[rest]
    assert 0.0005 < np.std(resid) < 0.012
    assert np.corrcoef(resid[:-1], resid[1:])[0, 1] > 0.9  # coloured, not white


def test_cli_rejects_bad_values_in_one_line(tmp_path):
    for args in (["--mu", "-1"], ["--friction-spread", "1.2"], ["--lag-ms", "nan"]):
        r = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path / "x"), *args])
        assert r.exit_code != 0
        assert "Traceback" not in r.output
        assert len(r.output.strip().splitlines()) == 1, r.output
