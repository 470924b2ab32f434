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


@pytest.mark.parametrize("lag_ms", [20, 80, 200])
@pytest.mark.parametrize("log_index", [0, 1], ids=["ramp", "servo"])
def test_simulated_damped_finger_gives_back_its_lag(tmp_path, lag_ms, log_index):
    """The simulator's damped finger (each joint integrated with its stop, so a joint is
    driven back onto its stop while opening) against calibrate's lag: within 3 SD plus 10 %
    of the truth or 15 ms, for a current-ramp and a position-servo free closing. (A ramp that
    stops for a short hold shows a 20 ms lag only in a few tens of milliseconds of creep:
    there the fit can land 15 ms low with an SD that does not cover it.)"""
    sim = tmp_path / "sim"
    r = CliRunner().invoke(
        app,
        ["simulate", "--out", str(sim), "--n", "1", "--calibration-logs", "2", "--seed", "11",
         "--lag-ms", str(lag_ms), "--format", "csv"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    out = tmp_path / "cal.toml"
    log = sim / "calibration" / f"free_00{log_index}.csv"
    r = CliRunner().invoke(app, ["calibrate", str(log), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    import json

    tau = json.loads(r.stdout)["values"]["lag_time_constant_s"]
    assert tau["determined"], tau
    true = lag_ms / 1000.0
    assert abs(tau["value"] - true) <= 3.0 * tau["sd"] + max(0.1 * true, 0.015), tau
