"""Log ids that need %-encoding survive every stage: ingest writes the partitions, estimate
and report read them back, through the real commands (no stage's helper copied here)."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import load_pipeline
from softcontact.sim.commands import simulate_closing
from softcontact.sim.writers import write_csv

IDS = ["run+1", "a@b", "p,q", "001", "x y", "50%"]


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    cfg = load_pipeline()
    root = tmp_path_factory.mktemp("ids")
    logs = root / "logs"
    for k, log_id in enumerate(IDS):
        log = simulate_closing(
            cfg, link=5, fraction=0.5, ta_contact_nmm=17.0, radius_mm=8.0, seed=k
        )
        write_csv(logs / f"{log_id}.csv", log.t_s, [log.finger], log.current_a, log.position_rad)
    r = CliRunner().invoke(app, ["run", str(logs), "--out", str(root / "out")])
    return r, root / "out"


def test_run_reads_every_id_back(run_out):
    r, out = run_out
    assert r.exit_code == 0, r.output
    contacts = pd.read_parquet(out / "estimates" / "contacts.parquet")
    assert sorted(contacts["log_id"]) == sorted(IDS)
    assert contacts["status"].isin(["ok", "ambiguous"]).all(), contacts[["log_id", "status"]]
    assert contacts["contact_detected"].all()


def test_report_finds_every_trace(run_out):
    _, out = run_out
    pictures = {p.name for p in (out / "report" / "traces").glob("*.png")}
    assert len(pictures) == len(IDS)
