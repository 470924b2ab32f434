"""The ``softcontact`` command line: a thin typed layer over the stage modules.

Each command parses its options, loads the pipeline file, calls the stage's ``run_*``
function and prints its :class:`~softcontact.results.CommandResult`: the plain-text summary
on stdout, or with ``--json`` the machine summary. Errors of the
:class:`~softcontact.errors.SoftcontactError` family become one line on stderr and their
exit code (2 for usage and pipeline errors); an OSError or MemoryError exits 1 with one line;
warnings (numpy's included) are shown as one line each. SIGINT and SIGTERM unwind the
command (its staging is removed, nothing half-done is published) and exit 130 / 143 with one
line saying what of the run was published. Nothing else is caught here.
"""

from __future__ import annotations

import functools
import json
import signal
import sys
import warnings
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from typer.core import TyperCommand, TyperGroup

from softcontact.errors import (
    EXIT_FAILED,
    Interrupted,
    SoftcontactError,
    UsageError,
    check_interrupted,
    raise_interrupted,
)
from softcontact.results import CommandResult

#: Placeholders of option values in --help, by option name (others: the name in capitals).
_METAVARS = {"out": "DIR", "pipeline": "FILE", "labels": "FILE", "ingested": "INGESTED"}


def _is_choice(p: Any) -> bool:
    """Whether a parameter takes one of named choices (its help lists them)."""
    desc = getattr(p, "type_descriptor", None)
    return bool(getattr(desc, "is_choice", False)) or (
        type(getattr(p, "type", None)).__name__ == "Choice"
    )


def _readable(params: list[Any]) -> list[Any]:
    """Help metavars that read well: none for a flag (typer would show ``<bool>``),
    ``DIR``, ``FILE`` or the option's name in capitals for a value, ``PATHS...`` for
    arguments (click's parameters, duck-typed: typer may vendor its own click)."""
    for p in params:
        if p.metavar is not None:
            continue
        name = p.name or ""
        if p.param_type_name == "argument":
            p.metavar = _METAVARS.get(name, name.upper())
            p.display_type_rich = lambda ctx=None: None  # not "<list[Path]>" beside it
        elif getattr(p, "is_flag", False) or getattr(p, "count", False):
            p.metavar = ""
        elif not _is_choice(p):
            p.metavar = _METAVARS.get(name, name.upper())
    return params


class _Command(TyperCommand):
    def get_params(self, ctx: Any) -> list[Any]:
        return _readable(super().get_params(ctx))


class _Group(TyperGroup):
    def get_params(self, ctx: Any) -> list[Any]:
        return _readable(super().get_params(ctx))


app = typer.Typer(
    name="softcontact",
    cls=_Group,
    help=(
        "Contact state of a tendon-driven soft finger from motor current and position alone: "
        "did it touch, which phalanx, where along the fingertip."
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from softcontact import __version__

        typer.echo(f"softcontact {__version__}")
        raise typer.Exit(0)


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose",
            "-v",
            help="Also name the pipeline file each command uses, with its digest.",
        ),
    ] = False,
    quiet: Annotated[
        bool,
        typer.Option(
            "--quiet", "-q", help="No progress bars, warnings or notes on stderr; errors only."
        ),
    ] = False,
) -> None:
    """Contact state of a tendon-driven soft finger from motor current and position alone."""
    from softcontact.results import set_verbosity

    if verbose and quiet:
        raise typer.BadParameter("give -v or -q, not both")
    set_verbosity(1 if verbose else -1 if quiet else 0)


PipelineOpt = Annotated[
    Path | None,
    typer.Option(
        "--pipeline",
        "-p",
        help="Pipeline TOML file (finger, actuator, stage settings). "
        "Default: pipelines/dr_hand_index.toml.",
    ),
]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Output folder.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")]
ForceOpt = Annotated[
    bool, typer.Option("--force", help="Redo work even where inputs and pipeline are unchanged.")
]
WaitOpt = Annotated[
    bool,
    typer.Option("--wait", help="Wait while another softcontact writes --out (default: exit 1)."),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers",
        "-j",
        min=1,
        help="Processes working on the logs (default: every core; 1: in this process).",
    ),
]
DaskOpt = Annotated[
    str | None,
    typer.Option(
        "--dask",
        metavar="ADDRESS",
        help="Run the per-log work on the Dask scheduler at ADDRESS (tcp://host:8786), or "
        "'local' for a LocalCluster of --workers processes. Needs softcontact[dask]; the "
        "workers must see the inputs and --out at the same paths.",
    ),
]


def _interrupted_line() -> str:
    from softcontact.io.stagefolder import published

    done = published()
    if not done:
        return "interrupted: nothing of this run was published"
    return f"interrupted: published {', '.join(str(p) for p in done)}; nothing else of this run was"


def _one_line_warning(message: Any, category: type, filename: str, lineno: int, *_: Any) -> None:
    """Show a warning (numpy's included) as one softcontact line, never a source excerpt."""
    text = " ".join(str(message).split())
    where = f"{Path(filename).name}:{lineno}"
    sys.stderr.write(f"softcontact: warning: {category.__name__}: {text} ({where})\n")


def _guarded(fn: Callable[..., None]) -> Callable[..., None]:
    """Turn the package's errors into one stderr line and their exit code (no traceback);
    the system's refusals (an OSError: disk full, name too long, no permission) and running
    out of memory likewise exit 1 with one line; warnings are shown as one line each."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        import pyarrow

        # pyarrow would otherwise put its own SIGINT handler in place during long reads.
        # Imported here, not in main(): `--help` and usage errors need no pyarrow.
        pyarrow.enable_signal_handlers(False)
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            try:
                try:
                    fn(*args, **kwargs)
                finally:
                    check_interrupted()
            except SoftcontactError as exc:
                typer.echo(f"softcontact: error: {exc}", err=True)
                raise typer.Exit(exc.exit_code) from None
            except (Interrupted, KeyboardInterrupt) as exc:
                typer.echo(f"softcontact: {_interrupted_line()}", err=True)
                code = exc.exit_code if isinstance(exc, Interrupted) else 128 + signal.SIGINT
                raise typer.Exit(code) from None
            except OSError as exc:
                name = f"{exc.filename}: " if exc.filename else ""
                typer.echo(f"softcontact: error: {name}{exc.strerror or exc}", err=True)
                raise typer.Exit(EXIT_FAILED) from None
            except MemoryError:
                typer.echo("softcontact: error: out of memory", err=True)
                raise typer.Exit(EXIT_FAILED) from None

    return wrapper


def _load(pipeline: Path | None):
    from softcontact.config import load_pipeline
    from softcontact.results import note

    cfg = load_pipeline(pipeline)
    note(f"pipeline {cfg.source} (sha256 {cfg.digest[:12]})", level=1)
    return cfg


def _emit(result: CommandResult, as_json: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(result.summary, indent=2, default=str) + "\n")
    elif result.text:
        sys.stdout.write(result.text.rstrip("\n") + "\n")
    sys.stdout.flush()
    raise typer.Exit(result.exit_code)


def _workers(workers: int | None, dask: str | None):
    from softcontact.parallel import Workers

    return Workers.from_options(workers, dask)


def _existing(paths: list[Path]) -> list[Path]:
    missing = [p for p in paths if not p.exists()]
    if missing:
        raise UsageError(f"{missing[0]}: no such file or folder")
    return paths


@app.command(cls=_Command)
@_guarded
def tables(
    out: OutOpt,
    pipeline: PipelineOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Write the model's K_c tables, the preshaping curve and the paper's figures redrawn."""
    from softcontact.tables import run_tables

    _emit(run_tables(_load(pipeline), out), json_)


class SimFormat(StrEnum):
    csv = "csv"
    mcap = "mcap"
    json = "json"
    mixed = "mixed"


@app.command(cls=_Command)
@_guarded
def simulate(
    out: OutOpt,
    pipeline: PipelineOpt = None,
    n: Annotated[int, typer.Option("--n", min=1, help="Number of closings (logs).")] = 24,
    seed: Annotated[int, typer.Option("--seed", help="Random seed (same seed, same bytes).")] = 0,
    fmt: Annotated[SimFormat, typer.Option("--format", help="Log format.")] = SimFormat.mixed,
    noise_ma: Annotated[
        float | None,
        typer.Option("--noise-ma", min=0.0, help="Current noise SD in mA (default: pipeline)."),
    ] = None,
    fingers: Annotated[
        int, typer.Option("--fingers", min=1, help="Fingers per log (MCAP formats).")
    ] = 1,
    lag_ms: Annotated[
        float | None,
        typer.Option("--lag-ms", help="Finger damping time constant τ in ms (simulate.lag_s)."),
    ] = None,
    mu: Annotated[
        float | None,
        typer.Option("--mu", help="Coulomb friction at the contact (simulate.contact_friction)."),
    ] = None,
    friction_spread: Annotated[
        float | None,
        typer.Option("--friction-spread", help="Per-log friction current in i_f·[1−x, 1+x]."),
    ] = None,
    finger_spread: Annotated[
        float | None,
        typer.Option("--finger-spread", help="True finger: springs and preloads within ±x."),
    ] = None,
    coloured_noise_ma: Annotated[
        float | None,
        typer.Option("--coloured-noise-ma", help="Coloured (OU) current noise SD, mA."),
    ] = None,
    coloured_noise_ms: Annotated[
        float | None,
        typer.Option("--coloured-noise-ms", help="Correlation time of the coloured noise, ms."),
    ] = None,
    counts_per_rev: Annotated[
        float | None,
        typer.Option("--counts-per-rev", help="Encoder counts per motor revolution."),
    ] = None,
    calibration_logs: Annotated[
        int | None,
        typer.Option("--calibration-logs", help="Also write N free closings with opening."),
    ] = None,
    grasps: Annotated[
        int,
        typer.Option(
            "--grasps", min=1, help="Grasps per log: each closes, holds, opens back to rest."
        ),
    ] = 1,
    json_: JsonOpt = False,
) -> None:
    """Simulate closings with known truth: logs/, labels.csv, truth.csv, true_pipeline.toml."""
    from softcontact.sim.commands import run_simulate

    def scaled(v: float | None, k: float) -> float | None:
        return None if v is None else v * k

    _emit(
        run_simulate(
            _load(pipeline),
            out,
            n=n,
            seed=seed,
            fmt=fmt.value,
            noise_ma=noise_ma,
            fingers=fingers,
            grasps=grasps,
            lag_s=scaled(lag_ms, 1e-3),
            contact_friction=mu,
            friction_spread=friction_spread,
            finger_spread=finger_spread,
            coloured_noise_a=scaled(coloured_noise_ma, 1e-3),
            coloured_noise_time_s=scaled(coloured_noise_ms, 1e-3),
            counts_per_rev=counts_per_rev,
            calibration_logs=calibration_logs,
        ),
        json_,
    )


@app.command(cls=_Command)
@_guarded
def ingest(
    paths: Annotated[
        list[Path], typer.Argument(help="Log files or folders (searched recursively).")
    ],
    out: OutOpt,
    pipeline: PipelineOpt = None,
    force: ForceOpt = False,
    wait: WaitOpt = False,
    workers: WorkersOpt = None,
    dask: DaskOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Read motor logs into actuation torque T_a and actuator angle θ_a."""
    from softcontact.ingest.commands import run_ingest
    from softcontact.progress import RichProgress

    cfg = _load(pipeline)
    on = _workers(workers, dask)
    with RichProgress() as progress:
        result = run_ingest(
            _existing(paths), cfg, out, force=force, progress=progress, wait=wait, workers=on
        )
    _emit(result, json_)


@app.command(cls=_Command)
@_guarded
def estimate(
    ingested: Annotated[Path, typer.Argument(help="Folder written by `softcontact ingest`.")],
    out: OutOpt,
    pipeline: PipelineOpt = None,
    force: ForceOpt = False,
    wait: WaitOpt = False,
    workers: WorkersOpt = None,
    dask: DaskOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Detect contact, name the phalanx and the DIP position: contacts.parquet and traces."""
    from softcontact.estimate.commands import run_estimate
    from softcontact.progress import RichProgress

    _existing([ingested])
    cfg = _load(pipeline)
    on = _workers(workers, dask)
    with RichProgress() as progress:
        result = run_estimate(
            ingested, cfg, out, force=force, progress=progress, wait=wait, workers=on
        )
    _emit(result, json_)


@app.command(cls=_Command)
@_guarded
def report(
    estimates: Annotated[Path, typer.Argument(help="Folder written by `softcontact estimate`.")],
    out: OutOpt,
    labels: Annotated[
        Path | None, typer.Option("--labels", "-l", help="Ground truth labels.csv.")
    ] = None,
    pipeline: PipelineOpt = None,
    max_traces: Annotated[
        int, typer.Option("--max-traces", min=0, help="Trace plots for at most this many logs.")
    ] = 12,
    wait: WaitOpt = False,
    json_: JsonOpt = False,
) -> None:
    """Success rates, K_c against the model, traces: parquet, PNG and index.html."""
    from softcontact.report.commands import run_report

    _existing([estimates] + ([labels] if labels else []))
    cfg = _load(pipeline)
    _emit(
        run_report(estimates, cfg, out, labels=labels, max_traces=max_traces, wait=wait),
        json_,
    )


@app.command(cls=_Command)
@_guarded
def export(
    estimates: Annotated[Path, typer.Argument(help="Folder written by `softcontact estimate`.")],
    mcap: Annotated[Path, typer.Option("--mcap", help="MCAP file to write (replaced whole).")],
    json_: JsonOpt = False,
) -> None:
    """Contact events, per-closing estimates and T_a/θ_a traces as MCAP JSON topics."""
    from softcontact.export import run_export

    _existing([estimates])
    _emit(run_export(estimates, mcap), json_)


@app.command(cls=_Command)
@_guarded
def run(
    paths: Annotated[
        list[Path], typer.Argument(help="Log files or folders (searched recursively).")
    ],
    out: OutOpt,
    labels: Annotated[
        Path | None, typer.Option("--labels", "-l", help="Ground truth labels.csv.")
    ] = None,
    pipeline: PipelineOpt = None,
    force: ForceOpt = False,
    max_traces: Annotated[
        int, typer.Option("--max-traces", min=0, help="Trace plots for at most this many logs.")
    ] = 12,
    wait: WaitOpt = False,
    workers: WorkersOpt = None,
    dask: DaskOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Ingest, estimate and report in one go: OUT/ingested, OUT/estimates, OUT/report."""
    from softcontact.progress import RichProgress
    from softcontact.runner import run_all

    _existing(list(paths) + ([labels] if labels else []))
    cfg = _load(pipeline)
    on = _workers(workers, dask)
    with RichProgress() as progress:
        result = run_all(
            paths,
            cfg,
            out,
            labels=labels,
            force=force,
            max_traces=max_traces,
            progress=progress,
            wait=wait,
            workers=on,
        )
    _emit(result, json_)


@app.command(cls=_Command)
@_guarded
def info(
    paths: Annotated[
        list[Path],
        typer.Argument(help="Log files, rosbag2 folders or folders (searched recursively)."),
    ],
    pipeline: PipelineOpt = None,
    json_: JsonOpt = False,
) -> None:
    """What logs hold: format, fingers, rate, closings and warnings. Writes nothing."""
    from softcontact.ingest.info import run_info

    _emit(run_info(_existing(paths), _load(pipeline)), json_)


@app.command(cls=_Command)
@_guarded
def calibrate(
    logs: Annotated[
        list[Path],
        typer.Argument(help="Motor logs of free closings (no contact), with hold and opening."),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Calibrated pipeline TOML to write.")],
    pipeline: PipelineOpt = None,
    finger: Annotated[
        str | None, typer.Option("--finger", help="Finger to use when a log has several.")
    ] = None,
    json_: JsonOpt = False,
) -> None:
    """Identify the finger from free closings: efficiency, friction, lag and springs."""
    from softcontact.estimate.calibrate import run_calibrate

    _existing(logs)
    _emit(run_calibrate(logs, _load(pipeline), out, finger=finger), json_)


@app.command(cls=_Command)
@_guarded
def watch(
    log: Annotated[str, typer.Argument(help="A CSV or MCAP motor log, or - for CSV on stdin.")],
    follow: Annotated[
        bool, typer.Option("--follow", "-f", help="Wait for the log to grow; Ctrl-C stops.")
    ] = False,
    jsonl: Annotated[bool, typer.Option("--jsonl", help="One JSON object per line.")] = False,
    pipeline: PipelineOpt = None,
    prior_from: Annotated[
        Path | None,
        typer.Option(
            "--prior-from",
            help="An estimate output whose run's learned friction prior and gains to use.",
        ),
    ] = None,
) -> None:
    """Estimate contact online: one line per event (contact, classified, released)."""
    from softcontact.errors import forget_interrupted
    from softcontact.online.watch import run_watch

    cfg = _load(pipeline)
    gains = None
    if prior_from is not None:
        from softcontact.estimate.commands import learned_from

        cfg, gains = learned_from(cfg, prior_from)

    def write(ev: Any) -> None:
        sys.stdout.write((ev.json() if jsonl else _event_text(ev)) + "\n")
        sys.stdout.flush()

    try:
        run_watch(log, cfg, follow=follow, write=write, gains=gains)
    except (Interrupted, KeyboardInterrupt):
        if not follow:
            raise
        forget_interrupted()  # Ctrl-C is how --follow ends


def _event_text(ev: Any) -> str:
    """One readable line of an event."""
    d = ev.to_dict()
    head = f"{d['emitted_at_s']:.3f} {d['finger']} closing {d['closing']}: {d['event']}"
    if d["event"] == "contact":
        return f"{head} at t = {d['t_s']:.3f} s, T_a {d['ta_nmm']:.2f} N·mm"
    call = d["event"] in ("classified", "reclassified")
    if call and d.get("contact_detected"):
        pos = f" {d['dip_position']}" if d.get("dip_position") else ""
        opening = d.get("opening_ratio")
        seen = f", opening {opening:.2f}" if opening is not None else ""
        return (
            f"{head} {d['phalanx']}{pos} (link {d['link']}, fraction "
            f"{d['position_fraction']:.2f}), K_c {d['kc_measured_nmm_per_rad']:.1f} N·mm/rad"
            f"{seen}, confidence {d['confidence']:.2f}, {d['status']}"
        )
    if call:
        return f"{head} no contact after all ({d['status']})"
    return head


def main() -> None:
    """Console-script entry point. Usage errors exit 2 (typer's own handling); the package's
    errors are mapped by each command's guard; SIGINT exits 130 and SIGTERM 143, after the
    command has removed its staging."""
    signal.signal(signal.SIGINT, raise_interrupted)
    signal.signal(signal.SIGTERM, raise_interrupted)
    app(prog_name="softcontact")


if __name__ == "__main__":  # pragma: no cover
    main()
