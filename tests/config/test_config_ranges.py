"""Every numeric pipeline key has a physical range (config.RANGES), checked at load.

The absurd values (1e308, 1e-300, 1e-9 steps) each give exit 2 naming the key,
before anything is allocated or computed.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softcontact import config as config_mod
from softcontact.cli import app
from softcontact.config import RANGES, PipelineConfig, load_pipeline
from softcontact.errors import ConfigError
from tests.config.test_config_errors import _set, mutate, write

ABSURD = [
    ("actuator.gear_ratio", 1e308),
    ("actuator.gear_ratio", 1e-300),
    ("actuator.friction_current_a", 1e308),
    ("tables.ta_step_nmm", 1e-9),
    ("tables.ta_max_nmm", 1e308),
    ("simulate.final_ta_nmm", 1e308),
    ("simulate.sample_rate_hz", 1e12),
    ("finger.joints[1].youngs_modulus_mpa", 1e308),
    ("finger.joints[1].thickness_mm", 1e-300),
    ("ingest.max_chunk_bytes", 10**15),
]


@pytest.mark.parametrize(("key", "value"), ABSURD, ids=[f"{k}={v:g}" for k, v in ABSURD])
def test_absurd_value_names_key(tmp_path: Path, key: str, value: float) -> None:
    p = write(tmp_path, mutate(_set(key, value)))
    with pytest.raises(ConfigError) as info:
        load_pipeline(p)
    assert info.value.key == key
    assert "must be between" in str(info.value)


@pytest.mark.parametrize(
    ("key", "value", "command"),
    [
        ("actuator.gear_ratio", 1e308, "run"),
        ("tables.ta_step_nmm", 1e-9, "tables"),
        ("simulate.sample_rate_hz", 1e12, "simulate"),
        ("finger.joints[1].thickness_mm", 1e-300, "run"),
    ],
)
def test_absurd_value_cli_exit_2(tmp_path: Path, key: str, value: float, command: str) -> None:
    p = write(tmp_path, mutate(_set(key, value)))
    args = {
        "run": ["run", str(tmp_path), "--out", str(tmp_path / "o")],
        "tables": ["tables", "--out", str(tmp_path / "o")],
        "simulate": ["simulate", "--n", "1", "--out", str(tmp_path / "o")],
    }[command]
    res = CliRunner().invoke(app, [*args, "--pipeline", str(p)])
    assert res.exit_code == 2, res.output
    assert key in res.output
    assert "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1


def _numeric_keys(cls: type, prefix: str) -> list[str]:
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.name in ("source", "digest"):
            continue
        tp = hints[f.name]
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            out += _numeric_keys(tp, key + ".")
        elif typing.get_origin(tp) is tuple and dataclasses.is_dataclass(typing.get_args(tp)[0]):
            out += _numeric_keys(typing.get_args(tp)[0], key + "[].")
        elif config_mod._is_numeric(tp):
            out.append(key)
    return out


def test_every_numeric_key_has_a_range() -> None:
    keys = _numeric_keys(PipelineConfig, "")
    assert set(keys) == set(RANGES), set(keys) ^ set(RANGES)
    for key, r in RANGES.items():
        assert r.lo <= r.hi, key


def test_default_pipeline_inside_ranges() -> None:
    cfg = load_pipeline()

    def get(obj, parts):
        if not parts:
            return [obj]
        head, *rest = parts
        if head.endswith("[]"):
            return [v for item in getattr(obj, head[:-2]) for v in get(item, rest)]
        return get(getattr(obj, head), rest)

    for key, r in RANGES.items():
        for v in get(cfg, key.split(".")):
            for x in v if isinstance(v, tuple) else (v,):
                assert x is None or r.lo <= x <= r.hi, (key, x)


def test_range_table_documented() -> None:
    doc = (Path(__file__).parents[2] / "docs" / "formats.md").read_text(encoding="utf-8")
    for key in RANGES:
        assert f"`{key}`" in doc, key


@pytest.mark.parametrize(
    ("role", "other", "named"),
    [
        ("current", "time_s", "current"),
        ("position", "current_a", "position"),
        ("time", "position_rad", "position"),
        ("finger", "time_s", "finger"),
    ],
)
def test_csv_columns_distinct(tmp_path: Path, role: str, other: str, named: str) -> None:
    p = write(tmp_path, mutate(_set(f"ingest.csv.{role}_column", other)))
    with pytest.raises(ConfigError, match="its own column") as info:
        load_pipeline(p)
    assert info.value.key == f"ingest.csv.{named}_column"


def test_table_grid_bounded(tmp_path: Path) -> None:
    data = mutate(_set("tables.ta_step_nmm", 1e-4))
    data["tables"]["ta_min_nmm"] = 0.001
    data["tables"]["ta_max_nmm"] = 1000.0
    with pytest.raises(ConfigError, match="points") as info:
        load_pipeline(write(tmp_path, data))
    assert info.value.key == "tables.ta_step_nmm"


def test_simulated_log_bounded(tmp_path: Path) -> None:
    data = mutate(_set("simulate.sample_rate_hz", 1e6))
    data["simulate"]["ramp_rate_nmm_per_s"] = 0.01
    with pytest.raises(ConfigError, match="samples") as info:
        load_pipeline(write(tmp_path, data))
    assert info.value.key == "simulate.sample_rate_hz"


def test_flexure_stiffness_in_range(tmp_path: Path) -> None:
    data = mutate(_set("finger.joints[1].thickness_mm", 0.01))
    data["finger"]["joints"][1]["youngs_modulus_mpa"] = 0.001
    with pytest.raises(ConfigError, match="stiffness") as info:
        load_pipeline(write(tmp_path, data))
    assert info.value.key == "finger.joints[1].youngs_modulus_mpa"
    assert re.search(r"must be between", str(info.value))
