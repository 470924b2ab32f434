"""Calibration recovers a known efficiency and friction from a free closing."""

from __future__ import annotations

import tomllib

import pytest

from softcontact.config import load_pipeline
from softcontact.estimate.calibrate import fit_calibration, write_calibrated_pipeline
from softcontact.model import FingerModel
from tests.estimate.conftest import CFG, make_closing

MODEL = FingerModel.from_config(CFG.finger)
A = CFG.actuator


def _fit(c):
    return fit_calibration(
        c.current,
        c.theta,
        c.direction,
        model=MODEL,
        gear_ratio=A.gear_ratio,
        torque_constant_mnm_per_a=A.torque_constant_mnm_per_a,
        spool_radius_mm=A.spool_radius_mm,
    )


@pytest.mark.parametrize("eta", [0.6, 0.7, 0.8])
def test_recovers_efficiency_from_a_closing(eta):
    fit = _fit(make_closing(None, eff_true=eta, seed=3))
    assert fit.efficiency == pytest.approx(eta, rel=0.01)
    assert fit.friction_current_a == pytest.approx(A.friction_current_a, abs=0.002)
    assert fit.preload_scale is None  # closing only: friction and preload are confounded
    assert fit.residual_rms_a == pytest.approx(0.002, rel=0.3)  # the noise we put in


def test_closing_and_opening_also_fit_the_preload():
    fit = _fit(make_closing(None, eff_true=0.65, seed=4, reopen=True))
    assert fit.opens
    assert fit.efficiency == pytest.approx(0.65, rel=0.01)
    assert fit.friction_current_a == pytest.approx(A.friction_current_a, abs=0.001)
    assert fit.preload_scale == pytest.approx(1.0, abs=0.03)


def test_calibrated_pipeline_loads_and_keeps_comments(tmp_path):
    fit = _fit(make_closing(None, eff_true=0.62, seed=5))
    out = tmp_path / "cal.toml"
    write_calibrated_pipeline(CFG, fit, out)
    new = load_pipeline(out)
    assert new.actuator.efficiency == pytest.approx(0.62, rel=0.01)
    assert new.finger == CFG.finger
    text = out.read_text()
    assert "three-stage planetary" in text  # the original comments survive
    assert tomllib.loads(text)["actuator"]["efficiency"] == new.actuator.efficiency


def test_a_log_without_motion_is_refused():
    from softcontact.errors import InputError

    c = make_closing(None, seed=6)
    with pytest.raises(InputError, match="full closing"):
        fit_calibration(
            c.current[:400],
            c.theta[:400],
            c.direction[:400],
            model=MODEL,
            gear_ratio=A.gear_ratio,
            torque_constant_mnm_per_a=A.torque_constant_mnm_per_a,
            spool_radius_mm=A.spool_radius_mm,
        )
