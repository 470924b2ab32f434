"""A "real finger" for a simulate run, and a pipeline TOML writer for its true parameters.

:func:`draw_finger` draws every elastic joint's spring stiffness and preload, and every
flexure's stiffness (through its Young's modulus, or its stiffness when given directly),
uniformly within ±``spread`` of nominal. :func:`pipeline_toml` writes a whole
:class:`~softcontact.config.PipelineConfig` back as a pipeline file that
:func:`~softcontact.config.load_pipeline` reads to the same values. Pure (no I/O).
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np

from softcontact.config import PipelineConfig
from softcontact.errors import UsageError

__all__ = ["draw_finger", "pipeline_toml", "true_pipeline"]


def draw_finger(cfg: PipelineConfig, spread: float, rng: np.random.Generator) -> PipelineConfig:
    """The pipeline with its joints' stiffnesses and preloads scaled by U(1 − x, 1 + x)."""
    if not 0.0 <= spread < 1.0:
        raise UsageError(f"--finger-spread must be in [0, 1), got {spread}")
    joints = []
    for j in cfg.finger.joints:
        k, p = (float(v) for v in rng.uniform(1.0 - spread, 1.0 + spread, size=2))
        ch: dict[str, Any] = {}
        if j.stiffness_nmm_per_rad is not None:
            ch["stiffness_nmm_per_rad"] = j.stiffness_nmm_per_rad * k
        else:
            assert j.youngs_modulus_mpa is not None
            ch["youngs_modulus_mpa"] = j.youngs_modulus_mpa * k
        if j.kind == "elastic":
            ch["preload_rad"] = j.preload_rad * p
        joints.append(dataclasses.replace(j, **ch))
    return cfg.replace(finger=dataclasses.replace(cfg.finger, joints=tuple(joints)))


def true_pipeline(cfg: PipelineConfig) -> PipelineConfig:
    """The true pipeline of a run: its finger lag is the simulated one (``simulate.lag_s``)."""
    finger = dataclasses.replace(cfg.finger, lag_time_constant_s=cfg.simulate.lag_s)
    return cfg.replace(finger=finger, name=f"{cfg.name}_true")


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _table(lines: list[str], header: str, obj: Any) -> None:
    """Append ``[header]`` with obj's scalar fields, then its sub-tables."""
    subs = []
    lines.append(f"\n[{header}]")
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        if dataclasses.is_dataclass(v) or (
            isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0])
        ):
            subs.append((f.name, v))
        else:
            lines.append(f"{f.name} = {_value(v)}")
    for name, v in subs:
        if isinstance(v, tuple):
            for item in v:
                lines.append(f"\n[[{header}.{name}]]")
                for g in dataclasses.fields(item):
                    x = getattr(item, g.name)
                    if x is not None:
                        lines.append(f"{g.name} = {_value(x)}")
        else:
            _table(lines, f"{header}.{name}", v)


def pipeline_toml(cfg: PipelineConfig, comment: str = "") -> str:
    """The pipeline file of ``cfg`` (every key written, so it does not depend on defaults)."""
    lines = [f"# {c}" for c in comment.splitlines()]
    lines.append("\n[pipeline]")
    lines.append(f"name = {_value(cfg.name)}")
    lines.append(f"description = {_value(cfg.description)}")
    for section in ("finger", "actuator", "ingest", "estimate", "tables", "simulate"):
        _table(lines, section, getattr(cfg, section))
    return "\n".join(lines).lstrip("\n") + "\n"
