"""Mutation fuzzing of motor logs: seeds and byte mutations, independent of
softcontact.

Seeds are small valid logs of the three formats (CSV, ROS 2 JointState MCAP, JSON MCAP),
written with mcap's own writer. A mutant is a seed with 1–4 mutations drawn from a seeded
generator (same seed, same bytes): bit flips, interesting bytes and 64-bit values (record
lengths, sizes), inserted, deleted and duplicated ranges, truncation; CSV mutants also get
line-level ones (lines dropped, duplicated or swapped, digits changed, numbers replaced by
1e308/NaN, commas, quotes and non-UTF-8 bytes inserted), MCAP mutants structure-aware ones (record
lengths, a chunk's declared uncompressed size, bytes inside compressed chunks).

:func:`reference_csv` is the oracle's independent CSV reading (stdlib ``csv`` and a strict
number pattern): a mutated CSV whose log is ``ok`` must give exactly these samples.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import struct
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic

__all__ = ["FORMATS", "mutant", "reference_csv", "write_seed"]

FORMATS = ("csv", "mcap-ros2", "mcap-json")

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

_N = 300
_INTERESTING_U64 = (0, 1, 8, 0xFF, 2**31 - 1, 2**31, 2**32, 2**63 - 1, 2**63, 2**64 - 1)
_INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0x2C, 0x0A, 0x0D, 0x22, 0x23)
_CSV_TOKENS = (b"1e308", b"-1e308", b"nan", b"inf", b"", b"-0", b"1e-320", b"\xff", b",", b'"')
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def _closing(seed: int = 0):
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(_N) / 500.0
    moving = np.clip(t - t[0] - 0.2, 0.0, None)
    phi = 3.0 + 32.0 * moving
    cur = 0.05 + 0.1 * moving + rng.normal(0.0, 0.002, _N)
    return t, cur, phi


def _mcap(path: Path, compression: CompressionType, chunked: bool) -> McapWriter:
    f = open(path, "wb")  # noqa: SIM115 - closed by the caller through w.finish + close
    w = McapWriter(
        f, chunk_size=2048, compression=compression, use_chunking=chunked, enable_data_crcs=True
    )
    w.start(profile="ros2", library="softcontact-fuzz")
    w._fuzz_file = f  # type: ignore[attr-defined]
    return w


def write_seed(fmt: str, path: Path, variant: int = 0) -> Path:
    """A valid log of ``fmt`` at ``path``; ``variant`` picks compression and chunking."""
    t, cur, phi = _closing(variant)
    if fmt == "csv":
        rows = ["# fuzz seed", "time_s,current_a,position_rad"]
        rows += [f"{t[i]:.6f},{cur[i]:.6f},{phi[i]:.6f}" for i in range(_N)]
        path.write_text("\n".join(rows) + "\n")
        return path
    comp = (CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE)[variant % 3]
    w = _mcap(path, comp, chunked=True)
    if fmt == "mcap-ros2":
        enc = serialize_dynamic("sensor_msgs/msg/JointState", JOINT_STATE_DEF)[
            "sensor_msgs/msg/JointState"
        ]
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", JOINT_STATE_DEF.encode())
        cid = w.register_channel("/joint_states", "cdr", sid)
        for i in range(_N):
            sec = math.floor(t[i])
            nsec = round((t[i] - sec) * 1e9)
            msg = {
                "header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": ""},
                "name": ["index"],
                "position": [float(phi[i])],
                "velocity": [],
                "effort": [float(cur[i])],
            }
            ns = sec * 10**9 + nsec
            w.add_message(cid, log_time=ns, data=enc(msg), publish_time=ns, sequence=i)
    elif fmt == "mcap-json":
        sid = w.register_schema("softcontact.MotorSample", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/motor", "json", sid)
        for i in range(_N):
            obj = {
                "finger": "index",
                "time_s": float(t[i]),
                "current_a": float(cur[i]),
                "position_rad": float(phi[i]),
            }
            ns = int(t[i] * 1e9)
            w.add_message(
                cid, log_time=ns, data=json.dumps(obj).encode(), publish_time=ns, sequence=i
            )
    else:
        raise ValueError(fmt)
    w.finish()
    w._fuzz_file.close()  # type: ignore[attr-defined]
    return path


def _byte_mutation(data: bytearray, rng: np.random.Generator) -> None:
    n = len(data)
    if n == 0:
        data += bytes(rng.integers(0, 256, int(rng.integers(1, 16)), dtype=np.uint8))
        return
    at = int(rng.integers(0, n))
    kind = int(rng.integers(0, 8))
    if kind == 0:  # bit flip
        data[at] ^= 1 << int(rng.integers(0, 8))
    elif kind == 1:  # interesting byte
        data[at] = _INTERESTING_BYTES[int(rng.integers(0, len(_INTERESTING_BYTES)))]
    elif kind == 2:  # interesting little-endian u64 (a record length, a size, a count)
        v = _INTERESTING_U64[int(rng.integers(0, len(_INTERESTING_U64)))]
        data[at : at + 8] = struct.pack("<Q", v)[: max(0, min(8, n - at))]
    elif kind == 3:  # random bytes inserted
        data[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 32)), dtype=np.uint8))
    elif kind == 4:  # range deleted
        del data[at : at + int(rng.integers(1, 64))]
    elif kind == 5:  # range duplicated
        piece = data[at : at + int(rng.integers(1, 256))]
        data[at:at] = piece
    elif kind == 6:  # truncated
        del data[at:]
    else:  # random byte
        data[at] = int(rng.integers(0, 256))


def _csv_mutation(data: bytearray, rng: np.random.Generator) -> None:
    lines = bytes(data).split(b"\n")
    if len(lines) < 3:
        _byte_mutation(data, rng)
        return
    i = int(rng.integers(1, len(lines)))
    # Duplicated and swapped lines always fail the log (time not increasing): rarer.
    kind = int(rng.choice(6, p=[0.15, 0.05, 0.05, 0.25, 0.25, 0.25]))
    if kind == 5:  # a digit changed: still a valid log, with another measurement
        digits = [k for k, b in enumerate(lines[i]) if 0x30 <= b <= 0x39]
        if digits:
            at = digits[int(rng.integers(0, len(digits)))]
            lines[i] = lines[i][:at] + bytes([0x30 + int(rng.integers(0, 10))]) + lines[i][at + 1 :]
    elif kind == 0:
        del lines[i]
    elif kind == 1:
        lines.insert(i, lines[i])
    elif kind == 2:
        j = int(rng.integers(1, len(lines)))
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == 3:  # a cell replaced by a token
        cells = lines[i].split(b",")
        cells[int(rng.integers(0, len(cells)))] = _CSV_TOKENS[int(rng.integers(0, 10))]
        lines[i] = b",".join(cells)
    else:  # a token inserted anywhere in the line
        at = int(rng.integers(0, len(lines[i]) + 1))
        tok = _CSV_TOKENS[int(rng.integers(0, 10))]
        lines[i] = lines[i][:at] + tok + lines[i][at:]
    data[:] = b"\n".join(lines)


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records of an MCAP file, up to damage."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        out.append((pos, op, length))
        if pos + 9 + length > len(data) or op == 0x02:
            break
        pos += 9 + length
    return out


def _mcap_mutation(data: bytearray, rng: np.random.Generator) -> None:
    """A structure-aware mutation: a record's length, or a chunk's declared uncompressed size
    (interesting values, ±1, ×2**k), or a byte inside a chunk's compressed records."""
    recs = _records(bytes(data))
    if not recs:
        _byte_mutation(data, rng)
        return
    pos, op, length = recs[int(rng.integers(0, len(recs)))]
    kind = int(rng.integers(0, 3))
    if op == 0x06 and kind > 0 and length > 40:
        size_at = pos + 9 + 16
        if kind == 1:
            (size,) = struct.unpack_from("<Q", data, size_at)
            choices = [*_INTERESTING_U64, size + 1, max(size - 1, 0), size * 2, size * 1024]
            v = choices[int(rng.integers(0, len(choices)))] % 2**64
            data[size_at : size_at + 8] = struct.pack("<Q", v)
        else:
            at = int(rng.integers(pos + 9 + 40, pos + 9 + length))
            data[at] ^= 1 << int(rng.integers(0, 8))
        return
    v = _INTERESTING_U64[int(rng.integers(0, len(_INTERESTING_U64)))]
    choices = [v, length + 1, max(length - 1, 0), length + 8]
    data[pos + 1 : pos + 9] = struct.pack("<Q", choices[int(rng.integers(0, 4))] % 2**64)


def mutant(seed_bytes: bytes, fmt: str, seed: int) -> bytes:
    """The seed with 1–4 mutations drawn from ``seed`` (deterministic)."""
    rng = np.random.default_rng(seed)
    data = bytearray(seed_bytes)
    for _ in range(int(rng.integers(1, 5))):
        if fmt == "csv" and rng.random() < 0.6:
            _csv_mutation(data, rng)
        elif fmt != "csv" and rng.random() < 0.4:
            _mcap_mutation(data, rng)
        else:
            _byte_mutation(data, rng)
    return bytes(data)


def reference_csv(data: bytes) -> np.ndarray | None:
    """The (n, 3) time, current, position of a CSV log read independently, or None when any
    data row is not three clean numbers (so that an ``ok`` status would be wrong)."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("utf-8", errors="surrogateescape")
    lines = text.split("\n")
    k = 0
    while k < len(lines) and (lines[k].startswith("#") or not lines[k].strip()):
        k += 1
    try:
        rows = list(csv.reader(io.StringIO("\n".join(lines[k:]), newline="")))
    except csv.Error:
        return None
    if not rows:
        return None
    header = [h.strip() for h in rows[0]]
    want = ("time_s", "current_a", "position_rad")
    if any(header.count(w) != 1 for w in want):
        return None
    idx = [header.index(w) for w in want]
    out = []
    for row in rows[1:]:
        if not row:
            continue
        if len(row) != len(header):
            return None
        cells = [row[i].strip() for i in idx]
        if not all(_NUMBER.fullmatch(c) for c in cells):
            return None
        out.append([float(c) for c in cells])
    return np.array(out, dtype=np.float64).reshape(-1, 3)
