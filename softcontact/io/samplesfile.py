"""The per-log samples file of ingest: ``samples/<partition>/part-0.parquet`` (SAMPLES).

How it is written (docs/formats.md: Ingested logs), each setting for what it costs:

* ``log_id`` and ``finger`` are constant within a finger's rows: they are handed to the
  writer as dictionary arrays built from the run lengths (no pass over a million strings to
  find the dictionary), and the file holds no Arrow schema, so every reader reads them back
  as plain strings, as the parquet types say (``direction`` as int8, the rest float64);
* dictionary encoding only for those two and ``direction``, column statistics only for
  ``t_s`` (nothing filters on the others);
* no compression: the float columns are noise to a compressor (snappy gained 8 % of the
  size and cost a third of the write), the others are dictionary runs already;
* values handed to the encoders 256 Ki at a time, not pyarrow's 1 Ki (a tenth of the
  write was per-batch overhead; pages stay near 2 MB).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from softcontact.schema import SAMPLES

__all__ = ["WRITE_OPTIONS", "samples_for_writing", "write_samples"]

#: The writer settings of a samples file (see the module docstring).
WRITE_OPTIONS = {
    "use_dictionary": ["log_id", "finger", "direction"],
    "write_statistics": ["t_s"],
    "compression": "none",
    "store_schema": False,
    "write_batch_size": 1 << 18,
}

_IDS = ("log_id", "finger")


def _runs(tables: list[pa.Table], column: str) -> pa.DictionaryArray:
    """One dictionary array of ``column`` over ``tables`` (each constant in it)."""
    values = [t.column(column)[0].as_py() if t.num_rows else "" for t in tables]
    names = list(dict.fromkeys(values))
    sizes = [t.num_rows for t in tables]
    if len(names) == 1:  # the usual case: zeros, which a calloc leaves untouched
        codes = np.zeros(sum(sizes), dtype=np.int32)
    else:
        codes = np.repeat(np.array([names.index(v) for v in values], dtype=np.int32), sizes)
    return pa.DictionaryArray.from_arrays(pa.array(codes), pa.array(names, pa.string()))


def samples_for_writing(tables: list[pa.Table]) -> pa.Table:
    """The SAMPLES tables of one log's fingers (each table one finger, its ``log_id`` and
    ``finger`` constant) as one table, the two ids as dictionary arrays."""
    whole = tables[0] if len(tables) == 1 else pa.concat_tables(tables)
    for name in _IDS:
        whole = whole.set_column(SAMPLES.get_field_index(name), name, _runs(tables, name))
    return whole


def write_samples(tables: list[pa.Table], dest: str | Path) -> None:
    """Write one log's samples file (see the module docstring); ``tables`` as
    :func:`samples_for_writing` takes them."""
    pq.write_table(samples_for_writing(tables), dest, **WRITE_OPTIONS)
