"""CSV motor logs (docs/formats.md: CSV) → the canonical table, through pyarrow's CSV reader.

The contract: an optional block of ``#`` comment lines, a comma-separated header row, then one
row per sample with ``time_s`` (s), ``current_a`` (A) and ``position_rad`` (motor shaft angle,
rad) and optionally ``finger``. The pipeline's ``[ingest.csv]`` renames the columns and gives
their units: current in ``A`` or ``mA``; position in ``rad``, ``deg`` or encoder ``counts``
(``actuator.counts_per_rev`` per motor revolution), on the ``motor`` or the ``output`` side of
the gearhead (output angle × ``actuator.gear_ratio`` = motor angle). Header names are matched
after trimming surrounding blanks; extra columns are ignored; without a finger column the
whole file is the pipeline's default finger (``finger.name``).

What is wrong with a file is said in one line naming its line number (1-based physical line of
the file, comments and header counted):

* fatal (:class:`~softcontact.errors.ReaderError`): empty file, no header, header only,
  missing column, a cell that is not a number;
* skipped, status ``partial``: a row with the wrong number of fields (typically the last line
  of a log cut off mid-write), a row whose finger cell is empty.

Empty, ``nan`` and ``inf`` cells are passed on as NaN/inf: :mod:`softcontact.ingest.validate`
drops those rows for every format alike.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from softcontact.errors import ReaderError
from softcontact.ingest.backends import (
    MCAP_MAGIC,
    Backend,
    Problems,
    ReadResult,
    canonical_table,
    wrap_period_rad,
)

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = ["BACKEND", "csv_columns", "read_csv_log"]

_BOM = b"\xef\xbb\xbf"
_NUMBERS = ("time", "current", "position")
#: Seconds per unit of ``ingest.csv.time_unit`` (not ``iso8601``).
_TIME_SCALE = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: Cells pyarrow reads as null in a float column (its defaults), as the fallback parser does.
_NULLS = {
    "",
    "#n/a",
    "#n/a n/a",
    "#na",
    "-1.#ind",
    "-1.#qnan",
    "-nan",
    "1.#ind",
    "1.#qnan",
    "n/a",
    "na",
    "nan",
    "null",
    "<na>",
}


def _short(text: str, limit: int = 40) -> str:
    """A cell or row for a one-line message: repr'd, cut to ``limit`` characters."""
    r = repr(text)
    return r if len(r) <= limit else r[: limit - 4] + "...'"


def _locate_header(head: bytes, size: int, path: Path) -> tuple[int, int]:
    """Byte offset of the header line, and how many lines (comments, blanks) precede it.

    ``head`` is the file's first bytes (``size`` in all); a comment block longer than that
    is rare and read whole."""
    pos = 3 if head.startswith(_BOM) else 0
    skipped = 0
    while pos < len(head):
        nl = head.find(b"\n", pos)
        if nl < 0 and len(head) < size:  # pragma: no cover - comment block > 1 MiB
            return _locate_header(path.read_bytes(), size, path)
        line = head[pos : nl if nl >= 0 else len(head)]
        if not (line.startswith(b"#") or not line.strip()):
            return pos, skipped
        skipped += 1
        if nl < 0:
            break
        pos = nl + 1
    if len(head) < size:  # pragma: no cover - comment block > 1 MiB
        return _locate_header(path.read_bytes(), size, path)
    return size, skipped


def _header_names(path: Path, offset: int, delimiter: str = ",") -> list[str]:
    with open(path, "rb") as f:
        f.seek(offset)
        raw = f.read(1 << 20)
    end = raw.find(b"\n")
    raw = raw[:end] if end >= 0 else raw
    try:
        text = raw.decode("utf-8").rstrip("\r")
    except UnicodeDecodeError:
        raise ReaderError(f"{path}: header line is not UTF-8 text") from None
    try:
        names = next(csv.reader([text], delimiter=delimiter))
    except (csv.Error, StopIteration):
        raise ReaderError(f"{path}: header line is not valid CSV") from None
    return [name.strip() for name in names]


def csv_columns(path: Path, cfg: PipelineConfig) -> list[str]:
    """The header names of a CSV log (after its comment lines), as the reader sees them."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(1 << 20)
    offset, _ = _locate_header(head, size, path)
    if offset >= size:
        raise ReaderError(f"{path}: no header line (only comments or blank lines)")
    return _header_names(path, offset, cfg.ingest.csv.delimiter)


def read_csv_log(path: Path, cfg: PipelineConfig, log_id: str) -> ReadResult:
    """Read one CSV motor log into the canonical table.

    Parameters
    ----------
    path : Path
        The CSV file (read-only; memory-mapped).
    cfg : PipelineConfig
        Column names and units from ``cfg.ingest.csv``, the default finger, the gear ratio and
        encoder counts from ``cfg.actuator``.
    log_id : str
        The log's id for the ``log_id`` column.

    Returns
    -------
    ReadResult
        ``unit = "line"``: ``source_index`` is each row's physical line in the file.

    Raises
    ------
    ReaderError
        The file cannot be used (see the module docstring).
    """
    try:
        return _read(path, cfg, log_id)
    except ReaderError:
        raise
    except (pa.ArrowException, ValueError, UnicodeError, csv.Error) as exc:
        msg = " ".join(str(exc).split())[:160]
        raise ReaderError(f"{path}: not a readable CSV file ({msg})") from None
    except OSError as exc:
        raise ReaderError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _read(path: Path, cfg: PipelineConfig, log_id: str) -> ReadResult:
    c = cfg.ingest.csv
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        head = f.read(1 << 20)
    if size == 0:
        raise ReaderError(f"{path}: empty file")
    offset, n_pre = _locate_header(head, size, path)
    if offset >= size:
        raise ReaderError(f"{path}: no header line (only comments or blank lines)")
    header_line = n_pre + 1
    names = _header_names(path, offset, c.delimiter)
    wanted = {
        "time": c.time_column,
        "current": c.current_column,
        "position": c.position_column,
    }
    idx: dict[str, int] = {}
    for role, col in wanted.items():
        hits = [i for i, nm in enumerate(names) if nm == col]
        if not hits:
            key = f"ingest.csv.{role}_column"
            raise ReaderError(
                f"{path}: line {header_line}: missing column {col!r} (columns: "
                f"{', '.join(repr(n) for n in names[:8])}{', ...' if len(names) > 8 else ''}; "
                f"set {key} in the pipeline file if it is named otherwise)"
            )
        if len(hits) > 1:
            raise ReaderError(f"{path}: line {header_line}: column {col!r} appears twice")
        idx[role] = hits[0]
    finger_hits = [i for i, nm in enumerate(names) if nm == c.finger_column]
    if len(finger_hits) > 1:
        raise ReaderError(f"{path}: line {header_line}: column {c.finger_column!r} appears twice")
    if finger_hits:
        idx["finger"] = finger_hits[0]
    # Unique internal names (blank or duplicate extra columns must not trip pyarrow).
    internal = [f"c{i}" for i in range(len(names))]
    keep = {role: internal[i] for role, i in idx.items()}
    iso = c.time_unit == "iso8601"
    numeric = [keep["current"], keep["position"]] if iso else [keep[k] for k in _NUMBERS]
    types = {keep[k]: pa.string() if iso and k == "time" else pa.float64() for k in _NUMBERS}
    if "finger" in keep:
        types[keep["finger"]] = pa.string()

    parse = _Parser(path, offset, internal, list(types), c.delimiter, c.decimal)
    bad_rows = parse.bad_rows

    used = types
    try:
        table = parse(types, threads=True)
    except pa.ArrowInvalid as exc:
        if "conversion error" not in str(exc):
            raise
        used = {k: pa.string() for k in types}  # find the bad cell, or parse blanks around
        table = parse(used, threads=True)
    if bad_rows and any(b[0] is None for b in bad_rows):
        table = parse(used, threads=False)  # single-threaded: pyarrow numbers the lines
    problems = Problems(unit="line")
    skipped_lines: list[int] = []
    for number, text, expected, actual in bad_rows:
        line = (number or 0) + n_pre
        skipped_lines.append(line)
        problems.add(
            f"expected {expected} fields, got {actual} ({_short(text)}); row skipped",
            f"line {line}",
        )
    n = table.num_rows
    if n == 0:
        if bad_rows:
            raise ReaderError(f"{path}: {problems.lines()[0]}; no valid data rows")
        raise ReaderError(f"{path}: no data rows (header only)")
    cache: list[np.ndarray] = []

    def lines() -> np.ndarray:
        if not cache:
            with pa.memory_map(str(path), "r") as mm:
                buf = mm.read_buffer()
                cache.append(_line_numbers(buf, offset, header_line, n, skipped_lines))
        return cache[0]

    col_names = {v: names[idx[k]] for k, v in keep.items()}
    if used is not types:
        table = _to_float(table, numeric, path, lines, col_names, c.decimal)
    if iso:
        t = _iso_seconds(table.column(keep["time"]), path, lines, col_names[keep["time"]])
    else:
        t = table.column(keep["time"]).to_numpy()
        t = t * _TIME_SCALE[c.time_unit] if c.time_unit != "s" else t
    cur = table.column(keep["current"]).to_numpy()
    pos = table.column(keep["position"]).to_numpy()
    cur = cur * 1e-3 if c.current_unit == "mA" else cur
    if c.position_unit == "deg":
        pos = np.deg2rad(pos)
    elif c.position_unit == "counts":
        pos = pos * (2.0 * math.pi / cfg.actuator.counts_per_rev)
    if c.position_side == "output":
        pos = pos * cfg.actuator.gear_ratio

    period = wrap_period_rad(c.position_wrap_counts, cfg, c.position_side)
    if "finger" not in keep:
        out = canonical_table(log_id, [cfg.finger.name], None, t, cur, pos)
        return ReadResult(
            out, lines, "line", "csv", problems.lines(), period, single_finger=cfg.finger.name
        )
    fcol = pc.utf8_trim_whitespace(table.column(keep["finger"]))
    if parse.repaired is not None:
        not_utf8 = pc.fill_null(pc.match_substring(fcol, "\ufffd"), False).to_numpy(
            zero_copy_only=False
        )
        if not_utf8.any():
            line = int(lines()[np.argmax(not_utf8)])
            raise ReaderError(f"{path}: line {line}: finger cell is not UTF-8 text")
    empty = pc.fill_null(pc.equal(fcol, ""), True).to_numpy(zero_copy_only=False)
    if empty.any():
        first = int(lines()[np.argmax(empty)])
        problems.add("empty finger cell; row dropped", f"line {first}", int(empty.sum()))
        keep_mask = ~empty
        if not keep_mask.any():
            raise ReaderError(f"{path}: line {first}: every finger cell is empty")
        kept = lines()[keep_mask]
        t, cur, pos = t[keep_mask], cur[keep_mask], pos[keep_mask]
        fcol = fcol.filter(pa.array(keep_mask))
        cache[0] = kept
    enc = pc.dictionary_encode(fcol).combine_chunks()
    fingers = enc.dictionary.to_pylist()
    codes = enc.indices.to_numpy()
    single = fingers[0] if len(fingers) == 1 else None
    out = canonical_table(log_id, fingers, codes if single is None else None, t, cur, pos)
    return ReadResult(out, lines, "line", "csv", problems.lines(), period, single_finger=single)


def _utf8_repaired(path: Path, offset: int, block: int = 1 << 22) -> bytearray:
    """The file from ``offset`` on, bytes that are not UTF-8 replaced by U+FFFD; converted a
    block of whole lines at a time (a newline is never inside a UTF-8 sequence), so memory
    stays at about the size of the file."""
    out = bytearray()
    tail = b""
    with open(path, "rb") as f:
        f.seek(offset)
        while chunk := f.read(block):
            data = tail + chunk
            cut = data.rfind(b"\n") + 1
            tail = data[cut:] if cut else data
            if cut:
                out += data[:cut].decode("utf-8", errors="replace").encode("utf-8")
    out += tail.decode("utf-8", errors="replace").encode("utf-8")
    return out


class _Parser:
    """pyarrow's CSV reader over the file from the header on, collecting the rows with a wrong
    field count in ``bad_rows`` (skipped).

    pyarrow cannot hand such a row to the handler when it holds bytes that are not UTF-8 (it
    fails the whole read, printing ``Exception ignored ... UnicodeDecodeError``), nor convert
    a cell holding them. A bad row is a bad row whatever its bytes: the read is then redone
    on a copy of the file with those bytes replaced by U+FFFD (``repaired``), so the row is
    skipped like any other and a number cell holding one is named as not a number; a finger
    cell holding one is refused by the caller."""

    def __init__(
        self,
        path: Path,
        offset: int,
        names: list[str],
        include: list[str],
        delimiter: str = ",",
        decimal: str = ".",
    ) -> None:
        self.path, self.offset, self.names, self.include = path, offset, names, include
        self.delimiter, self.decimal = delimiter, decimal
        self.bad_rows: list[tuple[int | None, str, int, int]] = []
        self.repaired: pa.Buffer | None = None
        self._decode_failed = False

    def _on_invalid(self, row: pacsv.InvalidRow) -> str:
        self.bad_rows.append((row.number, row.text, row.expected_columns, row.actual_columns))
        return "skip"

    def _unraisable(self, u: Any) -> None:
        if isinstance(u.exc_value, UnicodeDecodeError):
            self._decode_failed = True
        else:  # pragma: no cover - not ours
            sys.__unraisablehook__(u)

    def __call__(self, col_types: dict[str, pa.DataType], threads: bool) -> pa.Table:
        try:
            return self._once(col_types, threads)
        except pa.ArrowInvalid as exc:
            not_utf8 = self._decode_failed or "invalid UTF8" in str(exc)
            if self.repaired is not None or not not_utf8:
                raise
        self.repaired = pa.py_buffer(_utf8_repaired(self.path, self.offset))
        return self._once(col_types, threads)

    def _once(self, col_types: dict[str, pa.DataType], threads: bool) -> pa.Table:
        self.bad_rows.clear()
        self._decode_failed = False
        if self.repaired is not None:
            src = pa.BufferReader(self.repaired)
        else:
            # A file stream from the header on: memory stays at the parsed table (a memory
            # map would add the whole file to the resident set).
            src = pa.OSFile(str(self.path))
            src.seek(self.offset)
        hook, sys.unraisablehook = sys.unraisablehook, self._unraisable
        try:
            return pacsv.read_csv(
                src,
                read_options=pacsv.ReadOptions(
                    column_names=self.names, skip_rows=1, use_threads=threads, block_size=1 << 20
                ),
                parse_options=pacsv.ParseOptions(
                    delimiter=self.delimiter, invalid_row_handler=self._on_invalid
                ),
                convert_options=pacsv.ConvertOptions(
                    column_types=col_types,
                    include_columns=self.include,
                    strings_can_be_null=True,
                    decimal_point=self.decimal,
                ),
            )
        finally:
            sys.unraisablehook = hook


def _to_float(
    table: pa.Table,
    numeric: list[str],
    path: Path,
    lines: Callable[[], np.ndarray],
    names: dict[str, str],
    decimal: str = ".",
) -> pa.Table:
    """Numeric columns read as text (pyarrow could not convert a cell): convert them the
    lenient way (blanks around numbers), or name the first cell that is not a number."""
    import pandas as pd  # only here: a clean file never needs it, and it is slow to import

    for col in numeric:
        s = table.column(col).to_pandas()
        stripped = s.str.strip()
        text = stripped.str.replace(",", ".", regex=False) if decimal == "," else stripped
        if decimal == ",":
            text = text.where(~stripped.str.contains(".", regex=False, na=False), "x")
        num = pd.to_numeric(text, errors="coerce")
        bad = (num.isna() & s.notna() & ~stripped.str.lower().isin(_NULLS)).to_numpy(bool)
        if bad.any():
            i = int(np.argmax(bad))
            mark = " (ingest.csv.decimal is ',')" if decimal == "," else ""
            raise ReaderError(
                f"{path}: line {int(lines()[i])}: column {names[col]!r}: "
                f"{_short(str(s.iloc[i]))} is not a number{mark}"
            )
        pos = table.schema.get_field_index(col)
        table = table.set_column(pos, col, pa.array(num.to_numpy(np.float64)))
    return table


def _iso_seconds(
    col: pa.ChunkedArray, path: Path, lines: Callable[[], np.ndarray], name: str
) -> np.ndarray:
    """ISO 8601 text → seconds since the Unix epoch (float64; no zone given means UTC).
    Empty cells become NaN (validation drops the row); any other cell that is not an ISO 8601
    time fails the log, naming its line."""
    for ty in (pa.timestamp("ns", tz="UTC"), pa.timestamp("ns")):
        try:
            ns = pc.cast(pc.utf8_trim_whitespace(col), ty).cast(pa.int64())
            break
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            continue
    else:
        import pandas as pd

        s = col.to_pandas().str.strip()
        parsed = pd.to_datetime(s, utc=True, format="ISO8601", errors="coerce")
        bad = (parsed.isna() & s.notna() & (s != "")).to_numpy(bool)
        if bad.any():
            i = int(np.argmax(bad))
            raise ReaderError(
                f"{path}: line {int(lines()[i])}: column {name!r}: "
                f"{_short(str(s.iloc[i]))} is not an ISO 8601 time (ingest.csv.time_unit)"
            )
        ns = pa.array(parsed.dt.tz_localize(None).to_numpy("datetime64[ns]").view(np.int64))
        ns = pc.if_else(pa.array(parsed.isna().to_numpy(bool)), None, ns)
    raw = pc.fill_null(ns, 0).to_numpy()
    whole, frac = np.divmod(raw, 10**9)
    t = whole.astype(np.float64) + frac.astype(np.float64) * 1e-9
    missing = pc.is_null(ns).to_numpy(zero_copy_only=False)
    if isinstance(missing, np.ndarray) and missing.any():
        t[missing] = np.nan
    return t


def _line_numbers(
    buf: pa.Buffer, offset: int, header_line: int, n: int, skipped: list[int]
) -> np.ndarray:
    """Physical line (1-based) of each of the ``n`` parsed rows."""
    simple = np.arange(header_line + 1, header_line + 1 + n, dtype=np.int64)
    arr = np.frombuffer(buf, dtype=np.uint8, offset=offset)
    n_newlines = int(np.count_nonzero(arr == 10))
    total_lines = n_newlines + (0 if arr[-1] == 10 else 1)
    if not skipped and total_lines == n + 1:
        return simple
    # Blank or skipped lines: number the non-blank, non-skipped lines in order.
    nl = np.flatnonzero(arr == 10)
    starts = np.concatenate([[0], nl + 1])
    ends = np.concatenate([nl, [len(arr)]])
    length = ends - starts
    cr = (length > 0) & (arr[np.maximum(ends - 1, 0)] == 13)
    nonblank = (length - cr) > 0
    line_no = np.arange(header_line, header_line + len(starts), dtype=np.int64)
    rows = line_no[nonblank][1:]  # drop the header
    if skipped:
        rows = rows[~np.isin(rows, np.asarray(skipped, dtype=np.int64))]
    if len(rows) != n:  # quoted newlines or the like: fall back to the simple count
        return simple
    return rows


def _sniff(path: Path, head: bytes) -> bool:
    """Any file not starting with the MCAP magic is tried as CSV."""
    return not head.startswith(MCAP_MAGIC)


def _read_backend(path: Path, cfg: PipelineConfig, log_id: str) -> ReadResult:
    return read_csv_log(path, cfg, log_id)


BACKEND = Backend(name="csv", sniff=_sniff, read=_read_backend)
