"""Stages own their inputs: an estimate with another pipeline than its ingest's.

The case a new user met: ingest with the shipped pipeline, then estimate with the file
``calibrate`` writes (efficiency 0.716, friction current 25.4 mA). The estimate must come out
as if both stages had used that file, and say so."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import DEFAULT_PIPELINE

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "logs"


def _variant(path: Path, **keys: object) -> Path:
    text = DEFAULT_PIPELINE.read_text(encoding="utf-8")
    for key, value in keys.items():
        text, n = re.subn(rf"(?m)^{key} = \S+", f"{key} = {json.dumps(value)}", text)
        assert n == 1, key
    path.write_text(text, encoding="utf-8")
    return path


def _ok(args: list[str]):
    r = CliRunner().invoke(app, args)
    assert r.exit_code in (0, 3), r.output
    return r


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("mismatch")
    pipe = _variant(root / "calibrated.toml", efficiency=0.716, friction_current_a=0.0254)
    _ok(["ingest", str(SAMPLE), "--out", str(root / "ing_shipped")])
    return root, pipe


def test_estimate_rederives_with_its_own_pipeline(calibrated):
    root, pipe = calibrated
    r = _ok(["estimate", str(root / "ing_shipped"), "-p", str(pipe), "--out", str(root / "a")])
    assert "T_a and θ_a are re-derived" in r.stderr
    assert "actuator.efficiency 0.7 → 0.716" in r.stderr
    assert str(pipe) in r.stderr and str(DEFAULT_PIPELINE) in r.stderr
    manifest = json.loads((root / "a" / "manifest.json").read_text())
    assert manifest["rederived"]["keys"] == ["actuator.efficiency", "actuator.friction_current_a"]
    assert manifest["rederived"]["from_pipeline"] == str(DEFAULT_PIPELINE)

    _ok(["ingest", str(SAMPLE), "-p", str(pipe), "--out", str(root / "ing_cal")])
    r = _ok(["estimate", str(root / "ing_cal"), "-p", str(pipe), "--out", str(root / "b")])
    assert "re-derived" not in r.stderr
    a = pd.read_parquet(root / "a" / "contacts.parquet")
    b = pd.read_parquet(root / "b" / "contacts.parquet")
    assert a["contact_detected"].sum() == b["contact_detected"].sum() > 0
    pd.testing.assert_frame_equal(a, b)


def test_report_says_when_its_pipeline_differs(calibrated):
    root, pipe = calibrated
    est = root / "est_shipped"
    _ok(["estimate", str(root / "ing_shipped"), "--out", str(est)])
    r = _ok(["report", str(est), "-p", str(pipe), "--out", str(root / "rep"), "--max-traces", "0"])
    assert "whose ingest settings differ" in r.stderr
    manifest = json.loads((root / "rep" / "manifest.json").read_text())
    assert manifest["ingest_settings_differ"] == [
        "actuator.efficiency",
        "actuator.friction_current_a",
    ]


def test_reader_settings_cannot_be_rederived(calibrated):
    root, _ = calibrated
    mA = _variant(root / "milliamps.toml", current_unit="mA")
    r = CliRunner().invoke(
        app, ["estimate", str(root / "ing_shipped"), "-p", str(mA), "--out", str(root / "c")]
    )
    assert r.exit_code == 2, r.output
    line = r.stderr.strip()
    assert len(line.splitlines()) == 1
    assert str(mA) in line and str(DEFAULT_PIPELINE) in line
    assert "ingest.csv.current_unit" in line
    assert not (root / "c").exists()
