"""`softcontact estimate`: contacts.parquet and per-sample traces from an ingested folder.

Reads ``INGESTED/manifest.json``, ``INGESTED/logs.parquet`` and ``INGESTED/samples/`` (see
:mod:`softcontact.schema`), runs :func:`~softcontact.estimate.detect.estimate_finger` on every
(log, finger) and writes ``OUT/contacts.parquet``, ``OUT/traces/<partition>/part-0.parquet``
and ``OUT/manifest.json`` into a staging folder that replaces ``OUT`` at the end, under the
folder's lock (:mod:`softcontact.io.stagefolder`). Logs that ingest could not read get a
row with status ``bad_input``. A rerun on unchanged inputs and pipeline does nothing unless
``force``.

The estimate owns its input: when the ingest-stage settings recorded in the ingest manifest
differ from this pipeline's (:mod:`softcontact.ingest.settings`), T_a and θ_a are derived
again from the stored raw current and position with this pipeline (said on stderr and in the
manifest's ``rederived``); when they differ in what the log readers used, that is impossible
and the estimate stops with a :class:`~softcontact.errors.ConfigError` (exit 2).
"""

from __future__ import annotations

import contextlib
import hashlib
import shutil
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from softcontact import __version__
from softcontact.config import PipelineConfig
from softcontact.errors import ConfigError, InputError
from softcontact.estimate.detect import (
    SEGMENT_LABELS,
    ClassifyBasis,
    EstimatorContext,
    FingerEstimate,
    estimate_finger,
    reclassify,
)
from softcontact.estimate.pooling import (
    FrictionPriorFit,
    GainFit,
    fit_friction_prior,
    fit_run_gain,
)
from softcontact.estimate.segment import closing_bounds
from softcontact.ingest.settings import compare_settings, ingest_settings, settings_digest
from softcontact.io.partitions import partition_dir, read_partition, write_partition
from softcontact.io.stagefolder import (
    check_ours,
    clean_stale,
    folder_lock,
    read_manifest,
    stage_manifest,
    staged,
    write_manifest,
)
from softcontact.parallel import SERIAL, Runner, Workers
from softcontact.progress import NULL, Progress
from softcontact.results import CommandResult, warn_stderr
from softcontact.schema import CONTACTS, SAMPLES, TRACES

__all__ = [
    "STAGE",
    "ClosingResult",
    "EstimateDone",
    "EstimateTask",
    "RunPooling",
    "bad_input_row",
    "estimate_closings",
    "estimate_log",
    "estimate_table",
    "ingest_manifest",
    "learned_from",
    "pool_run",
    "run_estimate",
    "typed_row",
]

STAGE = "estimate"
_DERIVED = ("ta_nmm", "theta_a_rad", "theta_a_velocity_rad_s", "direction")


def estimate_table(samples: pa.Table | Any, ctx: EstimatorContext) -> FingerEstimate:
    """Estimate one closing from its SAMPLES table (pyarrow Table or pandas DataFrame)."""
    tbl = samples if isinstance(samples, pa.Table) else pa.Table.from_pandas(samples)
    cols = {
        name: tbl.column(name).to_numpy()
        for name in SAMPLES.names
        if name not in ("log_id", "finger")
    }
    return estimate_finger(
        cols["t_s"],
        cols["current_a"],
        cols["motor_position_rad"],
        cols["ta_nmm"],
        cols["theta_a_rad"],
        cols["direction"],
        ctx=ctx,
    )


@dataclass(frozen=True, eq=False)
class ClosingResult:
    """One closing of a finger's log: its index, its segment of the samples and the
    estimate on that segment."""

    closing: int
    samples: pa.Table
    estimate: FingerEstimate

    def row(self) -> dict[str, Any]:
        """The contacts columns of this closing (without log_id and finger)."""
        t = self.samples.column("t_s")
        return {
            "closing": self.closing,
            "t_start_s": float(t[0].as_py()) if len(t) else None,
            "t_end_s": float(t[-1].as_py()) if len(t) else None,
            **self.estimate.row(),
        }


def estimate_closings(samples: pa.Table | Any, ctx: EstimatorContext) -> list[ClosingResult]:
    """Segment one finger's time-ordered SAMPLES table into closings
    (:func:`~softcontact.estimate.segment.closing_bounds`) and estimate each one on its own
    segment. A log with one closing (or none) is one segment, the whole log."""
    tbl = samples if isinstance(samples, pa.Table) else pa.Table.from_pandas(samples)
    bounds = closing_bounds(
        tbl.column("theta_a_rad").to_numpy(),
        start_rad=ctx.settings.closing_start_rad,
        end_rad=ctx.settings.closing_end_rad,
    )
    out = []
    for j, (lo, hi) in enumerate(bounds.tolist()):
        part = tbl if (lo, hi) == (0, tbl.num_rows) else tbl.slice(lo, hi - lo)
        out.append(ClosingResult(j, part, estimate_table(part, ctx)))
    return out


def _rederived(sub: pa.Table, cfg: PipelineConfig) -> pa.Table:
    """One finger's samples with T_a, θ_a, θ̇_a and the direction derived again from the
    stored raw current and position with ``cfg`` (what ingest with ``cfg`` writes)."""
    from softcontact.signal.actuation import actuation_arrays

    derived = actuation_arrays(
        sub.column("t_s").to_numpy(),
        sub.column("current_a").to_numpy(),
        sub.column("motor_position_rad").to_numpy(),
        cfg,
    )
    for name in _DERIVED:
        field = SAMPLES.field(name)
        i = sub.schema.get_field_index(name)
        sub = sub.set_column(i, field, pa.array(derived[name], field.type))
    return sub


def _digest(ingested: Path, cfg: PipelineConfig) -> str:
    h = hashlib.sha256()
    h.update((ingested / "logs.parquet").read_bytes())
    h.update(cfg.digest.encode())
    h.update(__version__.encode())
    return h.hexdigest()


def ingest_manifest(ingested: Path) -> dict[str, Any]:
    """The manifest of an ingested folder; InputError when it is not one of ours."""
    return stage_manifest(ingested, "ingest")


def _read_logs(ingested: Path) -> pa.Table:
    path = ingested / "logs.parquet"
    if not path.is_file():
        raise InputError(f"{ingested}: not an ingested folder (no logs.parquet); run ingest first")
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None


def _rederivation(
    ingested: Path, manifest: dict[str, Any], cfg: PipelineConfig, warn: Callable[[str], None]
) -> dict[str, Any] | None:
    """None when the ingest ran with this pipeline's ingest settings; else what differs
    (T_a and θ_a are then re-derived). ConfigError when re-deriving cannot make up for it."""
    recorded = manifest.get("ingest_settings") or {}
    own = ingest_settings(cfg)
    diff = compare_settings(recorded, own)
    if not diff.differing:
        return None
    theirs = manifest.get("pipeline") or "an unknown pipeline"
    if diff.not_rederivable:
        raise ConfigError(
            f"{ingested} was ingested with {theirs}, which differs from {cfg.source} in "
            f"{', '.join(diff.not_rederivable)}: the log readers used these, so the stored "
            f"samples cannot be re-derived; ingest again with {cfg.source}"
        )
    warn(
        f"{ingested} was ingested with {theirs}, whose ingest settings differ from "
        f"{cfg.source} ({diff.describe(recorded, own)}): T_a and θ_a are re-derived from "
        f"the stored current and position with {cfg.source}"
    )
    return {"from_pipeline": theirs, "keys": list(diff.differing)}


def _up_to_date(out: Path, digest: str) -> bool:
    m = read_manifest(out)
    return (
        m is not None and m.get("input_digest") == digest and (out / "contacts.parquet").is_file()
    )


def run_estimate(
    ingested: Path,
    cfg: PipelineConfig,
    out: Path,
    *,
    force: bool = False,
    progress: Progress = NULL,
    warn: Callable[[str], None] | None = None,
    wait: bool = False,
    workers: Workers = SERIAL,
) -> CommandResult:
    """Estimate every (log, finger) of an ingested folder into ``out`` (module docstring).

    Raises
    ------
    InputError
        ``ingested`` is not an ingest output of ours, or its logs.parquet is unreadable.
    ConfigError
        It was ingested with log-reader settings this pipeline does not share.
    OutputError
        ``out`` is not ours, another process is writing it, or it cannot be written.
    """
    warn = warn or warn_stderr
    ingested = Path(ingested)
    out = Path(out)
    manifest = ingest_manifest(ingested)
    logs = _read_logs(ingested).to_pylist()
    rederived = _rederivation(ingested, manifest, cfg, warn)
    digest = _digest(ingested, cfg)
    with folder_lock(out, wait=wait, notify=warn):
        check_ours(out, STAGE)
        clean_stale(out.parent)
        if not force and _up_to_date(out, digest):
            rows = pq.read_table(out / "contacts.parquet").to_pylist()
            learned = RunPooling.from_manifest(read_manifest(out))
            return _result(rows, out, skipped=True, elapsed=0.0, pooling=learned)
        t0 = time.perf_counter()
        with staged(out) as stage:
            rows, compute, pooling = _estimate_all(
                ingested,
                logs,
                cfg,
                stage,
                progress,
                rederive=rederived is not None,
                workers=workers,
            )
            contacts = pa.Table.from_pylist([typed_row(r) for r in rows], schema=CONTACTS)
            pq.write_table(contacts, stage / "contacts.parquet", compression="zstd")
            own = ingest_settings(cfg)
            write_manifest(
                stage,
                stage=STAGE,
                cfg=cfg,
                inputs=[str(ingested)],
                input_digest=digest,
                ingest_settings=own,
                ingest_settings_digest=settings_digest(own),
                rederived=rederived,
                **pooling.record(),
            )
    elapsed = time.perf_counter() - t0
    return _result(rows, out, skipped=False, elapsed=elapsed, compute=compute, pooling=pooling)


@dataclass(frozen=True)
class EstimateTask:
    """One log of an ingested folder to estimate: its LOGS rows ``recs``; its traces go
    into ``traces_dir`` (the staging folder's ``traces``)."""

    ingested: Path
    log_id: str
    recs: list[dict[str, Any]]
    cfg: PipelineConfig
    traces_dir: Path
    rederive: bool


@dataclass(frozen=True)
class EstimateDone:
    """What estimating one log gave: its contacts rows, the seconds in the estimator, and
    what each row's classification rests on (None for a row without one), for
    :func:`pool_run`."""

    rows: list[dict[str, Any]]
    compute_s: float
    bases: list[ClassifyBasis | None]


_CONTEXTS: list[tuple[PipelineConfig, EstimatorContext]] = []
_MAX_CONTEXTS = 8


def _context(cfg: PipelineConfig) -> EstimatorContext:
    """The estimator context of ``cfg`` (a run's pipeline with one finger's model), built
    once per process and model."""
    for known, ctx in _CONTEXTS:
        if known == cfg:
            return ctx
    ctx = EstimatorContext.from_pipeline(cfg)
    _CONTEXTS[:] = [(cfg, ctx), *_CONTEXTS[: _MAX_CONTEXTS - 1]]
    return ctx


def estimate_log(task: EstimateTask) -> EstimateDone:
    """The unit of work of estimate, the same in-process, on a pool or on Dask: read one
    log's samples, estimate every finger, write its traces into the staging folder."""
    cfg, log_id = task.cfg, task.log_id
    recs = [dict(r) for r in task.recs]
    readable = [r for r in recs if r["status"] in ("ok", "partial")]
    traces: list[pa.Table] = []
    rows: list[dict[str, Any]] = []
    bases: list[ClassifyBasis | None] = []
    compute = 0.0
    table = None
    if readable:
        try:
            table = read_partition(task.ingested / "samples", log_id)
        except InputError as exc:
            for r in readable:
                r["status"], r["message"] = "failed", str(exc)
            readable = []
    for rec in recs:
        if rec not in readable or table is None:
            rows.append(bad_input_row(rec, cfg.finger.name))
            bases.append(None)
            continue
        finger = rec["finger"]
        fcfg = _finger_config(cfg, finger)
        sub = _finger_samples(table, finger)
        if task.rederive:
            sub = _rederived(sub, fcfg)
        c0 = time.perf_counter()
        closings = estimate_closings(sub, _context(fcfg))
        compute += time.perf_counter() - c0
        for c in closings:
            rows.append(_contacts_row(log_id, finger, rec, c))
            bases.append(c.estimate.basis)
            traces.append(_trace_table(c.samples, log_id, finger, c))
    if traces:
        write_partition(task.traces_dir, log_id, pa.concat_tables(traces))
    return EstimateDone(rows, compute, bases)


def _finger_samples(table: pa.Table, finger: str) -> pa.Table:
    """One finger's rows of a log's SAMPLES table, in time order (a stable sort, so rows
    of one time keep their order). Most logs hold one finger, already in time order:
    those are returned as they are, without the filter's and the sort's copies."""
    col = table.column("finger")
    if col.null_count or not pa.compute.all(pa.compute.equal(col, finger)).as_py():
        table = table.filter(pa.compute.equal(col, finger))
    t = table.column("t_s").to_numpy()
    if t.size > 1 and not bool(np.all(t[1:] >= t[:-1])):
        table = table.sort_by("t_s")
    return table


def _estimate_crashed(task: EstimateTask, reason: str) -> EstimateDone:
    """The result of a log whose worker failed: bad_input rows, no traces kept."""
    shutil.rmtree(partition_dir(task.traces_dir, task.log_id), ignore_errors=True)
    msg = f"{task.log_id}: estimate {reason}"
    rows = [bad_input_row({**r, "message": msg}, task.cfg.finger.name) for r in task.recs]
    return EstimateDone(rows, 0.0, [None] * len(rows))


def _estimate_all(
    ingested: Path,
    logs: list[dict[str, Any]],
    cfg: PipelineConfig,
    stage: Path,
    progress: Progress,
    *,
    rederive: bool,
    workers: Workers,
) -> tuple[list[dict[str, Any]], float, RunPooling]:
    """Every (log, finger) of LOGS rows ``logs`` that has a finger model: contacts rows
    (traces written into ``stage/traces``), each estimated under its finger's own model and
    classified again under what they share, learned from them all (:func:`pool_run`), the
    seconds spent in the estimator (those classifications included), and what was learned."""
    by_log: dict[str, list[dict[str, Any]]] = {}
    for rec in logs:
        if rec["status"] != "unmapped" and (rec["finger"] is None or cfg.model_for(rec["finger"])):
            by_log.setdefault(rec["log_id"], []).append(rec)
    tasks = [
        EstimateTask(ingested, log_id, by_log[log_id], cfg, stage / "traces", rederive)
        for log_id in sorted(by_log)
    ]
    rows: list[dict[str, Any]] = []
    bases: list[ClassifyBasis | None] = []
    compute = 0.0
    with Runner(workers) as runner:
        with contextlib.closing(runner.each(estimate_log, tasks, _estimate_crashed)) as done:
            for res in progress.track(done, total=len(tasks), description="estimate"):
                rows.extend(res.rows)
                bases.extend(res.bases)
                compute += res.compute_s
        c0 = time.perf_counter()
        recs = {(r["log_id"], r["finger"]): r for r in logs}
        pooling = pool_run(rows, bases, cfg, recs, runner=runner)
    return rows, compute + time.perf_counter() - c0, pooling


def _contacts_row(
    log_id: str, finger: str, rec: dict[str, Any], c: ClosingResult
) -> dict[str, Any]:
    """The contacts row of one closing; a partly readable log says so in its message."""
    row = {"log_id": log_id, "finger": finger, **c.row()}
    row["message"] = _with_partial_note(row["message"], rec)
    return row


def _with_partial_note(message: str, rec: dict[str, Any]) -> str:
    """A contacts row's message, with a note when its log was only partly readable."""
    if rec["status"] != "partial":
        return message
    note = f"log was partly readable: {rec.get('message') or ''}".strip()
    return "; ".join(m for m in (message, note) if m)


#: The contacts columns that the estimator itself fills (:class:`FingerEstimate`).
_ESTIMATE_COLUMNS = tuple(f.name for f in fields(FingerEstimate) if f.name in CONTACTS.names)


@dataclass(frozen=True)
class RunPooling:
    """What :func:`pool_run` learned from a run's contacts: the friction prior (None: not
    learned) and, per finger, the gain its closings share (docs/model.md §9.3, §9.4)."""

    friction: FrictionPriorFit | None = None
    gains: dict[str, GainFit] = field(default_factory=dict)

    def describe(self) -> list[str]:
        """One line per learned value, as ``estimate`` prints them."""
        lines = [f"{finger}: {fit.describe()}" for finger, fit in sorted(self.gains.items())]
        return lines + ([self.friction.describe()] if self.friction is not None else [])

    def record(self) -> dict[str, Any]:
        """The manifest's ``friction_prior`` and ``run_gain`` entries."""
        return {
            "friction_prior": None if self.friction is None else asdict(self.friction),
            "run_gain": {finger: fit.record() for finger, fit in sorted(self.gains.items())},
        }

    @classmethod
    def from_manifest(cls, manifest: dict[str, Any]) -> RunPooling:
        """The pooling a manifest records (what its fits' summaries hold)."""
        gains = {
            str(finger): fit
            for finger, rec in (manifest.get("run_gain") or {}).items()
            if (fit := GainFit.from_record(rec)) is not None
        }
        return cls(FrictionPriorFit.from_record(manifest.get("friction_prior")), gains)


def pool_run(
    rows: list[dict[str, Any]],
    bases: list[ClassifyBasis | None],
    cfg: PipelineConfig,
    recs: dict[tuple[str, str], dict[str, Any]] | None = None,
    context: Callable[[str], EstimatorContext] | None = None,
    runner: Runner | None = None,
) -> RunPooling:
    """Learn what the classified contacts among ``rows`` share and classify each of them
    again under it, updating ``rows`` and ``bases`` (aligned with them: each row's
    :class:`ClassifyBasis`, or None) in place: each finger's gain correction
    (``gain_from_run``, docs/model.md §9.4) and the friction prior
    (``friction_prior_from_run``, §9.3), the prior from the evidence of the first
    classification. ``recs``: the LOGS records by (log_id, finger), for the note of a partly
    readable log; ``context``: the estimator context a finger's rows were estimated with
    (default: its own model's); ``runner``: where the second classifications run, in
    batches (default: here, one by one; not with ``context``)."""
    e = cfg.estimate
    gains, pooled_gain = _pool_gains(rows, bases) if e.gain_from_run else ({}, {})
    pooled = [
        i for i, b in enumerate(bases) if b is not None and b.friction_log_evidence is not None
    ]
    fit = None
    if e.friction_prior_from_run and pooled:
        fit = fit_friction_prior(
            [bases[i].friction_log_evidence for i in pooled],  # type: ignore[union-attr]
            e.friction_coefficients,
            e.friction_prior,
            e.friction_prior_pseudocount,
        )
    prior = None if fit is None else fit.weights
    again = sorted(set(pooled_gain) | (set(pooled) if fit is not None else set()))
    if runner is not None and context is None:
        _reclassify_batches(rows, bases, again, cfg, recs, runner, prior, pooled_gain)
        return RunPooling(fit, gains)
    for i in again:
        _reclassify_row(
            rows, bases, i, cfg, recs, context, friction_prior=prior, gain=pooled_gain.get(i)
        )
    return RunPooling(fit, gains)


def _pool_gains(
    rows: list[dict[str, Any]], bases: list[ClassifyBasis | None]
) -> tuple[dict[str, GainFit], dict[int, tuple[float, float]]]:
    """Per finger, the gain corrections its closings measured (where one was applied)
    pooled (:func:`fit_run_gain`), and each such row's pooled gain (value, SD) by its index.
    A finger with one such closing keeps it as it is."""
    by_finger: dict[str, list[int]] = {}
    for i, b in enumerate(bases):
        if b is not None and b.gain_sd > 0.0:
            by_finger.setdefault(rows[i]["finger"], []).append(i)
    fits: dict[str, GainFit] = {}
    pooled: dict[int, tuple[float, float]] = {}
    for finger, idx in sorted(by_finger.items()):
        if len(idx) < 2:
            continue
        fit = fit_run_gain([bases[i].gain for i in idx], [bases[i].gain_sd for i in idx])  # type: ignore[union-attr]
        fits[finger] = fit
        pooled.update(zip(idx, zip(fit.gains, fit.sds, strict=True), strict=True))
    return fits, pooled


@dataclass(frozen=True)
class ReclassifyTask:
    """Rows of a run to classify again, each under its finger's model: per row its index,
    finger, the estimate's columns, its basis and the pooled gain (None: its own), all under
    the run's friction prior ``prior`` (None: the pipeline's)."""

    cfg: PipelineConfig
    prior: tuple[float, ...] | None
    items: list[tuple[int, str, dict[str, Any], ClassifyBasis | None, tuple[float, float] | None]]


#: Rows per task of the second classification: a few tens of milliseconds of work each,
#: so that the pool's round trips cost little and its workers share the rows evenly.
_RECLASSIFY_BATCH = 48


def reclassify_rows(task: ReclassifyTask) -> list[tuple[int, dict[str, Any], ClassifyBasis]]:
    """The unit of work of the second classification (:func:`pool_run`): each row's index,
    its estimate's new columns and its new basis."""
    out = []
    for i, finger, columns, basis, gain in task.items:
        ctx = _context(_finger_config(task.cfg, finger))
        out.append((i, *_reclassified(columns, basis, ctx, friction_prior=task.prior, gain=gain)))
    return out


def _reclassified(
    columns: dict[str, Any], basis: ClassifyBasis | None, ctx: EstimatorContext, **how: Any
) -> tuple[dict[str, Any], ClassifyBasis | None]:
    """An estimate's columns and basis classified again (:func:`reclassify` with ``how``):
    its new columns and basis."""
    est = FingerEstimate(**columns, basis=basis)
    reclassify(est, ctx, **how)
    return est.row(), est.basis


def _reclassify_batches(
    rows: list[dict[str, Any]],
    bases: list[ClassifyBasis | None],
    again: list[int],
    cfg: PipelineConfig,
    recs: dict[tuple[str, str], dict[str, Any]] | None,
    runner: Runner,
    prior: tuple[float, ...] | None,
    pooled_gain: dict[int, tuple[float, float]],
) -> None:
    """:func:`pool_run`'s second classification of rows ``again`` on ``runner``'s workers,
    in batches; a batch whose worker fails is classified here."""

    def item(i: int) -> tuple:
        columns = {k: rows[i][k] for k in _ESTIMATE_COLUMNS}
        return i, rows[i]["finger"], columns, bases[i], pooled_gain.get(i)

    tasks = [
        ReclassifyTask(cfg, prior, [item(i) for i in again[k : k + _RECLASSIFY_BATCH]])
        for k in range(0, len(again), _RECLASSIFY_BATCH)
    ]
    with contextlib.closing(
        runner.each(reclassify_rows, tasks, lambda task, _reason: reclassify_rows(task))
    ) as done:
        for batch in done:
            for i, columns, basis in batch:
                _apply_reclassified(rows, bases, i, columns, basis, recs)


def _apply_reclassified(
    rows: list[dict[str, Any]],
    bases: list[ClassifyBasis | None],
    i: int,
    columns: dict[str, Any],
    basis: ClassifyBasis | None,
    recs: dict[tuple[str, str], dict[str, Any]] | None,
) -> None:
    """Row ``i`` and its basis replaced by its second classification, a partly readable
    log's note kept."""
    row = rows[i]
    row.update(columns)
    bases[i] = basis
    rec = (recs or {}).get((row["log_id"], row["finger"]))
    if rec is not None:
        row["message"] = _with_partial_note(row["message"], rec)


def _reclassify_row(
    rows: list[dict[str, Any]],
    bases: list[ClassifyBasis | None],
    i: int,
    cfg: PipelineConfig,
    recs: dict[tuple[str, str], dict[str, Any]] | None,
    context: Callable[[str], EstimatorContext] | None,
    **how: Any,
) -> None:
    """Row ``i`` classified again from its basis (:func:`reclassify` with ``how``), the
    row and its basis replaced, a partly readable log's note kept."""
    row = rows[i]
    columns = {k: row[k] for k in _ESTIMATE_COLUMNS}
    ctx = context(row["finger"]) if context else _context(_finger_config(cfg, row["finger"]))
    _apply_reclassified(rows, bases, i, *_reclassified(columns, bases[i], ctx, **how), recs)


def learned_from(cfg: PipelineConfig, estimates: Path) -> tuple[PipelineConfig, dict[str, GainFit]]:
    """What the estimate in ``estimates`` learned from its run, for one closing estimated
    alone (online) to be classified as that run classified it: ``cfg`` with the learned
    friction prior as ``estimate.friction_prior`` (docs/model.md §9.3; as it is when the run
    learned none), and per finger the gain its closings shared (§9.4), for
    :class:`~softcontact.online.OnlineEstimator`'s ``gain``.

    Raises
    ------
    InputError
        ``estimates`` is not an estimate output of ours, or its run learned nothing.
    ConfigError
        It learned its prior over other friction coefficients than ``cfg`` weighs.
    """
    learned = RunPooling.from_manifest(stage_manifest(estimates, STAGE))
    fit = learned.friction
    if fit is None and not learned.gains:
        raise InputError(
            f"{estimates}: its run learned no friction prior and no gain "
            "(friction_prior_from_run and gain_from_run off, or no classified contact)"
        )
    if fit is None:
        return cfg, learned.gains
    mus = tuple(float(v) for v in cfg.estimate.friction_coefficients)
    if fit.coefficients != mus:
        raise ConfigError(
            f"{estimates} learned its prior over μ {list(fit.coefficients)}, not this "
            f"pipeline's {list(mus)}",
            source=cfg.source,
            key="estimate.friction_coefficients",
        )
    return cfg.replace(estimate=replace(cfg.estimate, friction_prior=fit.weights)), learned.gains


def _finger_config(cfg: PipelineConfig, finger: str) -> PipelineConfig:
    """The run's pipeline with ``finger``'s own model."""
    model = cfg.model_for(finger)
    return cfg if model is cfg.finger else cfg.replace(finger=model)


def bad_input_row(rec: dict[str, Any], default_finger: str) -> dict[str, Any]:
    """The row of a log ingest could not read (a wholly unreadable log names no finger:
    it is reported under the pipeline's default finger)."""
    row = {k: None for k in CONTACTS.names}
    row.update(
        log_id=rec["log_id"],
        finger=rec["finger"] or default_finger,
        closing=0,
        t_start_s=rec.get("t_start_s"),
        t_end_s=rec.get("t_end_s"),
        contact_detected=False,
        confidence=0.0,
        status="bad_input",
        message=rec.get("message") or "log could not be read",
    )
    return row


def typed_row(row: dict[str, Any]) -> dict[str, Any]:
    """A contacts row with every CONTACTS column, non-finite numbers as nulls."""
    out = {k: row.get(k) for k in CONTACTS.names}
    for k, v in out.items():
        if isinstance(v, float) and not np.isfinite(v):
            out[k] = None
    return out


def _trace_table(sub: pa.Table, log_id: str, finger: str, c: ClosingResult) -> pa.Table:
    n = sub.num_rows
    tr = c.estimate.traces
    return pa.table(
        {
            "log_id": pa.repeat(pa.scalar(log_id, pa.string()), n),
            "finger": pa.repeat(pa.scalar(finger, pa.string()), n),
            "closing": pa.array(np.full(n, c.closing, dtype=np.int64)),
            "t_s": sub.column("t_s"),
            "current_a": sub.column("current_a"),
            "motor_position_rad": sub.column("motor_position_rad"),
            "ta_nmm": sub.column("ta_nmm"),
            "theta_a_rad": sub.column("theta_a_rad"),
            "ka_nmm_per_rad": pa.array(tr["ka_nmm_per_rad"], pa.float64(), from_pandas=True),
            "residual_rad": pa.array(tr["residual_rad"], pa.float64()),
            "segment": _segment_column(tr["segment"]),
        },
        schema=TRACES,
    )


_SEGMENT_DICTIONARY = pa.array(SEGMENT_LABELS, pa.string())


def _segment_column(labels: np.ndarray) -> pa.Array:
    """The traces' ``segment`` labels as an Arrow string column: through their codes (a
    few comparisons and one cast in C++, where converting each Python string cost a
    fifth of a log's estimate), or one string at a time if a label is not one of ours."""
    codes = np.full(len(labels), -1, dtype=np.int8)
    for k, label in enumerate(SEGMENT_LABELS):
        codes[labels == label] = k
    if codes.size and codes.min() < 0:
        return pa.array(labels, pa.string())
    return pa.DictionaryArray.from_arrays(pa.array(codes), _SEGMENT_DICTIONARY).cast(pa.string())


def _result(
    rows: list[dict[str, Any]],
    out: Path,
    *,
    skipped: bool,
    elapsed: float,
    compute: float = 0.0,
    pooling: RunPooling | None = None,
) -> CommandResult:
    pooling = pooling or RunPooling()
    status = Counter(r["status"] for r in rows)
    detected = sum(bool(r["contact_detected"]) for r in rows)
    phal = Counter(r["phalanx"] for r in rows if r["contact_detected"] and r["phalanx"])
    n_bad = status.get("bad_input", 0)
    from softcontact.results import exit_code_for

    code = exit_code_for(len(rows) - n_bad, n_bad) if rows else 1
    lines = [
        f"estimate: {len(rows)} finger closings"
        + (" (up to date, nothing recomputed)" if skipped else f" in {elapsed:.2f} s"),
        f"  contact detected: {detected}/{len(rows)}",
        "  phalanx: " + (", ".join(f"{k} {v}" for k, v in sorted(phal.items())) or "-"),
        "  status: " + ", ".join(f"{k} {v}" for k, v in sorted(status.items())),
        *(f"  {line}" for line in pooling.describe()),
        f"  wrote {out / 'contacts.parquet'}",
    ]
    for r in rows:
        if r["status"] == "bad_input":
            lines.append(f"  {r['log_id']} [{r['finger']}]: {r['message']}")
    summary = {
        "out": str(out),
        "skipped": skipped,
        "n": len(rows),
        "contact_detected": detected,
        "status": dict(status),
        "phalanx": dict(phal),
        "elapsed_s": elapsed,
        "compute_s": compute,
        **pooling.record(),
        "contacts": [typed_row(r) for r in rows],
    }
    return CommandResult(code, summary, "\n".join(lines))
