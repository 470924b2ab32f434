"""`softcontact run`: ingest, estimate and report in one go.

``OUT/ingested``, ``OUT/estimates`` and ``OUT/report`` are written by the three stages as if
run one after another; the exit code follows ingest's rule (0 all logs read, 3 some failed
or were partial, 1 none readable) and the report is made from whatever was readable.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from softcontact import __version__
from softcontact.config import PipelineConfig
from softcontact.errors import EXIT_FAILED, EXIT_OK, EXIT_PARTIAL, OutputError
from softcontact.io.atomic import MANIFEST, atomic_file, check_output_dir
from softcontact.progress import NULL, Progress
from softcontact.results import CommandResult

__all__ = ["run_all"]

KIND = "softcontact run"


def run_all(
    paths: list[Path],
    cfg: PipelineConfig,
    out: Path,
    *,
    labels: Path | None = None,
    force: bool = False,
    max_traces: int = 12,
    progress: Progress = NULL,
) -> CommandResult:
    """Run the whole pipeline on ``paths`` into ``out``; see the module docstring."""
    from softcontact.estimate.commands import run_estimate
    from softcontact.ingest.commands import run_ingest
    from softcontact.report.commands import run_report

    out = Path(out)
    check_output_dir(out, KIND)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output folder ({exc.strerror})") from None
    with atomic_file(out / MANIFEST) as tmp:
        tmp.write_text(
            json.dumps(
                {
                    "written_by": KIND,
                    "version": __version__,
                    "inputs": [str(p) for p in paths],
                    "pipeline": cfg.source,
                    "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                },
                indent=2,
            ),
            encoding="utf-8",
        )
    ing = run_ingest(list(paths), cfg, out / "ingested", force=force, progress=progress)
    texts = [ing.text]
    summary: dict[str, object] = {"out": str(out), "ingest": ing.summary}
    if ing.exit_code == EXIT_FAILED:
        return CommandResult(EXIT_FAILED, summary, "\n".join(texts))
    est = run_estimate(out / "ingested", cfg, out / "estimates", force=force, progress=progress)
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
