"""Every pipeline-file error names the file and the dotted key; the CLI exits 2 with one line.

Pipelines are written as real TOML files (a tiny serialiser below turns a dict into inline
TOML tables), loaded with ``load_pipeline`` and through ``softcontact tables``.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.config import DEFAULT_PIPELINE, load_pipeline
from softcontact.errors import ConfigError

NOMINAL: dict[str, Any] = tomllib.loads(DEFAULT_PIPELINE.read_text(encoding="utf-8"))


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dumps(data: dict[str, Any]) -> str:
    """One ``key = value`` line per top-level key, nested tables inline (valid TOML 1.0)."""
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in data.items())


def write(tmp_path: Path, data: dict[str, Any], name: str = "bad.toml") -> Path:
    p = tmp_path / name
    p.write_text(dumps(data), encoding="utf-8")
    return p


def mutate(fn: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    d = copy.deepcopy(NOMINAL)
    fn(d)
    return d


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A mutation setting a dotted path (``finger.joints[1].width_mm``) to ``value``."""

    def fn(d: dict[str, Any]) -> None:
        *head, last = _parts(path)
        for p in head:
            d = d[p]
        d[last] = value

    return fn


def _del(path: str) -> Callable[[dict[str, Any]], None]:
    def fn(d: dict[str, Any]) -> None:
        *head, last = _parts(path)
        for p in head:
            d = d[p]
        del d[last]

    return fn


def _parts(path: str) -> list[Any]:
    out: list[Any] = []
    for part in path.split("."):
        if "[" in part:
            name, idx = part[:-1].split("[")
            out += [name, int(idx)]
        else:
            out.append(part)
    return out


def _dup_name(d: dict[str, Any]) -> None:
    d["finger"]["joints"][3]["name"] = "soft1"


def _no_joints(d: dict[str, Any]) -> None:
    d["finger"]["joints"] = []


# (id, mutation, dotted key the message must name, a fragment of the message)
CASES: list[tuple[str, Callable[[dict[str, Any]], None], str, str]] = [
    ("unknown top-level", _set("colour", "red"), "colour", "unknown key"),
    ("unknown in [pipeline]", _set("pipeline.owner", "me"), "pipeline.owner", "unknown key"),
    ("unknown in [finger]", _set("finger.nails", 5), "finger.nails", "unknown key"),
    (
        "unknown in a joint",
        _set("finger.joints[2].colour", "red"),
        "finger.joints[2].colour",
        "unknown key",
    ),
    ("unknown two deep", _set("ingest.csv.separator", ";"), "ingest.csv.separator", "unknown key"),
    ("unknown in tables", _set("tables.ta_mid_nmm", 3.0), "tables.ta_mid_nmm", "unknown key"),
    ("missing actuator", _del("actuator"), "actuator", "missing key"),
    ("missing actuator key", _del("actuator.gear_ratio"), "actuator.gear_ratio", "missing key"),
    ("missing finger name", _del("finger.name"), "finger.name", "missing key"),
    (
        "missing moment arm",
        _del("finger.joints[4].moment_arm_mm"),
        "finger.joints[4].moment_arm_mm",
        "missing key",
    ),
    (
        "missing elastic stiffness",
        _del("finger.joints[0].stiffness_nmm_per_rad"),
        "finger.joints[0].stiffness_nmm_per_rad",
        "missing key",
    ),
    (
        "missing flexure geometry",
        _del("finger.joints[1].thickness_mm"),
        "finger.joints[1].thickness_mm",
        "missing key",
    ),
    (
        "string for number",
        _set("tables.ta_step_nmm", "0.25"),
        "tables.ta_step_nmm",
        "must be a number",
    ),
    (
        "bool for number",
        _set("actuator.gear_ratio", True),
        "actuator.gear_ratio",
        "must be a number",
    ),
    (
        "float for int",
        _set("ingest.filter_order", 2.5),
        "ingest.filter_order",
        "must be an integer",
    ),
    ("number for string", _set("finger.name", 3), "finger.name", "must be a string"),
    ("scalar for array", _set("tables.links", 3), "tables.links", "must be an array"),
    (
        "string in int array",
        _set("tables.links", [1, "2"]),
        "tables.links[1]",
        "must be an integer",
    ),
    ("scalar for table", _set("actuator", 3), "actuator", "must be a table"),
    ("scalar for joint", _set("finger.joints", [1, 2]), "finger.joints[0]", "must be a table"),
    ("nan", _set("actuator.efficiency", float("nan")), "actuator.efficiency", "finite"),
    (
        "zero link length",
        _set("finger.joints[6].link_length_mm", 0.0),
        "finger.joints[6].link_length_mm",
        "must be between",
    ),
    (
        "negative moment arm",
        _set("finger.joints[5].moment_arm_mm", -2.5),
        "finger.joints[5].moment_arm_mm",
        "must be between",
    ),
    (
        "negative stiffness",
        _set("finger.joints[0].stiffness_nmm_per_rad", -12.8),
        "finger.joints[0].stiffness_nmm_per_rad",
        "must be between",
    ),
    (
        "zero Young's modulus",
        _set("finger.joints[2].youngs_modulus_mpa", 0.0),
        "finger.joints[2].youngs_modulus_mpa",
        "must be between",
    ),
    (
        "negative preload",
        _set("finger.joints[4].preload_rad", -0.1),
        "finger.joints[4].preload_rad",
        "must be between",
    ),
    (
        "flexure with preload",
        _set("finger.joints[1].preload_rad", 0.2),
        "finger.joints[1].preload_rad",
        "flexure has no preload",
    ),
    (
        "bad joint kind",
        _set("finger.joints[3].kind", "rigid"),
        "finger.joints[3].kind",
        "must be one of",
    ),
    (
        "bad phalanx",
        _set("finger.joints[3].phalanx", "TIP"),
        "finger.joints[3].phalanx",
        "must be one of",
    ),
    (
        "bad current unit",
        _set("ingest.csv.current_unit", "uA"),
        "ingest.csv.current_unit",
        "must be one of",
    ),
    (
        "bad effort meaning",
        _set("ingest.mcap.effort_meaning", "force"),
        "ingest.mcap.effort_meaning",
        "must be one of",
    ),
    ("duplicate joint name", _dup_name, "finger.joints[3].name", "duplicate joint name"),
    ("no joints", _no_joints, "finger.joints", "at least one joint"),
    ("link out of range", _set("tables.links", [1, 8]), "tables.links[1]", "out of range"),
    ("link zero", _set("tables.links", [0]), "tables.links[0]", "must be between 1 and"),
    ("link twice", _set("tables.links", [7, 5, 7]), "tables.links[2]", "listed twice"),
    (
        "ta_max equal ta_min",
        _set("tables.ta_max_nmm", 12.5),
        "tables.ta_max_nmm",
        "must be > tables.ta_min_nmm",
    ),
    (
        "ta_max below ta_min",
        _set("tables.ta_max_nmm", 10.0),
        "tables.ta_max_nmm",
        "must be > tables.ta_min_nmm",
    ),
    (
        "fraction above 1",
        _set("tables.fraction_max", 1.5),
        "tables.fraction_max",
        "must be between 0 and 1,",
    ),
    (
        "efficiency above 1",
        _set("actuator.efficiency", 1.2),
        "actuator.efficiency",
        "between 0.01 and 1,",
    ),
    (
        "negative friction",
        _set("actuator.friction_current_a", -0.01),
        "actuator.friction_current_a",
        "must be between",
    ),
]


@pytest.mark.parametrize(
    ("mutation", "key", "fragment"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_config_error_names_file_and_key(tmp_path: Path, mutation, key: str, fragment: str) -> None:
    p = write(tmp_path, mutate(mutation))
    with pytest.raises(ConfigError) as info:
        load_pipeline(p)
    err = info.value
    msg = str(err)
    assert err.source == str(p)
    assert err.key == key
    assert msg.startswith(f"{p}: {key}: "), msg
    assert fragment in msg
    assert "\n" not in msg


def test_nominal_round_trips_through_the_serialiser(tmp_path: Path) -> None:
    # guards the test helper: the unmodified dict must load and equal the shipped file
    assert load_pipeline(write(tmp_path, NOMINAL, "ok.toml")) == load_pipeline()


def test_bad_toml_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "broken.toml"
    p.write_text("[finger\nname = 'x'\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_pipeline(p)
    assert str(info.value).startswith(f"{p}: ")
    assert "\n" not in str(info.value)


def test_not_utf8_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'[pipeline]\nname = "caf\xe9"\n')
    with pytest.raises(ConfigError, match="UTF-8") as info:
        load_pipeline(p)
    assert str(info.value).startswith(f"{p}: ")


def test_missing_file_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "nowhere.toml"
    with pytest.raises(ConfigError, match="not found") as info:
        load_pipeline(p)
    assert str(info.value).startswith(f"{p}: ")


def test_missing_pipeline_name(tmp_path: Path) -> None:
    p = write(tmp_path, mutate(_del("pipeline.name")))
    with pytest.raises(ConfigError, match="missing key") as info:
        load_pipeline(p)
    assert str(info.value).startswith(f"{p}: pipeline.name: ")


def test_wrong_type_pipeline_description(tmp_path: Path) -> None:
    p = write(tmp_path, mutate(_set("pipeline.description", 5)))
    with pytest.raises(ConfigError, match="must be a string") as info:
        load_pipeline(p)
    assert str(info.value).startswith(f"{p}: pipeline.description: ")


def test_config_is_frozen() -> None:
    cfg = load_pipeline()
    with pytest.raises(AttributeError):
        cfg.tables.ta_min_nmm = 1.0  # type: ignore[misc]


# --------------------------------------------------------------------------------------
# Through the CLI
# --------------------------------------------------------------------------------------

CLI_CASES = [
    c
    for c in CASES
    if c[0]
    in {
        "unknown in a joint",
        "missing actuator key",
        "string for number",
        "negative stiffness",
        "negative preload",
        "flexure with preload",
        "bad joint kind",
        "duplicate joint name",
        "link out of range",
        "ta_max below ta_min",
        "zero link length",
        "unknown two deep",
    }
]


@pytest.mark.parametrize(
    ("mutation", "key"), [(c[1], c[2]) for c in CLI_CASES], ids=[c[0] for c in CLI_CASES]
)
def test_cli_config_error_exit_2_one_line(tmp_path: Path, mutation, key: str) -> None:
    p = write(tmp_path, mutate(mutation))
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["tables", "--pipeline", str(p), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("softcontact: error: ")
    assert str(p) in lines[0]
    assert key in lines[0]
    assert "Traceback" not in result.output
    assert not isinstance(result.exception, Exception) or isinstance(result.exception, SystemExit)
    assert not out.exists()  # nothing written on a config error


@pytest.mark.parametrize("content", [None, "[finger\n", b"\xff\xfe"])
def test_cli_unreadable_pipeline_exit_2(tmp_path: Path, content) -> None:
    p = tmp_path / "p.toml"
    if isinstance(content, str):
        p.write_text(content)
    elif isinstance(content, bytes):
        p.write_bytes(content)
    result = CliRunner().invoke(app, ["tables", "--pipeline", str(p), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(p) in lines[0]
    assert "Traceback" not in result.output


# --------------------------------------------------------------------------------------
# Another valid pipeline: a 4-joint thumb with no DIP phalanx and no flexure
# --------------------------------------------------------------------------------------


def _thumb(d: dict[str, Any]) -> None:
    d["pipeline"] = {"name": "thumb", "description": "4-joint thumb, no DIP, no flexure"}
    d["finger"] = {
        "name": "thumb",
        "half_thickness_mm": 5.0,
        "joints": [
            {
                "name": "CMC",
                "kind": "elastic",
                "phalanx": "MCP",
                "moment_arm_mm": 6.0,
                "stiffness_nmm_per_rad": 15.0,
                "preload_rad": 0.5,
                "link_length_mm": 20.0,
            },
            {
                "name": "MP",
                "kind": "elastic",
                "phalanx": "MCP",
                "moment_arm_mm": 5.0,
                "stiffness_nmm_per_rad": 12.0,
                "preload_rad": 0.6,
                "link_length_mm": 18.0,
            },
            {
                "name": "web",
                "kind": "flexure",
                "phalanx": "PIP",
                "moment_arm_mm": 2.0,
                "stiffness_nmm_per_rad": 80.0,
                "link_length_mm": 10.0,
            },
            {
                "name": "IP",
                "kind": "elastic",
                "phalanx": "PIP",
                "moment_arm_mm": 4.0,
                "stiffness_nmm_per_rad": 9.0,
                "preload_rad": 0.7,
                "link_length_mm": 16.0,
            },
        ],
    }
    d["tables"] = {
        "ta_min_nmm": 2.0,
        "ta_max_nmm": 12.0,
        "ta_step_nmm": 0.5,
        "fraction_min": 0.1,
        "fraction_max": 0.9,
        "fraction_step": 0.2,
        "links": [1, 3, 4],
        "plot_torques_nmm": [8.0, 11.0],
    }


def test_thumb_pipeline_loads_and_tables_run(tmp_path: Path) -> None:
    p = write(tmp_path, mutate(_thumb), "thumb.toml")
    cfg = load_pipeline(p)
    assert len(cfg.finger.joints) == 4
    assert cfg.finger.joints[2].stiffness == 80.0
    out = tmp_path / "thumb_out"
    result = CliRunner().invoke(app, ["tables", "--pipeline", str(p), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["dip_figure"] is None
    files = sorted(f.name for f in out.iterdir())
    assert files == [
        "fig4_preshaping.png",
        "fig6_system_stiffness.png",
        "fig8_kc_vs_position.png",
        "kc_table.parquet",
        "preshaping.parquet",
    ]
    kc = pq.read_table(out / "kc_table.parquet").to_pandas()
    # 21 torques (2..12 in 0.5) x 3 links x 5 fractions (0.1..0.9 in 0.2)
    assert len(kc) == 21 * 3 * 5
    assert sorted(kc["link"].unique()) == [1, 3, 4]
    assert set(kc["phalanx"]) == {"MCP", "PIP"}
    pre = pq.read_table(out / "preshaping.parquet")
    assert {"theta_CMC_rad", "theta_MP_rad", "theta_web_rad", "theta_IP_rad"} <= set(
        pre.column_names
    )
    assert pre.num_rows == 24  # 0.5 .. 12 in 0.5


def test_thumb_rigid_below_breakaway_gives_infinite_kc(tmp_path: Path) -> None:
    # At 2 N·mm CMC (breakaway 15·0.5/1 = 7.5 N·mm), MP (12·0.6/(5/6) = 8.64) and IP
    # (9·0.7/(4/6) = 9.45) are on their stops; only the flexure "web" turns. A contact on
    # link 3 or 4 holds the web too: nothing moves, K_c = inf, and the summary stays JSON.
    p = write(tmp_path, mutate(_thumb), "thumb.toml")
    out = tmp_path / "o"
    result = CliRunner().invoke(app, ["tables", "--pipeline", str(p), "--out", str(out), "--json"])
    assert result.exit_code == 0
    summary = json.loads(result.stdout)  # strict JSON: no Infinity
    kc = pq.read_table(out / "kc_table.parquet").to_pandas()
    n_inf = int((~kc["kc_nmm_per_rad"].map(math.isfinite)).sum())
    assert summary["kc_table"]["n_infinite"] == n_inf
    low = kc[kc["ta_nmm"] == 2.0]
    assert low[low["link"] >= 3]["kc_nmm_per_rad"].map(math.isinf).all()
    # a contact on link 1 (joint CMC on its stop) imposes nothing: K_c = k_web / X_web² = 720
    assert low[low["link"] == 1]["kc_nmm_per_rad"].to_numpy() == pytest.approx(720.0)
    assert (kc["kc_nmm_per_rad"] > 0).all()


def test_default_pipeline_ships_inside_the_package():
    """A plain (non-editable) install has no repository: the default pipeline must be
    package data, and the repository's pipelines/ file the same file."""
    from pathlib import Path

    import softcontact
    from softcontact.config import DEFAULT_PIPELINE, load_pipeline

    package = Path(softcontact.__file__).resolve().parent
    assert DEFAULT_PIPELINE.is_relative_to(package)
    assert DEFAULT_PIPELINE.is_file()
    repo_copy = package.parent / "pipelines" / "dr_hand_index.toml"
    if repo_copy.exists():
        assert repo_copy.resolve() == DEFAULT_PIPELINE.resolve()
    assert load_pipeline().name == "dr_hand_index"


def test_a_retired_key_loads_with_a_warning_naming_it(tmp_path: Path) -> None:
    """A pipeline file of an earlier release (its ``calibrate`` output, say) still loads:
    a key that no longer means anything is ignored, with a warning naming file and key;
    every other value is the file's."""
    data = mutate(_set("estimate.long_window_excess", 1.07))
    data["estimate"]["kc_window_long_nmm"] = 3.0
    p = write(tmp_path, data, "old.toml")
    with pytest.warns(UserWarning, match=r"old\.toml: estimate\.long_window_excess is no longer"):
        cfg = load_pipeline(p)
    assert cfg.estimate.kc_window_long_nmm == 3.0
    with pytest.raises(ConfigError, match="unknown key"):
        load_pipeline(write(tmp_path, mutate(_set("estimate.long_window_excesses", 1.0))))
