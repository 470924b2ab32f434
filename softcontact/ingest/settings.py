"""The ingest-stage settings of a pipeline, as the ingest manifest records them.

What ingest's output depends on, besides the logs: the ``[actuator]`` and ``[ingest]``
sections and the MCP moment arm r_1 (T_a and θ_a are referred to it). ``ingest`` writes them
to its ``manifest.json`` (flat dotted keys) with their digest; ``estimate`` and ``report``
compare that with their own pipeline (:func:`compare_settings`):

- keys only signal conditioning uses (gain, friction, filter, rest detection, r_1) can be
  applied again to the stored raw current and position, so ``estimate`` re-derives T_a and
  θ_a with its own pipeline;
- keys the log readers use (column names, units, topics, the sample checks, and the
  actuator keys a reader converts with under the recorded settings) cannot: the stored
  samples were already read with them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = ["SettingsDiff", "compare_settings", "ingest_settings", "settings_digest"]

#: Keys (or key prefixes) read by the log readers and validators.
_READER_KEYS = ("ingest.csv.", "ingest.mcap.", "ingest.min_samples", "ingest.max_gap_s")


def _flat(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            _flat(f"{prefix}.{f.name}", getattr(value, f.name), out)
    elif isinstance(value, tuple):
        out[prefix] = list(value)
    else:
        out[prefix] = value


def ingest_settings(cfg: PipelineConfig) -> dict[str, Any]:
    """The pipeline's ingest-stage settings as ``{dotted key: JSON value}``, sorted."""
    out: dict[str, Any] = {}
    _flat("actuator", cfg.actuator, out)
    _flat("ingest", cfg.ingest, out)
    out["finger.joints[0].moment_arm_mm"] = cfg.finger.joints[0].moment_arm_mm
    for k, model in enumerate(cfg.models):
        out[f"models[{k}].joints[0].moment_arm_mm"] = model.joints[0].moment_arm_mm
    return dict(sorted(out.items()))


def settings_digest(settings: dict[str, Any]) -> str:
    """sha256 of the settings' canonical JSON."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class SettingsDiff:
    """Keys whose values differ, and those of them the stored samples cannot be re-derived
    for (read by the log readers)."""

    differing: tuple[str, ...]
    not_rederivable: tuple[str, ...]

    def describe(self, recorded: dict[str, Any], own: dict[str, Any]) -> str:
        """``key recorded → own`` for every differing key, comma-separated."""
        return ", ".join(f"{k} {recorded.get(k)!r} → {own.get(k)!r}" for k in self.differing)


def _reader_keys(recorded: dict[str, Any]) -> tuple[str, ...]:
    """The actuator keys the readers used under the recorded settings, plus the fixed ones."""
    keys = list(_READER_KEYS)
    sides = (recorded.get("ingest.csv.position_side"), recorded.get("ingest.mcap.position_side"))
    if "output" in sides:
        keys.append("actuator.gear_ratio")
    if recorded.get("ingest.csv.position_unit") == "counts":
        keys.append("actuator.counts_per_rev")
    if recorded.get("ingest.mcap.effort_meaning") == "motor_torque":
        keys.append("actuator.torque_constant_mnm_per_a")
    return tuple(keys)


def compare_settings(recorded: dict[str, Any], own: dict[str, Any]) -> SettingsDiff:
    """Compare the settings an ingest recorded with a pipeline's own."""
    differing = tuple(k for k in sorted(set(recorded) | set(own)) if recorded.get(k) != own.get(k))
    reader = _reader_keys(recorded)
    blocked = tuple(k for k in differing if any(k == r or k.startswith(r) for r in reader))
    return SettingsDiff(differing, blocked)
