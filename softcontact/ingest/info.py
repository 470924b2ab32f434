"""``softcontact info LOG...``: what a motor log holds, in the manner of ``mcap info`` and
``ros2 bag info``, without writing anything.

For each log: its format; its columns (CSV), channels (MCAP) or files, compression and
topics (rosbag2); every finger id with the finger model it maps to (or why none), its
samples, rate, duration and the closings in it; the plausibility warnings and any
problem, exactly as ``ingest`` would write them to logs.parquet (the log is read by
:func:`softcontact.ingest.read_log`, so nothing here can disagree with ingest).
The closings are those ``estimate`` will cut the finger's log into
(:func:`softcontact.estimate.segment.closing_bounds`, the pipeline's
``estimate.closing_start_rad`` / ``closing_end_rad``), with their time spans.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from softcontact.results import CommandResult, exit_code_for

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = ["closing_spans", "log_info", "run_info"]


def closing_spans(samples: Any, cfg: PipelineConfig) -> list[tuple[float, float]]:
    """(t_start_s, t_end_s) of each closing ``estimate`` finds in one finger's samples."""
    from softcontact.estimate.segment import closing_bounds

    t = samples.column("t_s").to_numpy()
    bounds = closing_bounds(
        samples.column("theta_a_rad").to_numpy(),
        start_rad=cfg.estimate.closing_start_rad,
        end_rad=cfg.estimate.closing_end_rad,
    )
    return [(float(t[a]), float(t[b - 1])) for a, b in bounds if b > a]


def _layout(path: Path, fmt: str | None, cfg: PipelineConfig) -> dict[str, Any]:
    """The log's columns, channels or bag files (best effort: a fault leaves it empty; the
    reader's message says what is wrong)."""
    from softcontact.errors import ReaderError
    from softcontact.ingest.backends import rosbag2
    from softcontact.ingest.backends._mcap import scan_channels
    from softcontact.ingest.backends.csv_ import csv_columns

    try:
        if fmt == "rosbag2":
            info = rosbag2.bag_info(rosbag2.bag_root(path))  # type: ignore[arg-type]
            return {
                "files": [f.name for f in info.files],
                "storage": info.storage,
                "compression": f"{info.compression_mode} {info.compression_format}".strip()
                or "none",
                "topics": list(info.topics),
            }
        if fmt and fmt.startswith("mcap"):
            return {"channels": [c.describe() for c in scan_channels(path)]}
        if fmt == "csv":
            return {"columns": csv_columns(path, cfg)}
    except (ReaderError, OSError, ValueError):
        pass
    return {}


def log_info(path: Path, cfg: PipelineConfig) -> dict[str, Any]:
    """One log's description (the ``logs`` entries of ``info --json``)."""
    from softcontact.ingest import read_log

    lr = read_log(path, cfg)
    fingers = []
    for f in lr.fingers:
        model = cfg.model_for(f.finger) if f.finger is not None else None
        span = None if f.t_start_s is None else f.t_end_s - f.t_start_s  # type: ignore[operator]
        fingers.append(
            {
                "finger": f.finger,
                "model": model.name if model is not None else None,
                "status": f.status,
                "samples": f.n_samples,
                "rate_hz": f.rate_hz,
                "duration_s": span,
                "closings": closing_spans(f.samples, cfg) if f.samples is not None else None,
                "warnings": list(f.warnings),
                "message": f.message,
            }
        )
    return {
        "log_id": lr.log_id,
        "path": str(path),
        "format": lr.format,
        "status": lr.status,
        **_layout(path, lr.format, cfg),
        "fingers": fingers,
    }


def _text(entry: dict[str, Any]) -> list[str]:
    lines = [f"log:       {entry['log_id']}  ({entry['format'] or '-'}, {entry['path']})"]
    for key in ("files", "columns", "channels", "topics"):
        if entry.get(key):
            lines.append(f"{key + ':':<10} {', '.join(entry[key])}")
    if entry.get("compression"):
        lines.append(f"{'storage:':<10} {entry['storage']}, compression {entry['compression']}")
    lines.append(f"{'fingers:':<10} {len(entry['fingers'])}")
    for f in entry["fingers"]:
        if f["samples"]:
            rate = f"{f['rate_hz']:.4g} Hz" if f["rate_hz"] else "-"
            n_c = len(f["closings"] or [])
            detail = (
                f"{f['samples']} samples, {rate}, {f['duration_s']:.3f} s, "
                f"{n_c} closing{'s' if n_c != 1 else ''}"
            )
        else:
            detail = "not read"
        model = f"model {f['model']}" if f["model"] else "no model"
        lines.append(f"  {f['finger'] or '-':<16} {model:<18} {detail}  [{f['status']}]")
        message = f["message"].split(": ", 1)[-1] if f["message"] else ""
        for part in message.split("; ") if message else []:
            lines.append(f"      {part}")
    return lines


def run_info(paths: list[Path], cfg: PipelineConfig) -> CommandResult:
    """Describe every log named by ``paths`` (files, bag folders, folders searched as by
    ``ingest``). Exit code: ingest's rule (0 all readable, 3 some not, 1 none)."""
    from softcontact.ingest.commands import scan_logs

    logs, not_files = scan_logs(list(paths))
    entries = [log_info(p, cfg) for p in logs]
    n_bad = sum(e["status"] != "ok" for e in entries)
    code = exit_code_for(len(entries) - sum(e["status"] == "failed" for e in entries), n_bad)
    text: list[str] = []
    for e in entries:
        text += [*_text(e), ""]
    text += [f"not read: {line}" for line in not_files]
    summary = {"command": "info", "exit_code": code, "logs": entries, "not_read": not_files}
    return CommandResult(code, summary, "\n".join(text).rstrip("\n"))
