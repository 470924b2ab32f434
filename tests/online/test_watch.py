"""`softcontact watch`: replay, stdin, several fingers, --follow on a growing file, errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from datetime import UTC
from pathlib import Path

import numpy as np
import pytest

from tests.online.online_helpers import closing

ROOT = Path(__file__).resolve().parents[2]
SAMPLE_LOGS = ROOT / "sample_logs" / "logs"


def _cli(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "softcontact.cli", *args],
        input=stdin,
        capture_output=True,
        timeout=300,
    )


def _csv_text(link=7, fraction=0.8, drive="ramp") -> tuple[list[str], float]:
    t, cur, phi, truth = closing(link, fraction, drive)
    rows = [
        f"{a!r},{b!r},{c!r}"
        for a, b, c in zip(t.tolist(), cur.tolist(), phi.tolist(), strict=False)
    ]
    return ["time_s,current_a,position_rad", *rows], truth.t_contact_s


def test_replay_csv_jsonl(tmp_path):
    lines, t_true = _csv_text()
    log = tmp_path / "c.csv"
    log.write_text("\n".join(lines) + "\n")
    r = _cli("watch", str(log), "--jsonl")
    assert r.returncode == 0, r.stderr
    events = [json.loads(x) for x in r.stdout.decode().splitlines()]
    assert [e["event"] for e in events][:2] == ["contact", "classified"]
    assert abs(events[0]["t_s"] - t_true) < 0.01
    assert events[1]["phalanx"] == "DIP"


def test_stdin_csv():
    lines, _ = _csv_text()
    r = _cli("watch", "-", "--jsonl", stdin=("\n".join(lines) + "\n").encode())
    assert r.returncode == 0, r.stderr
    assert [json.loads(x)["event"] for x in r.stdout.decode().splitlines()][:1] == ["contact"]


def test_four_finger_mcap_each_finger_on_its_own():
    """The four-finger sample log: every finger's events, each named by its finger."""
    r = _cli("watch", str(SAMPLE_LOGS / "hand_023.mcap"), "--jsonl")
    assert r.returncode == 0, r.stderr
    events = [json.loads(x) for x in r.stdout.decode().splitlines()]
    fingers = {e["finger"] for e in events}
    assert len(fingers) >= 2, events
    for f in fingers:  # per finger, contact precedes its classification
        kinds = [e["event"] for e in events if e["finger"] == f]
        if "classified" in kinds and "contact" in kinds:
            assert kinds.index("contact") < kinds.index("classified")


def test_follow_prints_the_contact_before_the_log_ends(tmp_path):
    """A writer process appends a closing at real-time pace; `watch --follow` prints the
    contact while the file is still growing, and Ctrl-C ends it with exit 0."""
    lines, _ = _csv_text()
    src = tmp_path / "source.csv"
    src.write_text("\n".join(lines) + "\n")
    log = tmp_path / "growing.csv"
    log.write_text(lines[0] + "\n")
    writer = subprocess.Popen(
        [sys.executable, "-c", _WRITER, str(src), str(log)],
    )
    watch = subprocess.Popen(
        [sys.executable, "-m", "softcontact.cli", "watch", str(log), "--follow", "--jsonl"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        line = watch.stdout.readline()
        event = json.loads(line)
        assert event["event"] == "contact"
        assert writer.poll() is None, "the writer had finished before the contact was printed"
        last_t = float(log.read_text().rstrip("\n").rsplit("\n", 1)[-1].split(",")[0])
        assert last_t < float(lines[-1].split(",")[0])
    finally:
        writer.kill()
        writer.wait()
    time.sleep(0.3)
    watch.send_signal(signal.SIGINT)
    _, err = watch.communicate(timeout=60)
    assert watch.returncode == 0, err
    assert b"Traceback" not in err


#: Appends the source file's rows to the log in blocks of 50 (0.05 s of samples) every
#: 0.08 s: a little slower than real time (about 11 s for the whole closing).
_WRITER = """
import sys, time
src, dst = sys.argv[1], sys.argv[2]
rows = open(src).read().splitlines()[1:]
with open(dst, "a") as f:
    for i in range(0, len(rows), 50):
        f.write("\\n".join(rows[i:i + 50]) + "\\n")
        f.flush()
        time.sleep(0.08)
time.sleep(60)
"""


def test_bad_cell_one_line_error(tmp_path):
    lines, _ = _csv_text()
    lines[500] = "1.0,abc,2.0"
    log = tmp_path / "bad.csv"
    log.write_text("\n".join(lines) + "\n")
    r = _cli("watch", str(log))
    err = r.stderr.decode()
    assert r.returncode == 1
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "bad.csv: line 501: column 'current_a': 'abc' is not a number" in err


def test_time_backwards_one_line_error(tmp_path):
    lines, _ = _csv_text()
    lines[300], lines[301] = lines[301], lines[300]
    log = tmp_path / "back.csv"
    log.write_text("\n".join(lines) + "\n")
    r = _cli("watch", str(log))
    err = r.stderr.decode()
    assert r.returncode == 1 and err.count("\n") == 1, err
    assert "back.csv" in err and "time does not increase" in err


def test_missing_file_and_column(tmp_path):
    r = _cli("watch", str(tmp_path / "none.csv"))
    assert r.returncode == 2 and b"none.csv: no such file" in r.stderr
    log = tmp_path / "cols.csv"
    log.write_text("t,i,p\n0,0,0\n")
    r = _cli("watch", str(log))
    assert r.returncode == 1 and b"cols.csv: line 1: missing column 'time_s'" in r.stderr
    assert r.stderr.count(b"\n") == 1


def test_mcap_replay_matches_csv_replay(tmp_path):
    """A sample MCAP replays to the events of the same samples given as arrays."""
    from softcontact.config import load_pipeline
    from softcontact.ingest.backends import backend_for
    from tests.online.online_helpers import online

    path = SAMPLE_LOGS / "closing_002.mcap"
    tbl = backend_for(path).read(path, load_pipeline(), "x").table
    t, cur, phi = (tbl.column(c).to_numpy() for c in ("t_s", "current_a", "motor_position_rad"))
    expected = [e.to_dict() for e in online(t, cur, phi, chunk=1000)]
    r = _cli("watch", str(path), "--jsonl")
    assert r.returncode == 0, r.stderr
    assert [json.loads(x) for x in r.stdout.decode().splitlines()] == json.loads(
        json.dumps(expected)
    )
    assert np.all(np.diff(t) > 0) and os.path.getsize(path) > 0


def test_follow_mcap_growing(tmp_path):
    """An MCAP file written in two parts: the events come once the second part is there."""
    src = (SAMPLE_LOGS / "closing_002.mcap").read_bytes()
    log = tmp_path / "growing.mcap"
    log.write_bytes(src[: len(src) // 3])
    watch = subprocess.Popen(
        [sys.executable, "-m", "softcontact.cli", "watch", str(log), "--follow", "--jsonl"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    time.sleep(3.0)
    with open(log, "ab") as f:
        f.write(src[len(src) // 3 :])
    kinds = []
    while "classified" not in kinds:
        line = watch.stdout.readline()
        assert line, watch.stderr.read()
        kinds.append(json.loads(line)["event"])
    assert kinds[0] == "contact"
    watch.send_signal(signal.SIGINT)
    _, err = watch.communicate(timeout=60)
    assert watch.returncode == 0, err


def _events_of(log: Path, cfg) -> list:
    from softcontact.online.watch import run_watch

    out: list = []
    run_watch(str(log), cfg, follow=False, write=out.append)
    return out


def _with_csv(**kw):
    from dataclasses import replace

    from tests.online.online_helpers import CFG

    return replace(CFG, ingest=replace(CFG.ingest, csv=replace(CFG.ingest.csv, **kw)))


def test_iso8601_time_gives_the_events_of_numeric_time(tmp_path):
    from datetime import datetime

    t, cur, phi, _ = closing(7, 0.8, "ramp")
    t0 = 1_700_000_000.0
    iso = [
        datetime.fromtimestamp(t0 + x, tz=UTC).isoformat().replace("+00:00", "Z")
        for x in t.tolist()
    ]
    rows = zip(iso, cur.tolist(), phi.tolist(), strict=True)
    a = tmp_path / "iso.csv"
    a.write_text(
        "time_s,current_a,position_rad\n" + "".join(f"{x},{c!r},{p!r}\n" for x, c, p in rows)
    )
    b = tmp_path / "num.csv"
    rows = zip((t0 + t).tolist(), cur.tolist(), phi.tolist(), strict=True)
    b.write_text(
        "time_s,current_a,position_rad\n" + "".join(f"{x!r},{c!r},{p!r}\n" for x, c, p in rows)
    )
    ev_iso = _events_of(a, _with_csv(time_unit="iso8601"))
    ev_num = _events_of(b, _with_csv())
    assert [e.kind for e in ev_iso] == [e.kind for e in ev_num] != []
    for x, y in zip(ev_iso, ev_num, strict=True):
        dx, dy = x.to_dict(), y.to_dict()
        assert abs(dx["emitted_at_s"] - dy["emitted_at_s"]) < 2e-6  # ISO text holds µs
        assert dx.get("phalanx") == dy.get("phalanx")
        assert dx["sample"] == dy["sample"]


def test_iso8601_bad_cell_names_line_and_column(tmp_path):
    log = tmp_path / "iso.csv"
    log.write_text("time_s,current_a,position_rad\n2024-05-01T12:00:00Z,0.1,0.0\nlater,0.1,0.0\n")
    from softcontact.errors import ReaderError

    with pytest.raises(ReaderError) as err:
        _events_of(log, _with_csv(time_unit="iso8601"))
    assert str(err.value) == (
        f"{log}: line 3: column 'time_s': 'later' is not an ISO 8601 time (ingest.csv.time_unit)"
    )


def test_a_wrapping_encoder_is_unwrapped_as_ingest_does(tmp_path):
    from tests.online.online_helpers import CFG

    t, cur, phi, _ = closing(7, 0.8, "ramp")
    counts = phi * CFG.actuator.counts_per_rev / (2 * np.pi) + 1000.0
    assert np.ptp(counts) > 5 * 4096  # it wraps many times in one closing

    def write(name: str, pos: np.ndarray) -> Path:
        rows = zip(t.tolist(), cur.tolist(), pos.tolist(), strict=True)
        p = tmp_path / name
        p.write_text(
            "time_s,current_a,position_rad\n" + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in rows)
        )
        return p

    whole = _events_of(write("whole.csv", counts), _with_csv(position_unit="counts"))
    wrapped_log = write("wrapped.csv", np.mod(counts, 4096.0))
    wrapped = _events_of(
        wrapped_log, _with_csv(position_unit="counts", position_wrap_counts=4096.0)
    )
    assert [e.kind for e in whole][:2] == ["contact", "classified"]
    assert [(e.kind, e.sample) for e in wrapped] == [(e.kind, e.sample) for e in whole]
    for a, b in zip(wrapped, whole, strict=True):  # unwrapping rounds in the last bits
        for k, v in a.to_dict().items():
            w = b.to_dict()[k]
            assert (v == pytest.approx(w, rel=1e-9)) if isinstance(v, float) else v == w, k
    # without the setting the wrapped log is not read as one closing
    naive = _events_of(wrapped_log, _with_csv(position_unit="counts"))
    assert [e.to_dict() for e in naive] != [e.to_dict() for e in whole]


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """The sample logs ingested and estimated (the run learns its friction prior); the
    estimates folder and its contacts."""
    import pandas as pd

    root = tmp_path_factory.mktemp("learned")
    assert _cli("ingest", str(SAMPLE_LOGS), "--out", str(root / "ing")).returncode == 0
    r = _cli("estimate", str(root / "ing"), "--out", str(root / "est"))
    assert r.returncode == 0, r.stderr
    contacts = pd.read_parquet(root / "est" / "contacts.parquet").set_index("log_id")
    return root / "est", contacts


def _last_call(log: Path, finger: str, *args: str) -> dict:
    r = _cli("watch", str(log), "--jsonl", *args)
    assert r.returncode == 0, r.stderr
    calls = [
        e for e in map(json.loads, r.stdout.decode().splitlines())
        if e["event"] in ("classified", "reclassified") and e["finger"] == finger
    ]  # fmt: skip
    return calls[-1]


@pytest.mark.parametrize("log_id", ["closing_007", "closing_008", "closing_009"])
def test_under_a_runs_learned_prior_the_stream_makes_the_runs_call(learned, log_id):
    """`--prior-from` classifies under the prior the run learned from all its contacts, so
    the closing's last call is the run's (its probabilities too, up to what the opening
    adds offline without changing the call)."""
    est, contacts = learned
    row = contacts.loc[log_id]
    call = _last_call(next(SAMPLE_LOGS.glob(f"{log_id}.*")), "index", "--prior-from", str(est))
    assert (call["phalanx"], call["link"], call["dip_position"]) == (
        row["phalanx"], row["link"], row["dip_position"],
    )  # fmt: skip
    assert call["p_dip_a"] == pytest.approx(row["p_dip_a"], abs=0.005)


def test_the_stream_weighs_the_learned_weights(learned, tmp_path):
    """A near-boundary DIP contact (hand_024's index finger, p(A) 0.13 under the run's
    prior) read under priors learned all on μ 0 and all on μ 0.6: friction puts a K_c
    nearer the joint, so p(A) orders μ 0 < the run's < μ 0.6."""
    import shutil

    est, contacts = learned
    row = contacts[contacts["finger"] == "index"].loc["hand_024"]
    log = SAMPLE_LOGS / "hand_024.mcap"
    p_a = {}
    for name, weights in (("mu0", [1.0, 0, 0, 0, 0]), ("mu06", [0, 0, 0, 0, 1.0])):
        folder = tmp_path / name
        shutil.copytree(est, folder)
        manifest = json.loads((folder / "manifest.json").read_text())
        manifest["friction_prior"]["weights"] = weights
        (folder / "manifest.json").write_text(json.dumps(manifest))
        p_a[name] = _last_call(log, "index", "--prior-from", str(folder))["p_dip_a"]
    run = _last_call(log, "index", "--prior-from", str(est))["p_dip_a"]
    assert run == pytest.approx(row["p_dip_a"], abs=0.01)
    assert p_a["mu0"] + 0.05 < run < p_a["mu06"] - 0.05, (p_a, run)


def test_prior_from_what_is_not_an_estimate_with_a_learned_prior(learned, tmp_path):
    """An ingest folder, or an estimate over other friction coefficients: one line, and a
    non-zero exit."""
    est, _ = learned
    log = str(SAMPLE_LOGS / "closing_007.csv")
    r = _cli("watch", log, "--prior-from", str(est.parent / "ing"))
    assert r.returncode != 0
    err = r.stderr.decode().strip().splitlines()
    assert len(err) == 1 and "not a folder written by `softcontact estimate`" in err[0], err
    shipped = (ROOT / "pipelines" / "dr_hand_index.toml").read_text(encoding="utf-8")
    lines = [
        "friction_coefficients = [0.0, 0.3]" if x.startswith("friction_coefficients") else
        "friction_prior = []" if x.startswith("friction_prior =") else x
        for x in shipped.splitlines()
    ]  # fmt: skip
    other = tmp_path / "p.toml"
    other.write_text("\n".join(lines) + "\n")
    r = _cli("watch", log, "--prior-from", str(est), "--pipeline", str(other))
    assert r.returncode == 2
    assert "learned its prior over" in r.stderr.decode()
