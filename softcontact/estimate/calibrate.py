"""`softcontact calibrate`: identify the finger from free closings and write a pipeline file.

:func:`run_calibrate` reads one or more logs (any ingestible format), prepares each
(:func:`softcontact.estimate.identify.prepare_log`), identifies the finger jointly
(:func:`softcontact.estimate.identify.identify`: efficiency, friction per direction, lag τ,
the elastic joints' springs and preloads as far as the free path separates them, each with
its SD) and writes a copy of the pipeline with the identified values (comments kept), leaving
what the data could not determine at its nominal value. Convention: the flexures' stiffness
is held at design (η and an overall stiffness scale are confounded).
"""

from __future__ import annotations

import re
import statistics
import tomllib
from pathlib import Path
from typing import Any

from softcontact.config import PipelineConfig, pipeline_from_dict
from softcontact.errors import UsageError
from softcontact.estimate.identify import FreeFingerSpec, Identification, identify, prepare_log
from softcontact.io.stagefolder import atomic_file
from softcontact.results import CommandResult

__all__ = [
    "run_calibrate",
    "updated_pipeline_text",
    "write_calibrated_pipeline",
]


def _replace_key(text: str, section: str, key: str, value: object) -> str:
    """Set ``key = value`` inside ``[section]`` of TOML text, keeping comments; a missing key
    goes after the section's last assignment (a missing section is appended)."""
    lines = text.splitlines(keepends=True)
    header = re.compile(r"^\s*\[+([^\]]+)\]+\s*(#.*)?$")
    assign = re.compile(rf"^(\s*{re.escape(key)}\s*=\s*)([^#\n]*?)(\s*(#.*)?)$")
    cur, last = None, None
    for n, line in enumerate(lines):
        h = header.match(line.rstrip("\n"))
        if h:
            cur = h.group(1).strip() if not line.lstrip().startswith("[[") else "[[" + h.group(1)
            if cur == section:
                last = n
            continue
        if cur == section and "=" in line and not line.lstrip().startswith("#"):
            a = assign.match(line.rstrip("\n"))
            if a:
                lines[n] = f"{a.group(1)}{_toml(value)}{a.group(3)}\n"
                return "".join(lines)
            last = n
    if last is None:
        return "".join(lines) + f"\n[{section}]\n{key} = {_toml(value)}\n"
    lines.insert(last + 1, f"{key} = {_toml(value)}\n")
    return "".join(lines)


def _toml(value: object) -> str:
    return repr(round(value, 6)) if isinstance(value, float) else repr(value)


def _set_joint_key(text: str, joint: int, key: str, value: float) -> str:
    """Set ``key`` in the ``joint``-th ``[[finger.joints]]`` block (added after its last key)."""
    lines = text.splitlines(keepends=True)
    starts = [n for n, ln in enumerate(lines) if ln.strip().startswith("[[finger.joints]]")]
    if joint >= len(starts):
        raise UsageError(f"{key}: the pipeline text has no joint {joint + 1}")
    end = next(
        (n for n in range(starts[joint] + 1, len(lines)) if lines[n].lstrip().startswith("[")),
        len(lines),
    )
    pat = re.compile(rf"^(\s*{re.escape(key)}\s*=\s*)([^#\n]*?)(\s*(#.*)?)$")
    last = starts[joint]
    for n in range(starts[joint] + 1, end):
        m = pat.match(lines[n].rstrip("\n"))
        if m:
            lines[n] = f"{m.group(1)}{_toml(value)}{m.group(3)}\n"
            return "".join(lines)
        if "=" in lines[n] and not lines[n].lstrip().startswith("#"):
            last = n
    lines.insert(last + 1, f"{key} = {_toml(value)}\n")
    return "".join(lines)


def _sd_text(v) -> str:
    return f"{v.value:.5g} ± {v.sd:.2g}" if v.determined and v.sd is not None else "nominal"


def _header(ident: Identification, source: str) -> str:
    """Comment lines on top of the written pipeline: what was fitted, how, what was not."""
    rows = [
        f"# Calibrated by `softcontact calibrate` from {source} on {', '.join(ident.logs)}.",
        f"# Convention: {ident.convention}.",
        f"# efficiency {_sd_text(ident.efficiency)}; friction closing "
        f"{_sd_text(ident.friction_closing_a)} A, opening {_sd_text(ident.friction_opening_a)} A;"
        f" lag {_sd_text(ident.tau_s)} s; elastic joints fitted: {ident.mode}.",
    ]
    rows += [
        f"# {n}: stiffness {_sd_text(ident.stiffness[n])} N·mm/rad, preload "
        f"{_sd_text(ident.preload[n])} rad"
        for n in ident.stiffness
    ]
    if ident.friction_per_log_a:
        rows.append(f"# friction per log: {_per_log_friction(ident)}")
    rows += [f"# not determined: {u}" for u in ident.undetermined]
    return "\n".join(rows) + "\n"


def updated_pipeline_text(text: str, cfg: PipelineConfig, ident: Identification) -> str:
    """The pipeline text with every determined value set (comments and layout kept)."""
    text = _replace_key(text, "actuator", "efficiency", ident.efficiency.value)
    fc, fo = ident.friction_closing_a, ident.friction_opening_a
    text = _replace_key(text, "actuator", "friction_current_a", max(fc.value, 0.0))
    if fo.determined:
        text = _replace_key(text, "actuator", "friction_current_opening_a", max(fo.value, 0.0))
    if ident.tau_s.determined:
        text = _replace_key(text, "finger", "lag_time_constant_s", max(ident.tau_s.value, 0.0))
    names = [j.name for j in cfg.finger.joints]
    for n, v in ident.stiffness.items():
        if v.determined:
            text = _set_joint_key(text, names.index(n), "stiffness_nmm_per_rad", v.value)
        if ident.preload[n].determined:
            text = _set_joint_key(text, names.index(n), "preload_rad", ident.preload[n].value)
    return text


def write_calibrated_pipeline(cfg: PipelineConfig, fit: Identification, out: Path) -> str:
    """Write the source pipeline with the calibrated values; validate it first. Returns text."""
    src = Path(cfg.source)
    try:
        text = src.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{src}: cannot read the pipeline to calibrate ({exc.strerror})") from None
    text = _header(fit, cfg.source) + updated_pipeline_text(text, cfg, fit)
    pipeline_from_dict(tomllib.loads(text), source=str(out))  # must load back
    with atomic_file(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return text


def _finger_table(log: Path, cfg: PipelineConfig, finger: str | None) -> tuple[str, Any]:
    """One finger's SAMPLES table of ``log`` (``--finger`` chooses among several)."""
    from softcontact.ingest import load_log

    tables = load_log(Path(log), cfg)
    if finger is None:
        if len(tables) > 1:
            raise UsageError(
                f"{log}: holds fingers {', '.join(sorted(tables))}; choose one with --finger"
            )
        finger = next(iter(tables))
    if finger not in tables:
        raise UsageError(f"{log}: no finger {finger!r} (has {', '.join(sorted(tables))})")
    return finger, tables[finger]


def _per_log_friction(ident: Identification) -> str:
    """The summary's line on the friction fitted per log (the written value is the mean)."""
    pairs = ", ".join(f"{c * 1e3:.1f}/{o * 1e3:.1f}" for c, o in ident.friction_per_log_a)
    closing = [c for c, _ in ident.friction_per_log_a]
    spread = statistics.stdev(closing) * 1e3
    return f"{pairs} mA (closing/opening; spread {spread:.1f} mA); the mean is written"


def _text_summary(ident: Identification, cfg: PipelineConfig, out: Path) -> str:
    """The human summary: each value with its SD, then what was not determined."""
    a = cfg.actuator

    def row(label: str, v, unit: str, scale: float = 1.0, nd: int = 4) -> str:
        new = f"{v.value * scale:.{nd}f} ± {v.sd * scale:.{nd}f}" if v.determined else "nominal"
        note = f" ({v.note})" if v.note and v.determined else ""
        return f"  {label:<22} {v.nominal * scale:.{nd}f} -> {new} {unit}{note}"

    lines = [
        f"calibrate: {len(ident.logs)} log(s), {ident.n_samples} samples fitted; "
        f"elastic joints fitted: {ident.mode}",
        f"  convention: {ident.convention}",
        row("efficiency", ident.efficiency, ""),
        row("friction closing", ident.friction_closing_a, "mA", 1e3, 2),
        row("friction opening", ident.friction_opening_a, "mA", 1e3, 2),
        row("lag time constant", ident.tau_s, "s", 1.0, 4),
    ]
    if ident.friction_per_log_a:
        lines.append(f"  {'friction per log':<22} {_per_log_friction(ident)}")
    for n in ident.stiffness:
        lines.append(row(f"{n} stiffness", ident.stiffness[n], "N·mm/rad", 1.0, 3))
        lines.append(row(f"{n} preload", ident.preload[n], "rad", 1.0, 4))
    lines.append(
        f"  residual {ident.residual_rms_nmm:.3f} N·mm RMS; SDs inflated ×"
        f"{ident.sd_inflation:.1f}^½ for autocorrelated residuals; current offsets "
        + ", ".join(f"{v * 1e3:.2f}" for v in ident.current_offset_a)
        + " mA"
    )
    lines += [f"  not determined: {u}" for u in ident.undetermined]
    lines.append(f"  wrote {out}")
    del a
    return "\n".join(lines)


def run_calibrate(
    logs: Path | list[Path], cfg: PipelineConfig, out: Path, *, finger: str | None = None
) -> CommandResult:
    """Identify the finger from free closings (fitted jointly) and write ``out``, a pipeline.

    Parameters
    ----------
    logs : Path or list of Path
        Motor logs (any ingestible format) of closings without contact, each best with a hold
        and an opening. Fitted jointly: one finger, one friction per direction, a current
        offset per log.
    cfg : PipelineConfig
        The pipeline to start from (nominal values; comments are copied).
    out : Path
        The pipeline file to write (never the input pipeline).
    finger : str, optional
        The finger to use in multi-finger logs.

    Raises
    ------
    UsageError
        ``out`` is the input pipeline, or a multi-finger log without ``finger``.
    InputError
        A log that cannot be read, a finger that does not move, a closing that touches
        something, or an unphysical fit (one line each).
    """
    paths = [Path(logs)] if isinstance(logs, str | Path) else [Path(p) for p in logs]
    out = Path(out)
    if out.resolve() == Path(cfg.source).resolve():
        raise UsageError(f"{out}: would overwrite the input pipeline; choose another --out")
    spec = FreeFingerSpec.from_config(cfg)
    prepared, fingers = [], []
    for path in paths:
        name, df = _finger_table(path, cfg, finger)
        fingers.append(name)
        prepared.append(prepare_log(f"{path} [{name}]", df, cfg))
    ident = identify(prepared, spec)
    write_calibrated_pipeline(cfg, ident, out)
    summary: dict[str, Any] = {
        "logs": [str(p) for p in paths],
        "log": str(paths[0]),
        "finger": fingers[0],
        "out": str(out),
        "mode": ident.mode,
        "convention": ident.convention,
        "efficiency": ident.efficiency.value,
        "efficiency_sd": ident.efficiency.sd,
        "friction_current_a": ident.friction_closing_a.value,
        "friction_current_sd_a": ident.friction_closing_a.sd,
        "values": {
            "efficiency": ident.efficiency.as_dict(),
            "friction_current_a": ident.friction_closing_a.as_dict(),
            "friction_current_opening_a": ident.friction_opening_a.as_dict(),
            "lag_time_constant_s": ident.tau_s.as_dict(),
            "stiffness_nmm_per_rad": {n: v.as_dict() for n, v in ident.stiffness.items()},
            "preload_rad": {n: v.as_dict() for n, v in ident.preload.items()},
        },
        "undetermined": list(ident.undetermined),
        "current_offset_a": list(ident.current_offset_a),
        "friction_per_log_a": [list(pair) for pair in ident.friction_per_log_a],
        "residual_rms_nmm": ident.residual_rms_nmm,
        "sd_inflation": ident.sd_inflation,
        "n_samples": ident.n_samples,
        "phases": list(ident.phases),
    }
    return CommandResult(0, summary, _text_summary(ident, cfg, out))
