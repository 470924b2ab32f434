"""Writers of simulated motor logs in every format of docs/formats.md, and of labels and truth.

- CSV: optional ``#`` comment lines of metadata, a header, columns ``time_s``, ``current_a``,
  ``position_rad``; a ``finger`` column when the log holds several fingers (one row per
  finger per sample, in time order).
- MCAP, ROS 2 ``sensor_msgs/msg/JointState`` (schema encoding ``ros2msg``, message encoding
  ``cdr``, zstd chunks, profile ``ros2``) through ``mcap_ros2.writer.Writer``: one message per
  sample carrying every finger (``name[k]`` finger id, ``position[k]`` motor angle in rad,
  ``effort[k]`` current in A, ``velocity`` empty); ``header.stamp`` is the log's clock and
  the record's log time is the recorder's (epoch) clock.
- MCAP, JSON (schema encoding ``jsonschema``, schema ``softcontact.MotorSample``, message
  encoding ``json``): one object per finger per sample.
- ``labels.csv`` (docs/formats.md) and ``truth.csv`` (everything else the simulator knows).

Every file is written through :func:`softcontact.io.stagefolder.atomic_file`. Nothing embeds the
wall-clock time, so the same inputs give the same bytes.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from numpy.typing import ArrayLike

from softcontact.io.stagefolder import atomic_file
from softcontact.schema import LABELS_COLUMNS

__all__ = [
    "JOINT_STATE_MSGDEF",
    "MOTOR_SAMPLE_SCHEMA",
    "TOPIC",
    "TRUTH_COLUMNS",
    "write_csv",
    "write_labels",
    "write_mcap_json",
    "write_mcap_ros2",
    "write_truth",
]

TOPIC = "/joint_states"

#: sensor_msgs/msg/JointState with its dependencies, as rosbag2 stores it in the schema.
JOINT_STATE_MSGDEF = """\
# This is a message that holds data to describe the state of a set of torque controlled joints.
std_msgs/Header header

string[] name
float64[] position
float64[] velocity
float64[] effort

================================================================================
MSG: std_msgs/Header
# Standard metadata for higher-level stamped data types.
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
# This message communicates ROS Time.
int32 sec
uint32 nanosec
"""

MOTOR_SAMPLE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "softcontact.MotorSample",
    "type": "object",
    "properties": {
        "finger": {"type": "string"},
        "time_s": {"type": "number"},
        "current_a": {"type": "number"},
        "position_rad": {"type": "number"},
    },
    "required": ["finger", "time_s", "current_a", "position_rad"],
}

TRUTH_COLUMNS = (
    "log_id",
    "finger",
    "format",
    "drive",
    "contact",
    "link",
    "phalanx",
    "position_fraction",
    "dip_position",
    "t_contact_s",
    "ta_contact_nmm",
    "ta_contact_static_nmm",
    "theta_a_contact_rad",
    "kc_model_nmm_per_rad",
    "radius_mm",
    "object_x_mm",
    "object_y_mm",
    "ta_final_nmm",
    "stalled",
    "ta_first_event_nmm",
    "final_link",
    "final_fraction",
    "max_contacts",
    "noise_a",
    "lag_s",
    "sample_rate_hz",
    "t0_s",
    "phi0_rad",
    "contact_mode",
    "contact_friction",
    "kc_frictionless_nmm_per_rad",
    "friction_current_a",
    "coloured_noise_a",
    "coloured_noise_time_s",
    "counts_per_rev",
    "opening",
)


def _as_2d(x: ArrayLike, n_fingers: int, n: int) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return a.reshape(n_fingers, n)


def write_csv(
    path: str | Path,
    t_s: ArrayLike,
    fingers: Sequence[str],
    current_a: ArrayLike,
    position_rad: ArrayLike,
    *,
    comments: Mapping[str, str] | None = None,
    finger_column: bool | None = None,
) -> Path:
    """Write a CSV log. ``current_a``, ``position_rad``: (n_fingers, k) or (k,) for one.

    A ``finger`` column is written when there are several fingers (or if asked).
    """
    t = np.asarray(t_s, dtype=float)
    nf, k = len(fingers), t.size
    cur = _as_2d(current_a, nf, k)
    pos = _as_2d(position_rad, nf, k)
    with_finger = nf > 1 if finger_column is None else finger_column
    buf = io.StringIO()
    for key, value in (comments or {}).items():
        buf.write(f"# {key}: {value}\n")
    if with_finger:
        buf.write("time_s,finger,current_a,position_rad\n")
        cols = []
        for f in range(nf):
            b = io.StringIO()
            np.savetxt(
                b, np.column_stack([t, cur[f], pos[f]]), fmt=["%.6f", "%.6f", "%.9f"], delimiter=","
            )
            rows = b.getvalue().splitlines()
            cols.append([r.replace(",", f",{fingers[f]},", 1) for r in rows])
        for rows in zip(*cols, strict=True):
            buf.write("\n".join(rows) + "\n")
    else:
        buf.write("time_s,current_a,position_rad\n")
        np.savetxt(
            buf, np.column_stack([t, cur[0], pos[0]]), fmt=["%.6f", "%.6f", "%.9f"], delimiter=","
        )
    final = Path(path)
    with atomic_file(final) as tmp:
        tmp.write_bytes(buf.getvalue().encode("utf-8"))
    return final


def _ns(t_s: np.ndarray) -> np.ndarray:
    """Seconds to integer nanoseconds, rounded (exact for µs-resolution clocks)."""
    return np.round(t_s * 1e9).astype(np.int64)


def write_mcap_ros2(
    path: str | Path,
    t_s: ArrayLike,
    fingers: Sequence[str],
    current_a: ArrayLike,
    position_rad: ArrayLike,
    *,
    log_time_s: ArrayLike | None = None,
    metadata: Mapping[str, str] | None = None,
    topic: str = TOPIC,
    zero_stamp: bool = False,
) -> Path:
    """Write an MCAP log of ROS 2 JointState messages (CDR, zstd chunks).

    Parameters
    ----------
    t_s : (k,) the log's clock (``header.stamp``), s.
    fingers : finger ids, ``name[k]`` of every message.
    current_a, position_rad : (n_fingers, k) or (k,): ``effort`` and ``position``.
    log_time_s : (k,) the recorder's clock for the records' log time (default ``t_s``).
    metadata : an MCAP metadata record ``softcontact`` (strings).
    zero_stamp : write ``header.stamp`` = 0 (readers must then use the log time).
    """
    from mcap_ros2.writer import Writer as Ros2Writer

    t = np.asarray(t_s, dtype=float)
    nf, k = len(fingers), t.size
    cur = _as_2d(current_a, nf, k)
    pos = _as_2d(position_rad, nf, k)
    stamp_ns = _ns(t)
    log_ns = _ns(np.asarray(log_time_s, dtype=float)) if log_time_s is not None else stamp_ns
    names = list(fingers)
    final = Path(path)
    with atomic_file(final) as tmp, open(tmp, "wb") as fh:
        w = Ros2Writer(fh, compression=CompressionType.ZSTD)
        schema = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_MSGDEF)
        if metadata:
            w.add_metadata("softcontact", dict(metadata))
        for j in range(k):
            sec, nsec = divmod(int(stamp_ns[j]), 1_000_000_000)
            if zero_stamp:
                sec = nsec = 0
            msg = {
                "header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": ""},
                "name": names,
                "position": pos[:, j].tolist(),
                "velocity": [],
                "effort": cur[:, j].tolist(),
            }
            lt = int(log_ns[j])
            w.write_message(topic, schema, msg, log_time=lt, publish_time=lt, sequence=j)
        w.finish()
    return final


def write_mcap_json(
    path: str | Path,
    t_s: ArrayLike,
    fingers: Sequence[str],
    current_a: ArrayLike,
    position_rad: ArrayLike,
    *,
    log_time_s: ArrayLike | None = None,
    metadata: Mapping[str, str] | None = None,
    topic: str = TOPIC,
) -> Path:
    """Write an MCAP log of JSON ``softcontact.MotorSample`` objects, one per finger and
    sample (zstd chunks). Arguments as :func:`write_mcap_ros2`."""
    t = np.asarray(t_s, dtype=float)
    nf, k = len(fingers), t.size
    cur = _as_2d(current_a, nf, k)
    pos = _as_2d(position_rad, nf, k)
    log_ns = _ns(np.asarray(log_time_s, dtype=float) if log_time_s is not None else t)
    final = Path(path)
    with atomic_file(final) as tmp, open(tmp, "wb") as fh:
        w = McapWriter(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="softcontact simulate")
        sid = w.register_schema(
            name="softcontact.MotorSample",
            encoding="jsonschema",
            data=json.dumps(MOTOR_SAMPLE_SCHEMA, sort_keys=True).encode(),
        )
        cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        if metadata:
            w.add_metadata("softcontact", dict(metadata))
        seq = 0
        tl, cl, pl = t.tolist(), cur.tolist(), pos.tolist()
        for j in range(k):
            lt = int(log_ns[j])
            for f in range(nf):
                obj = {
                    "finger": fingers[f],
                    "time_s": tl[j],
                    "current_a": cl[f][j],
                    "position_rad": pl[f][j],
                }
                w.add_message(
                    cid, log_time=lt, data=json.dumps(obj).encode(), publish_time=lt, sequence=seq
                )
                seq += 1
        w.finish()
    return final


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return "" if not math.isfinite(float(v)) else repr(float(v))
    return str(v)


def _write_table(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    with atomic_file(path) as tmp:
        tmp.write_bytes(buf.getvalue().encode("utf-8"))
    return path


def _with_closing(columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> Sequence[str]:
    """``columns`` with ``closing`` after ``finger`` when a row names its closing (a log with
    several grasps); unchanged otherwise."""
    if not any("closing" in r for r in rows):
        return columns
    k = list(columns).index("finger") + 1
    return (*columns[:k], "closing", *columns[k:])


def write_labels(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``labels.csv`` (docs/formats.md): one row per (log, finger[, closing]), columns
    :data:`softcontact.schema.LABELS_COLUMNS` (and ``closing`` when rows name it);
    ``contact`` true/false, ``link`` empty and ``phalanx`` ``none`` without contact,
    ``dip_position`` only on the DIP link."""
    return _write_table(Path(path), _with_closing(LABELS_COLUMNS, rows), rows)


def write_truth(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write ``truth.csv``: the labels plus what else the simulator knows
    (:data:`TRUTH_COLUMNS`, and ``closing`` when rows name it; times in the log's clock)."""
    return _write_table(Path(path), _with_closing(TRUTH_COLUMNS, rows), rows)
