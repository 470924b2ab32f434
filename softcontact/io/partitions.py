"""Hive-partitioned parquet folders: ``ROOT/log_id=<id>/part-0.parquet``.

The partition value is URI-encoded in the folder name, as pyarrow's hive partitioning
expects, so ``pyarrow.dataset.dataset(ROOT, partitioning="hive")`` reads the same ids back.
"""

from __future__ import annotations

import urllib.parse
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from softcontact.errors import InputError
from softcontact.io.atomic import atomic_file

__all__ = [
    "iter_partitions",
    "log_id_of",
    "partition_dir",
    "partition_name",
    "read_partition",
    "write_partition",
]

KEY = "log_id"


def partition_name(log_id: str) -> str:
    """``log_id=<id>``, every character but letters, digits and ``_.-~`` %-encoded: the one
    encoder of partition folders (every stage writes and reads through it)."""
    return f"{KEY}={urllib.parse.quote(log_id, safe='')}"


def log_id_of(name: str) -> str | None:
    """The log id of a partition folder name (the inverse of :func:`partition_name`), or
    None when ``name`` is not a partition folder."""
    if not name.startswith(KEY + "="):
        return None
    return urllib.parse.unquote(name[len(KEY) + 1 :])


def partition_dir(root: str | Path, log_id: str) -> Path:
    """The folder of one log's partition."""
    return Path(root) / partition_name(log_id)


def write_partition(root: str | Path, log_id: str, table: pa.Table) -> Path:
    """Write one log's table atomically as ``part-0.parquet`` of its partition."""
    path = partition_dir(root, log_id) / "part-0.parquet"
    with atomic_file(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def iter_partitions(root: str | Path) -> Iterator[tuple[str, Path]]:
    """(log_id, folder) of every partition under ``root``, sorted by log_id."""
    r = Path(root)
    if not r.is_dir():
        return
    found = []
    for d in r.iterdir():
        log_id = log_id_of(d.name)
        if d.is_dir() and log_id is not None:
            found.append((log_id, d))
    yield from sorted(found)


def read_partition(root: str | Path, log_id: str) -> pa.Table:
    """All parquet files of one log's partition as one table (without the key column)."""
    d = partition_dir(root, log_id)
    files = sorted(d.glob("*.parquet")) if d.is_dir() else []
    if not files:
        raise InputError(f"{d}: no parquet data for log {log_id!r}")
    try:
        tables = [pq.read_table(f) for f in files]
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{d}: cannot read parquet ({exc})") from None
    t = pa.concat_tables(tables) if len(tables) > 1 else tables[0]
    if KEY in t.column_names:
        t = t.drop_columns([KEY])
    return t
