"""The samples file (softcontact.io.samplesfile): what any reader gets back is the table
handed over, whatever the write settings (dictionary ids, no Arrow schema, no compression)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from softcontact.ingest.backends import repeat_string
from softcontact.io.samplesfile import samples_for_writing, write_samples
from softcontact.schema import SAMPLES


def _finger(log_id: str, finger: str, n: int, seed: int) -> pa.Table:
    rng = np.random.default_rng(seed)
    floats = [pa.array(rng.normal(size=n)) for _ in range(6)]
    direction = pa.array(rng.integers(-1, 2, n).astype(np.int8))
    ids = [repeat_string(log_id, n), repeat_string(finger, n)]
    return pa.Table.from_arrays([*ids, *floats, direction], schema=SAMPLES)


@pytest.mark.parametrize("fingers", [["index"], ["index", "middle", "ring"], ["ünï", "a b"]])
def test_read_back_is_the_table_written(tmp_path, fingers):
    tables = [_finger("log 001", f, 1000 + 7 * k, k) for k, f in enumerate(fingers)]
    ours, plain = tmp_path / "ours", tmp_path / "plain"
    ours.mkdir(), plain.mkdir()
    write_samples(tables, ours / "part-0.parquet")
    back = pq.read_table(ours / "part-0.parquet")
    assert back.schema.equals(SAMPLES)
    assert back.equals(pa.concat_tables(tables))
    # pyarrow's default write of the same table reads back the same, file or folder.
    pq.write_table(pa.concat_tables(tables), plain / "part-0.parquet")
    for a, b in ((ours / "part-0.parquet", plain / "part-0.parquet"), (ours, plain)):
        assert pq.read_table(a).equals(pq.read_table(b))
        pd.testing.assert_frame_equal(pd.read_parquet(a), pd.read_parquet(b))


def test_ids_are_written_as_dictionaries_without_a_pass_over_them():
    tables = [_finger("001", "index", 5, 0), _finger("001", "thumb", 3, 1)]
    whole = samples_for_writing(tables)
    for name in ("log_id", "finger"):
        col = whole.column(name).combine_chunks()
        assert pa.types.is_dictionary(col.type)
        assert col.cast(pa.string()).to_pylist() == pa.concat_tables(tables)[name].to_pylist()
    assert whole.column("finger").combine_chunks().dictionary.to_pylist() == ["index", "thumb"]


def test_empty_finger_tables_keep_the_rest(tmp_path):
    tables = [_finger("x", "index", 0, 0), _finger("x", "middle", 4, 1)]
    write_samples(tables, tmp_path / "p.parquet")
    assert pq.read_table(tmp_path / "p.parquet").equals(pa.concat_tables(tables))
