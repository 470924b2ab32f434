"""CSV backend and the common validation, each bad-input case by name."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from softcontact.errors import ReaderError
from softcontact.ingest import read_log
from softcontact.ingest.backends.csv_ import read_csv_log
from softcontact.schema import CANONICAL
from tests.ingest.ingest_helpers import cfg, closing, write_csv


def _with_csv(base, **changes):
    return base.replace(
        ingest=dataclasses.replace(base.ingest, csv=dataclasses.replace(base.ingest.csv, **changes))
    )


def test_good_file_with_comments_gives_canonical_table(tmp_path):
    t, cur, phi = closing(500)
    p = write_csv(tmp_path / "run7.csv", t, cur, phi)
    r = read_csv_log(p, cfg(), "run7")
    assert r.table.schema == CANONICAL
    assert r.format == "csv"
    assert r.problems == ()
    np.testing.assert_allclose(r.table.column("t_s").to_numpy(), t, atol=1e-9)
    np.testing.assert_allclose(r.table.column("current_a").to_numpy(), cur, atol=1e-9)
    np.testing.assert_allclose(r.table.column("motor_position_rad").to_numpy(), phi, atol=1e-9)
    assert set(r.table.column("finger").to_pylist()) == {"index"}
    assert set(r.table.column("log_id").to_pylist()) == {"run7"}
    # two comment lines + header: the first data row is line 4
    assert r.index()[0] == 4
    assert r.unit == "line"


def test_units_and_renamed_columns_from_the_pipeline(tmp_path):
    t, cur, phi = closing(200)
    out_deg = phi / 64.0 * 180.0 / math.pi  # output-side degrees
    p = write_csv(tmp_path / "u.csv", t, cur * 1000.0, out_deg, header="t,I_mA,q_out_deg")
    c = _with_csv(
        cfg(),
        time_column="t",
        current_column="I_mA",
        position_column="q_out_deg",
        current_unit="mA",
        position_unit="deg",
        position_side="output",
    )
    r = read_csv_log(p, c, "u")
    np.testing.assert_allclose(r.table.column("current_a").to_numpy(), cur, atol=1e-9)
    np.testing.assert_allclose(r.table.column("motor_position_rad").to_numpy(), phi, atol=1e-6)


def test_counts_unit(tmp_path):
    t, cur, phi = closing(200)
    counts = np.round(phi / (2 * math.pi) * 3000.0)
    p = write_csv(tmp_path / "c.csv", t, cur, counts, fmt="{:.9g}")
    r = read_csv_log(p, _with_csv(cfg(), position_unit="counts"), "c")
    np.testing.assert_allclose(
        r.table.column("motor_position_rad").to_numpy(), counts * 2 * math.pi / 3000.0
    )


def test_missing_or_renamed_column_names_the_key(tmp_path):
    t, cur, phi = closing(100)
    p = write_csv(tmp_path / "m.csv", t, cur, phi, header="time_s,current,position_rad")
    with pytest.raises(
        ReaderError,
        match=r"m\.csv: line 3: missing column 'current_a'.*"
        r"ingest\.csv\.current_column",
    ):
        read_csv_log(p, cfg(), "m")


def test_extra_columns_blank_padded_header_and_finger_column(tmp_path):
    t, cur, phi = closing(300)
    lines = ["time_s , current_a,position_rad, temp_c ,finger"]
    for i in range(300):
        lines.append(f"{t[i]},{cur[i]}, {phi[i]} ,21.5,{'index' if i % 2 else 'thumb'}")
    p = tmp_path / "x.csv"
    p.write_text("\n".join(lines) + "\n")
    r = read_csv_log(p, cfg(), "x")
    fingers = r.table.column("finger").to_pylist()
    assert fingers[:2] == ["thumb", "index"]
    np.testing.assert_allclose(r.table.column("motor_position_rad").to_numpy(), phi)


def test_non_numeric_cell_names_line_and_column(tmp_path):
    t, cur, phi = closing(100)
    p = write_csv(tmp_path / "n.csv", t, cur, phi)
    text = p.read_text().splitlines()
    text[10] = text[10].split(",")[0] + ",abc," + text[10].split(",")[2]  # line 11
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(ReaderError, match=r"line 11: column 'current_a': 'abc' is not a number"):
        read_csv_log(p, cfg(), "n")


@pytest.mark.parametrize("cell", ["nan", "inf", "-inf", ""])
def test_nan_inf_empty_cells_are_dropped_and_reported(tmp_path, cell):
    t, cur, phi = closing(400)
    p = write_csv(tmp_path / "f.csv", t, cur, phi, comments=())
    text = p.read_text().splitlines()
    parts = text[20].split(",")
    text[20] = ",".join([parts[0], cell, parts[2]])  # line 21
    p.write_text("\n".join(text) + "\n")
    lr = read_log(p, cfg())
    (f,) = lr.fingers
    assert f.status == "partial"
    assert f.n_samples == 399
    assert "line 21: current is empty, NaN or inf; dropped" in f.message
    assert str(p) in f.message


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", "empty file"),
        (b"# only\n# comments\n", "no header line"),
        (b"time_s,current_a,position_rad\n", r"no data rows \(header only\)"),
    ],
)
def test_empty_header_only_comment_only(tmp_path, content, match):
    p = tmp_path / "e.csv"
    p.write_bytes(content)
    with pytest.raises(ReaderError, match=match):
        read_csv_log(p, cfg(), "e")
    assert read_log(p, cfg()).status == "failed"


def test_non_monotonic_and_duplicate_timestamps_fail_naming_the_line(tmp_path):
    t, cur, phi = closing(300)
    back = t.copy()
    back[100] = back[98]  # line 1 header + row 101 → line 102
    p = write_csv(tmp_path / "b.csv", back, cur, phi, comments=())
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "failed"
    assert "line 102: time goes backwards" in f.message
    dup = t.copy()
    dup[50] = dup[49]
    p = write_csv(tmp_path / "d.csv", dup, cur, phi, comments=())
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "failed"
    assert "line 52: duplicate time" in f.message


def test_too_few_samples(tmp_path):
    t, cur, phi = closing(20)
    p = write_csv(tmp_path / "s.csv", t, cur, phi)
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "failed"
    assert "only 20 samples (ingest.min_samples = 50)" in f.message


def test_large_gap(tmp_path):
    t, cur, phi = closing(400)
    t = t.copy()
    t[200:] += 1.0
    p = write_csv(tmp_path / "g.csv", t, cur, phi, comments=())
    (f,) = read_log(p, cfg()).fingers
    assert f.status == "failed"
    assert "line 202: gap of 1.001 s before this sample (ingest.max_gap_s = 0.25)" in f.message


def test_truncated_last_line_is_skipped_partial(tmp_path):
    t, cur, phi = closing(300)
    p = write_csv(tmp_path / "cut.csv", t, cur, phi, comments=("# c",))
    data = p.read_bytes()
    p.write_bytes(data[: data.rstrip(b"\n").rfind(b",")])  # last row loses its position
    lr = read_log(p, cfg())
    (f,) = lr.fingers
    assert f.status == "partial"
    assert f.n_samples == 299
    assert "line 302: expected 3 fields, got 2" in f.message


def test_blank_lines_keep_line_numbers_right(tmp_path):
    t, cur, phi = closing(300)
    p = write_csv(tmp_path / "bl.csv", t, cur, phi, comments=())
    text = p.read_text().splitlines()
    text.insert(5, "")  # a blank line 6
    text[150] = text[150].split(",")[0] + ",oops," + text[150].split(",")[2]
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(ReaderError, match=r"line 151: column 'current_a': 'oops'"):
        read_csv_log(p, cfg(), "bl")


def test_empty_finger_cells_dropped(tmp_path):
    t, cur, phi = closing(200)
    fingers = ["index"] * 200
    fingers[7] = ""
    p = write_csv(tmp_path / "ef.csv", t, cur, phi, finger=fingers, comments=())
    r = read_csv_log(p, cfg(), "ef")
    assert r.table.num_rows == 199
    assert r.problems == ("line 9: empty finger cell; row dropped",)
