"""Readers of what ``softcontact report`` consumes: estimates, labels, truth and traces.

- ``ESTIMATES/contacts.parquet`` (schema :data:`softcontact.schema.CONTACTS`; docs/formats.md's
  columns are required, the extra ones are used when present);
- ``ESTIMATES/traces/<partition>/*.parquet`` (schema :data:`softcontact.schema.TRACES`);
- ``labels.csv`` (docs/formats.md: Labels), validated against the pipeline's finger: every fault
  is one :class:`~softcontact.errors.InputError` naming the file, the line and the value;
- ``truth.csv`` beside ``labels.csv`` (written by ``softcontact simulate``), optional: its
  ``t_contact_s`` and ``ta_contact_nmm`` give the contact-time and contact-torque errors.

Readers only read and normalise; the metrics are in :mod:`softcontact.report.metrics`.
Nothing here writes a file.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from softcontact.config import PHALANGES
from softcontact.errors import InputError
from softcontact.io.partitions import partition_dir
from softcontact.schema import (
    CLOSING_COLUMNS,
    CLOSING_KEY,
    CONTACTS,
    LABELS_COLUMNS,
    TRACES,
    TRACES_ADDED,
)

__all__ = [
    "CONTACTS_REQUIRED",
    "find_traces",
    "read_contacts",
    "read_labels",
    "read_trace",
    "read_truth",
]

#: docs/formats.md's columns of contacts.parquet: a report cannot be made without them.
CONTACTS_REQUIRED = tuple(
    c for c in CONTACTS.names[: CONTACTS.get_field_index("status") + 1] if c not in CLOSING_COLUMNS
)


_TRUE = {"true"}
_FALSE = {"false"}


# --------------------------------------------------------------------------------------
# contacts.parquet
# --------------------------------------------------------------------------------------


def read_contacts(estimates: Path) -> pd.DataFrame:
    """Read ``ESTIMATES/contacts.parquet`` into a DataFrame with every CONTACTS column.

    Missing optional columns (those beyond docs/formats.md) are added as nulls, and a missing
    ``closing`` as 0 (estimates written before logs held several closings). Phalanx values
    ``none`` or empty are read as null (no call).

    Raises
    ------
    InputError
        The file is missing or unreadable, a docs/formats.md column is missing, a (log_id,
        finger, closing) key repeats, or a phalanx / dip_position value is not one of the
        allowed ones.
    """
    path = Path(estimates) / "contacts.parquet"
    if not path.is_file():
        raise InputError(f"{path}: not found (is {estimates} a folder written by `estimate`?)")
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{path}: not a readable parquet file ({_first_line(exc)})") from None
    missing = [c for c in CONTACTS_REQUIRED if c not in table.column_names]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    df = table.to_pandas()
    if "closing" not in df.columns:  # estimates from before many closings per log
        df["closing"] = 0
    for field in CONTACTS:
        if field.name not in df.columns:
            df[field.name] = None
    df = df[[*CONTACTS.names, *[c for c in df.columns if c not in CONTACTS.names]]]
    df = df.reset_index(drop=True)

    for col in ("log_id", "finger"):
        bad = df[col].isna() | (df[col].astype(str).str.strip() == "")
        if bad.any():
            raise InputError(f"{path}: row {int(np.flatnonzero(bad)[0])}: empty {col}")
        df[col] = df[col].astype(str)
    closing = pd.to_numeric(df["closing"], errors="coerce")
    if closing.isna().any() or (closing < 0).any():
        r = int(np.flatnonzero(closing.isna() | (closing < 0))[0])
        raise InputError(f"{path}: row {r}: closing must be an integer >= 0")
    df["closing"] = closing.astype(np.int64)
    dup = df.duplicated(list(CLOSING_KEY), keep="first")
    if dup.any():
        r = int(np.flatnonzero(dup)[0])
        raise InputError(
            f"{path}: row {r}: log_id {df.at[r, 'log_id']!r}, finger {df.at[r, 'finger']!r}, "
            f"closing {df.at[r, 'closing']} appears twice"
        )
    if df["contact_detected"].isna().any():
        r = int(np.flatnonzero(df["contact_detected"].isna())[0])
        raise InputError(f"{path}: row {r}: contact_detected is null")
    df["contact_detected"] = df["contact_detected"].astype(bool)

    def _cat(col: str, allowed: tuple[str, ...]) -> None:
        vals = [_opt_str(v) for v in df[col].tolist()]
        vals = [None if v is not None and v.strip() in ("", "none") else v for v in vals]
        for r, v in enumerate(vals):
            if v is not None and v not in allowed:
                raise InputError(
                    f"{path}: row {r}: {col} must be one of {', '.join(allowed)} or null, got {v!r}"
                )
        df[col] = pd.Series(vals, index=df.index, dtype=object)

    _cat("phalanx", PHALANGES)
    _cat("dip_position", ("A", "B"))
    df["status"] = pd.Series(
        [_opt_str(v) or "unknown" for v in df["status"].tolist()], index=df.index, dtype=object
    )
    df["message"] = pd.Series([_opt_str(v) for v in df["message"].tolist()], dtype=object)
    for field in CONTACTS:
        if pa.types.is_floating(field.type):
            df[field.name] = pd.to_numeric(df[field.name], errors="coerce").astype(float)
    df["link"] = pd.array(pd.to_numeric(df["link"], errors="coerce"), dtype="Int64")
    return df


# --------------------------------------------------------------------------------------
# labels.csv
# --------------------------------------------------------------------------------------


def read_labels(
    path: Path,
    *,
    link_phalanx: tuple[str, ...],
    default_finger: str,
    dip_boundary: float,
) -> pd.DataFrame:
    """Read and validate ``labels.csv`` (docs/formats.md: Labels).

    Parameters
    ----------
    path : the CSV file.
    link_phalanx : phalanx of each link of the pipeline's finger, link 1 first
        (``FingerModel.phalanx``): the valid links are 1..len(link_phalanx).
    default_finger : finger id used for an empty ``finger`` cell.
    dip_boundary : fraction separating DIP position A (below) from B (at or above).

    A label is of closing 0 of its log unless an optional ``closing`` column (0-based; empty:
    0) says which closing it is.

    Returns
    -------
    DataFrame with columns ``line`` (1-based line number in the file), ``log_id``, ``finger``,
    ``closing`` (int), ``contact`` (bool), ``link`` (Int64, null when unknown or no contact),
    ``phalanx`` (``MCP``/``PIP``/``DIP``/``none``), ``position_fraction`` (float, NaN when unknown),
    ``dip_position`` (``A``/``B`` or None; derived from the fraction on the last link when the
    cell is empty).

    Raises
    ------
    InputError
        Missing column, empty log_id, contact not true/false, link not an integer in range,
        phalanx not MCP/PIP/DIP/none or inconsistent with the link or with contact, fraction
        not a number in [0, 1], dip_position not A/B or inconsistent with the fraction, closing
        not an integer >= 0, or a (log_id, finger, closing) given twice. The message names the
        file and the line.
    """
    path = Path(path)
    try:
        raw = pd.read_csv(
            path,
            dtype=str,
            keep_default_na=False,
            skipinitialspace=True,
            encoding="utf-8-sig",
        )
    except FileNotFoundError:
        raise InputError(f"{path}: not found") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text") from None
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: empty file (expected a header and rows)") from None
    except (pd.errors.ParserError, OSError) as exc:
        raise InputError(f"{path}: not a readable CSV file ({_first_line(exc)})") from None
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in LABELS_COLUMNS if c not in raw.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    if raw.empty:
        raise InputError(f"{path}: no label rows")

    n_links = len(link_phalanx)
    dip_links = [k + 1 for k, p in enumerate(link_phalanx) if p == "DIP"]
    last_dip = dip_links[-1] if dip_links else None
    rows = []
    seen: dict[tuple[str, str, int], int] = {}
    closings = raw["closing"] if "closing" in raw.columns else pd.Series([""] * len(raw))
    for i, rec in enumerate(raw[list(LABELS_COLUMNS)].itertuples(index=False)):
        line = i + 2
        where = f"{path}: line {line}"
        log_id, finger, contact_s, link_s, phalanx_s, frac_s, dip_s = (str(v).strip() for v in rec)
        if not log_id:
            raise InputError(f"{where}: empty log_id")
        finger = finger or default_finger
        closing = _closing_cell(str(closings.iat[i]), where)
        key = (log_id, finger, closing)
        if key in seen:
            raise InputError(
                f"{where}: log_id {log_id!r}, finger {finger!r}, closing {closing} already "
                f"labelled on line {seen[key]}"
            )
        seen[key] = line
        c = contact_s.lower()
        if c in _TRUE:
            contact = True
        elif c in _FALSE:
            contact = False
        else:
            raise InputError(f"{where}: contact must be true or false, got {contact_s!r}")

        link: int | None = None
        if link_s:
            try:
                link_f = float(link_s)
            except ValueError:
                link_f = math.nan
            if not (math.isfinite(link_f) and link_f == int(link_f)):
                raise InputError(f"{where}: link must be an integer 1-{n_links}, got {link_s!r}")
            link = int(link_f)
            if not 1 <= link <= n_links:
                raise InputError(f"{where}: link {link} out of range 1-{n_links}")
        frac = math.nan
        if frac_s:
            try:
                frac = float(frac_s)
            except ValueError:
                frac = math.nan
            if not (math.isfinite(frac) and 0.0 <= frac <= 1.0):
                raise InputError(
                    f"{where}: position_fraction must be a number in [0, 1], got {frac_s!r}"
                )
        phalanx = phalanx_s.upper() if phalanx_s.lower() != "none" else "none"
        dip = dip_s.upper() or None

        if not contact:
            if link is not None or math.isfinite(frac) or dip is not None:
                raise InputError(
                    f"{where}: contact is false but link, position_fraction or dip_position "
                    "is given"
                )
            if phalanx not in ("", "none"):
                raise InputError(f"{where}: contact is false but phalanx is {phalanx_s!r}")
            phalanx = "none"
        else:
            if phalanx in ("", "none") and link is not None:
                phalanx = link_phalanx[link - 1]
            if phalanx not in PHALANGES:
                raise InputError(
                    f"{where}: phalanx must be MCP, PIP or DIP for a contact, got {phalanx_s!r}"
                )
            if link is not None and link_phalanx[link - 1] != phalanx:
                raise InputError(
                    f"{where}: link {link} is on the {link_phalanx[link - 1]} phalanx, "
                    f"not {phalanx}"
                )
            if dip is not None and dip not in ("A", "B"):
                raise InputError(f"{where}: dip_position must be A or B, got {dip_s!r}")
            if dip is not None and phalanx != "DIP":
                raise InputError(f"{where}: dip_position {dip} given for a {phalanx} contact")
            on_last = link is not None and link == last_dip
            if on_last and math.isfinite(frac):
                derived = "A" if frac < dip_boundary else "B"
                if dip is None:
                    dip = derived
                elif dip != derived:
                    raise InputError(
                        f"{where}: dip_position {dip} disagrees with position_fraction "
                        f"{frac:g} (A below {dip_boundary:g}, B at or above)"
                    )
        rows.append((line, log_id, finger, closing, contact, link, phalanx, frac, dip))
    out = pd.DataFrame(
        rows,
        columns=[
            "line",
            "log_id",
            "finger",
            "closing",
            "contact",
            "link",
            "phalanx",
            "position_fraction",
            "dip_position",
        ],
    )
    out["link"] = pd.array(out["link"], dtype="Int64")
    out["position_fraction"] = out["position_fraction"].astype(float)
    out["contact"] = out["contact"].astype(bool)
    return out


# --------------------------------------------------------------------------------------
# truth.csv (optional)
# --------------------------------------------------------------------------------------

TRUTH_NUMERIC = ("t_contact_s", "ta_contact_nmm")


def read_truth(path: Path) -> pd.DataFrame | None:
    """Read the simulator's ``truth.csv`` if it exists; None when it does not.

    Only ``log_id``, ``finger``, ``closing`` (optional, as in labels.csv), the numeric
    columns ``t_contact_s`` and ``ta_contact_nmm``
    (each optional; empty cells are NaN) and ``contact_mode`` (optional; ``sliding`` or
    ``sticking``, empty: none) are used.

    Raises
    ------
    InputError
        The file exists but is unreadable, lacks log_id/finger, holds a non-numeric time or
        torque, or repeats a (log_id, finger, closing).
    """
    path = Path(path)
    if not path.is_file():
        return None
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, encoding="utf-8-sig")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable CSV file ({_first_line(exc)})") from None
    raw.columns = [str(c).strip() for c in raw.columns]
    for col in ("log_id", "finger"):
        if col not in raw.columns:
            raise InputError(f"{path}: missing column {col}")
    closings = raw["closing"] if "closing" in raw.columns else pd.Series([""] * len(raw))
    out = pd.DataFrame(
        {
            "log_id": raw["log_id"].str.strip(),
            "finger": raw["finger"].str.strip(),
            "closing": [
                _closing_cell(str(c), f"{path}: line {i + 2}") for i, c in enumerate(closings)
            ],
        }
    )
    for col in TRUTH_NUMERIC:
        if col not in raw.columns:
            out[col] = np.nan
            continue
        txt = raw[col].str.strip()
        num = pd.to_numeric(txt.where(txt != "", None), errors="coerce")
        bad = num.isna() & (txt != "") & (txt.str.lower() != "nan")
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"{path}: line {i + 2}: {col} must be a number, got {txt[i]!r}")
        out[col] = num.astype(float)
    mode = raw["contact_mode"].str.strip() if "contact_mode" in raw.columns else None
    if mode is not None:
        bad = ~mode.isin(["", "sliding", "sticking"])
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"{path}: line {i + 2}: contact_mode must be sliding or sticking, got {mode[i]!r}"
            )
    out["contact_mode"] = mode.where(mode != "", None) if mode is not None else None
    dup = out.duplicated(list(CLOSING_KEY))
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise InputError(
            f"{path}: line {i + 2}: log_id {out.at[i, 'log_id']!r}, finger "
            f"{out.at[i, 'finger']!r}, closing {out.at[i, 'closing']} appears twice"
        )
    return out


# --------------------------------------------------------------------------------------
# traces
# --------------------------------------------------------------------------------------


def find_traces(estimates: Path, log_ids: Iterable[str]) -> dict[str, Path]:
    """Map each of ``log_ids`` that has a trace partition to its folder
    ``ESTIMATES/traces/<partition>`` (named by the one partition encoder)."""
    root = Path(estimates) / "traces"
    found = {}
    for log_id in log_ids:
        d = partition_dir(root, log_id)
        if d.is_dir():
            found[log_id] = d
    return found


def read_trace(folder: Path, finger: str, closing: int = 0) -> pd.DataFrame:
    """One closing's per-sample trace (TRACES columns), sorted by time; an older trace's
    missing :data:`~softcontact.schema.TRACES_ADDED` columns read as closing 0 and NaN.

    Raises
    ------
    InputError
        Unreadable parquet, a missing TRACES column, or no rows for ``finger``.
    """
    files = sorted(p for p in Path(folder).glob("*.parquet") if not p.name.startswith("."))
    if not files:
        raise InputError(f"{folder}: no parquet file")
    parts = []
    for f in files:
        try:
            t = pq.read_table(f)
        except (OSError, pa.ArrowException) as exc:
            raise InputError(f"{f}: not a readable parquet file ({_first_line(exc)})") from None
        for name in TRACES_ADDED:  # traces written before these columns existed
            if name not in t.column_names:
                fill = np.zeros(t.num_rows) if name == "closing" else np.full(t.num_rows, np.nan)
                t = t.append_column(TRACES.field(name), pa.array(fill, TRACES.field(name).type))
        missing = [c for c in TRACES.names if c not in t.column_names]
        if missing:
            raise InputError(f"{f}: missing column(s) {', '.join(missing)}")
        parts.append(t.select(TRACES.names).to_pandas())
    df = pd.concat(parts, ignore_index=True)
    df = df[(df["finger"].astype(str) == finger) & (df["closing"] == closing)]
    if df.empty:
        which = f"finger {finger!r}" + (f", closing {closing}" if closing else "")
        raise InputError(f"{folder}: no trace rows for {which}")
    return df.sort_values("t_s", kind="stable").reset_index(drop=True)


def _closing_cell(text: str, where: str) -> int:
    """A ``closing`` cell of labels.csv or truth.csv: a 0-based integer, empty meaning 0."""
    text = text.strip()
    if not text:
        return 0
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value) and value >= 0):
        raise InputError(f"{where}: closing must be an integer >= 0, got {text!r}")
    return int(value)


def _opt_str(v: object) -> str | None:
    """A cell as str, or None when null (None, NaN, pd.NA)."""
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return None
    return str(v)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
