"""The Python API a notebook needs, re-exported lazily by :mod:`softcontact`.

- :func:`load_pipeline` — the pipeline file (the shipped one by default);
- :func:`read_log` — one motor log → ``{finger: DataFrame}`` of the SAMPLES columns;
- :func:`estimate_closing` — one finger's DataFrame → a :class:`ClosingEstimate`;
- :func:`estimate_logs` — log files or folders → a DataFrame of contacts (the columns of
  ``contacts.parquet``), without writing anything.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softcontact.config import PipelineConfig, load_pipeline
from softcontact.estimate.detect import EstimatorContext, FingerEstimate

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["ClosingEstimate", "estimate_closing", "estimate_logs", "load_pipeline", "read_log"]


@dataclass
class ClosingEstimate(FingerEstimate):
    """One finger closing's estimate: the columns of ``contacts.parquet`` (docs/formats.md)
    as attributes, and the per-sample ``traces``."""

    def to_dict(self) -> dict[str, Any]:
        """The estimate's columns (without the traces)."""
        return self.row()


def _pipeline(pipeline: PipelineConfig | str | Path | None) -> PipelineConfig:
    if isinstance(pipeline, PipelineConfig):
        return pipeline
    return load_pipeline(pipeline)


@functools.lru_cache(maxsize=4)
def _context(cfg: PipelineConfig) -> EstimatorContext:
    return EstimatorContext.from_pipeline(cfg)


def read_log(
    path: str | Path, pipeline: PipelineConfig | str | Path | None = None
) -> dict[str, pd.DataFrame]:
    """Read one motor log (CSV or MCAP) into ``{finger: DataFrame}`` with the SAMPLES
    columns (``log_id``, ``finger``, ``t_s``, raw current and position, T_a, θ_a, ...).

    Raises ReaderError (one line naming the file and the fault) when no finger is usable.
    """
    from softcontact.ingest import load_log

    return load_log(path, _pipeline(pipeline))


def estimate_closing(
    df: pd.DataFrame, pipeline: PipelineConfig | str | Path | None = None
) -> ClosingEstimate:
    """Estimate contact, phalanx and position from one finger's samples (a DataFrame of
    :func:`read_log`, or any table with its columns)."""
    from softcontact.estimate.commands import estimate_table

    est = estimate_table(df, _context(_pipeline(pipeline)))
    return ClosingEstimate(**est.__dict__)


def estimate_logs(
    paths: str | Path | Iterable[str | Path],
    pipeline: PipelineConfig | str | Path | None = None,
) -> pd.DataFrame:
    """Estimate every finger of every log in ``paths`` (files, or folders searched
    recursively as ``ingest`` does) into a DataFrame with the columns of
    ``contacts.parquet``, one row per closing, classified under the friction prior learned
    from all of them as ``estimate`` does (docs/model.md §9.3); a log that cannot be read
    gets status ``bad_input``."""
    import pyarrow as pa

    from softcontact.estimate.commands import (
        bad_input_row,
        estimate_closings,
        pool_run,
        typed_row,
    )
    from softcontact.ingest import read_log as read_one
    from softcontact.ingest.commands import discover_logs
    from softcontact.schema import CONTACTS

    cfg = _pipeline(pipeline)
    ctx = _context(cfg)
    items = [paths] if isinstance(paths, str | Path) else list(paths)
    rows, bases = [], []
    for path in discover_logs([Path(p) for p in items]):
        lr = read_one(path, cfg)
        for f in lr.fingers:
            rec = {"log_id": lr.log_id, "finger": f.finger, "message": f.message}
            if f.samples is None:
                rows.append(bad_input_row(rec, cfg.finger.name))
                bases.append(None)
                continue
            for c in estimate_closings(f.samples, ctx):
                rows.append({"log_id": lr.log_id, "finger": f.finger, **c.row()})
                bases.append(c.estimate.basis)
    pool_run(rows, bases, cfg, context=lambda _finger: ctx)
    table = pa.Table.from_pylist([typed_row(r) for r in rows], schema=CONTACTS)
    return table.to_pandas()
