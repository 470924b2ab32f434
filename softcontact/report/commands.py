"""``softcontact report``: estimates (and labels) → summary parquet, pictures and index.html.

:func:`run_report` reads ``ESTIMATES/contacts.parquet`` and the traces beside it, joins the
labels (and the simulator's ``truth.csv`` beside them, when present), computes the paper's
evaluation (:mod:`softcontact.report.metrics`: Fig. 17's success rates, Figs. 13b/15b's K_c
against the model, contact-time errors, false alarms, confusion, outcomes), draws the
pictures (:mod:`softcontact.report.plots`) and writes one static page
(:mod:`softcontact.report.html`). The output folder is staged and swapped in whole, under
its lock (:mod:`softcontact.io.stagefolder`): a failed run leaves the previous report as it
was. The estimates must be an estimate output of ours (its manifest); when they were made
with other ingest-stage settings than this pipeline's, the report says so (stderr, a note on
the page and ``ingest_settings_differ`` in its manifest).

Output folder::

    OUT/index.html           the page (relative links only, no scripts)
    OUT/summary.parquet      tidy rows: section, group, metric, value, count, n, unit, definition
    OUT/confusion.parquet    labelled × estimated phalanx counts (with labels only)
    OUT/per_log.parquet      one row per (log_id, finger, closing): estimate, label, verdict
    OUT/summary.json         the machine summary (what ``--json`` prints)
    OUT/manifest.json        the stage folder's manifest
    OUT/success_rates.png, kc_scatter.png, confusion.png (with labels), kc_distribution.png
    OUT/traces/<log_id>__<finger>[__c<k>].png   at most ``max_traces`` of them (closing k > 0
                                                named)
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import softcontact
from softcontact.config import PipelineConfig
from softcontact.errors import EXIT_OK, InputError, UsageError
from softcontact.estimate.commands import RunPooling
from softcontact.ingest.settings import compare_settings, ingest_settings
from softcontact.io.stagefolder import (
    check_ours,
    clean_stale,
    folder_lock,
    read_manifest,
    stage_manifest,
    staged,
    write_manifest,
)
from softcontact.model import FingerModel
from softcontact.progress import NULL, Progress
from softcontact.report import html as html_mod
from softcontact.report import plots
from softcontact.report.inputs import (
    find_traces,
    read_contacts,
    read_labels,
    read_trace,
    read_truth,
)
from softcontact.report.metrics import (
    CONFUSION,
    PER_LOG,
    SUMMARY,
    confusion_table,
    per_log_table,
    summary_table,
)
from softcontact.results import CommandResult, warn_stderr
from softcontact.schema import CLOSING_KEY

__all__ = ["STAGE", "run_report"]

STAGE = "report"
_MAX_TRACE_NAME = 120

_BASIS = {
    "contact_detection": "all labelled closings",
    "phalanx": "true contacts that were detected",
    "dip_position": "true DIP contacts detected and called DIP",
}
_GROUP_TITLES = {
    "contact_detection": "contact detection",
    "phalanx": "phalanx",
    "dip_position": "DIP position A/B",
}


def run_report(
    estimates: Path,
    cfg: PipelineConfig,
    out: Path,
    *,
    labels: Path | None = None,
    max_traces: int = 12,
    progress: Progress = NULL,
    warn: Callable[[str], None] | None = None,
    wait: bool = False,
) -> CommandResult:
    """Write the report of an estimates folder into ``out`` (replaced whole, atomically).

    Parameters
    ----------
    estimates : folder written by ``softcontact estimate`` (contacts.parquet, traces/).
    cfg : the pipeline (its finger gives the model K_c and the free curve).
    out : the report folder; it must not hold the estimates or the labels, and if it exists
        it must be empty or a previous report.
    labels : ``labels.csv`` (docs/formats.md), optional. A ``truth.csv`` beside it is used when
        present (contact-time errors).
    max_traces : at most this many trace plots (0: none).
    progress : progress display (the trace plots are tracked).
    warn : where notes go (default: stderr).
    wait : wait for another softcontact writing ``out`` instead of failing.

    Returns
    -------
    CommandResult with exit code 0, ``summary`` (JSON-serialisable dict) and ``text`` (the
    plain-text summary: success rates first, then K_c, Δt, outcomes, path of index.html).

    Raises
    ------
    InputError
        ``estimates`` not an estimate output of ours; contacts.parquet missing or
        malformed; labels with missing columns or bad values;
        labels that match no estimate at all.
    UsageError
        ``out`` would overwrite the estimates or the labels.
    OutputError
        ``out`` is a file or a non-empty folder that is not a report; another process is
        writing it; a write fails.
    """
    estimates = Path(estimates)
    out = Path(out)
    labels = Path(labels) if labels is not None else None
    _check_out(out, estimates, labels)
    differ = _settings_differ(estimates, cfg, warn or warn_stderr)
    with folder_lock(out, wait=wait, notify=warn or warn_stderr):
        check_ours(out, STAGE)
        clean_stale(out.parent)
        return _report(estimates, cfg, out, labels, max_traces, progress, differ)


def _settings_differ(
    estimates: Path, cfg: PipelineConfig, warn: Callable[[str], None]
) -> list[str]:
    """The ingest-stage keys in which the estimates' pipeline differs from ``cfg`` (said on
    stderr); InputError when ``estimates`` is not an estimate output of ours."""
    m = stage_manifest(estimates, "estimate")
    recorded = m.get("ingest_settings") or {}
    own = ingest_settings(cfg)
    diff = compare_settings(recorded, own)
    if diff.differing:
        warn(
            f"{estimates} was estimated with {m.get('pipeline')}, whose ingest settings "
            f"differ from {cfg.source} ({diff.describe(recorded, own)}); the report's model "
            f"figures use {cfg.source}"
        )
    return list(diff.differing)


def _report(
    estimates: Path,
    cfg: PipelineConfig,
    out: Path,
    labels: Path | None,
    max_traces: int,
    progress: Progress,
    differ: list[str],
) -> CommandResult:
    contacts = read_contacts(estimates)
    model = FingerModel.from_config(cfg.finger)
    lab_df = truth = None
    truth_path = None
    if labels is not None:
        lab_df = read_labels(
            labels,
            link_phalanx=model.phalanx,
            default_finger=cfg.finger.name,
            dip_boundary=cfg.estimate.dip_ab_boundary,
        )
        keys = set(contacts[list(CLOSING_KEY)].itertuples(index=False, name=None))
        matched = [k in keys for k in lab_df[list(CLOSING_KEY)].itertuples(index=False, name=None)]
        if not any(matched):
            r = lab_df.iloc[0]
            raise InputError(
                f"{labels}: line {int(r['line'])}: no label matches an estimate in "
                f"{estimates / 'contacts.parquet'} (first: log_id {r['log_id']!r}, finger "
                f"{r['finger']!r})"
            )
        truth_path = labels.parent / "truth.csv"
        truth = read_truth(truth_path)
        if truth is None:
            truth_path = None

    per_log = per_log_table(contacts, lab_df, truth, model)
    summary = summary_table(per_log)
    confusion = confusion_table(per_log) if lab_df is not None else None
    notes = _notes(per_log, summary, lab_df is not None, truth is not None)
    if differ:
        notes.append(
            "The estimates were made with other ingest settings than this report's pipeline "
            f"({', '.join(differ)})."
        )
    learned = RunPooling.from_manifest(read_manifest(estimates) or {})
    for finger, fit in sorted(learned.gains.items()):
        notes.append(
            f"K_c of finger {finger} corrected by the {fit.describe()} (docs/model.md §9.4)."
        )
    if learned.friction is not None:
        notes.append(
            f"Contacts classified under the {learned.friction.describe()} (docs/model.md §9.3)."
        )
    generated = datetime.now(UTC).replace(microsecond=0).isoformat()
    provenance = [
        ("pipeline", cfg.name),
        ("generated (UTC)", generated),
        ("estimates", str(estimates)),
        ("labels", str(labels) if labels else "none"),
        ("truth", str(truth_path) if truth_path else "none"),
        ("pipeline file", cfg.source),
        ("pipeline sha256", cfg.digest or "–"),
        ("softcontact", softcontact.__version__),
    ]

    trace_dirs = find_traces(estimates, contacts["log_id"])
    chosen = _choose_traces(per_log, trace_dirs, max_traces)
    files: list[tuple[str, str]] = []
    trace_pics: list[html_mod.Picture] = []
    with staged(out) as stage:
        _write_parquet(summary, SUMMARY, stage / "summary.parquet")
        files.append(("summary.parquet", "tidy summary rows (schema in the page's table)"))
        _write_parquet(per_log, PER_LOG, stage / "per_log.parquet")
        files.append(
            ("per_log.parquet", "one row per (log_id, finger, closing): estimate and label")
        )
        if confusion is not None:
            _write_parquet(confusion, CONFUSION, stage / "confusion.parquet")
            files.append(("confusion.parquet", "labelled × estimated phalanx counts"))

        pictures = []
        if lab_df is not None:
            plots.plot_success_rates(summary, stage / "success_rates.png")
            pictures.append(
                html_mod.Picture(
                    "success_rates.png",
                    "Success rates (cf. Fig. 17)",
                    "Contact detection over all labelled closings; phalanx over detected true "
                    "contacts; DIP A/B over true DIP contacts detected and called DIP.",
                )
            )
            plots.plot_kc_scatter(per_log, summary, stage / "kc_scatter.png")
            pictures.append(
                html_mod.Picture(
                    "kc_scatter.png",
                    "Estimated vs analytical K_c (cf. Figs. 13b, 15b)",
                    "Analytical K_c: the model at the labelled link and fraction and the "
                    "measured contact torque. MAE = mean |error|, SD = SD of |error|.",
                )
            )
            assert confusion is not None
            plots.plot_confusion(confusion, stage / "confusion.png")
            pictures.append(
                html_mod.Picture(
                    "confusion.png",
                    "Phalanx confusion",
                    "Rows: labelled phalanx (none = no contact); columns: estimate "
                    "(none = no contact detected).",
                )
            )
        plots.plot_kc_distribution(
            per_log,
            model,
            stage / "kc_distribution.png",
            ta_range_nmm=(cfg.tables.ta_min_nmm, cfg.tables.ta_max_nmm),
            fraction_range=(cfg.tables.fraction_min, cfg.tables.fraction_max),
        )
        pictures.append(
            html_mod.Picture(
                "kc_distribution.png",
                "Measured K_c per estimated phalanx",
                "Grey: the model's first-contact K_c range of the phalanx over the pipeline's "
                f"table grid (T_a {cfg.tables.ta_min_nmm:g}–{cfg.tables.ta_max_nmm:g} N·mm).",
            )
        )

        if chosen:
            (stage / "traces").mkdir()
        used_names: set[str] = set()
        log_starts = _log_starts(contacts)
        for i in progress.track(chosen, total=len(chosen), description="report: traces"):
            row = per_log.loc[i]
            closing = int(row["closing"])
            name = _trace_name(str(row["log_id"]), str(row["finger"]), closing, used_names)
            try:
                trace = read_trace(trace_dirs[str(row["log_id"])], str(row["finger"]), closing)
            except InputError as exc:
                notes.append(f"trace not plotted: {exc}")
                continue
            plots.plot_trace(
                trace,
                row,
                model,
                stage / "traces" / name,
                kc_window_nmm=cfg.estimate.kc_window_nmm,
                t0_s=log_starts.get((str(row["log_id"]), str(row["finger"]))),
            )
            trace_pics.append(
                html_mod.Picture(
                    f"traces/{name}",
                    _closing_title(row),
                    f"verdict: {row['verdict']}",
                )
            )
        n_without = int(
            sum(
                1
                for r in per_log.itertuples(index=False)
                if r.estimated and r.log_id not in trace_dirs
            )
        )
        if n_without:
            notes.append(f"{n_without} estimate(s) have no trace in {estimates / 'traces'}.")

        result_summary = _summary_dict(
            summary, confusion, per_log, notes, out, cfg, generated, len(trace_pics)
        )
        files.append(("summary.json", "the machine summary (softcontact report --json)"))
        with open(stage / "summary.json", "w", encoding="utf-8") as fh:
            json.dump(result_summary, fh, indent=2)
            fh.write("\n")
        page = html_mod.render_index(
            summary=summary,
            per_log=per_log,
            pictures=pictures,
            traces=trace_pics,
            files=files,
            notes=notes,
            provenance=provenance,
            labelled=lab_df is not None,
        )
        (stage / "index.html").write_text(page, encoding="utf-8")
        write_manifest(
            stage,
            stage=STAGE,
            cfg=cfg,
            inputs=[str(estimates), *([str(labels)] if labels else [])],
            ingest_settings_differ=differ,
        )

    return CommandResult(EXIT_OK, result_summary, _text(result_summary))


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------


def _check_out(out: Path, estimates: Path, labels: Path | None) -> None:
    o = out.resolve()
    e = estimates.resolve()
    if o == e or o in e.parents:
        raise UsageError(f"--out {out}: would replace the estimates folder {estimates}")
    if labels is not None and o in labels.resolve().parents:
        raise UsageError(f"--out {out}: would replace the labels file {labels}")


def _write_parquet(df: pd.DataFrame, schema: pa.Schema, path: Path) -> None:
    table = pa.Table.from_pandas(df[schema.names], schema=schema, preserve_index=False)
    pq.write_table(table, path)


def _log_starts(contacts: pd.DataFrame) -> dict[tuple[str, str], float]:
    """Each (log, finger)'s first sample (s): the earliest start of its closings."""
    t = pd.to_numeric(contacts["t_start_s"], errors="coerce")
    first = t.groupby([contacts["log_id"], contacts["finger"]]).min()
    return {k: float(v) for k, v in first.items() if math.isfinite(v)}


def _closing_title(row: Any) -> str:
    """``log / finger``, with ``· closing k`` for every closing but a log's first."""
    k = int(row["closing"])
    return f"{row['log_id']} / {row['finger']}" + (f" · closing {k}" if k else "")


def _trace_name(log_id: str, finger: str, closing: int, used: set[str]) -> str:
    stem = f"{log_id}__{finger}" + (f"__c{closing}" if closing else "")
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "trace"
    if len(base) > _MAX_TRACE_NAME:  # a file name has at most 255 bytes
        digest = hashlib.sha256(f"{log_id}\0{finger}\0{closing}".encode()).hexdigest()[:12]
        base = f"{base[: _MAX_TRACE_NAME - 13]}-{digest}"
    name, k = f"{base}.png", 2
    while name in used:
        name, k = f"{base}-{k}.png", k + 1
    used.add(name)
    return name


def _choose_traces(per_log: pd.DataFrame, trace_dirs: dict[str, Path], n: int) -> list[int]:
    """Row indices to plot: wrong calls first, then round-robin over estimated phalanx (none
    included) so that every kind of closing is shown; log_id order within each."""
    if n <= 0:
        return []
    cand = per_log[per_log["estimated"] & per_log["log_id"].isin(list(trace_dirs))]
    bad = cand["verdict"].isin(
        ["missed", "false alarm", "wrong phalanx", "unclassified", "wrong DIP position"]
    )
    chosen = list(cand.index[bad])[:n]
    rest = cand[~bad]
    key = rest["phalanx"].astype(object).where(rest["contact_detected"].fillna(False), "none")
    key = key.fillna("unclassified")
    queues = [list(rest.index[key == k]) for k in ("MCP", "PIP", "DIP", "none", "unclassified")]
    while len(chosen) < n and any(queues):
        for q in queues:
            if q and len(chosen) < n:
                chosen.append(q.pop(0))
    return chosen


def _notes(per_log: pd.DataFrame, summary: pd.DataFrame, labelled: bool, truth: bool) -> list[str]:
    notes = []
    if labelled:
        unl = per_log[per_log["estimated"] & ~per_log["labelled"]]
        if len(unl):
            ids = ", ".join(_closing_ids(unl))
            notes.append(f"{len(unl)} estimate(s) have no label and are in no rate: {_cut(ids)}")
        lwe = per_log[~per_log["estimated"] & per_log["labelled"]]
        if len(lwe):
            ids = ", ".join(_closing_ids(lwe))
            notes.append(
                f"{len(lwe)} labelled closing(s) have no estimate and are in no rate: {_cut(ids)}"
            )
        if not truth:
            notes.append("No truth.csv beside the labels: contact-time errors are not computed.")
        elif not (summary["section"] == "timing").any():
            notes.append("truth.csv has no contact time for any detected contact: no Δt.")
    return notes


def _closing_ids(df: pd.DataFrame) -> list[str]:
    """``log/finger`` of each row, with ``#k`` for closing k > 0."""
    return [
        f"{a}/{b}" + (f"#{int(k)}" if k else "")
        for a, b, k in df[list(CLOSING_KEY)].itertuples(index=False, name=None)
    ]


def _cut(s: str, n: int = 300) -> str:
    return s if len(s) <= n else s[: n - 1] + "…"


def _num(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _summary_dict(
    summary: pd.DataFrame,
    confusion: pd.DataFrame | None,
    per_log: pd.DataFrame,
    notes: list[str],
    out: Path,
    cfg: PipelineConfig,
    generated: str,
    n_traces: int,
) -> dict[str, Any]:
    def sect(name: str) -> pd.DataFrame:
        return summary[summary["section"] == name]

    success: dict[str, Any] = {}
    for r in sect("success").itertuples(index=False):
        g = success.setdefault(r.group, {})
        if r.metric == "success_rate":
            g.update(rate=_num(r.value), count=int(r.count), n=int(r.n))
        else:
            g[r.metric] = {"rate": _num(r.value), "count": int(r.count), "n": int(r.n)}
    kc: dict[str, Any] = {}
    for r in sect("kc").itertuples(index=False):
        kc.setdefault(r.group, {"n": int(r.n)})[r.metric] = _num(r.value)
    timing: dict[str, Any] = {}
    for r in sect("timing").itertuples(index=False):
        timing.setdefault(r.group, {"n": int(r.n), "unit": r.unit})[r.metric] = _num(r.value)
    det = {
        r.metric: {"rate": _num(r.value), "count": int(r.count), "n": int(r.n)}
        for r in sect("detection").itertuples(index=False)
    }
    outcomes = {r.group: int(r.count) for r in sect("outcome").itertuples(index=False)}
    coverage = {r.group: int(r.count) for r in sect("coverage").itertuples(index=False)}
    dist = {}
    for r in sect("kc_distribution").itertuples(index=False):
        dist.setdefault(r.group, {"n": int(r.n)})[r.metric] = _num(r.value)
    return {
        "command": "report",
        "pipeline": cfg.name,
        "generated_utc": generated,
        "out": str(out),
        "index_html": str(out / "index.html"),
        "labelled": confusion is not None,
        "coverage": coverage,
        "success": success,
        "kc": kc,
        "timing": timing,
        "detection": det,
        "outcomes": outcomes,
        "kc_distribution": dist,
        "confusion": (
            [
                {"true": r.true_phalanx, "estimated": r.estimated_phalanx, "count": int(r.count)}
                for r in confusion.itertuples(index=False)
            ]
            if confusion is not None
            else None
        ),
        "n_traces": n_traces,
        "verdicts": {str(k): int(v) for k, v in per_log["verdict"].value_counts().items()},
        "notes": list(notes),
    }


def _pct(rate: float | None) -> str:
    return "   –  " if rate is None else f"{100 * rate:5.1f} %"


def _text(s: dict[str, Any]) -> str:
    cov = s["coverage"]
    lines = [
        f"softcontact report: {cov.get('estimates', 0)} closing(s), "
        f"{cov.get('labelled', 0)} labelled · pipeline {s['pipeline']}"
    ]
    if s["labelled"]:
        lines.append("Success rates")
        for g, title in _GROUP_TITLES.items():
            d = s["success"].get(g)
            if d is None:
                continue
            frac = f"{d['count']}/{d['n']}"
            lines.append(f"  {title:<18} {_pct(d['rate'])}  {frac:>7}   over {_BASIS[g]}")
        fa = s["detection"].get("false_alarm_rate")
        if fa is not None:
            lines.append(f"False alarms: {fa['count']} of {fa['n']} no-contact closing(s)")
        if s["kc"]:
            lines.append("K_c against the model (N·mm/rad, by labelled phalanx)")
            for g, d in s["kc"].items():
                mae = "–" if d.get("mae") is None else f"{d['mae']:.3f}"
                sd = "–" if d.get("sd") is None else f"{d['sd']:.3f}"
                lines.append(f"  {g:<6} n={d['n']:<4} MAE {mae:<7} SD {sd}")
        t = s["timing"].get("contact_time")
        if t:
            lines.append(
                f"Contact time |Δt|: median {t['median_abs_error']:.4f} s, "
                f"p90 {t['p90_abs_error']:.4f} s, max {t['max_abs_error']:.4f} s (n={t['n']})"
            )
    else:
        lines.append("No labels: no success rates (outcomes and K_c distribution only).")
        for g, d in s["kc_distribution"].items():
            lines.append(
                f"  K_c {g:<4} n={d['n']:<4} median {d['median']:.2f}  "
                f"range {d['min']:.2f}–{d['max']:.2f} N·mm/rad"
            )
    outc = ", ".join(f"{k} {v}" for k, v in s["outcomes"].items() if k != "contact_detected")
    outc = outc or "no estimates"
    lines.append(
        f"Outcomes: {outc} (contact detected in {s['outcomes'].get('contact_detected', 0)})"
    )
    for n in s["notes"]:
        lines.append(f"Note: {n}")
    lines.append(f"Report: {Path(s['index_html']).resolve()}")
    return "\n".join(lines) + "\n"
