"""``softcontact watch``: a motor log read as it grows, its events printed as they happen.

Sources (:func:`batches`) yield the samples that arrived since the last call, as
``(finger, t_s, current_a, motor_position_rad)`` arrays per finger:

- **CSV** (a file, or ``-`` for stdin) is parsed line by line as it is appended, with the
  pipeline's ``[ingest.csv]`` columns, delimiter, decimal mark and units, ISO 8601 time
  included (a partial last line waits for its newline);
- **MCAP** files are read with ingest's own readers; while a file grows (``follow``) it is
  read again whenever its size changes and only the samples after the last one seen are
  passed on (a recording's file is re-read from the start, which is fine for the minutes a
  recorder's split file lasts; an unfinished file is read as far as ingest salvages it).

An encoder that wraps (``position_wrap_counts`` of ``[ingest.csv]`` or ``[ingest.mcap]``) is
unwrapped per finger as the samples arrive, as ingest unwraps a whole log.

:func:`run_watch` feeds every finger's samples, one at a time in the order they were
logged, to its own :class:`~softcontact.online.OnlineEstimator` and writes one line per
event.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import IO

import numpy as np

from softcontact.config import PipelineConfig
from softcontact.errors import ReaderError, UsageError
from softcontact.estimate.pooling import GainFit
from softcontact.ingest.backends import MCAP_MAGIC, backend_for, wrap_period_rad
from softcontact.ingest.backends.csv_ import _TIME_SCALE
from softcontact.online.estimator import OnlineEstimator
from softcontact.online.events import Event

__all__ = ["batches", "run_watch"]

Batch = list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]


class _CsvLines:
    """Incremental CSV rows → samples, with ``[ingest.csv]``'s names and units."""

    def __init__(self, name: str, cfg: PipelineConfig) -> None:
        c = cfg.ingest.csv
        self.name, self.cfg, self.c = name, cfg, c
        self.iso = c.time_unit == "iso8601"
        self.cols: dict[str, int] | None = None
        self.line = 0
        self.rest = b""
        self.last_t: dict[str, float] = {}
        scale_pos = {"rad": 1.0, "deg": math.pi / 180.0}.get(c.position_unit)
        if scale_pos is None:  # counts
            scale_pos = 2.0 * math.pi / cfg.actuator.counts_per_rev
        if c.position_side == "output":
            scale_pos *= cfg.actuator.gear_ratio
        t_scale = 1.0 if self.iso else _TIME_SCALE[c.time_unit]
        self.scale = (t_scale, 1e-3 if c.current_unit == "mA" else 1.0, scale_pos)

    def feed(self, data: bytes) -> Batch:
        lines = (self.rest + data).split(b"\n")
        self.rest = lines.pop()
        rows: dict[str, list[tuple[float, float, float]]] = {}
        for raw in lines:
            self.line += 1
            text = raw.decode("utf-8", "replace").strip().lstrip("\ufeff")
            if not text or (self.cols is None and text.startswith("#")):
                continue
            cells = [x.strip() for x in text.split(self.c.delimiter)]
            if self.cols is None:
                self._header(cells)
                continue
            finger, sample = self._row(cells)
            rows.setdefault(finger, []).append(sample)
        return [(f, *np.array(v, dtype=float).T) for f, v in rows.items()]

    def _header(self, cells: list[str]) -> None:
        c = self.c
        want = {"time": c.time_column, "current": c.current_column, "position": c.position_column}
        cols = {}
        for role, col in want.items():
            if col not in cells:
                raise ReaderError(f"{self.name}: line {self.line}: missing column {col!r}")
            cols[role] = cells.index(col)
        if c.finger_column in cells:
            cols["finger"] = cells.index(c.finger_column)
        self.cols = cols

    def _row(self, cells: list[str]) -> tuple[str, tuple[float, float, float]]:
        cols = self.cols
        assert cols is not None
        if len(cells) <= max(cols.values()):
            raise ReaderError(f"{self.name}: line {self.line}: too few fields ({len(cells)})")
        vals = []
        for role, k in zip(("time", "current", "position"), self.scale, strict=True):
            cell = cells[cols[role]]
            if role == "time" and self.iso:
                vals.append(self._iso(cell))
                continue
            try:
                v = float(cell.replace(self.c.decimal, ".") if self.c.decimal != "." else cell)
            except ValueError:
                col = getattr(self.c, f"{role}_column")
                raise ReaderError(
                    f"{self.name}: line {self.line}: column {col!r}: {cell[:40]!r} is not a number"
                ) from None
            vals.append(v * k)
        finger = cells[cols["finger"]] if "finger" in cols else self.cfg.finger.name
        if not vals[0] > self.last_t.get(finger, -math.inf):
            raise ReaderError(
                f"{self.name}: line {self.line}: time does not increase (finger {finger!r})"
            )
        self.last_t[finger] = vals[0]
        return finger, (vals[0], vals[1], vals[2])

    def _iso(self, cell: str) -> float:
        """An ISO 8601 time cell → seconds since the Unix epoch (no zone means UTC), as
        ingest reads it (to the microsecond)."""
        try:
            d = datetime.fromisoformat(cell)
        except ValueError:
            raise ReaderError(
                f"{self.name}: line {self.line}: column {self.c.time_column!r}: "
                f"{cell[:40]!r} is not an ISO 8601 time (ingest.csv.time_unit)"
            ) from None
        return (d if d.tzinfo else d.replace(tzinfo=UTC)).timestamp()


class _Unwrap:
    """Per-finger unwrapping of a wrapping encoder across batches (``period`` 0: none)."""

    def __init__(self, period_rad: float) -> None:
        self.period = period_rad
        self.last: dict[str, float] = {}

    def __call__(self, batch: Batch) -> Batch:
        if self.period <= 0:
            return batch
        out: Batch = []
        for f, t, c, p in batch:
            prev = self.last.get(f)
            u = np.unwrap(p if prev is None else np.r_[prev, p], period=self.period)
            u = u if prev is None else u[1:]
            if u.size:
                self.last[f] = float(u[-1])
            out.append((f, t, c, u))
        return out


def _csv_batches(stream: IO[bytes], name: str, cfg: PipelineConfig, follow: bool, poll_s: float):
    parser = _CsvLines(name, cfg)
    c = cfg.ingest.csv
    unwrap = _Unwrap(wrap_period_rad(c.position_wrap_counts, cfg, c.position_side))
    read = getattr(stream, "read1", stream.read)
    while True:
        data = read(1 << 16)
        if data:
            yield unwrap(parser.feed(data))
            continue
        if not follow:
            break
        time.sleep(poll_s)
    if parser.rest.strip():
        yield unwrap(parser.feed(b"\n"))


def _mcap_batches(path: Path, cfg: PipelineConfig, follow: bool, poll_s: float):
    seen: dict[str, float] = {}
    unwrap: _Unwrap | None = None
    size = -1
    while True:
        now = path.stat().st_size
        if now != size:
            size = now
            try:
                read = backend_for(path).read(path, cfg, path.stem)
            except ReaderError:
                if not follow:
                    raise
                read = None  # the recorder is mid-write: try again when it grew
            if read is not None:
                unwrap = unwrap or _Unwrap(read.position_period_rad)
                yield unwrap(_new_samples(read.table, seen))
        if not follow:
            return
        time.sleep(poll_s)


def _new_samples(table, seen: dict[str, float]) -> Batch:
    out: Batch = []
    fingers = table.column("finger").to_numpy(zero_copy_only=False)
    t = table.column("t_s").to_numpy()
    cur = table.column("current_a").to_numpy()
    pos = table.column("motor_position_rad").to_numpy()
    for f in dict.fromkeys(fingers.tolist()):
        m = (fingers == f) & (t > seen.get(f, -math.inf))
        if m.any():
            order = np.argsort(t[m], kind="stable")
            out.append((f, t[m][order], cur[m][order], pos[m][order]))
            seen[f] = float(t[m].max())
    return out


def batches(
    log: str, cfg: PipelineConfig, *, follow: bool, poll_s: float = 0.05
) -> Iterator[Batch]:
    """The samples of ``log`` (a path or ``-``) as they arrive (module docstring)."""
    if log == "-":
        # Reading stdin blocks until data come; its end is the end of the stream.
        yield from _csv_batches(sys.stdin.buffer, "-", cfg, follow=False, poll_s=poll_s)
        return
    path = Path(log)
    if not path.is_file():
        raise UsageError(f"{log}: no such file")
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(MCAP_MAGIC[:5]):
        yield from _mcap_batches(path, cfg, follow, poll_s)
        return
    with open(path, "rb") as f:
        yield from _csv_batches(f, str(path), cfg, follow, poll_s)


def _merged(batch: Batch) -> Iterator[tuple[str, float, float, float]]:
    """The samples of a batch one at a time, across fingers in time order."""
    rows = [
        (t, f, c, p)
        for f, ts, cs, ps in batch
        for t, c, p in zip(ts.tolist(), cs.tolist(), ps.tolist(), strict=True)
    ]
    rows.sort(key=lambda r: r[0])
    for t, f, c, p in rows:
        yield f, t, c, p


def run_watch(
    log: str,
    cfg: PipelineConfig,
    *,
    follow: bool,
    write: Callable[[Event], None],
    poll_s: float = 0.05,
    gains: dict[str, GainFit] | None = None,
) -> int:
    """Estimate every finger of ``log`` online and ``write`` each event; the number of
    events. Samples out of time order within a finger are a ReaderError naming the log.
    ``gains``: per finger, the gain an earlier run's closings shared (:class:`OnlineEstimator`)."""
    fingers: dict[str, OnlineEstimator | None] = {}
    n = 0
    for batch in batches(log, cfg, follow=follow, poll_s=poll_s):
        for f, t, c, p in _merged(batch):
            if f not in fingers:
                fingers[f] = _estimator(log, cfg, f, (gains or {}).get(f))
            est = fingers[f]
            if est is None:
                continue
            for ev in _guarded_update(log, est, t, c, p):
                write(ev)
                n += 1
    for est in fingers.values():
        for ev in est.finish() if est is not None else ():
            write(ev)
            n += 1
    return n


def _estimator(
    log: str, cfg: PipelineConfig, finger: str, gain: GainFit | None = None
) -> OnlineEstimator | None:
    """The estimator of a finger id, or None (with a warning) when no model maps it."""
    from softcontact.results import warn_stderr

    if cfg.model_for(finger) is None:
        warn_stderr(f"{log}: finger {finger!r} not estimated: {cfg.unmapped_reason(finger)}")
        return None
    return OnlineEstimator(cfg, finger=finger, gain=gain)


def _guarded_update(log: str, est: OnlineEstimator, t: float, c: float, p: float) -> list[Event]:
    from softcontact.errors import InputError

    try:
        return est.update(t, c, p)
    except InputError as exc:
        raise ReaderError(f"{log}: finger {est.finger!r}: {exc}") from None
