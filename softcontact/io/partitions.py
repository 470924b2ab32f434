"""Per-log parquet folders: ``ROOT/<partition name>/part-0.parquet``.

The folder name is :func:`softcontact.io.stagefolder.partition_name` of the log id; every
file also holds the id as its ``log_id`` string column (the folder name of a long id is
bounded and cannot be decoded), so ``pandas.read_parquet(ROOT)`` reads every log with its
id as a string.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from softcontact.errors import InputError
from softcontact.io.stagefolder import atomic_file, partition_name

__all__ = ["partition_dir", "read_partition", "write_partition"]


def partition_dir(root: str | Path, log_id: str) -> Path:
    """The folder of one log's partition."""
    return Path(root) / partition_name(log_id)


def write_partition(root: str | Path, log_id: str, table: pa.Table) -> Path:
    """Write one log's table atomically as ``part-0.parquet`` of its partition.

    Only the string columns (ids, labels) are dictionary-encoded and only time has column
    statistics: nothing filters on the others, and both halve the write time.
    """
    path = partition_dir(root, log_id) / "part-0.parquet"
    strings = [f.name for f in table.schema if pa.types.is_string(f.type)]
    stats = ["t_s"] if "t_s" in table.schema.names else False
    with atomic_file(path) as tmp:
        pq.write_table(
            table, tmp, compression="zstd", use_dictionary=strings, write_statistics=stats
        )
    return path


def read_partition(root: str | Path, log_id: str) -> pa.Table:
    """All parquet files of one log's partition as one table."""
    d = partition_dir(root, log_id)
    files = sorted(d.glob("*.parquet")) if d.is_dir() else []
    if not files:
        raise InputError(f"{d}: no parquet data for log {log_id!r}")
    try:
        tables = [pq.read_table(f) for f in files]
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{d}: cannot read parquet ({exc})") from None
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]
