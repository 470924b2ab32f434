"""MCAP backends (ROS 2 JointState, JSON): formats, fast vs generic decoding, damaged files."""

from __future__ import annotations

import dataclasses
import struct
import zlib

import numpy as np
import pytest

from softcontact.errors import ReaderError
from softcontact.ingest import read_log
from softcontact.ingest.backends import backend_for
from softcontact.ingest.backends.mcap_json import read_mcap_json_log
from softcontact.ingest.backends.mcap_ros2 import read_mcap_ros2_log
from softcontact.schema import CANONICAL
from tests.ingest.ingest_helpers import (
    cfg,
    chunk_offsets,
    closing,
    encode_joint_state,
    mcap_writer,
    write_joint_state_mcap,
    write_json_mcap,
)

T0 = 1_700_000_000.0


def _finger_arrays(r, name):
    tab = r.table.filter(np.array(r.table.column("finger").to_pylist()) == name)
    return (
        tab.column("t_s").to_numpy(),
        tab.column("current_a").to_numpy(),
        tab.column("motor_position_rad").to_numpy(),
    )


def _with_mcap(base, **changes):
    return base.replace(
        ingest=dataclasses.replace(
            base.ingest, mcap=dataclasses.replace(base.ingest.mcap, **changes)
        )
    )


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize(
    ("chunked", "summary"), [(True, True), (True, False), (False, True), (False, False)]
)
def test_every_layout_reads_the_same_numbers(tmp_path, compression, chunked, summary):
    t, cur, phi = closing(600, t0=T0)
    p = write_joint_state_mcap(
        tmp_path / "j.mcap",
        {"index": (t, cur, phi)},
        compression=compression,
        chunked=chunked,
        summary=summary,
    )
    assert backend_for(p).name == "mcap-ros2"
    r = read_mcap_ros2_log(p, cfg(), "j")
    assert r.table.schema == CANONICAL
    assert r.problems == ()
    rt, rc, rp = _finger_arrays(r, "index")
    np.testing.assert_allclose(rt, t, rtol=0, atol=1e-6)  # ns rounding of the stamps
    np.testing.assert_array_equal(rc, cur)  # float64 round-trip: exact
    np.testing.assert_array_equal(rp, phi)
    assert r.index()[0] == 1
    assert r.index()[-1] == 600


def test_fast_and_generic_paths_give_identical_numbers(tmp_path):
    fingers = {name: closing(1500, t0=T0, seed=k) for k, name in enumerate(["index", "thumb"])}

    def vary(i, kw):
        if i % 97 == 5:  # another layout inside the same chunks: a longer frame_id
            return encode_joint_state(**kw, frame_id="base_link_long_name")
        if i % 31 == 3:  # velocity present on some messages
            return encode_joint_state(**kw, velocity=[0.5, 0.25])
        return None

    p = write_joint_state_mcap(
        tmp_path / "two.mcap", fingers, stamp_zero_every=50, message=vary, chunk_size=20000
    )
    fast = read_mcap_ros2_log(p, cfg(), "two", fast=True)
    slow = read_mcap_ros2_log(p, cfg(), "two", fast=False)
    assert fast.table.equals(slow.table)
    np.testing.assert_array_equal(fast.index(), slow.index())
    for name, (t, cur, phi) in fingers.items():
        rt, rc, rp = _finger_arrays(fast, name)
        np.testing.assert_array_equal(rc, cur)
        np.testing.assert_array_equal(rp, phi)
        np.testing.assert_allclose(rt, t, atol=1e-6)  # stamp 0 → log time, same instant


def test_effort_as_motor_torque_and_output_side(tmp_path):
    t, cur, phi = closing(300, t0=T0)
    kM = 2.68e-3
    p = write_joint_state_mcap(tmp_path / "tq.mcap", {"index": (t, cur * kM, phi / 64.0)})
    c = _with_mcap(cfg(), effort_meaning="motor_torque", position_side="output")
    _rt, rc, rp = _finger_arrays(read_mcap_ros2_log(p, c, "tq"), "index")
    np.testing.assert_allclose(rc, cur, rtol=1e-12)
    np.testing.assert_allclose(rp, phi, rtol=1e-12)


def test_wrong_topic_and_unknown_encoding_name_the_channels(tmp_path):
    t, cur, phi = closing(300, t0=T0)
    p = write_joint_state_mcap(tmp_path / "top.mcap", {"index": (t, cur, phi)}, topic="/arm/js")
    lr = read_log(p, cfg())
    assert lr.status == "failed"
    msg = lr.fingers[0].message
    assert "no usable channel" in msg
    assert "/arm/js" in msg
    assert "ingest.mcap.topics" in msg
    ok = read_log(p, _with_mcap(cfg(), topics=()))
    assert ok.status == "ok"
    q = tmp_path / "proto.mcap"
    with open(q, "wb") as f:
        w = mcap_writer(f)
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"x")
        cid = w.register_channel("/joint_states", "protobuf", sid)
        w.add_message(cid, log_time=1, data=b"\x00" * 40, publish_time=1)
        w.finish()
    lr = read_log(q, cfg())
    assert lr.status == "failed"
    assert "no usable channel" in lr.fingers[0].message
    assert "ros2msg/protobuf" in lr.fingers[0].message


def test_truncated_file_salvages_what_is_readable(tmp_path):
    t, cur, phi = closing(3000, t0=T0)
    p = write_joint_state_mcap(tmp_path / "tr.mcap", {"index": (t, cur, phi)}, chunk_size=8000)
    data = p.read_bytes()
    offs = chunk_offsets(data)
    assert len(offs) > 4
    p.write_bytes(data[: offs[3] + 100])  # cut inside the 4th chunk
    lr = read_log(p, cfg())
    (f,) = lr.fingers
    assert f.status == "partial"
    assert "truncated" in f.message
    assert str(p) in f.message
    assert 0 < f.n_samples < 3000
    got = f.samples.column("current_a").to_numpy()
    np.testing.assert_array_equal(got, cur[: len(got)])


def test_chunk_failing_its_crc_is_skipped_never_decoded(tmp_path):
    t, cur, phi = closing(3000, t0=T0)
    p = write_joint_state_mcap(
        tmp_path / "crc.mcap", {"index": (t, cur, phi)}, compression="none", chunk_size=8000
    )
    data = bytearray(p.read_bytes())
    off = chunk_offsets(bytes(data))[2]
    # Chunk record: op, len, start, end, size, crc(4), comp len(4)+comp, data len(8), data
    (clen,) = struct.unpack_from("<I", data, off + 9 + 24 + 4)
    data_start = off + 9 + 24 + 4 + 4 + clen + 8
    # Overwrite 8 bytes deep inside a message's effort value with another float.
    target = data_start + 2000
    data[target : target + 8] = struct.pack("<d", 12345.0)
    p.write_bytes(bytes(data))
    lr = read_log(p, cfg())
    (f,) = lr.fingers
    assert f.status == "partial"
    assert "chunk 3" in f.message
    assert "CRC mismatch" in f.message
    got = f.samples.column("current_a").to_numpy()
    assert not np.any(np.abs(got) > 10)  # the corrupted bytes never became a number
    assert set(np.round(got, 12)) <= set(np.round(cur, 12))


def test_unknown_chunk_compression_is_reported(tmp_path):
    t, cur, phi = closing(2000, t0=T0)
    p = write_joint_state_mcap(tmp_path / "cmp.mcap", {"index": (t, cur, phi)}, chunk_size=8000)
    data = bytearray(p.read_bytes())
    off = chunk_offsets(bytes(data))[1]
    comp = off + 9 + 24 + 4 + 4
    assert bytes(data[comp : comp + 4]) == b"zstd"
    data[comp : comp + 4] = b"zzzz"
    p.write_bytes(bytes(data))
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "partial"
    assert "unknown chunk compression 'zzzz'" in f.message


def test_unequal_arrays_and_missing_effort_drop_those_messages(tmp_path):
    t, cur, phi = closing(400, t0=T0)

    def damage(i, kw):
        if i == 100:
            kw = {**kw, "effort": []}
        elif i in (200, 201):
            kw = {**kw, "position": [1.0, 2.0]}
        else:
            return None
        return encode_joint_state(**kw)

    p = write_joint_state_mcap(tmp_path / "bad.mcap", {"index": (t, cur, phi)}, message=damage)
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "partial"
    assert f.n_samples == 397
    assert "message 101 on /joint_states: JointState without effort" in f.message
    assert (
        "message 201 on /joint_states: JointState arrays of unequal length (name 1, "
        "position 2, effort 1); message dropped (2 messages)" in f.message
    )


def test_all_messages_without_effort_fail(tmp_path):
    t, cur, phi = closing(100, t0=T0)
    p = write_joint_state_mcap(
        tmp_path / "noeff.mcap",
        {"index": (t, cur, phi)},
        message=lambda i, kw: encode_joint_state(**{**kw, "effort": []}),
    )
    with pytest.raises(ReaderError, match=r"no samples read.*without effort"):
        read_mcap_ros2_log(p, cfg(), "noeff")


def test_garbage_payload_is_dropped(tmp_path):
    t, cur, phi = closing(300, t0=T0)
    p = write_joint_state_mcap(
        tmp_path / "g.mcap",
        {"index": (t, cur, phi)},
        message=lambda i, kw: b"\x00\x01\x00\x00\xff" if i == 7 else None,
    )
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "partial"
    assert f.n_samples == 299
    assert "message 8" in f.message
    assert "does not decode as JointState" in f.message


def test_unchunked_data_section_crc_mismatch_drops_unverified_messages(tmp_path):
    t, cur, phi = closing(300, t0=T0)
    p = write_joint_state_mcap(
        tmp_path / "u.mcap", {"index": (t, cur, phi)}, chunked=False, data_crc=True
    )
    assert read_log(p, cfg()).status == "ok"
    data = bytearray(p.read_bytes())
    i = bytes(data).find(struct.pack("<d", cur[150]))
    data[i : i + 8] = struct.pack("<d", 999.0)
    p.write_bytes(bytes(data))
    lr = read_log(p, cfg())
    assert lr.status == "failed"
    assert "data section CRC mismatch" in lr.fingers[0].message


def test_json_log_and_missing_fields(tmp_path):
    t, cur, phi = closing(300)
    objs = [
        {
            "finger": "index",
            "time_s": float(t[i]),
            "current_a": float(cur[i]),
            "position_rad": float(phi[i]),
        }
        for i in range(300)
    ]
    del objs[10]["current_a"]
    objs[20]["time_s"] = "soon"
    objs[30] = b"{not json"
    p = write_json_mcap(tmp_path / "js.mcap", objs)
    assert backend_for(p).name == "mcap-json"
    r = read_mcap_json_log(p, cfg(), "js")
    assert r.format == "mcap-json"
    assert r.table.num_rows == 297
    text = "; ".join(r.problems)
    assert "message 11: JSON message missing field 'current_a' on /motor" in text
    assert "message 21: JSON field 'time_s' is not a number" in text
    assert "message 31: message is not valid JSON" in text
    keep = np.setdiff1d(np.arange(300), [10, 20, 30])
    np.testing.assert_array_equal(r.table.column("current_a").to_numpy(), cur[keep])
    assert read_log(p, cfg()).status == "partial"


def test_json_wrong_schema_name_is_no_usable_channel(tmp_path):
    p = write_json_mcap(tmp_path / "other.mcap", [{"a": 1}], schema_name="other.Thing")
    with pytest.raises(ReaderError, match=r"no usable channel.*softcontact\.MotorSample"):
        read_mcap_json_log(p, cfg(), "other")


def test_not_mcap_after_magic(tmp_path):
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 4)
    lr = read_log(p, cfg())
    assert lr.status == "failed"
    assert str(p) in lr.fingers[0].message


def test_chunk_crc_is_really_checked_by_our_reader(tmp_path):
    """Independent check of the CRC field we validate: zlib.crc32 of the chunk payload."""
    t, cur, phi = closing(500, t0=T0)
    p = write_joint_state_mcap(tmp_path / "c.mcap", {"index": (t, cur, phi)}, compression="none")
    data = p.read_bytes()
    off = chunk_offsets(data)[0]
    (size,) = struct.unpack_from("<Q", data, off + 9 + 16)
    (crc,) = struct.unpack_from("<I", data, off + 9 + 24)
    (clen,) = struct.unpack_from("<I", data, off + 9 + 28)
    start = off + 9 + 32 + clen + 8
    assert zlib.crc32(data[start : start + size]) == crc


def test_uniform_file_never_needs_the_generic_decoder(tmp_path, monkeypatch):
    import softcontact.ingest.backends.mcap_ros2 as m

    calls = []
    real = m._decode_generic
    monkeypatch.setattr(m, "_decode_generic", lambda *a: calls.append(1) or real(*a))
    t, cur, phi = closing(5000, t0=T0)
    p = write_joint_state_mcap(tmp_path / "u.mcap", {"index": (t, cur, phi)}, chunk_size=30000)
    assert read_mcap_ros2_log(p, cfg(), "u").table.num_rows == 5000
    assert calls == []
    read_mcap_ros2_log(p, cfg(), "u", fast=False)
    assert calls  # and the switch really routes through it
