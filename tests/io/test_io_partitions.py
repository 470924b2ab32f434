"""Per-log parquet partitions (softcontact.io.partitions): what is written reads back as
the same table, types included, whatever the writer's encodings."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from softcontact.errors import InputError
from softcontact.io.partitions import partition_dir, read_partition, write_partition
from softcontact.schema import SAMPLES, TRACES


def _table(schema: pa.Schema, n: int, seed: int) -> pa.Table:
    """A table of ``schema`` with ``n`` rows of varied values: noise in the floats (with
    NaN, ±inf, −0.0 and subnormals), runs and nulls in the strings."""
    rng = np.random.default_rng(seed)
    cols = {}
    for f in schema:
        if pa.types.is_floating(f.type):
            v = rng.normal(0.0, 10.0, n)
            v[:5] = [np.nan, np.inf, -np.inf, -0.0, 5e-324]
            cols[f.name] = pa.array(v, f.type)
        elif pa.types.is_integer(f.type):
            cols[f.name] = pa.array(rng.integers(-1, 2, n), f.type)
        elif pa.types.is_string(f.type):
            vals = np.array(["pre", "post", "é ü", ""], dtype=object)[rng.integers(0, 4, n)]
            vals[7] = None
            cols[f.name] = pa.array(vals, f.type)
        else:
            cols[f.name] = pa.nulls(n, f.type)
    return pa.table(cols, schema=schema)


def _assert_same(back: pa.Table, table: pa.Table) -> None:
    """The same schema and the same values, floats bit for bit (NaN, −0.0 included)."""
    assert back.schema.equals(table.schema)
    for f in table.schema:
        a, b = back.column(f.name), table.column(f.name)
        if pa.types.is_floating(f.type):
            bits = [np.asarray(c.to_numpy()).view(np.int64) for c in (a, b)]
            assert np.array_equal(*bits), f.name
        else:
            assert a.equals(b), f.name


@pytest.mark.parametrize("schema", [SAMPLES, TRACES], ids=["samples", "traces"])
def test_a_partition_reads_back_as_written(tmp_path, schema):
    table = _table(schema, 5000, 3)
    path = write_partition(tmp_path, "log/ä 1", table)
    assert path == partition_dir(tmp_path, "log/ä 1") / "part-0.parquet"
    back = read_partition(tmp_path, "log/ä 1")
    _assert_same(back, table)
    # pandas, as a user reads a folder of partitions, sees the same values.
    pd.testing.assert_frame_equal(pd.read_parquet(path), table.to_pandas())
    # No temporary file is left beside it.
    assert [p.name for p in path.parent.iterdir()] == ["part-0.parquet"]


def test_the_floats_are_byte_stream_split_and_compressed(tmp_path):
    table = _table(TRACES, 20000, 4)
    path = write_partition(tmp_path, "a", table)
    meta = pq.ParquetFile(path).metadata.row_group(0)
    by_name = {meta.column(i).path_in_schema: meta.column(i) for i in range(meta.num_columns)}
    for f in TRACES:
        col = by_name[f.name]
        if pa.types.is_floating(f.type):
            assert "BYTE_STREAM_SPLIT" in col.encodings, f.name
            assert col.compression == "LZ4"
        if pa.types.is_string(f.type):
            assert any("DICTIONARY" in e for e in col.encodings), f.name
    # Statistics only on time.
    assert by_name["t_s"].is_stats_set and not by_name["ta_nmm"].is_stats_set


def test_several_files_of_a_partition_are_read_together_and_a_missing_one_is_named(tmp_path):
    a, b = _table(TRACES, 100, 5), _table(TRACES, 50, 6)
    write_partition(tmp_path, "x", a)
    pq.write_table(b, partition_dir(tmp_path, "x") / "part-1.parquet")
    _assert_same(read_partition(tmp_path, "x"), pa.concat_tables([a, b]))
    with pytest.raises(InputError, match="no parquet data for log 'y'"):
        read_partition(tmp_path, "y")
    (partition_dir(tmp_path, "x") / "part-1.parquet").write_bytes(b"PAR1 not parquet")
    with pytest.raises(InputError, match="cannot read parquet"):
        read_partition(tmp_path, "x")
