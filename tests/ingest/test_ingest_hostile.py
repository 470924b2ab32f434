"""Hostile input to ingest: special files, symlink loops, non-UTF-8 bad rows,
absurd numbers, huge JointState messages, over-long names — one line each, never a
traceback, and the good log beside them is ingested."""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.ingest import read_log
from softcontact.ingest.backends import backend_for
from softcontact.ingest.commands import run_ingest, scan_logs
from softcontact.progress import NULL
from tests.ingest.ingest_helpers import (
    JOINT_STATE_DEF,
    cfg,
    closing,
    encode_joint_state,
    mcap_writer,
    write_csv,
    write_json_mcap,
)

CFG = cfg()


def _folder(tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    t, cur, phi = closing(600)
    write_csv(d / "good.csv", t, cur, phi)
    return d


def _ingest(paths, out):
    msgs: list[str] = []
    res = run_ingest(paths, CFG, out, force=False, progress=NULL, warn=msgs.append)
    return res, msgs


def _by_id(res):
    return {e["log_id"]: e for e in res.summary["logs"]}


def test_fifo_and_socket_skipped_good_log_ingested(tmp_path):
    """A FIFO named x.csv blocked forever and the good log beside it was never ingested."""
    d = _folder(tmp_path)
    os.mkfifo(d / "x.csv")
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(d / "s.mcap"))
        res, msgs = _ingest([d], tmp_path / "out")
    finally:
        sock.close()
    assert res.exit_code == 0
    assert list(_by_id(res)) == ["good"]
    assert _by_id(res)["good"]["status"] == "ok"
    assert msgs == [
        f"{d / 's.mcap'}: a socket, not a regular file; skipped",
        f"{d / 'x.csv'}: a FIFO, not a regular file; skipped",
    ]
    assert res.summary["not_read"] == msgs
    assert "not read: " in res.text


def test_fifo_never_opened_by_read_log(tmp_path):
    p = tmp_path / "f.csv"
    os.mkfifo(p)
    lr = read_log(p, CFG)  # would block forever if it opened the FIFO for reading
    assert lr.status == "failed"
    assert lr.fingers[0].message == f"{p}: a FIFO, not a regular file; not read"


def test_character_device_given_by_name(tmp_path):
    logs, skipped = scan_logs([_folder(tmp_path), "/dev/null"])
    assert [p.name for p in logs] == ["good.csv"]
    assert skipped == ["/dev/null: a character device, not a regular file; skipped"]


def test_symlink_loop_and_dangling_link_fail_alone(tmp_path):
    """A file symlink loop (a.csv → a.csv) aborted the whole ingest with a traceback."""
    d = _folder(tmp_path)
    (d / "a.csv").symlink_to("a.csv")
    (d / "dangling.csv").symlink_to("nowhere.csv")
    res, msgs = _ingest([d], tmp_path / "out")
    by = _by_id(res)
    assert res.exit_code == 3
    assert by["good"]["status"] == "ok"
    assert by["a"]["status"] == "failed"
    assert by["dangling"]["status"] == "failed"
    assert any("a.csv" in m and "symbolic links" in m for m in msgs), msgs
    assert any("dangling.csv" in m and "No such file" in m for m in msgs), msgs
    assert all("\n" not in m for m in msgs)


def test_symlink_loop_cli_one_line(tmp_path):
    d = _folder(tmp_path)
    (d / "a.csv").symlink_to("a.csv")
    res = CliRunner().invoke(app, ["ingest", str(d), "--out", str(tmp_path / "out")])
    assert res.exit_code == 3, res.output
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


def _csv_with_row(tmp_path, name, row: bytes):
    t, cur, phi = closing(600)
    p = write_csv(tmp_path / name, t, cur, phi)
    lines = p.read_bytes().split(b"\n")
    lines.insert(200, row)
    p.write_bytes(b"\n".join(lines))
    return p


@pytest.mark.parametrize("row", [b"1.0,\xff\xfe,2,3", b"1.0,\xff", b"\xc3(,\x80\x80"])
def test_bad_row_with_non_utf8_bytes_is_skipped(tmp_path, row, capfd):
    """A wrong-field-count row holding a non-UTF-8 byte printed `Exception ignored …
    UnicodeDecodeError` and failed the whole log; the same row in ASCII was skipped."""
    p = _csv_with_row(tmp_path, "bin.csv", row)
    ascii_twin = _csv_with_row(
        tmp_path, "ascii.csv", row.decode("latin-1").encode("ascii", "replace")
    )
    lr = read_log(p, CFG)
    twin = read_log(ascii_twin, CFG)
    assert lr.status == twin.status == "partial"
    assert "line 201: expected 3 fields" in lr.fingers[0].message
    assert "row skipped" in lr.fingers[0].message
    assert lr.fingers[0].n_samples == twin.fingers[0].n_samples == 600
    # The same samples (each table names its own log in the log_id column).
    assert lr.fingers[0].samples.drop(["log_id"]).equals(twin.fingers[0].samples.drop(["log_id"]))
    err = capfd.readouterr().err
    assert "Exception ignored" not in err
    assert "UnicodeDecodeError" not in err


@pytest.mark.parametrize("also_bad_row", [False, True])
def test_non_utf8_finger_cell_refused(tmp_path, also_bad_row):
    """A finger cell that is not UTF-8 is never turned into another finger id."""
    t, cur, phi = closing(300)
    p = write_csv(tmp_path / "f.csv", t, cur, phi, finger="index")
    lines = p.read_bytes().split(b"\n")
    lines[100] = lines[100].replace(b"index", b"ind\xffex")
    if also_bad_row:  # an undecodable bad row: the repaired read is used
        lines.insert(50, b"1,\xff")
    p.write_bytes(b"\n".join(lines))
    lr = read_log(p, CFG)
    assert lr.status == "failed"
    msg = lr.fingers[0].message
    assert f"line {102 if also_bad_row else 101}: finger cell is not UTF-8 text" in msg


def test_absurd_currents_and_positions_dropped(tmp_path):
    """Currents and positions of 1e308 gave status ok, every ta_nmm NaN and numpy warnings."""
    t, cur, phi = closing(1000)
    cur = cur.copy()
    phi = phi.copy()
    cur[[100, 400]] = [1e308, -1e308]
    phi[700] = 1e308
    cur[800] = 1e4  # far above 100 × the 0.25 A current limit
    p = write_csv(tmp_path / "h.csv", t, cur, phi, fmt="{:.17g}")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lr = read_log(p, CFG)
    f = lr.fingers[0]
    assert lr.status == "partial"
    assert f.n_samples == 996
    assert "current is beyond any physical range (|current| > 25 A); dropped (3 lines)" in (
        f.message
    )
    assert "position is beyond any physical range" in f.message
    assert np.isfinite(f.samples.column("ta_nmm").to_numpy()).all()


def test_output_side_overflow_dropped_without_warning(tmp_path):
    """position × gear ratio overflowing to inf is a dropped row, not a numpy warning."""
    base = CFG
    c = base.replace(
        ingest=dataclasses.replace(
            base.ingest, csv=dataclasses.replace(base.ingest.csv, position_side="output")
        )
    )
    t, cur, phi = closing(600)
    phi = phi / 64.0
    phi[10] = 1e307
    p = write_csv(tmp_path / "o.csv", t, cur, phi, fmt="{:.17g}")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lr = read_log(p, c)
    assert lr.status == "partial"
    assert "position is empty, NaN or inf; dropped" in lr.fingers[0].message


def test_json_mcap_absurd_values_dropped(tmp_path):
    t, cur, phi = closing(400)
    objs = [
        {
            "finger": "index",
            "time_s": float(t[i]),
            "current_a": float(cur[i]),
            "position_rad": float(phi[i]),
        }
        for i in range(len(t))
    ]
    objs[50]["current_a"] = 1e308
    objs[60]["position_rad"] = -1e300
    objs[70]["time_s"] = 10**400  # a JSON integer no float holds
    p = write_json_mcap(tmp_path / "j.mcap", objs)
    lr = read_log(p, CFG)
    assert lr.status == "partial"
    assert lr.fingers[0].n_samples == 397
    assert "JSON field 'time_s' is an integer beyond any float" in lr.fingers[0].message


def test_non_finite_torque_never_ok(tmp_path):
    """Torques that come out non-finite fail the finger (a config built in code can bypass
    the ranges of the pipeline file)."""
    t, cur, phi = closing(600)
    p = write_csv(tmp_path / "g.csv", t, cur, phi)
    act = dataclasses.replace(CFG.actuator, gear_ratio=1e308, torque_constant_mnm_per_a=1e308)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lr = read_log(p, CFG.replace(actuator=act))
    assert lr.status == "failed"
    assert "ta_nmm is not finite after conversion" in lr.fingers[0].message


def _joint_state_file(path, n_names: int, n_msgs: int = 3):
    names = [f"finger_{i}" for i in range(n_names)]
    with open(path, "wb") as f:
        w = mcap_writer(f)
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        for i in range(n_msgs):
            data = encode_joint_state(i + 1, 0, names, np.zeros(n_names), np.zeros(n_names))
            w.add_message(cid, log_time=(i + 1) * 10**9, data=data, publish_time=0, sequence=i)
        w.finish()
    return path


def test_joint_state_cost_linear_in_names(tmp_path):
    """10³ names took 3.1 s, 10⁴ took 38 s: now the cost grows linearly with the names."""
    small = _joint_state_file(tmp_path / "s.mcap", 1_000)
    big = _joint_state_file(tmp_path / "b.mcap", 10_000)
    read_log(small, CFG)  # warm up imports

    def timed(p):
        t0 = time.perf_counter()
        lr = read_log(p, CFG)
        return time.perf_counter() - t0, lr

    dt_small, _ = timed(small)
    dt_big, lr = timed(big)
    assert len(lr.fingers) == 10_000
    assert lr.status == "failed"  # 3 samples per finger: too few, said per finger
    assert dt_big < 25 * max(dt_small, 0.02), (dt_small, dt_big)
    assert dt_big < 10


def test_long_file_name_one_line(tmp_path):
    """A file name longer than 255 bytes once %-encoded gave a traceback."""
    d = _folder(tmp_path)
    t, cur, phi = closing(600)
    write_csv(d / ("é" * 120 + ".csv"), t, cur, phi)
    res = CliRunner().invoke(app, ["ingest", str(d), "--out", str(tmp_path / "out"), "--json"])
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert res.exit_code in (0, 3)
    start = res.output.index("{")
    summary = json.loads(res.output[start : res.output.rindex("}") + 1])
    assert {e["log_id"][:3]: e["status"] for e in summary["logs"]}["goo"] == "ok"


def test_backend_for_refuses_directory(tmp_path):
    from softcontact.errors import ReaderError

    with pytest.raises(ReaderError, match=r"cannot open|a folder"):
        backend_for(tmp_path)


@pytest.mark.parametrize("block", [7, 64, 1 << 22])
def test_utf8_repair_by_blocks_equals_whole(tmp_path, block):
    """The repaired copy of a CSV file is built a block of lines at a time; it equals the
    whole file decoded with replacement."""
    from softcontact.ingest.backends.csv_ import _utf8_repaired

    rng = np.random.default_rng(3)
    alphabet = np.frombuffer(b"ab,\n\xff\xc3\xa9\xe2\x82", np.uint8)
    data = rng.choice(alphabet, 20_000).tobytes()
    p = tmp_path / "u.bin"
    p.write_bytes(data)
    assert bytes(_utf8_repaired(p, 5, block)) == data[5:].decode("utf-8", "replace").encode()
