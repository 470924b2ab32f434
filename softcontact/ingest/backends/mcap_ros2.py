"""MCAP logs of ROS 2 ``sensor_msgs/msg/JointState`` (docs/formats.md: MCAP) → the canonical table.

A channel is read when its schema is ``sensor_msgs/msg/JointState`` (schema encoding
``ros2msg``), its message encoding is ``cdr`` and its topic is one of ``ingest.mcap.topics``
(empty: every such channel). ``name[k]`` is the finger, ``position[k]`` the motor shaft angle
(rad; × ``actuator.gear_ratio`` when ``ingest.mcap.position_side = "output"``), ``effort[k]``
the motor current in A, or the motor torque in N·m when ``ingest.mcap.effort_meaning =
"motor_torque"`` (current = effort / k_M). Time is ``header.stamp``, or the record's log time
when the stamp is zero. Velocity is not used, whatever its length.

Speed: messages are decoded in bulk with numpy. The CDR layout of a little-endian JointState
is a 4-byte encapsulation header, then (offsets counted from after that header, each field
aligned to its size) ``header.stamp`` (int32 sec, uint32 nanosec), ``header.frame_id``
(uint32 length incl. NUL, bytes), ``name`` (uint32 count, then per string uint32 length and
bytes), ``position``, ``velocity``, ``effort`` (uint32 count, then float64s aligned to 8).
Messages of one length whose structural bytes (encapsulation, frame_id length, the whole
name block, the three counts) equal those of a template message share that layout, so their
fields are read as strided columns of the ``(k, W)`` payload matrix. The template itself is
checked against mcap-ros2-support's generic decoder; any message that fits no template
(another layout, big-endian CDR) goes through that generic decoder, one at a time. Both paths
end in the same numpy arithmetic, so they give identical numbers (tested).

Per-message faults — position or effort not one per name ("unequal length"), no effort, a
message that does not decode — drop that message and are reported (status ``partial``).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from softcontact.errors import ReaderError
from softcontact.ingest.backends import (
    MCAP_MAGIC,
    Backend,
    Problems,
    ReadResult,
    wrap_period_rad,
)
from softcontact.ingest.backends._mcap import Batch, ChannelInfo, scan_channels, stream_batches
from softcontact.ingest.backends._mcap_common import FingerParts, finish_mcap

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = ["BACKEND", "JOINT_STATE", "is_joint_state", "read_mcap_ros2_log"]

JOINT_STATE = "sensor_msgs/msg/JointState"
#: Templates tried per batch before the remaining messages go to the generic decoder.
_MAX_TEMPLATES = 8


def is_joint_state(ch: ChannelInfo) -> bool:
    """Whether a channel carries CDR-encoded ROS 2 JointState messages."""
    return (
        ch.schema_name == JOINT_STATE
        and ch.schema_encoding == "ros2msg"
        and ch.message_encoding == "cdr"
    )


@dataclass(frozen=True)
class _Layout:
    """Byte offsets of one JointState message layout (LE CDR)."""

    names: tuple[str, ...]
    pos_off: int
    n_pos: int
    eff_off: int
    n_eff: int
    struct_cols: np.ndarray  # int64 byte indices that must equal the template's


def _layout(msg: bytes) -> _Layout | None:
    """Parse one little-endian CDR JointState into its layout, or None if it is not one."""
    n = len(msg)
    if n < 24 or msg[0] != 0 or msg[1] != 1:
        return None

    def align(o: int, a: int) -> int:
        return o + ((-(o - 4)) % a)

    try:
        cols: list[range] = [range(0, 4)]
        o = 12  # after stamp sec (4..8) and nanosec (8..12)
        (flen,) = struct.unpack_from("<I", msg, o)
        cols.append(range(o, o + 4))
        o += 4 + flen
        o = align(o, 4)
        names_start = o
        (count,) = struct.unpack_from("<I", msg, o)
        o += 4
        if count > n:
            return None
        names = []
        for _ in range(count):
            o = align(o, 4)
            (slen,) = struct.unpack_from("<I", msg, o)
            o += 4
            if o + slen > n:
                return None
            names.append(msg[o : o + slen - 1].decode("utf-8") if slen > 1 else "")
            o += slen
        cols.append(range(names_start, o))
        offs = []
        counts = []
        for _ in range(3):  # position, velocity, effort
            o = align(o, 4)
            (c,) = struct.unpack_from("<I", msg, o)
            cols.append(range(o, o + 4))
            o += 4
            if c:
                o = align(o, 8)
            offs.append(o)
            counts.append(c)
            o += 8 * c
            if o > n:
                return None
    except (struct.error, UnicodeDecodeError):
        return None
    struct_cols = np.concatenate([np.arange(r.start, r.stop) for r in cols]).astype(np.int64)
    return _Layout(tuple(names), offs[0], counts[0], offs[2], counts[2], struct_cols)


def _f8_columns(block: np.ndarray, off: int, m: int) -> np.ndarray:
    """``m`` float64 values per row starting at byte ``off``: (k, m) array."""
    return np.ascontiguousarray(block[:, off : off + 8 * m]).view("<f8").reshape(len(block), m)


@dataclass
class _Accumulator:
    """Per-finger parts decoded so far, and the conversion settings."""

    cfg_effort_torque: bool
    torque_constant_nm_per_a: float
    position_gain: float
    parts: dict[str, FingerParts] = field(default_factory=dict)
    problems: Problems = field(default_factory=Problems)
    generic: dict[int, Any] = field(default_factory=dict)
    fast: bool = True

    def add(
        self,
        names: tuple[str, ...],
        sec: np.ndarray,
        nsec: np.ndarray,
        log_time_ns: np.ndarray,
        position: np.ndarray,
        effort: np.ndarray,
        msg_no: np.ndarray,
        verified: bool,
    ) -> None:
        """Store messages of one layout: stamps (k,), arrays (k, len(names))."""
        stamp_zero = (sec == 0) & (nsec == 0)
        t = sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9
        if stamp_zero.any():
            lt_sec = (log_time_ns // np.uint64(10**9)).astype(np.float64)
            lt_ns = (log_time_ns % np.uint64(10**9)).astype(np.float64)
            t = np.where(stamp_zero, lt_sec + lt_ns * 1e-9, t)
        current = effort / self.torque_constant_nm_per_a if self.cfg_effort_torque else effort
        pos = position * self.position_gain if self.position_gain != 1.0 else position
        for j, name in enumerate(names):
            fp = self.parts.get(name)
            if fp is None:
                fp = self.parts[name] = FingerParts()
            fp.append(t, current[:, j], pos[:, j], msg_no, log_time_ns, verified)

    def check_counts(
        self, layout_names: int, n_pos: int, n_eff: int, msg_no: np.ndarray, topic: str
    ) -> bool:
        """Report a layout whose arrays are not one per name; True when it is usable."""
        where = f"message {int(msg_no[0])} on {topic}"
        if layout_names == 0:
            self.problems.add("JointState with no names; message dropped", where, len(msg_no))
            return False
        if n_eff == 0:
            self.problems.add("JointState without effort; message dropped", where, len(msg_no))
            return False
        if n_pos != layout_names or n_eff != layout_names:
            self.problems.add(
                f"JointState arrays of unequal length (name {layout_names}, position {n_pos}, "
                f"effort {n_eff}); message dropped",
                where,
                len(msg_no),
            )
            return False
        return True


def _generic_decoder(acc: _Accumulator, ch: ChannelInfo) -> Any:
    dec = acc.generic.get(ch.id)
    if dec is None:
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory

        schema = Schema(
            id=ch.id, name=ch.schema_name, encoding=ch.schema_encoding, data=ch.schema_data
        )
        try:
            dec = DecoderFactory().decoder_for("cdr", schema)
        except Exception:
            dec = None
        acc.generic[ch.id] = dec or False
        dec = dec or False
    return dec


def _decode_generic(acc: _Accumulator, batch: Batch, rows: list[tuple[int, bytes]]) -> None:
    """Decode messages one at a time with mcap-ros2-support (rows: index in batch, payload)."""
    ch = batch.channel
    dec = _generic_decoder(acc, ch)
    if dec is False:
        acc.problems.add(
            f"schema of {ch.topic} cannot be parsed as a ROS 2 message definition; "
            "messages dropped",
            f"message {int(batch.msg_no[rows[0][0]])}",
            len(rows),
        )
        return
    groups: dict[tuple[str, ...], list[tuple[int, int, int, list[float], list[float]]]] = {}
    for i, payload in rows:
        no = int(batch.msg_no[i])
        try:
            msg = dec(payload)
            sec, nsec = int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)
            names = tuple(str(x) for x in msg.name)
            pos = [float(x) for x in msg.position]
            eff = [float(x) for x in msg.effort]
        except Exception:
            acc.problems.add(
                f"does not decode as JointState on {ch.topic}; message dropped", f"message {no}"
            )
            continue
        if not acc.check_counts(len(names), len(pos), len(eff), np.array([no]), ch.topic):
            continue
        groups.setdefault(names, []).append((i, sec, nsec, pos, eff))
    for names, items in groups.items():
        idx = np.array([it[0] for it in items], dtype=np.int64)
        acc.add(
            names,
            np.array([it[1] for it in items], dtype=np.int64),
            np.array([it[2] for it in items], dtype=np.int64),
            batch.log_time_ns[idx],
            np.array([it[3] for it in items], dtype=np.float64).reshape(len(items), -1),
            np.array([it[4] for it in items], dtype=np.float64).reshape(len(items), -1),
            batch.msg_no[idx],
            batch.verified,
        )


def _same_as_generic(acc: _Accumulator, ch: ChannelInfo, lay: _Layout, row: bytes) -> bool:
    """The fast layout of ``row`` agrees with the generic decoder (names and every number)."""
    dec = _generic_decoder(acc, ch)
    if dec is False:
        return False
    try:
        msg = dec(row)
    except Exception:
        return False
    sec, nsec = struct.unpack_from("<iI", row, 4)
    pos = np.frombuffer(row, "<f8", lay.n_pos, lay.pos_off)
    eff = np.frombuffer(row, "<f8", lay.n_eff, lay.eff_off)
    return (
        tuple(msg.name) == lay.names
        and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nsec)
        and np.array_equal(np.asarray(msg.position, float), pos, equal_nan=True)
        and np.array_equal(np.asarray(msg.effort, float), eff, equal_nan=True)
    )


def _decode_block(acc: _Accumulator, batch: Batch, block: np.ndarray, rows: np.ndarray) -> None:
    """Decode equal-length payloads ``block`` (k, W) (batch rows ``rows``) template by
    template; what fits no template goes to the generic decoder."""
    ch = batch.channel
    remaining = np.arange(len(block))
    for _ in range(_MAX_TEMPLATES if acc.fast else 0):
        if len(remaining) == 0:
            return
        sub = block[remaining] if len(remaining) != len(block) else block
        template = sub[0].tobytes()
        lay = _layout(template)
        if lay is None or not _same_as_generic(acc, ch, lay, template):
            break
        cols = lay.struct_cols
        match = (sub[:, cols] == sub[0, cols]).all(axis=1)
        hit = sub if match.all() else sub[match]
        hit_rows = rows[remaining[match]] if not match.all() else rows[remaining]
        msg_no = batch.msg_no[hit_rows]
        if acc.check_counts(len(lay.names), lay.n_pos, lay.n_eff, msg_no, ch.topic):
            sec = np.ascontiguousarray(hit[:, 4:8]).view("<i4").ravel()
            nsec = np.ascontiguousarray(hit[:, 8:12]).view("<u4").ravel()
            acc.add(
                lay.names,
                sec,
                nsec,
                batch.log_time_ns[hit_rows],
                _f8_columns(hit, lay.pos_off, lay.n_pos),
                _f8_columns(hit, lay.eff_off, lay.n_eff),
                msg_no,
                batch.verified,
            )
        remaining = remaining[~match]
    if len(remaining):
        _decode_generic(acc, batch, [(int(rows[i]), block[i].tobytes()) for i in remaining])


def _on_batch(acc: _Accumulator, batch: Batch) -> None:
    if batch.data is not None:
        _decode_block(acc, batch, batch.data, np.arange(len(batch.data)))
        return
    assert batch.blobs is not None
    by_len: dict[int, list[int]] = {}
    for i, blob in enumerate(batch.blobs):
        by_len.setdefault(len(blob), []).append(i)
    for length, idx in by_len.items():
        rows = np.asarray(idx, dtype=np.int64)
        block = np.frombuffer(b"".join(batch.blobs[i] for i in idx), np.uint8)
        _decode_block(acc, batch, block.reshape(len(idx), length), rows)


def _inflated(batch: Batch, limit: int, problems: Problems) -> Batch:
    """A batch of zstd-compressed payloads (rosbag2's message compression) inflated, each
    never past ``limit`` bytes; payloads that do not inflate are dropped and reported."""
    import zstandard

    rows = batch.blobs if batch.blobs is not None else [r.tobytes() for r in batch.data]
    dec = zstandard.ZstdDecompressor()
    keep, blobs = [], []
    for i, raw in enumerate(rows):
        try:
            blobs.append(dec.decompress(raw, max_output_size=limit))
            keep.append(i)
        except zstandard.ZstdError:
            problems.add(
                "payload does not inflate as zstd (compression_mode: message); message dropped",
                f"message {int(batch.msg_no[i])}",
            )
    idx = np.asarray(keep, dtype=np.int64)
    return Batch(
        batch.channel, batch.msg_no[idx], batch.log_time_ns[idx], None, blobs, batch.verified
    )


def read_mcap_ros2_log(
    path: Path,
    cfg: PipelineConfig,
    log_id: str,
    *,
    fast: bool = True,
    message_zstd: bool = False,
) -> ReadResult:
    """Read the JointState channels of one MCAP file into the canonical table.

    Parameters
    ----------
    path : Path
        The MCAP file.
    cfg : PipelineConfig
        ``cfg.ingest.mcap`` (topics, effort meaning, position side), ``cfg.actuator``.
    log_id : str
        The log's id.
    fast : bool
        False decodes every message with mcap-ros2-support's generic decoder (for tests and
        benchmarks; the numbers are identical).
    message_zstd : bool
        Each payload is a zstd frame (a rosbag2 bag with ``compression_mode: message``).

    Returns
    -------
    ReadResult
        ``unit = "message"``; rows ordered by log time per finger.

    Raises
    ------
    ReaderError
        No usable channel, or no message could be read.
    """
    m = cfg.ingest.mcap
    topics = set(m.topics)

    def select(ch: ChannelInfo) -> bool:
        return is_joint_state(ch) and (not topics or ch.topic in topics)

    acc = _Accumulator(
        cfg_effort_torque=m.effort_meaning == "motor_torque",
        torque_constant_nm_per_a=cfg.actuator.torque_constant_mnm_per_a * 1e-3,
        position_gain=cfg.actuator.gear_ratio if m.position_side == "output" else 1.0,
        fast=fast,
    )
    stats = stream_batches(
        path,
        select,
        (lambda b: _on_batch(acc, _inflated(b, cfg.ingest.max_chunk_bytes, acc.problems)))
        if message_zstd
        else (lambda b: _on_batch(acc, b)),
        acc.problems,
        max_chunk_bytes=cfg.ingest.max_chunk_bytes,
    )
    if not any(select(ch) for ch in stats.channels.values()):
        if stats.truncated and not stats.channels:
            first = acc.problems.lines()[0].replace("; read up to there", "")
            raise ReaderError(f"{path}: {first} before any channel record; nothing to read")
        have = ", ".join(ch.describe() for ch in list(stats.channels.values())[:6]) or "none"
        wanted = f"on topics {sorted(topics)} " if topics else ""
        hint = "; set ingest.mcap.topics in the pipeline file" if topics else ""
        extra = f"; {acc.problems.lines()[0]}" if acc.problems else ""
        raise ReaderError(
            f"{path}: no usable channel: no {JOINT_STATE} (ros2msg/cdr) channel {wanted}"
            f"(channels: {have}){hint}{extra}"
        )
    period = wrap_period_rad(m.position_wrap_counts, cfg, m.position_side)
    return finish_mcap(path, log_id, acc.parts, acc.problems, stats, "mcap-ros2", period)


def _sniff(path: Path, head: bytes) -> bool:
    if not head.startswith(MCAP_MAGIC):
        return False
    chans = scan_channels(path)
    has_json = any(ch.schema_encoding == "jsonschema" for ch in chans)
    return any(is_joint_state(ch) for ch in chans) or not has_json


BACKEND = Backend(
    name="mcap-ros2",
    sniff=_sniff,
    read=lambda path, cfg, log_id: read_mcap_ros2_log(path, cfg, log_id),
)
