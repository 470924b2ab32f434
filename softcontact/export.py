"""``softcontact export``: the estimates back into the robotics tools, as one MCAP file.

Three JSON topics (``jsonschema`` schemas, ``json`` messages, zstd chunks), so that Foxglove
or PlotJuggler show them beside the raw recording:

- ``/softcontact/contact`` (``softcontact.ContactEvent``): one message per detected contact,
  at its instant;
- ``/softcontact/estimate`` (``softcontact.ClosingEstimate``): one message per closing (every
  row of contacts.parquet), at the end of the closing's segment of the log;
- ``/softcontact/trace`` (``softcontact.TraceSample``): T_a, θ_a and the segment of every
  sample the estimate used, log by log (in time order per finger), a bounded batch of rows
  at a time.

Message times (log and publish time) are the log's own clock, the ``t_s`` ingest read
(``header.stamp`` for ROS 2 logs), in ns; every message also holds it as ``timestamp``
``{sec, nsec}`` (negative times are written as 0). The file is written beside ``OUT`` and
renamed onto it when complete.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from mcap.writer import CompressionType, Writer

import softcontact
from softcontact.errors import InputError, UsageError
from softcontact.io.stagefolder import atomic_file, stage_manifest
from softcontact.results import CommandResult
from softcontact.schema import CONTACTS, TRACES

__all__ = ["TOPICS", "run_export"]

#: Topic → (schema name, the message's fields beyond ``timestamp``).
TOPICS = {
    "/softcontact/contact": (
        "softcontact.ContactEvent",
        ("log_id", "finger", "closing", "t_contact_s", "phalanx", "link", "position_fraction",
         "dip_position", "kc_measured_nmm_per_rad", "kc_sd_nmm_per_rad", "ta_contact_nmm",
         "theta_a_contact_rad", "contact_mode", "confidence", "status"),
    ),
    "/softcontact/estimate": ("softcontact.ClosingEstimate", tuple(CONTACTS.names)),
    "/softcontact/trace": (
        "softcontact.TraceSample",
        ("log_id", "finger", "closing", "t_s", "ta_nmm", "theta_a_rad", "segment"),
    ),
}  # fmt: skip

_JSON_TYPE = {"string": "string", "int64": "integer", "bool": "boolean", "double": "number"}


def _schema(name: str, fields: tuple[str, ...]) -> bytes:
    """The JSON schema of a topic's messages, typed from CONTACTS / TRACES."""
    types = {f.name: str(f.type) for f in (*CONTACTS, *TRACES)}
    props: dict[str, Any] = {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        }
    }
    for f in fields:
        props[f] = {"type": [_JSON_TYPE[types[f]], "null"]}
    return json.dumps({"title": name, "type": "object", "properties": props}).encode()


def _ns(t_s: float) -> int:
    """Nanoseconds of a time in s (whole seconds and the fraction apart, so an epoch time
    keeps its digits), 0 for a negative or non-finite one."""
    if not (math.isfinite(t_s) and t_s > 0):
        return 0
    sec = math.floor(t_s)
    return sec * 1_000_000_000 + round((t_s - sec) * 1e9)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _clean(v: Any) -> Any:
    """A JSON value: NaN/inf as null, numpy scalars as Python ones."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _read_estimates(est: Path) -> tuple[list[dict[str, Any]], list[Path]]:
    """contacts.parquet rows and the trace files, of an estimate folder of ours."""
    stage_manifest(est, "estimate")
    from softcontact.report.inputs import read_contacts

    contacts = read_contacts(est).to_dict("records")
    root = est / "traces"
    files = sorted(p for p in root.rglob("*.parquet") if not p.name.startswith("."))
    return contacts, files if root.is_dir() else []


#: Trace rows converted to messages at a time: bounds the memory of a long log's export.
_BATCH_ROWS = 65_536


def _trace_batches(files: list[Path]) -> Iterator[dict[str, list[Any]]]:
    """The trace columns of the trace topic, a bounded batch of rows at a time, file by file
    (each file is one log, its rows in time order per finger)."""
    want = TOPICS["/softcontact/trace"][1]
    for f in files:
        try:
            pf = pq.ParquetFile(f)
            cols = [c for c in want if c in pf.schema_arrow.names]
            for batch in pf.iter_batches(batch_size=_BATCH_ROWS, columns=cols):
                yield {c: batch.column(c).to_pylist() for c in cols}
        except (OSError, pa.ArrowException) as exc:
            raise InputError(f"{f}: cannot read the trace ({str(exc).splitlines()[0]})") from None


def _write(w: Writer, contacts: list[dict[str, Any]], traces: list[Path]) -> dict[str, int]:
    """Register the topics and write every message."""
    cid = {}
    for topic, (name, fields) in TOPICS.items():
        sid = w.register_schema(name=name, encoding="jsonschema", data=_schema(name, fields))
        cid[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
    counts = dict.fromkeys(TOPICS, 0)

    def emit(topic: str, t_s: float, obj: dict[str, Any]) -> None:
        ns = _ns(t_s)
        obj = {"timestamp": _stamp(ns), **{k: _clean(v) for k, v in obj.items()}}
        w.add_message(cid[topic], log_time=ns, publish_time=ns, sequence=counts[topic],
                      data=json.dumps(obj).encode())  # fmt: skip
        counts[topic] += 1

    by_time = sorted(contacts, key=lambda r: _clean(r.get("t_end_s")) or 0.0)
    for r in by_time:
        emit("/softcontact/estimate", _clean(r.get("t_end_s")) or 0.0,
             {k: r.get(k) for k in TOPICS["/softcontact/estimate"][1]})  # fmt: skip
    events = [r for r in contacts if r["contact_detected"] and _clean(r["t_contact_s"])]
    for r in sorted(events, key=lambda r: r["t_contact_s"]):
        emit("/softcontact/contact", r["t_contact_s"],
             {k: r.get(k) for k in TOPICS["/softcontact/contact"][1]})  # fmt: skip
    for cols in _trace_batches(traces):
        for j, t in enumerate(cols["t_s"]):
            emit("/softcontact/trace", t, {c: v[j] for c, v in cols.items()})
    return counts


def run_export(estimates: Path, mcap: Path) -> CommandResult:
    """Write the estimates in ``estimates`` (contacts.parquet, traces/) as ``mcap``.

    Raises
    ------
    InputError
        ``estimates`` is not an estimate folder of ours, or its files cannot be read.
    UsageError
        ``mcap`` lies inside ``estimates`` (no command modifies its inputs).
    OutputError
        ``mcap`` cannot be written.
    """
    est, out = Path(estimates), Path(mcap)
    if est.resolve() in out.resolve().parents:
        raise UsageError(f"--mcap {out}: would write into the estimates folder {est}")
    contacts, traces = _read_estimates(est)
    with atomic_file(out) as tmp, open(tmp, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"softcontact {softcontact.__version__}")
        w.add_metadata("softcontact", {"estimates": str(est), "version": softcontact.__version__})
        counts = _write(w, contacts, traces)
        w.finish()
    text = (
        f"exported {counts['/softcontact/estimate']} closing estimates, "
        f"{counts['/softcontact/contact']} contact events and "
        f"{counts['/softcontact/trace']} trace samples to {out}"
    )
    return CommandResult(0, {"out": str(out), "messages": counts}, text)
