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
    assert not [p for p in out.rglob("*") if p.name.startswith(".softcontact-")]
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


def test_calibrate_two_logs_writes_a_pipeline_every_stage_accepts(tmp_path):
    from tests.estimate.calib_sim import Truth, simulate_free

    truth = Truth(tau=0.08, i_fc=0.030, i_fo=0.020, k_scale={"MCP": 0.9, "PIP": 1.1},
                  th0_scale={"MCP": 1.1, "DIP": 0.9})  # fmt: skip
    logs = [
        simulate_free(tmp_path / "a.csv", truth, seed=1),
        simulate_free(tmp_path / "b.csv", truth, seed=2, drive="servo"),
    ]
    out = tmp_path / "cal.toml"
    r = CliRunner().invoke(app, ["calibrate", *map(str, logs), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["mode"] == "joints" and s["undetermined"] == []
    assert s["values"]["lag_time_constant_s"]["value"] == pytest.approx(0.08, abs=0.01)
    cal = load_pipeline(out)
    assert cal.finger.lag_time_constant_s == pytest.approx(0.08, abs=0.01)
    assert cal.actuator.friction_current_opening_a == pytest.approx(0.020, abs=0.002)
    assert cal.finger.joints[0].stiffness_nmm_per_rad == pytest.approx(11.52, rel=0.1)
    text = out.read_text()
    assert "three-stage planetary" in text and "Convention: flexure stiffness" in text
    for cmd in (
        ["ingest", str(tmp_path / "a.csv"), "--out", str(tmp_path / "ing")],
        ["estimate", str(tmp_path / "ing"), "--out", str(tmp_path / "est")],
        ["run", str(logs[1]), "--out", str(tmp_path / "run")],
    ):
        r = CliRunner().invoke(app, [*cmd, "--pipeline", str(out)])
        assert r.exit_code == 0, (cmd, r.output)


def test_calibrate_prints_each_logs_friction_and_writes_their_mean(tmp_path):
    from tests.estimate.calib_sim import Truth, simulate_free

    frictions = [(0.018, 0.019), (0.032, 0.030)]
    logs = [
        simulate_free(tmp_path / f"f{k}.csv", Truth(tau=0.05, i_fc=c, i_fo=o), seed=5 + k)
        for k, (c, o) in enumerate(frictions)
    ]
    out = tmp_path / "cal.toml"
    args = ["calibrate", *map(str, logs)]
    r = CliRunner().invoke(app, [*args, "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    per_log = json.loads(r.stdout)["friction_per_log_a"]
    assert per_log == [pytest.approx(list(f), abs=0.001) for f in frictions]
    cal = load_pipeline(out)
    assert cal.actuator.friction_current_a == pytest.approx(
        sum(c for c, _ in per_log) / 2, abs=1e-6
    )
    assert cal.actuator.friction_current_opening_a == pytest.approx(
        sum(o for _, o in per_log) / 2, abs=1e-6
    )
    assert "# friction per log: " in out.read_text()
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "again.toml")])
    line = next(x for x in r.output.splitlines() if "friction per log" in x)
    assert "mA (closing/opening; spread" in line and "the mean is written" in line


def test_calibrate_text_says_what_is_not_determined(tmp_path):
    r = CliRunner().invoke(
        app,
        [
            "calibrate",
            str(SAMPLES / "logs" / "closing_006.mcap"),
            "--out",
            str(tmp_path / "c.toml"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "not determined: opening friction" in r.output
    assert "±" in r.output


def test_calibrate_refuses_a_finger_that_does_not_move(tmp_path):
    from tests.estimate.calib_sim import Truth, simulate_free

    log = simulate_free(tmp_path / "still.csv", Truth(), peak=0.5, rate=0.5, hold=0.5)
    r = CliRunner().invoke(app, ["calibrate", str(log), "--out", str(tmp_path / "c.toml")])
    assert r.exit_code == 1
    assert "does not move" in r.output and "Traceback" not in r.output
