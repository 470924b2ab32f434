"""`softcontact estimate`: contacts.parquet and per-sample traces from an ingested folder.

Reads ``INGESTED/logs.parquet`` and ``INGESTED/samples/`` (see :mod:`softcontact.schema`),
runs :func:`~softcontact.estimate.detect.estimate_finger` on every (log, finger) and writes
``OUT/contacts.parquet``, ``OUT/traces/log_id=<id>/part-0.parquet`` and ``OUT/manifest.json``
into a staging folder that replaces ``OUT`` at the end. Logs that ingest could not read get a
row with status ``bad_input``. A rerun on unchanged inputs and pipeline does nothing unless
``force``.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from softcontact import __version__
from softcontact.config import PipelineConfig
from softcontact.errors import InputError
from softcontact.estimate.detect import EstimatorContext, FingerEstimate, estimate_finger
from softcontact.io.atomic import MANIFEST, check_output_dir, clean_stale, staged_dir
from softcontact.io.partitions import read_partition, write_partition
from softcontact.progress import NULL, Progress
from softcontact.results import CommandResult
from softcontact.schema import CONTACTS, SAMPLES, TRACES

__all__ = ["estimate_table", "run_estimate"]

KIND = "softcontact estimate"


def _context(cfg: PipelineConfig) -> EstimatorContext:
    return EstimatorContext.from_pipeline(cfg)


def estimate_table(samples: pa.Table | Any, ctx: EstimatorContext) -> FingerEstimate:
    """Estimate one finger from its SAMPLES table (pyarrow Table or pandas DataFrame)."""
    tbl = samples if isinstance(samples, pa.Table) else pa.Table.from_pandas(samples)
    cols = {name: tbl.column(name).to_numpy() for name in SAMPLES.names if name != "finger"}
    return estimate_finger(
        cols["t_s"],
        cols["current_a"],
        cols["motor_position_rad"],
        cols["ta_nmm"],
        cols["theta_a_rad"],
        cols["direction"],
        ctx=ctx,
    )


def _digest(ingested: Path, cfg: PipelineConfig) -> str:
    h = hashlib.sha256()
    h.update((ingested / "logs.parquet").read_bytes())
    h.update(cfg.digest.encode())
    h.update(__version__.encode())
    return h.hexdigest()


def _read_logs(ingested: Path) -> pa.Table:
    path = ingested / "logs.parquet"
    if not path.is_file():
        raise InputError(f"{ingested}: not an ingested folder (no logs.parquet); run ingest first")
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None


def run_estimate(
    ingested: Path,
    cfg: PipelineConfig,
    out: Path,
    *,
    force: bool = False,
    progress: Progress = NULL,
) -> CommandResult:
    """Estimate every (log, finger) of an ingested folder into ``out``."""
    ingested = Path(ingested)
    out = Path(out)
    logs = _read_logs(ingested).to_pylist()
    digest = _digest(ingested, cfg)
    check_output_dir(out, KIND)
    clean_stale(out.parent) if out.parent.exists() else None
    manifest = out / MANIFEST
    if not force and manifest.is_file():
        try:
            old = json.loads(manifest.read_text(encoding="utf-8"))
        except ValueError:
            old = {}
        if old.get("input_digest") == digest and (out / "contacts.parquet").is_file():
            rows = pq.read_table(out / "contacts.parquet").to_pylist()
            return _result(rows, out, skipped=True, elapsed=0.0)

    ctx = _context(cfg)
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    compute = 0.0
    with staged_dir(out) as stage:
        by_log: dict[str, list[dict[str, Any]]] = {}
        for rec in logs:
            by_log.setdefault(rec["log_id"], []).append(rec)
        for log_id in progress.track(sorted(by_log), total=len(by_log), description="estimate"):
            recs = by_log[log_id]
            readable = [r for r in recs if r["status"] in ("ok", "partial")]
            traces: list[pa.Table] = []
            table = None
            if readable:
                try:
                    table = read_partition(ingested / "samples", log_id)
                except InputError as exc:
                    for r in readable:
                        r["status"], r["message"] = "failed", str(exc)
                    readable = []
            for rec in recs:
                if rec not in readable or table is None:
                    rows.append(_bad_row(rec, cfg.finger.name))
                    continue
                finger = rec["finger"]
                sub = table.filter(pa.compute.equal(table.column("finger"), finger))
                sub = sub.sort_by("t_s")
                c0 = time.perf_counter()
                est = estimate_table(sub, ctx)
                compute += time.perf_counter() - c0
                row = {"log_id": log_id, "finger": finger, **est.row()}
                if rec["status"] == "partial":
                    note = f"log was partly readable: {rec.get('message') or ''}".strip()
                    row["message"] = "; ".join(m for m in (row["message"], note) if m)
                rows.append(row)
                traces.append(_trace_table(sub, finger, est))
            if traces:
                write_partition(stage / "traces", log_id, pa.concat_tables(traces))
        contacts = pa.Table.from_pylist([_typed(r) for r in rows], schema=CONTACTS)
        pq.write_table(contacts, stage / "contacts.parquet", compression="zstd")
        (stage / MANIFEST).write_text(
            json.dumps(
                {
                    "written_by": KIND,
                    "version": __version__,
                    "input": str(ingested),
                    "input_digest": digest,
                    "pipeline": cfg.source,
                    "pipeline_digest": cfg.digest,
                    "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                },
                indent=2,
            ),
            encoding="utf-8",
        )
    elapsed = time.perf_counter() - t0
    return _result(rows, out, skipped=False, elapsed=elapsed, compute=compute)


def _bad_row(rec: dict[str, Any], default_finger: str) -> dict[str, Any]:
    """The row of a log ingest could not read (a wholly unreadable log names no finger:
    it is reported under the pipeline's default finger)."""
    row = {k: None for k in CONTACTS.names}
    row.update(
        log_id=rec["log_id"],
        finger=rec["finger"] or default_finger,
        contact_detected=False,
        confidence=0.0,
        status="bad_input",
        message=rec.get("message") or "log could not be read",
    )
    return row


def _typed(row: dict[str, Any]) -> dict[str, Any]:
    out = {k: row.get(k) for k in CONTACTS.names}
    for k, v in out.items():
        if isinstance(v, float) and not np.isfinite(v):
            out[k] = None
    return out


def _trace_table(sub: pa.Table, finger: str, est: FingerEstimate) -> pa.Table:
    n = sub.num_rows
    tr = est.traces
    return pa.table(
        {
            "finger": pa.array([finger] * n, pa.string()),
            "t_s": sub.column("t_s"),
            "ta_nmm": sub.column("ta_nmm"),
            "theta_a_rad": sub.column("theta_a_rad"),
            "ka_nmm_per_rad": pa.array(tr["ka_nmm_per_rad"], pa.float64(), from_pandas=True),
            "residual_rad": pa.array(tr["residual_rad"], pa.float64()),
            "segment": pa.array(list(tr["segment"]), pa.string()),
        },
        schema=TRACES,
    )


def _result(
    rows: list[dict[str, Any]],
    out: Path,
    *,
    skipped: bool,
    elapsed: float,
    compute: float = 0.0,
) -> CommandResult:
    status = Counter(r["status"] for r in rows)
    detected = sum(bool(r["contact_detected"]) for r in rows)
    phal = Counter(r["phalanx"] for r in rows if r["contact_detected"] and r["phalanx"])
    n_bad = status.get("bad_input", 0)
    from softcontact.results import exit_code_for

    code = exit_code_for(len(rows) - n_bad, n_bad) if rows else 1
    lines = [
        f"estimate: {len(rows)} finger closings"
        + (" (up to date, nothing recomputed)" if skipped else f" in {elapsed:.2f} s"),
        f"  contact detected: {detected}/{len(rows)}",
        "  phalanx: " + (", ".join(f"{k} {v}" for k, v in sorted(phal.items())) or "-"),
        "  status: " + ", ".join(f"{k} {v}" for k, v in sorted(status.items())),
        f"  wrote {out / 'contacts.parquet'}",
    ]
    for r in rows:
        if r["status"] == "bad_input":
            lines.append(f"  {r['log_id']} [{r['finger']}]: {r['message']}")
    summary = {
        "out": str(out),
        "skipped": skipped,
        "n": len(rows),
        "contact_detected": detected,
        "status": dict(status),
        "phalanx": dict(phal),
        "elapsed_s": elapsed,
        "compute_s": compute,
        "contacts": [_typed(r) for r in rows],
    }
    return CommandResult(code, summary, "\n".join(lines))
