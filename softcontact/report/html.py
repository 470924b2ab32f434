"""The report's ``index.html``: one static page, no scripts, relative links only.

It opens from the file system (``file://``) and shows, in this order: the success rates
(Fig. 17), notes on what could not be evaluated, K_c against the model (Figs. 13b, 15b), the
phalanx confusion, the K_c distribution, contact timing, outcome counts, the whole summary
table, the trace plots (Fig. 11), the per-log table (estimate against label), the data files
and the run's provenance. :func:`render_index` only builds the text; the caller writes it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from urllib.parse import quote

import pandas as pd

__all__ = ["Picture", "render_index"]


@dataclass(frozen=True)
class Picture:
    """An image of the report: path relative to index.html, title and caption."""

    src: str
    title: str
    caption: str = ""


_CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1200px;
       color: #222; padding: 0 1em; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.bad td { background: #fde8e0; } tr.none td { color: #888; }
.rates td.big { font-size: 1.4em; font-weight: bold; }
.note { background: #fff6d5; border-left: 4px solid #e0b000; padding: 0.4em 0.8em; }
figure { margin: 0.8em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
.gallery figure { display: inline-block; width: 48%; vertical-align: top; margin-right: 1%; }
.prov { font-size: 0.85em; color: #555; }
.wide { max-width: 100%; overflow-x: auto; }
table.per { font-size: 0.8em; } table.per th, table.per td { padding: 0.2em 0.4em; }
table.per td { overflow-wrap: anywhere; max-width: 16em; }
"""


def _e(v: object) -> str:
    return html.escape(str(v), quote=True)


def _href(rel: str) -> str:
    return _e(quote(rel, safe="/"))


def _fmt(v: object, unit: str = "") -> str:
    if v is None or v is pd.NA:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        if unit == "1":
            return f"{100 * v:.1f} %"
        return f"{v:.4g}"
    return str(v)


def _call(contact: object, phalanx: object, link: object, fraction: object, dip: object) -> str:
    """One cell for a contact call or label: ``DIP B · link 7 · 0.8``, ``no contact``, or
    ``–`` when there is none."""
    if contact is None or contact is pd.NA or (isinstance(contact, float) and math.isnan(contact)):
        return "–"
    if not bool(contact):
        return "no contact"
    head = " ".join(_fmt(v) for v in (phalanx, dip) if _fmt(v) not in ("–", "none"))
    bits = [head or "contact"]
    if _fmt(link) != "–":
        bits.append(f"link {_fmt(link)}")
    if _fmt(fraction) != "–":
        bits.append(f"{float(fraction):.2f}")  # type: ignore[arg-type]
    return " · ".join(bits)


def _table(
    headers: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    cls: str = "",
    row_classes: Sequence[str] | None = None,
) -> str:
    """Cells are already-escaped HTML."""
    out = [f'<table class="{cls}">' if cls else "<table>", "<tr>"]
    out += [f"<th>{_e(h)}</th>" for h in headers]
    out.append("</tr>")
    for i, r in enumerate(rows):
        rc = row_classes[i] if row_classes else ""
        out.append(f'<tr class="{rc}">' if rc else "<tr>")
        for c in r:
            num = c[:1].isdigit() or (c[:1] in "-−+" and c[1:2].isdigit())
            out.append(f'<td class="num">{c}</td>' if num else f"<td>{c}</td>")
        out.append("</tr>")
    out.append("</table>")
    return "\n".join(out)


def _figure(p: Picture) -> str:
    cap = f"<figcaption><b>{_e(p.title)}</b>. {_e(p.caption)}</figcaption>"
    return (
        f'<figure><a href="{_href(p.src)}"><img src="{_href(p.src)}" alt="{_e(p.title)}"></a>'
        f"{cap}</figure>"
    )


def _rows(summary: pd.DataFrame, section: str) -> pd.DataFrame:
    return summary[summary["section"] == section]


def render_index(
    *,
    summary: pd.DataFrame,
    per_log: pd.DataFrame,
    pictures: Sequence[Picture],
    traces: Sequence[Picture],
    files: Sequence[tuple[str, str]],
    notes: Sequence[str],
    provenance: Sequence[tuple[str, str]],
    labelled: bool,
) -> str:
    """The report page as HTML text.

    Parameters
    ----------
    summary : :data:`softcontact.report.metrics.SUMMARY` rows.
    per_log : :data:`softcontact.report.metrics.PER_LOG` rows.
    pictures : the summary pictures (relative paths); shown in their sections by file name.
    traces : the trace plots, one per (log, finger, closing).
    files : (relative path, description) of the data files written beside index.html.
    notes : plain-text notes shown near the top (what could not be evaluated, and why).
    provenance : (key, value) pairs: pipeline, time, inputs, versions.
    labelled : whether labels were given (without them no rate is shown).
    """
    by_name = {p.src: p for p in pictures}
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        "<title>softcontact report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>softcontact report</h1>",
        '<p class="prov">' + " · ".join(f"{_e(k)}: {_e(v)}" for k, v in provenance[:3]) + "</p>",
    ]

    # ---- success rates first
    parts.append("<h2>Success rates</h2>")
    succ = _rows(summary, "success")
    if labelled and len(succ):
        rows = []
        for group, title in (
            ("contact_detection", "Contact detection"),
            ("phalanx", "Phalanx"),
            ("dip_position", "DIP position A/B"),
        ):
            r = succ[(succ["group"] == group) & (succ["metric"] == "success_rate")]
            e2e = succ[(succ["group"] == group) & (succ["metric"] == "end_to_end_rate")]
            if not len(r):
                continue
            r = r.iloc[0]
            e2e_txt = (
                f"{_fmt(float(e2e['value'].iloc[0]), '1')} "
                f"({int(e2e['count'].iloc[0])}/{int(e2e['n'].iloc[0])})"
                if len(e2e)
                else "–"
            )
            rows.append(
                [
                    _e(title),
                    f'<span class="big">{_e(_fmt(float(r["value"]), "1"))}</span>',
                    f"{int(r['count'])}/{int(r['n'])}",
                    _e(r["definition"]),
                    _e(e2e_txt),
                ]
            )
        parts.append(
            _table(
                ["group", "success rate", "n/N", "over", "end to end (misses count as wrong)"],
                rows,
                cls="rates",
            )
        )
    else:
        parts.append(
            '<p class="note">No labels were given: no success rate, K_c error or timing can '
            "be computed. Outcome counts, the K_c distribution and traces follow.</p>"
        )
    if "success_rates.png" in by_name:
        parts.append(_figure(by_name["success_rates.png"]))
    for n in notes:
        parts.append(f'<p class="note">{_e(n)}</p>')

    # ---- K_c
    kc = _rows(summary, "kc")
    if len(kc):
        parts.append("<h2>K_c against the model</h2>")
        groups = list(dict.fromkeys(kc["group"]))
        rows = []
        for g in groups:
            gr = kc[kc["group"] == g].set_index("metric")
            rows.append(
                [
                    _e(g),
                    str(int(gr["n"].iloc[0])),
                    _e(_fmt(float(gr.at["mae", "value"]))),
                    _e(_fmt(float(gr.at["sd", "value"]))),
                    _e(_fmt(float(gr.at["bias", "value"]))),
                    _e(_fmt(float(gr.at["rel_mae", "value"]), "1")),
                ]
            )
        parts.append(
            _table(
                ["labelled phalanx", "n", "MAE (N·mm/rad)", "SD of |error|", "bias", "MAE / K_c"],
                rows,
            )
        )
    for name in ("kc_scatter.png", "confusion.png", "kc_distribution.png"):
        if name in by_name:
            if name == "confusion.png":
                parts.append("<h2>Phalanx confusion</h2>")
            if name == "kc_distribution.png":
                parts.append("<h2>K_c distribution</h2>")
            parts.append(_figure(by_name[name]))

    # ---- timing
    tim = _rows(summary, "timing")
    if len(tim):
        parts.append("<h2>Contact timing (against the simulator's truth)</h2>")
        parts.append(
            _table(
                ["quantity", "metric", "value", "unit", "n", "definition"],
                [
                    [
                        _e(r.group),
                        _e(r.metric),
                        _e(_fmt(r.value)),
                        _e(r.unit),
                        str(r.n),
                        _e(r.definition),
                    ]
                    for r in tim.itertuples(index=False)
                ],
            )
        )

    # ---- outcomes
    out = _rows(summary, "outcome")
    cov = _rows(summary, "coverage")
    parts.append("<h2>Outcomes</h2>")
    parts.append(
        _table(
            ["status / flag", "count", "of"],
            [[_e(r.group), str(r.count), str(r.n)] for r in out.itertuples(index=False)]
            + [[_e(r.group), str(r.count), str(r.n)] for r in cov.itertuples(index=False)],
        )
    )

    # ---- whole summary
    parts.append("<h2>Summary table</h2>")
    parts.append(
        '<p>Every row of <a href="summary.parquet">summary.parquet</a>: rates have '
        "value = count / n.</p>"
    )
    parts.append(
        _table(
            ["section", "group", "metric", "value", "count", "n", "unit", "definition"],
            [
                [
                    _e(r.section),
                    _e(r.group),
                    _e(r.metric),
                    _e(_fmt(r.value, r.unit)),
                    str(r.count),
                    str(r.n),
                    _e(r.unit),
                    _e(r.definition),
                ]
                for r in summary.itertuples(index=False)
            ],
        )
    )

    # ---- traces
    parts.append("<h2>Traces (cf. Fig. 11)</h2>")
    if traces:
        parts.append(
            "<p>T_a and K_a against θ_a (left) and time (right); grey rest, blue preshaping, "
            "orange contact; the star and dotted line mark the detected contact; dashed black "
            "is the model's free closing; the thick pink segment is the measured K_c over the "
            "estimator's ΔT_a window.</p>"
        )
        parts.append('<div class="gallery">')
        parts += [_figure(p) for p in traces]
        parts.append("</div>")
    else:
        parts.append("<p>No trace plot (none requested, or no traces in the estimates).</p>")

    # ---- per closing: 13 columns (the call and the label each in one cell) fit 1280 px
    parts.append("<h2>Per closing: estimate against label</h2>")
    rows, classes = [], []
    for r in per_log.itertuples(index=False):
        rows.append(
            [
                _e(r.log_id),
                _e(r.finger),
                _e(_fmt(r.closing)),
                _e(r.verdict),
                _e(_call(r.contact_detected, r.phalanx, r.link, r.position_fraction,
                         r.dip_position)),
                _e(_fmt(r.kc_measured_nmm_per_rad)),
                _e(_fmt(r.ta_contact_nmm)),
                _e(_fmt(r.confidence)),
                _e(_fmt(r.contact_mode)),
                _e(_fmt(r.status)),
                _e(_call(r.true_contact, r.true_phalanx, r.true_link, r.true_position_fraction,
                         r.true_dip_position)),
                _e(_fmt(r.kc_label_model_nmm_per_rad)),
                _e(_fmt(r.dt_contact_s)),
            ]
        )  # fmt: skip
        v = str(r.verdict)
        classes.append(
            "" if v == "correct" else ("none" if v in ("unlabelled", "no estimate") else "bad")
        )
    headers = [
        "log_id", "finger", "closing", "verdict", "estimate", "K_c (N·mm/rad)", "T_a,c (N·mm)",
        "confidence", "contact mode", "status", "label", "model K_c at label", "Δt (s)",
    ]  # fmt: skip
    parts.append('<div class="wide">')
    parts.append(_table(headers, rows, row_classes=classes, cls="per"))
    parts.append("</div>")
    parts.append(
        '<p class="prov">estimate and label: phalanx, link, fraction along the link and DIP '
        "position (A/B); every column is in per_log.parquet.</p>"
    )

    # ---- files and provenance
    parts.append("<h2>Data files</h2><ul>")
    parts += [f'<li><a href="{_href(f)}">{_e(f)}</a> — {_e(d)}</li>' for f, d in files]
    parts.append("</ul>")
    parts.append("<h2>Provenance</h2>")
    parts.append(_table(["key", "value"], [[_e(k), _e(v)] for k, v in provenance]))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
