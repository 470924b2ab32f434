"""``softcontact export EST --mcap OUT``: read back with the mcap library, independently of
our writer."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.export import TOPICS
from tests.report.conftest import CASES
from tests.report.report_fakes import build


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("exp")
    est, _ = build(root, CASES)
    out = root / "results.mcap"
    res = CliRunner().invoke(app, ["export", str(est), "--mcap", str(out), "--json"])
    assert res.exit_code == 0, res.output
    return est, out, json.loads(res.stdout)


def _read(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        msgs = [(c.topic, s, m.log_time, json.loads(m.data)) for s, c, m in reader.iter_messages()]
    return summary, msgs


def test_topics_schemas_and_counts(exported):
    est, out, summary = exported
    info, msgs = _read(out)
    contacts = pd.read_parquet(est / "contacts.parquet")
    traces = pd.read_parquet(est / "traces")
    by_topic = {t: [m for m in msgs if m[0] == t] for t in TOPICS}
    assert len(by_topic["/softcontact/estimate"]) == len(contacts)
    assert len(by_topic["/softcontact/contact"]) == int(contacts["contact_detected"].sum())
    assert len(by_topic["/softcontact/trace"]) == len(traces)
    assert summary["messages"] == {t: len(v) for t, v in by_topic.items()}
    for s in info.schemas.values():
        assert s.encoding == "jsonschema"
        assert json.loads(s.data)["type"] == "object"
    assert {c.message_encoding for c in info.channels.values()} == {"json"}


def test_contact_events_carry_the_estimate_at_its_instant(exported):
    est, out, _ = exported
    _, msgs = _read(out)
    contacts = pd.read_parquet(est / "contacts.parquet").set_index(["log_id", "finger"])
    for _, _, log_time, obj in (m for m in msgs if m[0] == "/softcontact/contact"):
        row = contacts.loc[(obj["log_id"], obj["finger"])]
        assert obj["phalanx"] == row["phalanx"]
        assert obj["closing"] == row["closing"] == 0
        assert log_time / 1e9 == pytest.approx(row["t_contact_s"], abs=1e-6)
        ts = obj["timestamp"]
        assert ts["sec"] + ts["nsec"] / 1e9 == pytest.approx(row["t_contact_s"], abs=1e-6)


def test_trace_messages_are_in_time_order_per_finger_and_hold_ta_theta(exported):
    _, out, _ = exported
    _, msgs = _read(out)
    tr = [m for m in msgs if m[0] == "/softcontact/trace"]
    for key in {(m[3]["log_id"], m[3]["finger"]) for m in tr}:
        times = [m[2] for m in tr if (m[3]["log_id"], m[3]["finger"]) == key]
        assert times == sorted(times)
    assert {"ta_nmm", "theta_a_rad", "segment", "closing"} <= set(tr[0][3])


def test_the_write_is_atomic_and_refuses_the_estimates_folder(exported, tmp_path):
    est, out, _ = exported
    before = out.read_bytes()
    res = CliRunner().invoke(app, ["export", str(est), "--mcap", str(est / "x.mcap")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert not (est / "x.mcap").exists()
    bad = CliRunner().invoke(app, ["export", str(tmp_path), "--mcap", str(out)])
    assert bad.exit_code == 1 and len(bad.output.strip().splitlines()) == 1
    assert out.read_bytes() == before  # a failed export leaves the old file
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_small_batches_give_the_same_messages(exported, tmp_path, monkeypatch):
    from softcontact import export

    est, out, _ = exported
    monkeypatch.setattr(export, "_BATCH_ROWS", 7)
    again = tmp_path / "again.mcap"
    export.run_export(est, again)
    assert [m[1:] for m in _read(again)[1]] == [m[1:] for m in _read(out)[1]]
