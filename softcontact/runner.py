"""`softcontact run`: ingest, estimate and report in one go.

``OUT/ingested``, ``OUT/estimates`` and ``OUT/report`` are written by the three stages as if
run one after another, each publishing its folder whole; OUT itself holds the run's
``manifest.json`` and is locked for the whole run (:mod:`softcontact.io.stagefolder`). The
exit code follows ingest's rule (0 all logs read, 3 some failed or were partial, 1 none
readable) and the report is made from whatever was readable.
"""

from __future__ import annotations

from pathlib import Path

from softcontact.config import PipelineConfig
from softcontact.errors import EXIT_FAILED, EXIT_OK, EXIT_PARTIAL, OutputError
from softcontact.io.stagefolder import check_ours, clean_stale, folder_lock, write_manifest
from softcontact.parallel import SERIAL, Workers
from softcontact.progress import NULL, Progress
from softcontact.results import CommandResult

__all__ = ["STAGE", "run_all"]

STAGE = "run"


def run_all(
    paths: list[Path],
    cfg: PipelineConfig,
    out: Path,
    *,
    labels: Path | None = None,
    force: bool = False,
    max_traces: int = 12,
    progress: Progress = NULL,
    wait: bool = False,
    workers: Workers = SERIAL,
) -> CommandResult:
    """Run the whole pipeline on ``paths`` into ``out``; see the module docstring. Ingest
    and estimate run their per-log work on ``workers``."""
    out = Path(out)
    with folder_lock(out, wait=wait):
        check_ours(out, STAGE)
        clean_stale(out.parent)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{out}: cannot create the output folder ({exc.strerror})") from None
        inputs = [str(p) for p in paths] + ([str(labels)] if labels else [])
        write_manifest(out, stage=STAGE, cfg=cfg, inputs=inputs)
        return _stages(paths, cfg, out, labels, force, max_traces, progress, workers)


def _stages(
    paths: list[Path],
    cfg: PipelineConfig,
    out: Path,
    labels: Path | None,
    force: bool,
    max_traces: int,
    progress: Progress,
    workers: Workers,
) -> CommandResult:
    from softcontact.estimate.commands import run_estimate
    from softcontact.ingest.commands import run_ingest
    from softcontact.report.commands import run_report

    ing = run_ingest(
        list(paths), cfg, out / "ingested", force=force, progress=progress, workers=workers
    )
    texts = [ing.text]
    summary: dict[str, object] = {"out": str(out), "ingest": ing.summary}
    if ing.exit_code == EXIT_FAILED:
        return CommandResult(EXIT_FAILED, summary, "\n".join(texts))
    est = run_estimate(
        out / "ingested",
        cfg,
        out / "estimates",
        force=force,
        progress=progress,
        workers=workers,
    )
    texts.append(est.text)
    summary["estimate"] = {k: v for k, v in est.summary.items() if k != "contacts"}
    rep = run_report(
        out / "estimates",
        cfg,
        out / "report",
        labels=labels,
        max_traces=max_traces,
        progress=progress,
    )
    texts.append(rep.text)
    summary["report"] = rep.summary
    code = ing.exit_code
    if code == EXIT_OK and (est.exit_code != EXIT_OK or rep.exit_code != EXIT_OK):
        code = EXIT_PARTIAL
    return CommandResult(code, summary, "\n\n".join(t for t in texts if t))
