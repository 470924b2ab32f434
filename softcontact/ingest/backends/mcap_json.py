"""MCAP logs of JSON motor samples (docs/formats.md: MCAP, JSON) → the canonical table.

A channel is read when its schema encoding is ``jsonschema``, its schema name is
``ingest.mcap.json_schema_name`` (``softcontact.MotorSample``) and its message encoding is
``json``. Each message is one object ``{"finger": str, "time_s": float, "current_a": float,
"position_rad": float}`` (extra keys ignored; position × ``actuator.gear_ratio`` when
``ingest.mcap.position_side = "output"``).

Topics: the schema name identifies these channels. ``ingest.mcap.topics`` narrows the choice
only when one of its topics carries such a channel (the default ``/joint_states`` is a ROS 2
topic and would otherwise hide every JSON log); else every MotorSample channel is read.

A message that is not a JSON object, misses a field, or has a field of the wrong type is
dropped and reported (status ``partial``), naming its message number.
"""

from __future__ import annotations

import json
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

__all__ = ["BACKEND", "FIELDS", "read_mcap_json_log"]

#: The fields of one MotorSample object (docs/formats.md).
FIELDS = ("finger", "time_s", "current_a", "position_rad")


def _is_motor_sample(ch: ChannelInfo, schema_name: str) -> bool:
    return (
        ch.schema_encoding == "jsonschema"
        and ch.schema_name == schema_name
        and ch.message_encoding == "json"
    )


def _payloads(batch: Batch) -> list[bytes]:
    if batch.blobs is not None:
        return batch.blobs
    assert batch.data is not None
    return [row.tobytes() for row in batch.data]


def _check(obj: Any) -> str | None:
    """Why a decoded message is not a MotorSample, or None."""
    if not isinstance(obj, dict):
        return "JSON message is not an object"
    for key in FIELDS:
        if key not in obj:
            return f"JSON message missing field {key!r}"
    if not isinstance(obj["finger"], str):
        return "JSON field 'finger' is not a string"
    for key in FIELDS[1:]:
        v = obj[key]
        if isinstance(v, bool) or not isinstance(v, int | float):
            return f"JSON field {key!r} is not a number"
        if isinstance(v, int) and not -1e308 < v < 1e308:  # no float64 holds it
            return f"JSON field {key!r} is an integer beyond any float"
    return None


def read_mcap_json_log(path: Path, cfg: PipelineConfig, log_id: str) -> ReadResult:
    """Read the MotorSample JSON channels of one MCAP file into the canonical table.

    Parameters
    ----------
    path : Path
        The MCAP file.
    cfg : PipelineConfig
        ``cfg.ingest.mcap`` (schema name, topics, position side), ``cfg.actuator``.
    log_id : str
        The log's id.

    Returns
    -------
    ReadResult
        ``unit = "message"``.

    Raises
    ------
    ReaderError
        No usable channel, or no message could be read.
    """
    m = cfg.ingest.mcap
    name = m.json_schema_name
    topics = set(m.topics)
    chans = [ch for ch in scan_channels(path) if _is_motor_sample(ch, name)]
    narrow = bool(topics & {ch.topic for ch in chans})
    gain = cfg.actuator.gear_ratio if m.position_side == "output" else 1.0
    problems = Problems()
    parts: dict[str, FingerParts] = {}

    def select(ch: ChannelInfo) -> bool:
        return _is_motor_sample(ch, name) and (not narrow or ch.topic in topics)

    def on_batch(batch: Batch) -> None:
        blobs = _payloads(batch)
        try:
            objs = json.loads(b"[" + b",".join(blobs) + b"]")
            if len(objs) != len(blobs):
                raise ValueError("message count changed")  # a payload held a top-level ','
        except (ValueError, UnicodeDecodeError, RecursionError):
            objs = []
            for blob in blobs:
                try:
                    objs.append(json.loads(blob))
                except (ValueError, UnicodeDecodeError, RecursionError):
                    objs.append(None)
        groups: dict[str, list[int]] = {}
        for i, obj in enumerate(objs):
            why = "message is not valid JSON" if obj is None else _check(obj)
            if why is not None:
                problems.add(
                    f"{why} on {batch.channel.topic}; message dropped",
                    f"message {int(batch.msg_no[i])}",
                )
                continue
            groups.setdefault(obj["finger"], []).append(i)
        for finger, idx in groups.items():
            rows = [objs[i] for i in idx]
            sel = np.asarray(idx, dtype=np.int64)
            fp = parts.get(finger)
            if fp is None:
                fp = parts[finger] = FingerParts()
            pos = np.array([o["position_rad"] for o in rows], dtype=np.float64)
            fp.append(
                np.array([o["time_s"] for o in rows], dtype=np.float64),
                np.array([o["current_a"] for o in rows], dtype=np.float64),
                pos * gain if gain != 1.0 else pos,
                batch.msg_no[sel],
                batch.log_time_ns[sel],
                batch.verified,
            )

    stats = stream_batches(
        path, select, on_batch, problems, max_chunk_bytes=cfg.ingest.max_chunk_bytes
    )
    if not any(select(ch) for ch in stats.channels.values()):
        if stats.truncated and not stats.channels:
            first = problems.lines()[0].replace("; read up to there", "")
            raise ReaderError(f"{path}: {first} before any channel record; nothing to read")
        have = ", ".join(ch.describe() for ch in list(stats.channels.values())[:6]) or "none"
        raise ReaderError(
            f"{path}: no usable channel: no {name} (jsonschema/json) channel (channels: {have})"
        )
    period = wrap_period_rad(m.position_wrap_counts, cfg, m.position_side)
    return finish_mcap(path, log_id, parts, problems, stats, "mcap-json", period)


def _sniff(path: Path, head: bytes) -> bool:
    if not head.startswith(MCAP_MAGIC):
        return False
    return any(ch.schema_encoding == "jsonschema" for ch in scan_channels(path))


BACKEND = Backend(name="mcap-json", sniff=_sniff, read=read_mcap_json_log)
