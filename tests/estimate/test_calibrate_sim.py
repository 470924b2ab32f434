"""`simulate --calibration-logs` → `calibrate` → the true finger of DIR/true_pipeline.toml.

The simulator's true finger has its flexures off design too, so under calibrate's convention
(flexures at design) the efficiency reads η·c_f,true/c_f,design; the convention-free check is
the free curve from current to angle, θ_a(i) = S(G·i), which must match the truth's.
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import load_pipeline
from softcontact.estimate.identify import FreeFingerSpec
from softcontact.model import FingerModel, actuator_angle


def _curve(cfg, current_a):
    spec = FreeFingerSpec.from_config(cfg)
    return actuator_angle(FingerModel.from_config(cfg.finger), spec.gain_nmm_per_a * current_a)


def test_simulated_calibration_logs_give_back_the_true_finger(tmp_path):
    sim = tmp_path / "sim"
    r = CliRunner().invoke(
        app,
        ["simulate", "--out", str(sim), "--n", "1", "--calibration-logs", "2", "--seed", "3",
         "--finger-spread", "0.1", "--format", "csv"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    logs = sorted(str(p) for p in (sim / "calibration").glob("free_*.csv"))
    out = tmp_path / "cal.toml"
    r = CliRunner().invoke(app, ["calibrate", *logs, "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    true, cal = load_pipeline(sim / "true_pipeline.toml"), load_pipeline(out)
    c_true = FreeFingerSpec.from_config(true).flexure_compliance
    c_design = FreeFingerSpec.from_config(load_pipeline()).flexure_compliance
    eta_conv = true.actuator.efficiency * c_true / c_design
    assert cal.actuator.efficiency == pytest.approx(eta_conv, rel=0.01)
    assert cal.actuator.friction_current_a == pytest.approx(
        true.actuator.friction_current_a, abs=0.002
    )
    i = np.linspace(0.0, 0.2, 81)
    th_true, th_cal = _curve(true, i), _curve(cal, i)
    assert np.max(np.abs(th_cal - th_true)) < 0.03 * th_true.max()
