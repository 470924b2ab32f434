"""Each fact has one source: the current-to-torque gain, the phalanx names, the DIP A/B
boundary and the estimator context are taken from one place by every stage."""

from __future__ import annotations

import dataclasses

import pytest

from softcontact import config
from softcontact.config import load_pipeline
from softcontact.errors import InputError
from softcontact.estimate import EstimatorContext, classify
from softcontact.estimate.identify import FreeFingerSpec
from softcontact.report import inputs
from softcontact.report.commands import run_report
from softcontact.signal.actuation import actuation_torque_nmm, torque_gain_nmm_per_a
from tests.report.report_fakes import Case, build

CFG = load_pipeline()


def test_phalanx_names_come_from_config():
    assert classify.PHALANGES is config.PHALANGES
    assert inputs.PHALANGES is config.PHALANGES


def test_one_current_to_torque_gain():
    a, r1 = CFG.actuator, CFG.finger.joints[0].moment_arm_mm
    gain = torque_gain_nmm_per_a(
        gear_ratio=a.gear_ratio,
        efficiency=a.efficiency,
        torque_constant_mnm_per_a=a.torque_constant_mnm_per_a,
        r1_mm=r1,
        spool_radius_mm=a.spool_radius_mm,
    )
    assert EstimatorContext.from_pipeline(CFG).gain_nmm_per_a == gain
    assert FreeFingerSpec.from_config(CFG).gain_nmm_per_a == pytest.approx(gain, rel=1e-15)
    ta = actuation_torque_nmm(
        [1.0],
        [0],
        gear_ratio=a.gear_ratio,
        efficiency=a.efficiency,
        torque_constant_mnm_per_a=a.torque_constant_mnm_per_a,
        friction_current_a=a.friction_current_a,
        r1_mm=r1,
        spool_radius_mm=a.spool_radius_mm,
    )
    assert ta[0] == gain


def test_estimator_context_takes_the_ingest_dead_band_and_the_lag():
    cfg = CFG.replace(
        ingest=dataclasses.replace(CFG.ingest, rest_velocity_rad_s=0.08),
        finger=dataclasses.replace(CFG.finger, lag_time_constant_s=0.05),
    )
    default, ctx = EstimatorContext.from_pipeline(CFG), EstimatorContext.from_pipeline(cfg)
    assert ctx.lag_s == 0.05
    assert ctx.moving_velocity_rad_s == pytest.approx(4 * default.moving_velocity_rad_s)


def test_report_labels_use_the_pipelines_dip_boundary(tmp_path):
    est, labels = build(tmp_path, [Case("a", True, 7, 0.55, dip_position="B")])
    labels.write_text(
        "log_id,finger,contact,link,phalanx,position_fraction,dip_position\n"
        "a,index,true,7,DIP,0.55,B\n"
    )
    with pytest.raises(InputError, match=r"A below 0\.6"):
        run_report(est, CFG, tmp_path / "r", labels=labels, max_traces=0)
    half = CFG.replace(estimate=dataclasses.replace(CFG.estimate, dip_ab_boundary=0.5))
    res = run_report(est, half, tmp_path / "r", labels=labels, max_traces=0)
    assert res.summary["success"]["dip_position"]["rate"] == 1.0
