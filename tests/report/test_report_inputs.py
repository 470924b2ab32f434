"""Bad inputs of ``report``: one InputError naming the file and the row, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from softcontact.errors import InputError
from softcontact.report.commands import run_report
from softcontact.report.inputs import read_contacts, read_labels, read_truth
from tests.report.report_fakes import CFG, MODEL, write_estimate_manifest

HEADER = "log_id,finger,contact,link,phalanx,position_fraction,dip_position"


def _labels(tmp_path: Path, *rows: str, header: str = HEADER) -> Path:
    p = tmp_path / "labels.csv"
    p.write_text("\n".join([header, *rows]) + "\n")
    return p


def _read(p: Path):
    return read_labels(
        p,
        link_phalanx=MODEL.phalanx,
        default_finger="index",
        dip_boundary=CFG.estimate.dip_ab_boundary,
    )


def test_good_labels_normalised(tmp_path):
    p = _labels(
        tmp_path,
        "a,index,true,7,DIP,0.7,",  # dip derived: B
        "b,,TRUE,5,,0.2,",  # finger defaulted, phalanx derived from the link
        "c,index,false,,none,,",
        "d,index,true,,MCP,,",  # phalanx only
    )
    df = _read(p).set_index("log_id")
    assert df.at["a", "dip_position"] == "B"
    assert df.at["b", "finger"] == "index"
    assert df.at["b", "phalanx"] == "PIP"
    assert not df.at["c", "contact"]
    assert df.at["c", "phalanx"] == "none"
    assert df.at["d", "link"] is pd_na()
    assert list(df["line"]) == [2, 3, 4, 5]


def pd_na():
    import pandas as pd

    return pd.NA


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ("a,index,yes,1,MCP,0.5,", "line 2: contact must be true or false, got 'yes'"),
        ("a,index,true,8,MCP,0.5,", "line 2: link 8 out of range 1-7"),
        ("a,index,true,0,MCP,0.5,", "line 2: link 0 out of range 1-7"),
        ("a,index,true,two,MCP,0.5,", "line 2: link must be an integer 1-7, got 'two'"),
        ("a,index,true,1.5,MCP,0.5,", "line 2: link must be an integer"),
        ("a,index,true,1,MCP,1.5,", "line 2: position_fraction must be a number in [0, 1]"),
        ("a,index,true,1,MCP,half,", "line 2: position_fraction must be a number"),
        ("a,index,true,1,PIP,0.5,", "line 2: link 1 is on the MCP phalanx, not PIP"),
        ("a,index,true,1,THUMB,0.5,", "line 2: phalanx must be MCP, PIP or DIP"),
        ("a,index,true,7,DIP,0.3,B", "line 2: dip_position B disagrees with position_fraction 0.3"),
        ("a,index,true,7,DIP,0.3,C", "line 2: dip_position must be A or B, got 'C'"),
        ("a,index,true,5,PIP,0.3,A", "line 2: dip_position A given for a PIP contact"),
        ("a,index,false,3,none,,", "line 2: contact is false but link"),
        ("a,index,false,,DIP,,", "line 2: contact is false but phalanx is 'DIP'"),
        (",index,true,1,MCP,0.5,", "line 2: empty log_id"),
    ],
)
def test_bad_label_values(tmp_path, row, message):
    p = _labels(tmp_path, row)
    with pytest.raises(InputError) as e:
        _read(p)
    assert str(e.value).startswith(str(p))
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_duplicate_label(tmp_path):
    p = _labels(tmp_path, "a,index,false,,none,,", "a,index,false,,none,,")
    with pytest.raises(InputError, match=r"line 3: .*already labelled on line 2"):
        _read(p)


def test_missing_label_columns(tmp_path):
    p = _labels(tmp_path, "a,index,true", header="log_id,finger,contact")
    with pytest.raises(InputError, match=r"missing column.*link, phalanx, position_fraction"):
        _read(p)


def test_empty_and_absent_labels(tmp_path):
    p = tmp_path / "labels.csv"
    p.write_text("")
    with pytest.raises(InputError, match="empty file"):
        _read(p)
    p.write_text(HEADER + "\n")
    with pytest.raises(InputError, match="no label rows"):
        _read(p)
    with pytest.raises(InputError, match="not found"):
        _read(tmp_path / "nope.csv")


def test_labels_matching_no_estimate(folder, tmp_path):
    _, est, _ = folder
    p = _labels(tmp_path, "zz1,index,false,,none,,", "zz2,index,false,,none,,")
    with pytest.raises(InputError, match=r"labels.csv: line 2: no label matches an estimate"):
        run_report(est, CFG, tmp_path / "r", labels=p, max_traces=0)
    assert not (tmp_path / "r").exists()


def test_missing_contacts(tmp_path):
    with pytest.raises(InputError, match=r"not a folder written by `softcontact estimate`"):
        run_report(tmp_path, CFG, tmp_path / "r", labels=None, max_traces=0)
    write_estimate_manifest(tmp_path)
    with pytest.raises(InputError, match=r"contacts\.parquet: not found"):
        run_report(tmp_path, CFG, tmp_path / "r", labels=None, max_traces=0)


def test_contacts_missing_column_and_garbage(tmp_path):
    pq.write_table(pa.table({"log_id": ["a"], "finger": ["index"]}), tmp_path / "contacts.parquet")
    with pytest.raises(InputError, match=r"missing column.*contact_detected"):
        read_contacts(tmp_path)
    (tmp_path / "contacts.parquet").write_bytes(b"not parquet at all")
    with pytest.raises(InputError, match="not a readable parquet file"):
        read_contacts(tmp_path)


def test_contacts_bad_phalanx_and_duplicates(folder, tmp_path):
    _, est, _ = folder
    t = pq.read_table(est / "contacts.parquet")
    ph = t["phalanx"].to_pylist()
    ph[2] = "THUMB"
    pq.write_table(
        t.set_column(t.schema.get_field_index("phalanx"), "phalanx", pa.array(ph)),
        tmp_path / "contacts.parquet",
    )
    with pytest.raises(InputError, match="row 2: phalanx must be one of MCP, PIP, DIP"):
        read_contacts(tmp_path)
    pq.write_table(pa.concat_tables([t, t.slice(0, 1)]), tmp_path / "contacts.parquet")
    with pytest.raises(
        InputError, match="row 11: log_id 'c01', finger 'index', closing 0 appears twice"
    ):
        read_contacts(tmp_path)


def test_truth_optional_and_checked(tmp_path):
    assert read_truth(tmp_path / "truth.csv") is None
    (tmp_path / "truth.csv").write_text("log_id,finger,t_contact_s\na,index,soon\n")
    with pytest.raises(InputError, match="line 2: t_contact_s must be a number, got 'soon'"):
        read_truth(tmp_path / "truth.csv")
    (tmp_path / "truth.csv").write_text("log_id,finger,t_contact_s,other\na,index,,x\n")
    df = read_truth(tmp_path / "truth.csv")
    assert df["t_contact_s"].isna().all()
    assert df["ta_contact_nmm"].isna().all()
