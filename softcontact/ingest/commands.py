"""``softcontact ingest``: motor logs in, OUT/samples/ and OUT/logs.parquet out.

Inputs are files and folders; folders are searched recursively for ``*.csv`` and ``*.mcap``
(case-insensitive; hidden files and folders skipped; sorted). A file given by name is read
whatever its extension (MCAP by its magic, anything else as CSV). Only regular files are
read: FIFOs, sockets and devices are listed (``not_read``) and skipped, never opened.
``log_id`` is the file name without its extension; a second file with the same ``log_id``
fails, naming the first.

Outputs (schemas in :mod:`softcontact.schema`):

* ``OUT/samples/<partition>/part-0.parquet`` — SAMPLES, every finger of the log, with the
  log id as a string column (the folder is :func:`softcontact.io.stagefolder.partition_name`
  of the id);
* ``OUT/logs.parquet`` — LOGS, one row per log and finger (a log that failed as a whole has
  one row with a null finger);
* ``OUT/manifest.json`` — the stage folder's manifest, with the ingest-stage settings
  (:mod:`softcontact.ingest.settings`) that ``estimate`` checks its pipeline against.

The whole OUT folder is built in a staging folder beside it and swapped in at the end, under
the folder's lock (:mod:`softcontact.io.stagefolder`): an interrupted run leaves OUT as it
was. OUT must be new, empty, or an earlier ingest output. Inputs are only read.

Reruns: a log whose bytes (sha256) and pipeline (``cfg.digest``) are unchanged since the
output in OUT is not read again (its partition is hard-linked into the new output) unless
``force``. OUT always describes exactly the logs of the latest run: logs no longer given are
dropped, so that ``estimate`` never mixes in logs the user did not ask for.

Exit codes (:func:`softcontact.results.exit_code_for`): 0 every log read, 3 some failed or
partial (the rest are written), 1 none readable, 2 usage errors (raised as UsageError).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from softcontact.errors import UsageError
from softcontact.ingest.backends import special_kind
from softcontact.ingest.backends.rosbag2 import METADATA, bag_root, bag_sha256, log_id_of
from softcontact.ingest.settings import ingest_settings, settings_digest
from softcontact.io.samplesfile import write_samples
from softcontact.io.stagefolder import (
    check_ours,
    clean_stale,
    folder_lock,
    partition_name,
    staged,
    write_manifest,
)
from softcontact.parallel import SERIAL, Workers, run_each
from softcontact.results import CommandResult, exit_code_for, warn_stderr
from softcontact.schema import LOGS

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig
    from softcontact.ingest import LogRead
    from softcontact.progress import Progress

__all__ = [
    "STAGE",
    "IngestDone",
    "IngestTask",
    "discover_logs",
    "ingest_log",
    "run_ingest",
    "scan_logs",
    "sha256_file",
]

STAGE = "ingest"

_SUFFIXES = (".csv", ".mcap")


#: Ground-truth files of docs/formats.md (and the simulator's truth), never motor logs: a folder
#: scan passes over them, so ``softcontact run sample_logs`` reads only the logs.
_NOT_LOGS = frozenset({"labels.csv", "truth.csv"})


def discover_logs(paths: list[Path]) -> list[Path]:
    """The log files named by ``paths`` (see :func:`scan_logs`, whose skipped entries are
    dropped here)."""
    return scan_logs(paths)[0]


def scan_logs(paths: list[Path]) -> tuple[list[Path], list[str]]:
    """The log files named by ``paths`` (files as given, folders searched recursively;
    a folder scan skips ``labels.csv`` and ``truth.csv``), and one message per entry skipped
    because it is not a regular file (a FIFO, socket or device is never opened). An entry
    that cannot be followed (a symlink loop, a dangling link) is kept: it fails alone.

    Raises
    ------
    UsageError
        A path does not exist, or no log file was found.
    """
    found: list[Path] = []
    skipped: list[str] = []
    seen: set[Path] = set()
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise UsageError(f"{p}: no such file or folder")
        bag = bag_root(p)
        if bag is not None:
            items = [bag]
        elif p.is_dir():
            batch = []
            for root, dirs, files in os.walk(p):
                dirs[:] = sorted(d for d in dirs if not d.startswith("."))
                if METADATA in files:  # a rosbag2 recording: one log, its files inside
                    batch.append(Path(root))
                    dirs[:] = []
                    continue
                for name in files:
                    if (
                        not name.startswith(".")
                        and name.lower().endswith(_SUFFIXES)
                        and name.lower() not in _NOT_LOGS
                    ):
                        batch.append(Path(root) / name)
            items = sorted(batch)
        else:
            items = [p]
        for item in items:
            try:
                kind = "" if bag_root(item) else special_kind(os.stat(item).st_mode)
            except OSError:
                kind = ""  # a loop or dangling link: read_log names the fault
            if kind:
                skipped.append(f"{item}: {kind}, not a regular file; skipped")
                continue
            try:
                key = item.resolve()
            except (OSError, RuntimeError):  # symlink loop
                key = item.absolute()
            if key not in seen:
                seen.add(key)
                found.append(item)
    if not found:
        shown = ", ".join(str(p) for p in paths[:3])
        extra = f" ({skipped[0]})" if skipped else ""
        raise UsageError(f"no *.csv or *.mcap log files found in {shown}{extra}")
    return found, skipped


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes (read in 1 MiB blocks); of a rosbag2 folder, over its
    files."""
    if bag_root(path) is not None:
        return bag_sha256(path)
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def _check_inputs(out: Path, inputs: list[Path]) -> None:
    out_r = out.resolve()
    for p in inputs:
        pr = Path(p).resolve()
        if pr == out_r or out_r in pr.parents:
            raise UsageError(f"{out}: the output folder would replace input {p}")


def _previous(out: Path, warn: Callable[[str], None]) -> dict[str, list[dict[str, Any]]]:
    f = out / "logs.parquet"
    if not f.exists():
        return {}
    try:
        rows = pq.read_table(f).to_pylist()
    except (pa.ArrowException, OSError, ValueError) as exc:
        warn(f"{f}: unreadable ({' '.join(str(exc).split())[:80]}); every log is read again")
        return {}
    prev: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        prev.setdefault(str(r.get("log_id")), []).append(r)
    return prev


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _rows_for(lr: LogRead, source: str, sha: str, digest: str) -> list[dict[str, Any]]:
    return [
        {
            "log_id": lr.log_id,
            "finger": f.finger,
            "source_path": source,
            "format": lr.format,
            "sha256": sha,
            "pipeline_digest": digest,
            "n_samples": int(f.n_samples),
            "rate_hz": f.rate_hz,
            "t_start_s": f.t_start_s,
            "t_end_s": f.t_end_s,
            "status": f.status,
            "message": f.message,
        }
        for f in lr.fingers
    ]


def _log_status(rows: list[dict[str, Any]]) -> str:
    states = {r["status"] for r in rows} - {"unmapped"} or {"failed"}
    if states == {"ok"}:
        return "ok"
    if states == {"failed"}:
        return "failed"
    return "partial"


def run_ingest(
    paths: list[Path],
    cfg: PipelineConfig,
    out: Path,
    *,
    force: bool,
    progress: Progress,
    warn: Callable[[str], None] | None = None,
    wait: bool = False,
    workers: Workers = SERIAL,
) -> CommandResult:
    """Ingest motor logs into ``out`` (see the module docstring).

    Parameters
    ----------
    paths : list of Path
        Log files and folders.
    cfg : PipelineConfig
        The pipeline; ``cfg.digest`` keys reruns.
    out : Path
        Output folder (created, or replaced whole if it is an earlier ingest output).
    force : bool
        Read every log even when its bytes and the pipeline are unchanged.
    progress : Progress
        Receives one step per log.
    warn : callable, optional
        Where the one-line message of each bad log goes (default: stderr).
    wait : bool
        Wait for another softcontact writing ``out`` instead of failing.
    workers : Workers
        Where the logs are read (:mod:`softcontact.parallel`); the output is the same.

    Returns
    -------
    CommandResult
        ``summary``: ``out``, ``counts`` and per-log ``logs`` entries (log_id, path, format,
        status, skipped, samples, fingers with status/samples/message); ``text``: a table.

    Raises
    ------
    UsageError
        No paths, a missing path, no log found, or OUT overlapping an input.
    OutputError
        OUT exists but is not an ingest output, another process is writing it, or it
        cannot be written.
    """
    warn = warn or warn_stderr
    if not paths:
        raise UsageError("no log files or folders given")
    out = Path(out)
    logs, not_files = scan_logs(list(paths))
    for line in not_files:
        warn(line)
    _check_inputs(out, list(paths))
    digest = cfg.digest or hashlib.sha256(repr(cfg).encode()).hexdigest()
    settings = ingest_settings(cfg)
    with folder_lock(out, wait=wait, notify=warn):
        check_ours(out, STAGE)
        clean_stale(out.parent)
        previous = {} if force else _previous(out, warn)
        with staged(out) as stage:
            rows, entries = _ingest_all(
                logs, cfg, digest, previous, out, stage, progress, warn, workers
            )
            pq.write_table(pa.Table.from_pylist(rows, schema=LOGS), stage / "logs.parquet")
            write_manifest(
                stage,
                stage=STAGE,
                cfg=cfg,
                inputs=[str(p) for p in paths],
                ingest_settings=settings,
                ingest_settings_digest=settings_digest(settings),
            )
    counts = {s: sum(e["status"] == s for e in entries) for s in ("ok", "partial", "failed")}
    counts["skipped"] = sum(e["skipped"] for e in entries)
    n_ok = counts["ok"] + counts["partial"]
    n_bad = counts["partial"] + counts["failed"]
    code = exit_code_for(n_ok, n_bad)
    summary = {
        "command": "ingest",
        "out": str(out),
        "exit_code": code,
        "counts": counts,
        "samples": sum(e["samples"] for e in entries),
        "logs": entries,
        "not_read": not_files,
    }
    listed = [f"not read: {line}" for line in not_files]
    return CommandResult(code, summary, "\n".join([_text(entries, counts, out), *listed]))


@dataclass(frozen=True)
class IngestTask:
    """One log to ingest into ``samples_dir`` (the staging folder's ``samples``); ``old``
    its LOGS rows in the previous output ``out`` (for reuse), ``duplicate`` the message
    when its log_id is already taken."""

    path: Path
    log_id: str
    cfg: PipelineConfig
    digest: str
    old: list[dict[str, Any]] | None
    out: Path
    samples_dir: Path
    duplicate: str = ""


@dataclass(frozen=True)
class IngestDone:
    """What ingesting one log gave: its LOGS rows and whether its old output was reused."""

    rows: list[dict[str, Any]]
    skipped: bool


def ingest_log(task: IngestTask) -> IngestDone:
    """The unit of work of ingest, the same in-process, on a pool or on Dask: read one log
    and write its partition into the staging folder."""
    if task.duplicate:
        return IngestDone(
            [_bare_row(task.log_id, str(task.path), "", task.digest, task.duplicate)], False
        )
    rows, skipped = _ingest_one(
        task.path, task.log_id, task.cfg, task.digest, task.old, task.out, task.samples_dir
    )
    return IngestDone(rows, skipped)


def _ingest_crashed(task: IngestTask, reason: str) -> IngestDone:
    """The result of a log whose worker failed: nothing of it is kept in the staging."""
    shutil.rmtree(task.samples_dir / partition_name(task.log_id), ignore_errors=True)
    msg = f"{task.path}: {reason}; log not ingested"
    return IngestDone([_bare_row(task.log_id, str(task.path), "", task.digest, msg)], False)


def _ingest_all(
    logs: list[Path],
    cfg: PipelineConfig,
    digest: str,
    previous: dict[str, list[dict[str, Any]]],
    out: Path,
    stage: Path,
    progress: Progress,
    warn: Callable[[str], None],
    workers: Workers,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Every log into ``stage/samples``: its LOGS rows and its summary entry."""
    rows: list[dict[str, Any]] = []
    entries: list[dict[str, Any]] = []
    first_path: dict[str, Path] = {}
    samples_dir = stage / "samples"
    samples_dir.mkdir()
    tasks = []
    for path in logs:
        log_id = log_id_of(path)
        dup = ""
        if log_id in first_path:
            dup = f"{path}: duplicate log_id {log_id!r} (already used by {first_path[log_id]})"
        else:
            first_path[log_id] = path
        old = None if dup else previous.get(log_id)
        tasks.append(IngestTask(path, log_id, cfg, digest, old, out, samples_dir, dup))
    with contextlib.closing(run_each(ingest_log, tasks, workers, _ingest_crashed)) as done:
        for task, res in zip(
            tasks, progress.track(done, total=len(tasks), description="ingest"), strict=True
        ):
            for r in res.rows:
                if r["message"]:
                    warn(r["message"])
            rows.extend(res.rows)
            entries.append(_entry(task.log_id, str(task.path), res.rows, res.skipped))
    return rows, entries


def _entry(log_id: str, source: str, log_rows: list[dict[str, Any]], skipped: bool) -> dict:
    return {
        "log_id": log_id,
        "path": source,
        "format": log_rows[0]["format"],
        "status": _log_status(log_rows),
        "skipped": skipped,
        "samples": sum(int(r["n_samples"] or 0) for r in log_rows),
        "fingers": [
            {
                "finger": r["finger"],
                "status": r["status"],
                "samples": int(r["n_samples"] or 0),
                "rate_hz": r["rate_hz"],
                "message": r["message"],
            }
            for r in log_rows
        ],
    }


def _ingest_one(
    path: Path,
    log_id: str,
    cfg: PipelineConfig,
    digest: str,
    old: list[dict[str, Any]] | None,
    out: Path,
    samples_dir: Path,
) -> tuple[list[dict[str, Any]], bool]:
    """One log: reuse its earlier output when bytes and pipeline are unchanged, else read it
    and write its partition into the staging folder. Returns its LOGS rows and whether it
    was reused."""
    from softcontact.ingest import read_log

    source = str(path)
    part = Path(partition_name(log_id)) / "part-0.parquet"
    try:
        if old is None:
            return _read_hashed(path, log_id, cfg, samples_dir / part, source, digest), False
        sha = sha256_file(path)
    except OSError as exc:
        return [_bare_row(log_id, source, "", digest, _unreadable(path, exc))], False
    failed_before = _log_status(old) == "failed"
    if all(r["sha256"] == sha and r["pipeline_digest"] == digest for r in old) and (
        failed_before or (out / "samples" / part).is_file()
    ):
        if not failed_before:
            _link_or_copy(out / "samples" / part, samples_dir / part)
        return [{**r, "source_path": source} for r in old], True
    lr = read_log(path, cfg, log_id=log_id)
    failed = _write_samples(lr, samples_dir / part, path, source, digest)
    return [{**failed, "sha256": sha}] if failed else _rows_for(lr, source, sha, digest), False


_HASHER: tuple[int, ThreadPoolExecutor] | None = None


def _hasher() -> ThreadPoolExecutor:
    """This process's hashing threads, started on first use and kept (a thread started
    per log cost about 0.3 ms of a small log's 5 ms ingest): one while logs are read one
    after another, more only for logs read at once in threads (a Dask worker's). Keyed by
    pid: a forked child has the parent's executor but not its threads, so it starts its
    own."""
    global _HASHER
    if _HASHER is None or _HASHER[0] != os.getpid():
        pool = ThreadPoolExecutor(os.cpu_count() or 1, thread_name_prefix="softcontact-sha256")
        _HASHER = (os.getpid(), pool)
    return _HASHER[1]


def _read_hashed(
    path: Path, log_id: str, cfg: PipelineConfig, dest: Path, source: str, digest: str
) -> list[dict[str, Any]]:
    """Read the log and write its samples, hashing the file's bytes meanwhile in another
    thread, from the moment the file is read (hashlib and pyarrow's parquet writer release
    the GIL; filtering and the writer leave the second core mostly idle, where the CSV
    reader would compete for both); the log's LOGS rows. Raises OSError when the file
    cannot be hashed (then nothing of it is kept)."""
    from softcontact.ingest import read_log

    hashing: list[Future] = []

    def start() -> None:
        hashing.append(_hasher().submit(sha256_file, path))

    try:
        lr = read_log(path, cfg, log_id=log_id, on_read=start)
        if not hashing:  # the file could not be read: its row still names its bytes
            start()
        failed = _write_samples(lr, dest, path, source, digest)
    finally:
        if hashing:  # the hash ends before this returns, as it did with its own thread
            hashing[0].exception()
    try:
        sha = hashing[0].result()
    except OSError:
        shutil.rmtree(dest.parent, ignore_errors=True)
        raise
    return [{**failed, "sha256": sha}] if failed else _rows_for(lr, source, sha, digest)


def _unreadable(path: Path, exc: OSError) -> str:
    return f"{path}: cannot read ({exc.strerror})"


def _write_samples(
    lr: LogRead, dest: Path, path: Path, source: str, digest: str
) -> dict[str, Any] | None:
    """Write the log's SAMPLES partition to ``dest``; None, or the failed log's row (without
    its hash) when it cannot be written (nothing half-written is kept)."""
    tables = [f.samples for f in lr.fingers if f.samples is not None]
    if not tables:
        return None
    try:
        dest.parent.mkdir(parents=True)
        write_samples(tables, dest)
    except OSError as exc:  # e.g. a log_id too long for a folder name
        shutil.rmtree(dest.parent, ignore_errors=True)
        msg = f"{path}: cannot write its samples ({exc.strerror or exc}); log not ingested"
        return _bare_row(lr.log_id, source, "", digest, msg)
    return None


def _bare_row(log_id: str, source: str, sha: str, digest: str, msg: str) -> dict[str, Any]:
    return {
        "log_id": log_id,
        "finger": None,
        "source_path": source,
        "format": None,
        "sha256": sha,
        "pipeline_digest": digest,
        "n_samples": 0,
        "rate_hz": None,
        "t_start_s": None,
        "t_end_s": None,
        "status": "failed",
        "message": msg,
    }


def _text(entries: list[dict[str, Any]], counts: dict[str, int], out: Path) -> str:
    lines = [f"{'log_id':<24} {'format':<10} {'fingers':>7} {'samples':>10}  status"]
    for e in entries[:200]:
        status = e["status"] + (" (unchanged)" if e["skipped"] else "")
        lines.append(
            f"{e['log_id'][:24]:<24} {(e['format'] or '-'):<10} {len(e['fingers']):>7} "
            f"{e['samples']:>10}  {status}"
        )
    if len(entries) > 200:
        lines.append(f"... and {len(entries) - 200} more logs")
    lines.append(
        f"{len(entries)} logs: {counts['ok']} ok, {counts['partial']} partial, "
        f"{counts['failed']} failed ({counts['skipped']} unchanged) -> {out}"
    )
    return "\n".join(lines)
