"""run_ingest: outputs, statuses, exit codes, reruns, staging, duplicate ids."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from softcontact.errors import OutputError, UsageError
from softcontact.ingest import load_log
from softcontact.ingest.commands import run_ingest
from softcontact.io.stagefolder import STAGING_MARKER, STAGING_PREFIX, partition_name
from softcontact.progress import NULL
from softcontact.schema import LOGS, SAMPLES
from tests.ingest.ingest_helpers import cfg, closing, write_csv, write_joint_state_mcap


def _logs(tmp_path):
    d = tmp_path / "logs"
    (d / "sub").mkdir(parents=True)
    t, cur, phi = closing(800)
    write_csv(d / "a.csv", t, cur, phi)
    write_joint_state_mcap(d / "sub" / "b.mcap", {"index": closing(900, t0=1.7e9)}, chunk_size=8000)
    (d / "notes.txt").write_text("not a log")
    (d / ".hidden.csv").write_text("junk")
    return d


def _run(paths, out, **kw):
    msgs: list[str] = []
    res = run_ingest(
        paths, cfg(), out, force=kw.pop("force", False), progress=NULL, warn=msgs.append, **kw
    )
    return res, msgs


def test_writes_dataset_and_logs_table(tmp_path):
    d = _logs(tmp_path)
    out = tmp_path / "out"
    res, msgs = _run([d], out)
    assert res.exit_code == 0
    assert msgs == []
    logs = pq.read_table(out / "logs.parquet")
    assert logs.schema.equals(LOGS)
    assert sorted(logs.column("log_id").to_pylist()) == ["a", "b"]
    assert set(logs.column("format").to_pylist()) == {"csv", "mcap-ros2"}
    assert logs.column("n_samples").to_pylist() == [800, 900]
    part = pq.read_table(out / "samples" / partition_name("a") / "part-0.parquet")
    assert part.schema.equals(SAMPLES)
    assert set(part.column("log_id").to_pylist()) == {"a"}
    data = ds.dataset(out / "samples").to_table()
    assert data.num_rows == 1700
    assert sorted(set(data.column("log_id").to_pylist())) == ["a", "b"]
    assert res.summary["counts"] == {"ok": 2, "partial": 0, "failed": 0, "skipped": 0}
    assert "2 logs: 2 ok" in res.text
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".softcontact-")]


def test_bad_logs_exit_3_and_are_reported(tmp_path):
    d = _logs(tmp_path)
    (d / "empty.csv").write_bytes(b"")
    out = tmp_path / "out"
    res, msgs = _run([d], out)
    assert res.exit_code == 3
    assert msgs == [f"{d / 'empty.csv'}: empty file"]
    rows = {r["log_id"]: r for r in pq.read_table(out / "logs.parquet").to_pylist()}
    assert rows["empty"]["status"] == "failed"
    assert rows["empty"]["finger"] is None
    assert rows["empty"]["message"] == f"{d / 'empty.csv'}: empty file"
    assert not (out / "samples" / partition_name("empty")).exists()


def test_none_readable_exit_1(tmp_path):
    (tmp_path / "x.csv").write_bytes(b"a,b\n1,2\n")
    res, msgs = _run([tmp_path / "x.csv"], tmp_path / "out")
    assert res.exit_code == 1
    assert "missing column 'time_s'" in msgs[0]


def test_rerun_skips_unchanged_force_rereads_and_dropped_logs_go(tmp_path):
    d = _logs(tmp_path)
    out = tmp_path / "out"
    _run([d], out)
    res, _ = _run([d], out)
    assert res.summary["counts"]["skipped"] == 2
    assert pq.read_table(out / "samples" / partition_name("b") / "part-0.parquet").num_rows == 900
    res, _ = _run([d], out, force=True)
    assert res.summary["counts"]["skipped"] == 0
    t, cur, phi = closing(700)
    write_csv(d / "a.csv", t, cur, phi)  # changed bytes: read again
    res, _ = _run([d], out)
    by_id = {e["log_id"]: e for e in res.summary["logs"]}
    assert not by_id["a"]["skipped"]
    assert by_id["b"]["skipped"]
    assert by_id["a"]["samples"] == 700
    res, _ = _run([d / "a.csv"], out)  # b no longer given: dropped from the output
    assert pq.read_table(out / "logs.parquet").column("log_id").to_pylist() == ["a"]
    assert not (out / "samples" / partition_name("b")).exists()


def test_duplicate_log_id_fails_the_second(tmp_path):
    d = _logs(tmp_path)
    t, cur, phi = closing(300)
    write_csv(d / "sub" / "a.csv", t, cur, phi)
    res, msgs = _run([d], tmp_path / "out")
    assert res.exit_code == 3
    assert any("duplicate log_id 'a' (already used by" in m for m in msgs)


def test_usage_and_output_errors(tmp_path):
    d = _logs(tmp_path)
    with pytest.raises(UsageError, match="no such file"):
        _run([tmp_path / "nope"], tmp_path / "out")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(UsageError, match=r"no \*\.csv or \*\.mcap log files found"):
        _run([tmp_path / "emptydir"], tmp_path / "o")
    with pytest.raises(UsageError, match="would replace input"):
        _run([d], d)
    other = tmp_path / "other"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    with pytest.raises(OutputError, match="not written by softcontact"):
        _run([d], other)
    assert (other / "precious.txt").read_text() == "keep me"


def test_interrupted_run_leaves_previous_output_untouched(tmp_path, monkeypatch):
    d = _logs(tmp_path)
    out = tmp_path / "out"
    _run([d], out)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    inputs = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}

    import softcontact.ingest as ingest_pkg

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(ingest_pkg, "read_log", boom)
    with pytest.raises(KeyboardInterrupt):
        _run([d], out, force=True)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".softcontact-")]
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == inputs


def test_stale_staging_is_cleaned_and_nothing_else(tmp_path):
    d = _logs(tmp_path)
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead = int(gone.stdout)
    stale = tmp_path / f"{STAGING_PREFIX}{dead}-abcd1234"
    stale.mkdir()
    (stale / STAGING_MARKER).write_text(json.dumps({"pid": dead}))
    (stale / "half.parquet").write_bytes(b"PAR")
    users = [tmp_path / ".staging-out.abc123", tmp_path / ".tmp-notes.txt"]
    users[0].mkdir()
    users[1].write_text("mine")
    _run([d], tmp_path / "out")
    assert not stale.exists()
    assert all(p.exists() for p in users)


def test_load_log_returns_samples_per_finger(tmp_path):
    d = _logs(tmp_path)
    tables = load_log(d / "sub" / "b.mcap", cfg())
    assert list(tables) == ["index"]
    df = tables["index"]
    assert list(df.columns) == SAMPLES.names
    assert len(df) == 900
    assert np.all(np.isfinite(df["ta_nmm"]))


def test_cli_exit_codes(tmp_path):
    from typer.testing import CliRunner

    from softcontact.cli import app

    d = _logs(tmp_path)
    (d / "bad.csv").write_text("time_s,current_a,position_rad\n")
    r = CliRunner().invoke(app, ["ingest", str(d), "--out", str(tmp_path / "o"), "--json"])
    assert r.exit_code == 3, r.output
    assert os.path.isdir(tmp_path / "o" / "samples")
