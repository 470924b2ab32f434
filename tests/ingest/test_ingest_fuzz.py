"""Fuzzing the CSV reader: any bytes give a table or a ReaderError, never another exception."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softcontact.errors import ReaderError
from softcontact.ingest import read_log
from softcontact.ingest.backends.csv_ import read_csv_log
from softcontact.schema import CANONICAL
from tests.ingest.ingest_helpers import cfg

CFG = cfg()
_DIR = Path(tempfile.mkdtemp(prefix="softcontact-fuzz-"))

cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", " ", "nan", "inf", "abc", '"1.5"', '"a,b"', "1e999", "\x00", "é", "#"]),
    st.text(max_size=6),
)
rows = st.lists(st.lists(cells, min_size=0, max_size=5).map(",".join), max_size=12)
headers = st.sampled_from(
    [
        "time_s,current_a,position_rad",
        "time_s,current_a,position_rad,finger",
        "position_rad,time_s,current_a,extra",
        "time_s,current_a",
        "",
    ]
)


def _check(data: bytes) -> None:
    p = _DIR / "f.csv"
    p.write_bytes(data)
    try:
        r = read_csv_log(p, CFG, "f")
    except ReaderError as exc:
        message = str(exc)
        r = None
    if r is None:
        assert "\n" not in message
        assert str(p) in message
    else:
        assert r.table.schema == CANONICAL
        assert len(r.index()) == r.table.num_rows
    lr = read_log(p, CFG)  # the whole chain never raises either
    assert lr.status in ("ok", "partial", "failed")
    for f in lr.fingers:
        assert "\n" not in f.message


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_any_bytes(data):
    _check(data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.sampled_from(["# c", "#", ""]), max_size=3),
    headers,
    rows,
    st.sampled_from(["\n", "\r\n"]),
    st.booleans(),
)
def test_csv_like_text(comments, header, body, nl, bom):
    text = nl.join([*comments, header, *body])
    data = text.encode("utf-8", "surrogatepass")
    _check((b"\xef\xbb\xbf" if bom else b"") + data)
