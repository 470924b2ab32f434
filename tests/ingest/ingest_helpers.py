"""Fixture builders for the ingest tests: synthetic closings written as CSV and MCAP.

Everything is written here with mcap's and mcap-ros2-support's own writers (or byte-level
edits of their output), independent of the readers under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic

from softcontact.config import load_pipeline

JOINT_STATE_DEF = """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def cfg():
    return load_pipeline()


def closing(n: int = 2000, fs: float = 1000.0, t0: float = 0.0, seed: int = 0):
    """A closing: 0.5 s rest, then the motor turns at 32 rad/s with a rising current."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / fs
    moving = np.clip(t - t0 - 0.5, 0.0, None)
    phi = 3.0 + 32.0 * moving
    cur = 0.05 + 0.1 * moving + rng.normal(0.0, 0.002, n)
    return t, cur, phi


def write_csv(
    path: Path,
    t,
    cur,
    phi,
    *,
    header="time_s,current_a,position_rad",
    comments=("# rig: test", "# operator: none"),
    finger=None,
    fmt="{:.9f}",
) -> Path:
    lines = [*list(comments), header + (",finger" if finger is not None else "")]
    for i in range(len(t)):
        row = ",".join(fmt.format(v) for v in (t[i], cur[i], phi[i]))
        if finger is not None:
            row += "," + (finger[i] if not isinstance(finger, str) else finger)
        lines.append(row)
    path.write_text("\n".join(lines) + "\n")
    return path


_ENCODER = None


def encode_joint_state(sec, nsec, names, position, effort, velocity=(), frame_id="") -> bytes:
    global _ENCODER
    if _ENCODER is None:
        _ENCODER = serialize_dynamic("sensor_msgs/msg/JointState", JOINT_STATE_DEF)[
            "sensor_msgs/msg/JointState"
        ]
    return _ENCODER(
        {
            "header": {"stamp": {"sec": int(sec), "nanosec": int(nsec)}, "frame_id": frame_id},
            "name": list(names),
            "position": [float(x) for x in position],
            "velocity": [float(x) for x in velocity],
            "effort": [float(x) for x in effort],
        }
    )


def mcap_writer(
    f, *, compression="zstd", chunked=True, summary=True, chunk_size=4096, data_crc=False
) -> McapWriter:
    kw = {}
    if not summary:
        kw = dict(
            index_types=IndexType.NONE,
            repeat_channels=False,
            repeat_schemas=False,
            use_statistics=False,
            use_summary_offsets=False,
        )
    w = McapWriter(
        f,
        chunk_size=chunk_size,
        compression=COMPRESSION[compression],
        use_chunking=chunked,
        enable_data_crcs=data_crc,
        **kw,
    )
    w.start(profile="ros2", library="softcontact-tests")
    return w


def split_time(ts: float) -> tuple[int, int]:
    sec = math.floor(ts)
    nsec = round((ts - sec) * 1e9)
    if nsec >= 10**9:
        sec, nsec = sec + 1, nsec - 10**9
    return sec, nsec


def write_joint_state_mcap(
    path: Path,
    fingers: dict[str, tuple],
    *,
    topic="/joint_states",
    stamp_zero_every=0,
    message=None,
    **writer_kw,
) -> Path:
    """``fingers``: name → (t, cur, phi), equal lengths; one JointState per sample with every
    finger. ``message(i, default_kwargs)`` may alter a message's fields (or return bytes)."""
    names = list(fingers)
    t = fingers[names[0]][0]
    with open(path, "wb") as f:
        w = mcap_writer(f, **writer_kw)
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
        cid = w.register_channel(topic, "cdr", sid)
        for i in range(len(t)):
            sec, nsec = split_time(t[i])
            log_ns = sec * 10**9 + nsec
            if stamp_zero_every and i % stamp_zero_every == 0:
                sec = nsec = 0
            kw = dict(
                sec=sec,
                nsec=nsec,
                names=names,
                position=[fingers[n][2][i] for n in names],
                effort=[fingers[n][1][i] for n in names],
            )
            data = None
            if message is not None:
                data = message(i, kw)
            if data is None:
                data = encode_joint_state(**kw)
            w.add_message(cid, log_time=log_ns, data=data, publish_time=log_ns, sequence=i)
        w.finish()
    return path


def write_json_mcap(
    path: Path, objs: list, *, topic="/motor", schema_name="softcontact.MotorSample", **writer_kw
) -> Path:
    with open(path, "wb") as f:
        w = mcap_writer(f, **writer_kw)
        sid = w.register_schema(schema_name, "jsonschema", b'{"type": "object"}')
        cid = w.register_channel(topic, "json", sid)
        for i, obj in enumerate(objs):
            data = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
            w.add_message(
                cid,
                log_time=1_000_000 * (i + 1),
                data=data,
                publish_time=1_000_000 * (i + 1),
                sequence=i,
            )
        w.finish()
    return path


def chunk_offsets(data: bytes) -> list[int]:
    """Byte offsets of the Chunk records (opcode 6) of an MCAP file, walking the records."""
    import struct

    pos, out = 8, []
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if op == 6:
            out.append(pos)
        if op == 2:  # footer
            break
        pos += 9 + length
    return out
