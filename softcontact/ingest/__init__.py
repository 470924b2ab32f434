"""Ingest: any motor log in (docs/formats.md), a clean actuation table out (docs/model.md §2).

Layers, each usable alone:

1. :mod:`softcontact.ingest.backends` — one reader per format (CSV, MCAP ROS 2 JointState,
   MCAP JSON), each returning the canonical table :data:`softcontact.schema.CANONICAL`;
2. :mod:`softcontact.ingest.validate` — checks every format passes (finite values, strictly
   increasing time, gaps, enough samples);
3. :mod:`softcontact.signal.actuation` — filtering, friction compensation, rest zero → the
   :data:`softcontact.schema.SAMPLES` columns;
4. :mod:`softcontact.ingest.commands` — ``softcontact ingest``: many files, logs.parquet, the
   per-log samples dataset, the manifest, reruns.

:func:`read_log` runs 1–3 on one file and never raises for a bad file: it returns a
:class:`LogRead` with a status per finger. :func:`load_log` is the short form for callers that
want tables (calibrate, benchmarks).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from softcontact.errors import InputError, ReaderError
from softcontact.ingest.plausible import plausibility_warnings
from softcontact.schema import SAMPLES

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    import pandas as pd

    from softcontact.config import PipelineConfig
    from softcontact.ingest.backends import ReadResult
    from softcontact.ingest.validate import CleanSamples

__all__ = ["FingerRead", "LogRead", "load_log", "read_log"]


@dataclass(frozen=True)
class FingerRead:
    """One finger of one log: its status, message and (unless failed) its SAMPLES table."""

    finger: str | None
    status: str  # ok | partial | failed | unmapped (no finger model: not read further)
    message: str  # one line, naming the file; "" when ok
    samples: pa.Table | None  # schema SAMPLES
    n_samples: int = 0
    rate_hz: float | None = None
    t_start_s: float | None = None
    t_end_s: float | None = None
    #: Plausibility warnings (:mod:`softcontact.ingest.plausible`), also in ``message``;
    #: they do not change the status.
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class LogRead:
    """One log file after reading, validation and signal conditioning."""

    path: Path
    log_id: str
    format: str | None
    fingers: tuple[FingerRead, ...]

    @property
    def status(self) -> str:
        """``ok`` when every finger is ok, ``failed`` when all failed, else ``partial``
        (names without a finger model do not count)."""
        states = {f.status for f in self.fingers} - {"unmapped"} or {"failed"}
        if states == {"ok"}:
            return "ok"
        if states == {"failed"}:
            return "failed"
        return "partial"


def _failed(path: Path, log_id: str, fmt: str | None, message: str) -> LogRead:
    return LogRead(path, log_id, fmt, (FingerRead(None, "failed", message, None),))


def _id_columns(read: ReadResult, finger: str, n: int) -> list:
    """The ``log_id`` and ``finger`` columns of one finger's ``n`` samples. The read's own
    columns are constant when it holds one finger: a slice of them costs nothing."""
    from softcontact.ingest.backends import repeat_string

    log_ids = read.table.column("log_id").slice(0, n)
    if read.single_finger is not None:
        return [log_ids, read.table.column("finger").slice(0, n)]
    return [log_ids, repeat_string(finger, n)]


def _samples_table(ids: list, t, cur, pos, derived: dict[str, np.ndarray]) -> pa.Table:
    return pa.Table.from_arrays(
        [
            *ids,
            pa.array(t),
            pa.array(cur),
            pa.array(pos),
            pa.array(derived["ta_nmm"]),
            pa.array(derived["theta_a_rad"]),
            pa.array(derived["theta_a_velocity_rad_s"]),
            pa.array(derived["direction"].astype(np.int8, copy=False)),
        ],
        schema=SAMPLES,
    )


def _split_fingers(read: ReadResult) -> tuple[list[str], Iterator[tuple]]:
    """The finger ids of a read, and per finger ``(name, t, current, position, source)``.

    One dictionary encoding and one stable sort for all fingers: the cost is linear in the
    rows whatever the number of fingers (filtering once per finger was quadratic)."""
    table = read.table
    cols = [table.column(c).to_numpy() for c in ("t_s", "current_a", "motor_position_rad")]
    if read.single_finger is not None:
        return [read.single_finger], iter([(read.single_finger, *cols, read.source_index)])
    enc = pc.dictionary_encode(table.column("finger"), null_encoding="encode").combine_chunks()
    names = enc.dictionary.to_pylist()
    if len(names) <= 1:
        return names, iter([(n, *cols, read.source_index) for n in names])
    codes = enc.indices.to_numpy(zero_copy_only=False)
    src_all = read.index()
    if bool(np.all(codes[1:] >= codes[:-1])):
        # Already one block per finger (the MCAP readers assemble it so): slices, no sort.
        bounds = np.searchsorted(codes, np.arange(len(names) + 1))

        def each() -> Iterator[tuple]:
            for k, name in enumerate(names):
                sl = slice(int(bounds[k]), int(bounds[k + 1]))
                yield (name, *(c[sl] for c in cols), src_all[sl])

        return names, each()
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(len(names) + 1))

    def each() -> Iterator[tuple]:
        for k, name in enumerate(names):
            idx = order[bounds[k] : bounds[k + 1]]
            yield (name, *(c[idx] for c in cols), src_all[idx])

    return names, each()


def _derived(clean: CleanSamples, cfg: PipelineConfig) -> dict[str, np.ndarray]:
    """The SAMPLES columns of validated samples, all finite (or InputError: never ``ok``)."""
    from softcontact.signal.actuation import actuation_arrays

    with np.errstate(all="ignore"):
        derived = actuation_arrays(
            clean.t_s,
            clean.current_a,
            clean.motor_position_rad,
            cfg,
            median_step_s=clean.median_step_s,
        )
    for name in ("ta_nmm", "theta_a_rad", "theta_a_velocity_rad_s"):
        finite = np.isfinite(derived[name])
        if not finite.all():
            raise InputError(
                f"{name} is not finite after conversion ({int((~finite).sum())} samples, first "
                f"at sample {int(np.argmin(finite)) + 1}); check the actuator settings"
            )
    return derived


def _read_finger(
    name: str, cols: tuple, read: ReadResult, cfg: PipelineConfig, prefix: str
) -> FingerRead:
    """One finger of a read (``cols``: time, current, position, source index): validated,
    unwrapped, checked for plausibility and conditioned under its own model ``cfg``."""
    from softcontact.ingest.validate import CURRENT_LIMIT_FACTOR, validate_finger

    file_problems = list(read.problems)
    try:
        clean = validate_finger(
            *cols,
            unit=read.unit,
            min_samples=cfg.ingest.min_samples,
            max_gap_s=cfg.ingest.max_gap_s,
            max_abs_current_a=CURRENT_LIMIT_FACTOR * cfg.actuator.current_limit_a,
        )
        if read.position_period_rad > 0:
            unwrapped = np.unwrap(clean.motor_position_rad, period=read.position_period_rad)
            clean = replace(clean, motor_position_rad=unwrapped)
        derived = _derived(clean, cfg)
    except (ReaderError, InputError) as exc:
        detail = "; ".join([str(exc), *file_problems])
        return FingerRead(name, "failed", prefix + detail, None)
    problems = file_problems + list(clean.problems)
    t = clean.t_s
    step = clean.median_step_s
    warned = plausibility_warnings(
        t, clean.current_a, clean.motor_position_rad, cfg, read.format, step_s=step
    )
    notes = problems + list(warned)
    ids = _id_columns(read, name, len(t))
    samples = _samples_table(ids, t, clean.current_a, clean.motor_position_rad, derived)
    return FingerRead(
        name,
        "partial" if problems else "ok",
        prefix + "; ".join(notes) if notes else "",
        samples,
        n_samples=len(t),
        rate_hz=float(1.0 / step) if step is not None else None,
        t_start_s=float(t[0]),
        t_end_s=float(t[-1]),
        warnings=warned,
    )


def read_log(
    path: str | Path,
    cfg: PipelineConfig,
    *,
    log_id: str | None = None,
    on_read: Callable[[], object] | None = None,
) -> LogRead:
    """Read one motor log (any format) into per-finger SAMPLES tables.

    Parameters
    ----------
    path : str or Path
        A CSV or MCAP file (never modified).
    cfg : PipelineConfig
        The pipeline (column names, units, topics, filter and rest settings, actuator).
    log_id : str, optional
        Defaults to the file name without its extension.
    on_read : callable, optional
        Called once the file has been read, before validation and filtering (ingest
        starts hashing the file then: the reader no longer needs the second core).

    Returns
    -------
    LogRead
        Never raises for a bad file: faults become ``failed``/``partial`` statuses with
        one-line messages naming the file, the row or message, and what is wrong.
    """
    from softcontact.ingest.backends import backend_for
    from softcontact.ingest.backends.rosbag2 import log_id_of

    path = Path(path)
    log_id = log_id_of(path) if log_id is None else log_id
    try:
        backend = backend_for(path)
        # Unit conversions may overflow on absurd values: they become inf, and validation
        # drops them as rows (no numpy warning reaches the user).
        with np.errstate(over="ignore", invalid="ignore"):
            read = backend.read(path, cfg, log_id)
    except ReaderError as exc:
        return _failed(path, log_id, None, " ".join(str(exc).split()))
    if on_read is not None:
        on_read()
    results: list[FingerRead] = []
    names, fingers = _split_fingers(read)
    for name, t, cur, pos, src in fingers:
        prefix = f"{path}: " if len(names) == 1 else f"{path}: finger {name!r}: "
        model = cfg.model_for(name)
        if model is None:
            reason = cfg.unmapped_reason(name)
            results.append(FingerRead(name, "unmapped", f"{prefix}not estimated: {reason}", None))
            continue
        fcfg = cfg if model is cfg.finger else cfg.replace(finger=model)
        results.append(_read_finger(name, (t, cur, pos, src), read, fcfg, prefix))
    if not results:
        return _failed(path, log_id, read.format, f"{path}: no samples")
    return LogRead(path, log_id, read.format, tuple(results))


def load_log(
    path: str | Path, cfg: PipelineConfig, *, strict: bool = False
) -> dict[str, pd.DataFrame]:
    """Read one motor log into ``{finger: SAMPLES DataFrame}`` (for calibrate, benchmarks).

    Parameters
    ----------
    path : str or Path
        A CSV or MCAP motor log.
    cfg : PipelineConfig
    strict : bool
        Raise on any problem (partial or failed finger) instead of returning what is usable.

    Raises
    ------
    ReaderError
        No finger could be read (or, with ``strict``, any problem), with the log's message.
    """
    lr = read_log(path, cfg)
    bad = [f.message for f in lr.fingers if f.status != "ok"]
    usable = {f.finger: f.samples.to_pandas() for f in lr.fingers if f.samples is not None}
    if not usable or (strict and bad):
        raise ReaderError(bad[0] if bad else f"{path}: no samples")
    return usable  # type: ignore[return-value]
