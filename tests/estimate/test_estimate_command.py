"""`softcontact estimate` on an ingested folder built in the test (schemas of schema.py)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.estimate.commands import run_estimate
from softcontact.ingest.settings import ingest_settings, settings_digest
from softcontact.io.partitions import write_partition
from softcontact.io.stagefolder import partition_name, write_manifest
from softcontact.schema import CONTACTS, LOGS, SAMPLES, TRACES
from tests.estimate.conftest import CFG, make_closing

CASES = {
    "dip_b": dict(link=7, frac=0.8, tc=18.0, seed=1),
    "pip": dict(link=6, frac=0.5, tc=17.0, seed=2),
    "free": dict(link=None, seed=3),
}


def _ingested(root, cases=CASES, bad=("broken",)):
    rows = []
    for log_id, kw in cases.items():
        c = make_closing(**kw)
        n = c.t.size
        table = pa.table(
            {
                "log_id": [log_id] * n,
                "finger": ["index"] * n,
                "t_s": c.t + 1.7e9,  # an epoch clock
                "current_a": c.current,
                "motor_position_rad": c.phi,
                "ta_nmm": c.ta,
                "theta_a_rad": c.theta,
                "theta_a_velocity_rad_s": np.gradient(c.theta, c.t),
                "direction": c.direction.astype(np.int8),
            },
            schema=SAMPLES,
        )
        write_partition(root / "samples", log_id, table)
        rows.append(
            dict(
                log_id=log_id,
                finger="index",
                source_path=f"/x/{log_id}.csv",
                format="csv",
                sha256="0" * 64,
                pipeline_digest=CFG.digest,
                n_samples=n,
                rate_hz=1000.0,
                t_start_s=float(c.t[0]),
                t_end_s=float(c.t[-1]),
                status="ok",
                message="",
            )
        )
    for log_id in bad:
        rows.append(
            dict(
                log_id=log_id,
                finger="index",
                source_path=f"/x/{log_id}.mcap",
                format="mcap-ros2",
                sha256="1" * 64,
                pipeline_digest=CFG.digest,
                n_samples=0,
                rate_hz=None,
                t_start_s=None,
                t_end_s=None,
                status="failed",
                message="/x/broken.mcap: chunk 3: CRC mismatch",
            )
        )
    pq.write_table(pa.Table.from_pylist(rows, schema=LOGS), root / "logs.parquet")
    settings = ingest_settings(CFG)
    write_manifest(
        root,
        stage="ingest",
        cfg=CFG,
        inputs=[],
        ingest_settings=settings,
        ingest_settings_digest=settings_digest(settings),
    )
    return root


def test_contacts_and_traces(tmp_path):
    ing = _ingested(tmp_path / "ing")
    out = tmp_path / "est"
    res = run_estimate(ing, CFG, out)
    assert res.exit_code == 3  # one log was unreadable: partial
    contacts = pq.read_table(out / "contacts.parquet")
    assert contacts.schema.equals(CONTACTS)
    df = contacts.to_pandas().set_index("log_id")
    assert df.loc["dip_b", "contact_detected"]
    assert df.loc["dip_b", "phalanx"] == "DIP" and df.loc["dip_b", "dip_position"] == "B"
    assert df.loc["pip", "phalanx"] == "PIP"
    assert not df.loc["free", "contact_detected"]
    assert pd.isna(df.loc["free", "kc_measured_nmm_per_rad"])
    assert df.loc["broken", "status"] == "bad_input"
    assert "CRC" in df.loc["broken", "message"]
    # t_contact in the log's own (epoch) clock
    assert df.loc["dip_b", "t_contact_s"] > 1.7e9
    traces = pq.read_table(out / "traces" / partition_name("dip_b") / "part-0.parquet")
    assert traces.schema.equals(TRACES)
    assert set(traces.column("segment").to_pylist()) == {"rest", "preshaping", "contact"}
    # readable as one dataset too, the ids from the files' own column
    whole = pd.read_parquet(out / "traces")
    assert set(whole["log_id"]) == {"dip_b", "pip", "free"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert (manifest["written_by"], manifest["stage"]) == ("softcontact", "estimate")
    assert manifest["rederived"] is None
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".softcontact-")]


def test_rerun_is_idempotent_and_force_recomputes(tmp_path):
    ing = _ingested(tmp_path / "ing", bad=())
    out = tmp_path / "est"
    first = run_estimate(ing, CFG, out)
    assert first.exit_code == 0
    mtime = (out / "contacts.parquet").stat().st_mtime_ns
    again = run_estimate(ing, CFG, out)
    assert again.summary["skipped"]
    assert (out / "contacts.parquet").stat().st_mtime_ns == mtime
    forced = run_estimate(ing, CFG, out, force=True)
    assert not forced.summary["skipped"]
    a = pq.read_table(out / "contacts.parquet").to_pandas()
    assert a["contact_detected"].sum() == 2


def test_refuses_a_folder_it_did_not_write(tmp_path):
    ing = _ingested(tmp_path / "ing", bad=())
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("do not delete")
    r = CliRunner().invoke(app, ["estimate", str(ing), "--out", str(precious)])
    assert r.exit_code == 1
    assert "not written by" in r.output
    assert (precious / "thesis.tex").read_text() == "do not delete"


def test_cli_json_and_missing_input(tmp_path):
    ing = _ingested(tmp_path / "ing", bad=())
    r = CliRunner().invoke(app, ["estimate", str(ing), "--out", str(tmp_path / "e"), "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["contact_detected"] == 2 and summary["n"] == 3
    r = CliRunner().invoke(app, ["estimate", str(tmp_path / "nope"), "--out", str(tmp_path / "e2")])
    assert r.exit_code == 2
    assert "no such file" in r.output
    r = CliRunner().invoke(app, ["estimate", str(tmp_path), "--out", str(tmp_path / "e3")])
    assert r.exit_code == 1
    assert "not a folder written by `softcontact ingest`" in r.output
    assert "Traceback" not in r.output


@pytest.mark.parametrize("log_id", ["with space", "a=b", "ünï"])
def test_odd_log_ids_survive_partitioning(tmp_path, log_id):
    ing = _ingested(tmp_path / "ing", cases={log_id: dict(link=5, frac=0.5, tc=17.0)}, bad=())
    run_estimate(ing, CFG, tmp_path / "e")
    df = pq.read_table(tmp_path / "e" / "contacts.parquet").to_pandas()
    assert df["log_id"].tolist() == [log_id]


@pytest.mark.parametrize("seed", range(6))
def test_a_fingers_samples_are_pyarrows_filter_and_stable_sort(seed):
    # One finger in time order (returned as it is), several fingers, missing fingers, time
    # out of order and ties: the rows pyarrow's filter and (stable) sort_by give.
    from softcontact.estimate.commands import _finger_samples

    rng = np.random.default_rng(seed)
    for case in range(60):
        n = int(rng.integers(0, 40))
        names = ["index", "thumb", None] if case % 3 == 0 else ["index"]
        t = np.round(rng.uniform(0.0, 2.0, n), 1)
        t = t if case % 2 else np.sort(t)
        tbl = pa.table(
            {
                "finger": pa.array(rng.choice(names, size=n).tolist(), pa.string()),
                "t_s": t,
                "row": np.arange(n),
            }
        )
        want = tbl.filter(pa.compute.equal(tbl.column("finger"), "index")).sort_by("t_s")
        assert _finger_samples(tbl, "index").equals(want)


POOLED = {
    "dip_a": dict(link=7, frac=0.45, tc=17.0, seed=11),
    "dip_edge": dict(link=7, frac=0.63, tc=18.0, seed=12),
    "dip_b": dict(link=7, frac=0.8, tc=18.0, seed=13),
    "pip": dict(link=6, frac=0.5, tc=17.0, seed=14),
    "free": dict(link=None, seed=15),
}


def _partly_readable(ing, log_id):
    logs = pq.read_table(ing / "logs.parquet").to_pylist()
    for r in logs:
        if r["log_id"] == log_id:
            r["status"], r["message"] = "partial", "/x/dip_a.csv: row 9: not a number"
    pq.write_table(pa.Table.from_pylist(logs, schema=LOGS), ing / "logs.parquet")


def test_the_learned_friction_prior_is_what_each_closing_is_classified_under(tmp_path):
    """The run learns the friction prior from its contacts, records it in the manifest and
    prints it; every row is then the one a run with that prior as the pipeline's, and no
    learning, gives (the same classification, status and message, the partly readable
    log's note kept)."""
    import dataclasses

    ing = _ingested(tmp_path / "ing", cases=POOLED, bad=())
    _partly_readable(ing, "dip_a")
    res = run_estimate(ing, CFG, tmp_path / "pooled")
    fit = json.loads((tmp_path / "pooled" / "manifest.json").read_text())["friction_prior"]
    assert fit["contacts"] == 4 and fit["coefficients"] == list(CFG.estimate.friction_coefficients)
    assert "friction prior from 4 contacts" in res.text
    assert "friction prior from 4 contacts" in run_estimate(ing, CFG, tmp_path / "pooled").text
    assert fit["weights"] != pytest.approx(fit["prior"], abs=1e-6)
    fixed = dataclasses.replace(
        CFG.estimate, friction_prior=tuple(fit["weights"]), friction_prior_from_run=False
    )
    alone = run_estimate(ing, dataclasses.replace(CFG, estimate=fixed), tmp_path / "alone")
    assert json.loads((tmp_path / "alone" / "manifest.json").read_text())["friction_prior"] is None
    assert "friction prior from" not in alone.text
    a = pd.read_parquet(tmp_path / "pooled" / "contacts.parquet")
    b = pd.read_parquet(tmp_path / "alone" / "contacts.parquet")
    pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-9, atol=1e-12)
    assert "partly readable" in a.set_index("log_id").loc["dip_a", "message"]
