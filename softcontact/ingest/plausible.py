"""Plausibility checks of one finger's validated samples: warnings, never failures.

A log can pass validation and still be read wrongly — a torque read as a current, seconds
that are milliseconds, an encoder that wraps. Each check here names what it saw and the
pipeline key that fixes the usual cause; the log keeps its status (docs/formats.md:
plausibility warnings):

* the current is too small to be a current in A (below half the friction current the
  motor needs to move at all: a torque in N·m read as a current?) or too large (over
  :data:`LARGE_CURRENT_FACTOR` × ``actuator.current_limit_a``: mA read as A?);
* the current exceeds ``actuator.current_limit_a`` (by more than :data:`LIMIT_MARGIN` and
  :data:`NOISE_SDS` noise SDs);
* the sample rate is below twice ``ingest.filter_cutoff_hz``;
* the position jumps by about a revolution or more between two samples (an encoder that
  wraps; ``position_wrap_counts``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from softcontact.signal.noise import noise_sd

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = ["LARGE_CURRENT_FACTOR", "LIMIT_MARGIN", "NOISE_SDS", "plausibility_warnings"]

#: A current whose 99th percentile is over this many times the current limit is not in A.
LARGE_CURRENT_FACTOR = 10.0
#: Currents within this factor of the limit are the limit (servo overshoot) ...
LIMIT_MARGIN = 1.05
#: ... and so are those within this many SDs of the current's white noise above it (the
#: noise SD from second differences, robust to the signal).
NOISE_SDS = 5.0
#: A step of the motor position between two samples over this (rad, half a turn), and over
#: :data:`JUMP_OVER_TYPICAL` × the typical step, is a jump rather than motion.
JUMP_RAD = np.pi
JUMP_OVER_TYPICAL = 20.0


def _current_warnings(cur: np.ndarray, pos: np.ndarray, cfg: PipelineConfig, fmt: str) -> list:
    act = cfg.actuator
    # max |i| from the extremes; |i| itself only where a check below needs it.
    peak = max(float(cur.max()), -float(cur.min()))
    limit = act.current_limit_a
    unit_key = "ingest.csv.current_unit" if fmt == "csv" else "ingest.mcap.effort_meaning"
    # The percentile and the noise SD (each a partition of the whole log) only where the
    # peak says they can matter: no percentile exceeds the peak, and the noise only raises
    # the threshold of "over".
    p99 = float(np.percentile(np.abs(cur), 99)) if peak > LARGE_CURRENT_FACTOR * limit else 0.0
    if p99 > LARGE_CURRENT_FACTOR * limit:
        return [
            f"current {p99:.4g} A (99th percentile) is over {LARGE_CURRENT_FACTOR:g}× "
            f"actuator.current_limit_a ({limit:g} A): too large to be a current in A "
            f"(mA read as A? see {unit_key})"
        ]
    out = []
    if peak > LIMIT_MARGIN * limit:
        # The current noise rides on a current held at the limit: only beyond it is "over".
        noise = noise_sd(cur)
        over = np.abs(cur) > LIMIT_MARGIN * limit + NOISE_SDS * (noise if noise == noise else 0.0)
        if over.any():
            out.append(
                f"current beyond actuator.current_limit_a ({limit:g} A) in {int(over.sum())} "
                f"samples (up to {peak:.4g} A)"
            )
    moved = float(np.ptp(pos)) > 2.0 * np.pi
    i_f = act.friction_current_a
    if moved and i_f > 0 and peak < 0.5 * i_f:
        out.append(
            f"current never exceeds {peak:.3g} A although the motor turned, below "
            f"half the friction current ({i_f:g} A): too small to be a current in A (a torque "
            f"in N·m read as a current? see ingest.mcap.effort_meaning, {unit_key})"
        )
    return out


def _rate_warning(t: np.ndarray, cfg: PipelineConfig, fmt: str, step_s: float | None) -> list:
    if step_s is None:
        dt = np.diff(t)
        if not len(dt):
            return []
        step_s = float(np.median(dt))
    elif len(t) < 2:
        return []
    rate = 1.0 / step_s
    cutoff = cfg.ingest.filter_cutoff_hz
    if rate >= 2.0 * cutoff:
        return []
    hint = " (timestamps in ms read as s? see ingest.csv.time_unit)" if fmt == "csv" else ""
    return [
        f"sample rate {rate:.3g} Hz is below twice ingest.filter_cutoff_hz ({cutoff:g} Hz): "
        f"the log cannot carry what the filter keeps{hint}"
    ]


def _jump_warning(t: np.ndarray, pos: np.ndarray, fmt: str) -> list:
    step = np.diff(pos)
    if len(step) == 0 or max(float(step.max()), -float(step.min())) <= JUMP_RAD:
        return []  # no jump without a step over JUMP_RAD: neither |step| nor the median
    np.abs(step, out=step)
    big = step > JUMP_RAD
    moving = step[step > 0]
    typical = float(np.median(moving))
    jumps = big & (step > JUMP_OVER_TYPICAL * typical)
    if not jumps.any():
        return []
    k = int(np.argmax(jumps))
    key = "ingest.csv" if fmt == "csv" else "ingest.mcap"
    n = int(jumps.sum())
    many = f" ({n} such jumps)" if n > 1 else ""
    return [
        f"position jumps by {step[k]:.4g} rad ({step[k] / (2 * np.pi):.2f} revolutions) "
        f"between two samples at t = {t[k + 1]:.6g} s{many}: an encoder that wraps? set "
        f"{key}.position_wrap_counts"
    ]


def plausibility_warnings(
    t: np.ndarray,
    cur: np.ndarray,
    pos: np.ndarray,
    cfg: PipelineConfig,
    fmt: str,
    *,
    step_s: float | None = None,
) -> tuple[str, ...]:
    """The warnings of one finger's validated samples (s, A, motor rad), as phrases each
    starting with ``warning:``; empty when nothing looks odd. ``fmt`` is the log's format
    (``csv``, ``mcap-ros2``, ...), to name the pipeline key that fixes the usual cause.
    ``step_s``: the median sample interval when the caller has it (else computed)."""
    if not len(t):
        return ()
    found = [
        *_current_warnings(cur, pos, cfg, fmt),
        *_rate_warning(t, cfg, fmt, step_s),
        *_jump_warning(t, pos, fmt),
    ]
    return tuple(f"warning: {w}" for w in found)
