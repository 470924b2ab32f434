"""`softcontact run` end to end on sample logs, and `softcontact calibrate`, via the CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import load_pipeline

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"


def _two_logs(tmp_path: Path) -> tuple[Path, Path]:
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("closing_004.csv", "closing_005.mcap"):  # a DIP contact and an MCP one
        shutil.copy(SAMPLES / "logs" / name, logs / name)
    labels = pd.read_csv(SAMPLES / "labels.csv", dtype=str, keep_default_na=False)
    labels = labels[labels["log_id"].isin(["closing_004", "closing_005"])]
    lab = tmp_path / "labels.csv"
    labels.to_csv(lab, index=False)
    return logs, lab


def test_run_end_to_end_on_two_sample_logs(tmp_path):
    logs, labels = _two_logs(tmp_path)
    before = {p.name: p.read_bytes() for p in logs.iterdir()}
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["run", str(logs), "--labels", str(labels), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "index.html" in r.output
    for sub in (
        "ingested/logs.parquet",
        "estimates/contacts.parquet",
        "report/index.html",
        "report/summary.parquet",
        "report/success_rates.png",
    ):
        assert (out / sub).is_file(), sub
    contacts = pd.read_parquet(out / "estimates" / "contacts.parquet").set_index("log_id")
    truth = pd.read_csv(labels).set_index("log_id")
    for log_id in ("closing_004", "closing_005"):
        assert bool(contacts.loc[log_id, "contact_detected"]) == bool(truth.loc[log_id, "contact"])
        assert contacts.loc[log_id, "phalanx"] == truth.loc[log_id, "phalanx"]
    # the inputs are untouched and nothing half-written is left behind
    assert {p.name: p.read_bytes() for p in logs.iterdir()} == before
    assert not [p for p in out.rglob("*") if p.name.startswith((".tmp-", ".staging-"))]
    # a rerun is up to date and says so
    r2 = CliRunner().invoke(
        app, ["run", str(logs), "--labels", str(labels), "--out", str(out), "--json"]
    )
    assert r2.exit_code == 0, r2.output
    summary = json.loads(r2.stdout)
    assert summary["estimate"]["skipped"]


def test_run_with_a_bad_log_is_partial(tmp_path):
    logs, labels = _two_logs(tmp_path)
    (logs / "broken.csv").write_text("time_s,current_a,position_rad\n0,abc,1\n")
    r = CliRunner().invoke(
        app, ["run", str(logs), "--labels", str(labels), "--out", str(tmp_path / "o")]
    )
    assert r.exit_code == 3
    assert "broken.csv" in r.output and "not a number" in r.output
    assert "Traceback" not in r.output


def test_run_on_nothing_readable_fails(tmp_path):
    (tmp_path / "a.csv").write_text("nonsense\n")
    r = CliRunner().invoke(app, ["run", str(tmp_path / "a.csv"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1


def test_calibrate_on_a_free_closing(tmp_path):
    out = tmp_path / "cal.toml"
    r = CliRunner().invoke(
        app, ["calibrate", str(SAMPLES / "logs" / "closing_006.mcap"), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    cal = load_pipeline(out)
    assert cal.actuator.efficiency == pytest.approx(0.70, abs=0.02)  # the simulator's value
    assert cal.actuator.friction_current_a == pytest.approx(0.027, abs=0.003)


def test_calibrate_refuses_a_closing_with_contact(tmp_path):
    r = CliRunner().invoke(
        app,
        ["calibrate", str(SAMPLES / "logs" / "closing_001.csv"), "--out", str(tmp_path / "c.toml")],
    )
    assert r.exit_code == 1
    assert "without contact" in r.output
    assert not (tmp_path / "c.toml").exists()


def test_calibrate_needs_a_finger_for_multi_finger_logs(tmp_path):
    r = CliRunner().invoke(
        app,
        ["calibrate", str(SAMPLES / "logs" / "hand_023.mcap"), "--out", str(tmp_path / "c.toml")],
    )
    assert r.exit_code == 2
    assert "--finger" in r.output


def test_calibrate_will_not_overwrite_its_pipeline(tmp_path):
    pipe = tmp_path / "p.toml"
    shutil.copy(ROOT / "pipelines" / "dr_hand_index.toml", pipe)
    r = CliRunner().invoke(
        app,
        [
            "calibrate",
            str(SAMPLES / "logs" / "closing_006.mcap"),
            "--pipeline",
            str(pipe),
            "--out",
            str(pipe),
        ],
    )
    assert r.exit_code == 2
