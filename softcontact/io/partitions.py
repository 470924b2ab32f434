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

    Each setting for what it costs (a 7 k-row trace table, measured):

    * the float columns byte-stream-split and lz4-compressed: the split puts the bytes of
      like significance together, so lz4 compresses them better than zstd compressed the
      plain doubles (a fifth smaller) in two thirds of the time;
    * only the string columns (ids, labels) dictionary-encoded and only time with column
      statistics: nothing filters on the others;
    * no Arrow schema stored: the parquet types read back as the same Arrow types (strings,
      int64, float64), and encoding it is a tenth of the write.
    """
    path = partition_dir(root, log_id) / "part-0.parquet"
    strings = [f.name for f in table.schema if pa.types.is_string(f.type)]
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    stats = ["t_s"] if "t_s" in table.schema.names else False
    with atomic_file(path) as tmp:
        pq.write_table(
            table,
            tmp,
            compression="lz4",
            use_byte_stream_split=floats or False,
            use_dictionary=strings,
            write_statistics=stats,
            store_schema=False,
        )
    return path


def read_partition(root: str | Path, log_id: str) -> pa.Table:
    """All parquet files of one log's partition as one table."""
    d = partition_dir(root, log_id)
    files = sorted(d.glob("*.parquet")) if d.is_dir() else []
    if not files:
        raise InputError(f"{d}: no parquet data for log {log_id!r}")
    try:
        # ParquetFile.read: the same table as read_table without its dataset layer, which
        # costs a small file more than its decoding.
        tables = []
        for f in files:
            with pq.ParquetFile(f) as pf:
                tables.append(pf.read())
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{d}: cannot read parquet ({exc})") from None
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]
