"""`softcontact calibrate`: fit the actuator's efficiency and friction from a free closing.

The paper (§6.4) calibrates an "actuated efficiency" by hand against a full closing with no
contact. Here it is a least-squares fit. In the all-joints-turning stage the free model is
linear, T_a = K_t·(θ_a + P) with K_t = 1/Σ X_j²/k_j and P = Σ_elastic X_j θ_j0 (model.md §3),
and the motor current is (model.md §2, inverted)

    i = T_a / G + i_f·sgn(φ̇) + i_0,     G = N·η·k_M·(r_1/r_s),

so with α = K_t/G the moving samples obey i = α·θ_a + α·P + i_f·s + i_0 and the rest samples
i = i_0 (a current-sensor offset). That is linear in (α, i_f, i_0). When the log also opens
the finger (s = −1), the friction and the preload offset separate, so the preload scale
p (P → p·P, every elastic preload scaled alike) is fitted too: i = α·θ_a + γ + i_f·s + i_0
with γ = α·p·P. Samples in the preload-overcoming stage are left out: there T_a is so steep
in θ_a that a small position error would dominate.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softcontact.config import PipelineConfig, pipeline_from_dict
from softcontact.errors import InputError, UsageError
from softcontact.io.atomic import atomic_file
from softcontact.model import FingerModel, actuator_angle, breakaway_torques, tangent_stiffness
from softcontact.results import CommandResult

__all__ = ["CalibrationFit", "fit_calibration", "run_calibrate", "write_calibrated_pipeline"]


@dataclass(frozen=True)
class CalibrationFit:
    efficiency: float
    efficiency_sd: float
    friction_current_a: float
    friction_current_sd_a: float
    current_offset_a: float
    preload_scale: float | None  # None when the data cannot separate it from friction
    preload_scale_sd: float | None
    residual_rms_a: float
    residual_rms_nmm: float
    n_samples: int
    n_moving: int
    opens: bool


def fit_calibration(
    current_a: NDArray[np.float64],
    theta_a_rad: NDArray[np.float64],
    direction: NDArray[np.integer],
    *,
    model: FingerModel,
    gear_ratio: float,
    torque_constant_mnm_per_a: float,
    spool_radius_mm: float,
    rest_until: int | None = None,
) -> CalibrationFit:
    """Least-squares efficiency, friction current (and preload scale) from a free closing.

    ``direction`` is −1/0/+1 per sample (ingest's dead-banded sign of motion). Rest samples
    before the motion starts (``rest_until``, default: the leading direction-0 run) pin the
    current offset.
    """
    i = np.asarray(current_a, dtype=float)
    th = np.asarray(theta_a_rad, dtype=float)
    s = np.asarray(direction, dtype=float)
    kt = float(tangent_stiffness(model, float(np.max(breakaway_torques(model))) + 1.0))
    theta_b = float(actuator_angle(model, float(np.max(breakaway_torques(model)))))
    P = float(np.sum(model.transmission * model.preload_rad))
    if rest_until is None:
        moving_idx = np.flatnonzero(s != 0)
        rest_until = int(moving_idx[0]) if moving_idx.size else i.size
    rest = np.zeros(i.size, dtype=bool)
    rest[:rest_until] = True
    moving = (s != 0) & (th > theta_b + 0.02)
    opens = bool(np.sum(moving & (s < 0)) >= 20 and np.sum(moving & (s > 0)) >= 20)
    if np.sum(moving) < 20:
        raise InputError(
            "fewer than 20 samples of motion with every joint turning; "
            "a calibration needs a full closing without contact"
        )
    use = rest | moving
    m = moving[use].astype(float)
    y = i[use]
    if opens:
        A = np.column_stack([th[use] * m, m, s[use] * m, np.ones(y.size)])
    else:
        A = np.column_stack([(th[use] + P) * m, s[use] * m, np.ones(y.size)])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ coef
    dof = max(y.size - A.shape[1], 1)
    sigma2 = float(r @ r) / dof
    cov = sigma2 * np.linalg.pinv(A.T @ A)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    alpha, alpha_sd = float(coef[0]), float(sd[0])
    if opens:
        gamma, i_f, i0 = (float(c) for c in coef[1:])
        i_f_sd = float(sd[2])
        p = gamma / (alpha * P) if P > 0 else None
        p_sd = (
            abs(p) * math.hypot(float(sd[1]) / abs(gamma), alpha_sd / abs(alpha))
            if p is not None and gamma != 0
            else None
        )
    else:
        i_f, i0 = float(coef[1]), float(coef[2])
        i_f_sd = float(sd[1])
        p = p_sd = None
    if not alpha > 0:
        raise InputError("the fitted torque gain is not positive; is this a closing?")
    G = kt / alpha
    unit = (
        gear_ratio * torque_constant_mnm_per_a * (float(model.moment_arm_mm[0]) / spool_radius_mm)
    )
    eta = G / unit
    eta_sd = eta * alpha_sd / alpha
    rms = float(np.sqrt(np.mean(r**2)))
    return CalibrationFit(
        efficiency=float(eta),
        efficiency_sd=float(eta_sd),
        friction_current_a=i_f,
        friction_current_sd_a=i_f_sd,
        current_offset_a=i0,
        preload_scale=p,
        preload_scale_sd=p_sd,
        residual_rms_a=rms,
        residual_rms_nmm=rms * G,
        n_samples=int(y.size),
        n_moving=int(np.sum(moving)),
        opens=opens,
    )


def _replace_key(text: str, section: str, key: str, value: float) -> str:
    """Replace ``key = …`` inside ``[section]`` of TOML text, keeping comments; or add it."""
    lines = text.splitlines(keepends=True)
    cur = None
    header = re.compile(r"^\s*\[+([^\]]+)\]+\s*(#.*)?$")
    assign = re.compile(rf"^(\s*{re.escape(key)}\s*=\s*)([^#\n]*?)(\s*(#.*)?)$")
    sec_end = None
    for n, line in enumerate(lines):
        h = header.match(line.rstrip("\n"))
        if h:
            if cur == section and sec_end is None:
                sec_end = n
            cur = h.group(1).strip()
            continue
        if cur == section:
            a = assign.match(line.rstrip("\n"))
            if a:
                lines[n] = f"{a.group(1)}{value!r}{a.group(3)}\n"
                return "".join(lines)
    insert_at = sec_end if sec_end is not None else len(lines)
    if cur != section and sec_end is None:
        lines.append(f"\n[{section}]\n")
        insert_at = len(lines)
    lines.insert(insert_at, f"{key} = {value!r}\n")
    return "".join(lines)


def _scale_preloads(text: str, scale: float, cfg: PipelineConfig) -> str:
    """Scale every elastic joint's ``preload_rad`` in ``[[finger.joints]]`` blocks."""
    out: list[str] = []
    joint = -1
    in_joint = False
    for line in text.splitlines(keepends=True):
        stripped = line.strip()
        if stripped.startswith("[[finger.joints]]"):
            joint += 1
            in_joint = True
        elif stripped.startswith("["):
            in_joint = False
        m = re.match(r"^(\s*preload_rad\s*=\s*)([^#\n]*?)(\s*(#.*)?)$", line.rstrip("\n"))
        if in_joint and m and cfg.finger.joints[joint].kind == "elastic":
            new = round(cfg.finger.joints[joint].preload_rad * scale, 6)
            line = f"{m.group(1)}{new!r}{m.group(3)}\n"
        out.append(line)
    return "".join(out)


def write_calibrated_pipeline(cfg: PipelineConfig, fit: CalibrationFit, out: Path) -> str:
    """Write the source pipeline with the calibrated values; validate it first. Returns text."""
    src = Path(cfg.source)
    try:
        text = src.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{src}: cannot read the pipeline to calibrate ({exc.strerror})") from None
    text = _replace_key(text, "actuator", "efficiency", round(fit.efficiency, 5))
    text = _replace_key(
        text, "actuator", "friction_current_a", round(max(fit.friction_current_a, 0.0), 6)
    )
    if fit.preload_scale is not None:
        text = _scale_preloads(text, fit.preload_scale, cfg)
    header = (
        f"# Calibrated by `softcontact calibrate` from {cfg.source}: efficiency "
        f"{fit.efficiency:.4f} ± {fit.efficiency_sd:.4f}, friction current "
        f"{fit.friction_current_a * 1e3:.2f} mA"
        + (f", preload scale {fit.preload_scale:.4f}" if fit.preload_scale is not None else "")
        + f"; residual {fit.residual_rms_nmm:.3f} N·mm RMS.\n"
    )
    text = header + text
    pipeline_from_dict(tomllib.loads(text), source=str(out))  # must load back
    with atomic_file(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return text


def run_calibrate(
    log: Path, cfg: PipelineConfig, out: Path, *, finger: str | None = None
) -> CommandResult:
    """Fit the calibration on one log's no-contact closing and write ``out`` (a pipeline)."""
    from softcontact.ingest import load_log

    out = Path(out)
    if out.resolve() == Path(cfg.source).resolve():
        raise UsageError(f"{out}: would overwrite the input pipeline; choose another --out")
    tables = load_log(Path(log), cfg)
    if not tables:
        raise InputError(f"{log}: no finger data")
    if finger is None:
        if len(tables) > 1:
            raise UsageError(
                f"{log}: holds fingers {', '.join(sorted(tables))}; choose one with --finger"
            )
        finger = next(iter(tables))
    if finger not in tables:
        raise UsageError(f"{log}: no finger {finger!r} (has {', '.join(sorted(tables))})")
    df = tables[finger]
    model = FingerModel.from_config(cfg.finger)
    a = cfg.actuator
    # A contact would bend the torque-angle curve away from the free model and the fit
    # would return nonsense: refuse such a log rather than calibrate on it.
    from softcontact.estimate.commands import estimate_table
    from softcontact.estimate.detect import EstimatorContext

    check = estimate_table(df, EstimatorContext.build(model, a, cfg.estimate))
    if check.contact_detected:
        raise InputError(
            f"{log} [{finger}]: the closing touches something at t = {check.t_contact_s:.3f} s "
            f"(T_a {check.ta_contact_nmm:.2f} N·mm); calibrate needs a closing without contact"
        )
    if check.status == "no_motion":
        raise InputError(f"{log} [{finger}]: the finger does not move ({check.message})")
    try:
        fit = fit_calibration(
            df["current_a"].to_numpy(),
            df["theta_a_rad"].to_numpy(),
            df["direction"].to_numpy(),
            model=model,
            gear_ratio=a.gear_ratio,
            torque_constant_mnm_per_a=a.torque_constant_mnm_per_a,
            spool_radius_mm=a.spool_radius_mm,
        )
    except InputError as exc:
        raise InputError(f"{log} [{finger}]: {exc}") from None
    if not 0.05 <= fit.efficiency <= 1.0 or fit.friction_current_a < 0:
        raise InputError(
            f"{log} [{finger}]: the fit is not physical (efficiency {fit.efficiency:.3f}, "
            f"friction current {fit.friction_current_a * 1e3:.1f} mA); is the pipeline's "
            "actuator (gear ratio, torque constant, spool) right for this finger?"
        )
    write_calibrated_pipeline(cfg, fit, out)
    summary: dict[str, Any] = {
        "log": str(log),
        "finger": finger,
        "out": str(out),
        **fit.__dict__,
        "efficiency_before": a.efficiency,
        "friction_current_before_a": a.friction_current_a,
    }
    lines = [
        f"calibrate: {log} [{finger}], {fit.n_moving} moving samples"
        + (" (closing and opening)" if fit.opens else " (closing only)"),
        f"  efficiency        {a.efficiency:.4f} -> {fit.efficiency:.4f} ± {fit.efficiency_sd:.4f}",
        f"  friction current  {a.friction_current_a * 1e3:.2f} -> "
        f"{fit.friction_current_a * 1e3:.2f} ± {fit.friction_current_sd_a * 1e3:.2f} mA",
        f"  current offset    {fit.current_offset_a * 1e3:.2f} mA",
        "  preload scale     "
        + (
            f"{fit.preload_scale:.4f} ± {fit.preload_scale_sd or 0:.4f}"
            if fit.preload_scale is not None
            else "not fitted (the log does not open the finger, so friction and preload "
            "cannot be told apart)"
        ),
        f"  residual          {fit.residual_rms_a * 1e3:.2f} mA RMS"
        f" = {fit.residual_rms_nmm:.3f} N·mm",
        f"  wrote {out}",
    ]
    return CommandResult(0, summary, "\n".join(lines))
