"""Log ids survive every stage: ingest writes the partitions, estimate and report read them
back, through the real commands (no stage's helper copied here). The ids need %-encoding,
are numeric with leading zeros, non-ASCII, or too long for a folder name; every parquet file
holds them as a string column."""

from __future__ import annotations

import pandas as pd
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import load_pipeline
from softcontact.sim.commands import simulate_closing
from softcontact.sim.writers import write_csv

LONG = "L" * 149 + "+@,%= " * 8 + "end"  # 200 characters, ~280 bytes %-encoded
IDS = ["run+1", "a@b", "p,q", "001", "x y", "50%", "k=v", "ünïcødé", "007", LONG]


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


def test_every_parquet_file_holds_the_ids_as_strings(run_out):
    _, out = run_out
    assert len(LONG) == 200
    samples = pd.read_parquet(out / "ingested" / "samples")
    assert sorted(samples["log_id"].unique()) == sorted(IDS)  # "001" stays "001"
    traces = pd.read_parquet(out / "estimates" / "traces")
    assert sorted(traces["log_id"].unique()) == sorted(IDS)
    for name in ("ingested/logs.parquet", "estimates/contacts.parquet", "report/per_log.parquet"):
        ids = pd.read_parquet(out / name)["log_id"]
        assert sorted(ids.unique()) == sorted(IDS), name
    folders = [p.name for p in (out / "ingested" / "samples").iterdir()]
    assert max(len(n.encode()) for n in folders) <= 200
