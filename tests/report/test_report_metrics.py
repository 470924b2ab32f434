"""The report's numbers against a hand-computed fixture (conftest.CASES).

Expected values are worked out by hand from the fixture's comments:
10 labelled closings with an estimate; 8 true contacts, 7 detected; 2 no-contact closings, one
false alarm; one estimate without a label (u11) and one label without an estimate (m12).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from softcontact.report.metrics import CONFUSION, PER_LOG, SUMMARY
from tests.report.conftest import GOLDEN_KC


def _get(summary: pd.DataFrame, section: str, group: str, metric: str) -> pd.Series:
    r = summary[
        (summary["section"] == section)
        & (summary["group"] == group)
        & (summary["metric"] == metric)
    ]
    assert len(r) == 1, (section, group, metric)
    return r.iloc[0]


@pytest.fixture(scope="module")
def summary(report) -> pd.DataFrame:
    out, _ = report
    t = pq.read_table(out / "summary.parquet")
    assert t.schema.equals(SUMMARY, check_metadata=False)
    return t.to_pandas()


def test_success_rates_by_hand(summary):
    # detection: c01–c07 right, c08 missed, n09 right, n10 false alarm → 8 of 10
    r = _get(summary, "success", "contact_detection", "success_rate")
    assert (r["count"], r["n"]) == (8, 10)
    assert r["value"] == pytest.approx(0.8)
    # phalanx over detected true contacts c01–c07: c04 wrong → 6 of 7; end to end 6 of 8
    r = _get(summary, "success", "phalanx", "success_rate")
    assert (r["count"], r["n"]) == (6, 7)
    assert r["value"] == pytest.approx(6 / 7)
    r = _get(summary, "success", "phalanx", "end_to_end_rate")
    assert (r["count"], r["n"]) == (6, 8)
    # DIP A/B over c05, c06, c07 (all called DIP): c06 wrong → 2 of 3
    r = _get(summary, "success", "dip_position", "success_rate")
    assert (r["count"], r["n"]) == (2, 3)
    # per phalanx: MCP 2/2, PIP 1/2, DIP 3/3
    for ph, (k, n) in {"MCP": (2, 2), "PIP": (1, 2), "DIP": (3, 3)}.items():
        r = _get(summary, "success", f"phalanx.{ph}", "success_rate")
        assert (r["count"], r["n"]) == (k, n)


def test_contact_mode_agreement_by_hand(summary):
    """Detected true contacts c01–c07 (7); truth says sticking for the two DIP-B ones (c06,
    c07), every estimate says sliding: 5 of 7 agree."""
    r = _get(summary, "success", "contact_mode", "success_rate")
    assert (r["count"], r["n"]) == (5, 7)
    assert r["value"] == pytest.approx(5 / 7)


def test_detection_and_false_alarms(summary):
    r = _get(summary, "detection", "no_contact", "false_alarm_rate")
    assert (r["count"], r["n"], r["value"]) == (1, 2, 0.5)
    r = _get(summary, "detection", "true_contact", "detected_rate")
    assert (r["count"], r["n"]) == (7, 8)


def test_kc_errors_by_hand(summary):
    # errors (measured − model): MCP +0.2, −0.4; PIP +0.3, −1.0; DIP +0.5, −0.6, 0.0
    r = _get(summary, "kc", "MCP", "mae")
    assert r["n"] == 2
    assert r["value"] == pytest.approx(0.3, abs=1e-9)
    assert _get(summary, "kc", "MCP", "sd")["value"] == pytest.approx(math.sqrt(0.02), abs=1e-9)
    assert _get(summary, "kc", "MCP", "bias")["value"] == pytest.approx(-0.1, abs=1e-9)
    assert _get(summary, "kc", "PIP", "mae")["value"] == pytest.approx(0.65, abs=1e-9)
    assert _get(summary, "kc", "PIP", "sd")["value"] == pytest.approx(0.7 / math.sqrt(2), abs=1e-9)
    assert _get(summary, "kc", "DIP", "mae")["value"] == pytest.approx(1.1 / 3, abs=1e-9)
    # SD of |e| = (0.5, 0.6, 0.0): mean 11/30, squared deviations sum 0.62/3, ddof 1
    assert _get(summary, "kc", "DIP", "sd")["value"] == pytest.approx(math.sqrt(0.62 / 6), abs=1e-9)
    r = _get(summary, "kc", "all", "mae")
    assert (r["n"], r["value"]) == (7, pytest.approx(3.0 / 7, abs=1e-9))
    assert _get(summary, "kc", "DIP-A", "mae")["n"] == 1
    assert _get(summary, "kc", "DIP-B", "mae")["value"] == pytest.approx(0.3, abs=1e-9)


def test_model_kc_at_labels_is_model_md_golden(report):
    out, _ = report
    per_log = pq.read_table(out / "per_log.parquet").to_pandas().set_index("log_id")
    for log_id, kc in GOLDEN_KC.items():
        assert per_log.at[log_id, "kc_label_model_nmm_per_rad"] == pytest.approx(kc, abs=2e-3)


def test_contact_time_errors_by_hand(summary):
    # Δt of c01–c07 = 0.01, −0.02, 0.03, 0.04, −0.05, 0, 0.1 → |Δt| sorted
    # 0, .01, .02, .03, .04, .05, .1; signed sorted −.05, −.02, 0, .01, .03, .04, .1
    r = _get(summary, "timing", "contact_time", "median_abs_error")
    assert r["n"] == 7
    assert r["value"] == pytest.approx(0.03, abs=1e-9)
    # numpy linear percentile: position 0.9·6 = 5.4 → 0.05 + 0.4·0.05
    assert _get(summary, "timing", "contact_time", "p90_abs_error")["value"] == pytest.approx(
        0.07, abs=1e-9
    )
    assert _get(summary, "timing", "contact_time", "max_abs_error")["value"] == pytest.approx(0.1)
    assert _get(summary, "timing", "contact_time", "median_error")["value"] == pytest.approx(0.01)
    assert _get(summary, "timing", "contact_torque", "median_abs_error")["value"] == pytest.approx(
        0.0, abs=1e-12
    )


def test_outcomes_and_coverage(summary):
    assert _get(summary, "outcome", "ok", "count")["count"] == 10
    assert _get(summary, "outcome", "ambiguous", "count")["count"] == 1
    assert _get(summary, "outcome", "contact_detected", "count")["count"] == 9
    assert _get(summary, "coverage", "estimates", "count")["count"] == 11
    assert _get(summary, "coverage", "labelled", "count")["count"] == 10
    assert _get(summary, "coverage", "unlabelled", "count")["count"] == 1
    assert _get(summary, "coverage", "labels_without_estimate", "count")["count"] == 1


def test_confusion_by_hand(report):
    out, _ = report
    t = pq.read_table(out / "confusion.parquet")
    assert t.schema.equals(CONFUSION, check_metadata=False)
    c = {(r["true_phalanx"], r["estimated_phalanx"]): r["count"] for r in t.to_pylist()}
    assert c[("MCP", "MCP")] == 2
    assert c[("MCP", "none")] == 1
    assert c[("PIP", "PIP")] == 1
    assert c[("PIP", "MCP")] == 1
    assert c[("DIP", "DIP")] == 3
    assert c[("none", "none")] == 1
    assert c[("none", "MCP")] == 1
    assert sum(c.values()) == 10
    assert len(c) == 16  # the full 4 × 4 grid, zeros included


def test_per_log_verdicts(report):
    out, _ = report
    t = pq.read_table(out / "per_log.parquet")
    assert t.schema.equals(PER_LOG, check_metadata=False)
    v = dict(zip(t["log_id"].to_pylist(), t["verdict"].to_pylist(), strict=True))
    assert v == {
        "c01": "correct",
        "c02": "correct",
        "c03": "correct",
        "c04": "wrong phalanx",
        "c05": "correct",
        "c06": "wrong DIP position",
        "c07": "correct",
        "c08": "missed",
        "n09": "correct",
        "n10": "false alarm",
        "u11": "unlabelled",
        "m12": "no estimate",
    }


def test_summary_dict_and_text(report):
    _, res = report
    s = res.summary
    assert res.exit_code == 0
    assert s["success"]["contact_detection"] == {"rate": 0.8, "count": 8, "n": 10}
    assert s["success"]["phalanx"]["count"] == 6
    assert s["outcomes"]["ok"] == 10
    lines = res.text.splitlines()
    i_rates = next(i for i, x in enumerate(lines) if x.startswith("Success rates"))
    i_kc = next(i for i, x in enumerate(lines) if x.startswith("K_c"))
    assert i_rates < i_kc
    assert "80.0 %" in lines[i_rates + 1]
    assert "8/10" in lines[i_rates + 1]
    assert lines[-1].startswith("Report: ")
    assert lines[-1].endswith("index.html")
    json.dumps(s)  # serialisable


def test_no_fake_rates_without_labels(report_nolabels):
    out, res = report_nolabels
    summary = pq.read_table(out / "summary.parquet").to_pandas()
    assert not summary["section"].isin(["success", "kc", "timing", "detection"]).any()
    assert _get(summary, "outcome", "ok", "count")["count"] == 10
    d = summary[summary["section"] == "kc_distribution"]
    # estimated MCP calls: c01, c02, c04, n10, u11 → 5
    assert int(d[(d["group"] == "MCP") & (d["metric"] == "median")]["n"].iloc[0]) == 5
    assert not (out / "confusion.parquet").exists()
    assert not (out / "success_rates.png").exists()
    assert (out / "kc_distribution.png").is_file()
    assert "No labels" in res.text
    assert "%" not in res.text
    assert res.summary["labelled"] is False
    assert np.isfinite(res.summary["kc_distribution"]["DIP"]["median"])
