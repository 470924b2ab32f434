"""Trace figures: the contact drawn on the plotted curve, raw panels, time from the log's
start; the per-closing table narrow enough for a 1280 px window."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from softcontact.config import load_pipeline
from softcontact.model import FingerModel
from softcontact.report import plots
from softcontact.report.html import _call

CFG = load_pipeline()
MODEL = FingerModel.from_config(CFG.finger)


def _trace(t0=1.7e9, gain=1.1):
    t = t0 + np.linspace(0.0, 5.0, 501)
    th = np.linspace(0.0, 1.0, t.size)
    ta = 20.0 * th * gain
    return pd.DataFrame(
        {
            "log_id": "x", "finger": "index", "closing": 0, "t_s": t,
            "current_a": ta / 60.0, "motor_position_rad": 160.0 * th - 40.0,
            "ta_nmm": ta, "theta_a_rad": th, "ka_nmm_per_rad": ta / np.maximum(th, 1e-3),
            "residual_rad": 0.0, "segment": ["preshaping"] * 250 + ["contact"] * 251,
        }
    )  # fmt: skip


def _row(trace, gain=1.1):
    t_c = float(trace["t_s"].iloc[250])
    return pd.Series(
        {
            "log_id": "x", "finger": "index", "closing": 0, "contact_detected": True,
            "t_contact_s": t_c, "theta_a_contact_rad": 0.5,
            "ta_contact_nmm": float(trace["ta_nmm"].iloc[250]) / gain,  # gain-corrected
            "kc_measured_nmm_per_rad": 20.0, "kc_model_nmm_per_rad": 21.0,
            "gain_correction": gain, "phalanx": "DIP", "status": "ok",
        }
    )  # fmt: skip


def test_the_contact_mark_sits_on_the_plotted_curve():
    tr = _trace()
    mark = plots._ContactMark.of(tr, _row(tr))
    assert mark is not None
    assert mark.ta_nmm == pytest.approx(float(tr["ta_nmm"].iloc[250]))
    assert mark.theta_rad == pytest.approx(float(tr["theta_a_rad"].iloc[250]))
    # the K_c slope is drawn in the plotted (uncorrected) torque: × the gain
    assert mark.kc_meas * mark.gain == pytest.approx(22.0)


def test_no_mark_outside_the_trace():
    tr = _trace()
    row = _row(tr)
    row["t_contact_s"] = float(tr["t_s"].iloc[-1]) + 10.0
    assert plots._ContactMark.of(tr, row) is None


def test_trace_figure_has_raw_panels_and_a_relative_time_axis(tmp_path, monkeypatch):
    tr = _trace()
    seen = {}

    def keep(fig, path):
        seen["fig"] = fig

    monkeypatch.setattr(plots, "_save", keep)
    plots.plot_trace(tr, _row(tr), MODEL, tmp_path / "t.png", kc_window_nmm=1.5, t0_s=1.7e9)
    axes = [a for a in seen["fig"].axes if a.get_label() != "inset_axes"]
    ylabels = " ".join(a.get_ylabel() for a in axes)
    assert "motor current as logged (A)" in ylabels
    assert "motor position as logged (rad)" in ylabels
    time_axes = [a for a in axes if "time since" in a.get_xlabel()]
    assert len(time_axes) == 4
    for a in time_axes:
        lo, hi = a.get_xlim()
        assert -1.0 < lo < 1.0 and hi < 10.0  # seconds from the log's start, not 1.7e9


def test_trace_png_is_written(tmp_path):
    tr = _trace()
    plots.plot_trace(tr, _row(tr), MODEL, tmp_path / "t.png", kc_window_nmm=1.5)
    assert (tmp_path / "t.png").stat().st_size > 10_000


def test_call_cells():
    assert _call(True, "DIP", 7, 0.8, "B") == "DIP B · link 7 · 0.80"
    assert _call(False, None, None, float("nan"), None) == "no contact"
    assert _call(pd.NA, None, None, float("nan"), None) == "–"


def test_per_closing_table_fits_a_1280px_window(report):
    out, _ = report
    html = (out / "index.html").read_text(encoding="utf-8")
    assert "max-width: 1200px" in html and '<div class="wide">' in html
    table = html[html.index('<table class="per">') :]
    table = table[: table.index("</table>")]
    header = re.findall(r"<th>(.*?)</th>", table)
    assert len(header) <= 13
    # the widest unbreakable word of each column, at ~7 px per character at 0.8 em
    words = [max(len(w) for w in h.split()) for h in header]
    assert sum(7 * w + 12 for w in words) < 1200
