"""CSV dialects and units (delimiter, decimal comma, time units, ISO 8601, wrapping encoders),
plausibility warnings, and finger models mapped from log finger ids."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from softcontact.config import (
    CsvIngestConfig,
    IngestConfig,
    JointMapEntry,
    McapIngestConfig,
    load_pipeline,
)
from softcontact.errors import ConfigError
from softcontact.ingest import read_log
from tests.ingest.ingest_helpers import cfg, closing, write_csv, write_joint_state_mcap


def _with_csv(**kw):
    base = cfg()
    return base.replace(ingest=IngestConfig(csv=CsvIngestConfig(**kw)))


def _reference(tmp_path: Path):
    t, cur, phi = closing()
    return read_log(write_csv(tmp_path / "ref.csv", t, cur, phi), cfg()).fingers[0]


def test_semicolon_decimal_comma(tmp_path: Path) -> None:
    t, cur, phi = closing()
    lines = ["time_s;current_a;position_rad"] + [
        f"{a:.9f};{b:.9f};{c:.9f}".replace(".", ",") for a, b, c in zip(t, cur, phi, strict=True)
    ]
    p = tmp_path / "semi.csv"
    p.write_text("\n".join(lines) + "\n")
    got = read_log(p, _with_csv(delimiter=";", decimal=",")).fingers[0]
    ref = _reference(tmp_path)
    assert got.status == "ok", got.message
    np.testing.assert_array_equal(got.samples.column("ta_nmm"), ref.samples.column("ta_nmm"))


def test_semicolon_decimal_comma_bad_cell_named(tmp_path: Path) -> None:
    t, cur, phi = closing(n=200)
    lines = ["time_s;current_a;position_rad"] + [
        f"{a:.6f};{b:.6f};{c:.6f}".replace(".", ",") for a, b, c in zip(t, cur, phi, strict=True)
    ]
    lines[5] = "0,004;abc;3,0"
    p = tmp_path / "bad.csv"
    p.write_text("\n".join(lines) + "\n")
    lr = read_log(p, _with_csv(delimiter=";", decimal=","))
    assert lr.status == "failed"
    assert "line 6: column 'current_a': 'abc' is not a number" in lr.fingers[0].message


def test_tab_delimiter(tmp_path: Path) -> None:
    t, cur, phi = closing()
    lines = ["time_s\tcurrent_a\tposition_rad"] + [
        f"{a:.9f}\t{b:.9f}\t{c:.9f}" for a, b, c in zip(t, cur, phi, strict=True)
    ]
    p = tmp_path / "tab.tsv"
    p.write_text("\n".join(lines) + "\n")
    assert read_log(p, _with_csv(delimiter="\t")).fingers[0].status == "ok"


def test_decimal_comma_needs_other_delimiter(tmp_path: Path) -> None:
    src = Path(load_pipeline().source).read_text()
    p = tmp_path / "p.toml"
    p.write_text(
        src.replace(
            'position_side = "motor"            # motor or output side',
            'decimal = ","\nposition_side = "motor" #',
        )
    )
    with pytest.raises(ConfigError) as info:
        load_pipeline(p)
    assert info.value.key == "ingest.csv.decimal"


def test_iso8601_times(tmp_path: Path) -> None:
    t, cur, phi = closing()
    base = np.datetime64("2024-05-01T12:00:00", "ns")
    stamps = [str(base + np.timedelta64(round(x * 1e9), "ns")) + "Z" for x in t]
    lines = ["time_s,current_a,position_rad"] + [
        f"{s},{b:.9f},{c:.9f}" for s, b, c in zip(stamps, cur, phi, strict=True)
    ]
    p = tmp_path / "iso.csv"
    p.write_text("\n".join(lines) + "\n")
    got = read_log(p, _with_csv(time_unit="iso8601")).fingers[0]
    assert got.status == "ok", got.message
    epoch = (base - np.datetime64("1970-01-01T00:00:00", "ns")).astype(np.int64) / 1e9
    assert got.t_start_s == pytest.approx(epoch, abs=1e-6)
    assert got.rate_hz == pytest.approx(1000.0, rel=1e-3)


def test_iso8601_bad_cell(tmp_path: Path) -> None:
    p = tmp_path / "iso_bad.csv"
    p.write_text("time_s,current_a,position_rad\n2024-05-01T12:00:00Z,0.1,3\nyesterday,0.1,3\n")
    lr = read_log(p, _with_csv(time_unit="iso8601"))
    assert "line 3: column 'time_s': 'yesterday' is not an ISO 8601 time" in lr.fingers[0].message


def _dynamixel_csv(path: Path, ids=("1", "2")) -> Path:
    """Long format as a Dynamixel SDK logger writes it: ms, mA, 12-bit counts that wrap, and
    one row per (time, id)."""
    t, cur, phi = closing(n=3000)
    counts_per_rev = 3000.0
    counts = np.round(phi / (2 * math.pi) * counts_per_rev + 2900).astype(np.int64)
    wrapped = counts % 4096
    rows = ["timestamp_ms,id,present_current_ma,present_position"]
    for i in range(len(t)):
        for k, fid in enumerate(ids):
            rows.append(f"{t[i] * 1000:.3f},{fid},{cur[i] * 700 * (1 + 0.2 * k):.2f},{wrapped[i]}")
    path.write_text("\n".join(rows) + "\n")
    return path


def _dynamixel_cfg(wrap: float):
    return _with_csv(
        time_column="timestamp_ms",
        current_column="present_current_ma",
        position_column="present_position",
        finger_column="id",
        current_unit="mA",
        position_unit="counts",
        time_unit="ms",
        position_wrap_counts=wrap,
    )


def test_dynamixel_long_csv_unwrapped(tmp_path: Path) -> None:
    p = _dynamixel_csv(tmp_path / "dxl.csv")
    lr = read_log(p, _dynamixel_cfg(4096.0))
    assert [f.finger for f in lr.fingers] == ["1", "2"]
    for f in lr.fingers:
        assert f.status == "ok", f.message
        assert f.warnings == ()
        assert f.rate_hz == pytest.approx(1000.0, rel=1e-3)
        pos = f.samples.column("motor_position_rad").to_numpy()
        assert np.abs(np.diff(pos)).max() < 0.1  # no jump of a revolution left
        assert pos[-1] - pos[0] == pytest.approx(32.0 * 2.5, rel=0.01)


def test_wrapping_encoder_warned_without_wrap_key(tmp_path: Path) -> None:
    p = _dynamixel_csv(tmp_path / "dxl.csv", ids=("1",))
    f = read_log(p, _dynamixel_cfg(0.0)).fingers[0]
    assert f.status == "ok"
    assert any("position jumps by" in w and "position_wrap_counts" in w for w in f.warnings)
    assert "warning: position jumps" in f.message


def test_millisecond_times_read_as_seconds_warned(tmp_path: Path) -> None:
    t, _, phi = closing(n=300, fs=0.5)  # one sample every 2 s: ms read as s, say
    p = write_csv(tmp_path / "slow.csv", t, np.full(len(t), 0.05), phi)
    base = cfg()
    c = base.replace(ingest=IngestConfig(max_gap_s=3.0))
    f = read_log(p, c).fingers[0]
    assert f.status == "ok"
    assert any("below twice ingest.filter_cutoff_hz" in w for w in f.warnings)


def test_torque_read_as_current_warned(tmp_path: Path) -> None:
    t, cur, phi = closing()
    torque = cur * 2.68e-3  # N·m
    p = write_joint_state_mcap(tmp_path / "torque.mcap", {"index": (t, torque, phi)})
    f = read_log(p, cfg()).fingers[0]
    assert f.status == "ok"
    assert any("too small to be a current in A" in w for w in f.warnings)
    c = cfg().replace(ingest=IngestConfig(mcap=McapIngestConfig(effort_meaning="motor_torque")))
    assert read_log(p, c).fingers[0].warnings == ()


def test_current_beyond_limit_and_ma_as_a_warned(tmp_path: Path) -> None:
    t, cur, phi = closing()
    over = write_csv(tmp_path / "over.csv", t, cur * 3.0, phi)
    assert any(
        "beyond actuator.current_limit_a" in w for w in read_log(over, cfg()).fingers[0].warnings
    )
    ma = write_csv(tmp_path / "ma.csv", t, cur * 1000.0 / 20.0, phi)
    warned = read_log(ma, cfg()).fingers[0].warnings
    assert any("too large to be a current in A" in w for w in warned)


def test_mcap_wrap_counts(tmp_path: Path) -> None:
    t, cur, phi = closing()
    period = 4096 * 2 * math.pi / 3000.0
    p = write_joint_state_mcap(tmp_path / "wrap.mcap", {"index": (t, cur, np.mod(phi, period))})
    c = cfg().replace(ingest=IngestConfig(mcap=McapIngestConfig(position_wrap_counts=4096.0)))
    f = read_log(p, c).fingers[0]
    pos = f.samples.column("motor_position_rad").to_numpy()
    np.testing.assert_allclose(pos - pos[0], phi - phi[0], atol=1e-9)
    assert f.warnings == ()


def test_joint_map_models_and_unmapped(tmp_path: Path) -> None:
    hand = load_pipeline(Path(__file__).parents[2] / "pipelines" / "dr_hand.toml")
    t, cur, phi = closing()
    fingers = {n: (t, cur, phi) for n in ("rh_thumb", "rh_index", "wrist")}
    lr = read_log(write_joint_state_mcap(tmp_path / "hand.mcap", fingers), hand)
    by = {f.finger: f for f in lr.fingers}
    assert by["wrist"].status == "unmapped" and by["wrist"].samples is None
    assert "'wrist' has no finger model" in by["wrist"].message
    assert by["rh_thumb"].status == by["rh_index"].status == "ok"
    assert lr.status == "ok"
    assert hand.model_for("rh_thumb").name == "thumb"
    assert hand.model_for("rh_index").name == "index"


def test_joint_map_must_name_a_model() -> None:
    import tomllib

    from softcontact.config import pipeline_from_dict

    data = tomllib.loads(Path(load_pipeline().source).read_text())
    data["joint_map"] = [{"log_name": "a", "model": "nope"}]
    with pytest.raises(ConfigError) as info:
        pipeline_from_dict(data)
    assert info.value.key == "joint_map[0].model"


def test_single_finger_pipeline_unchanged() -> None:
    c = load_pipeline()
    assert c.models == () and c.joint_map == ()
    assert c.model_for("anything") is c.finger
    assert JointMapEntry("a", "index").model == "index"


def _hand_with_thumb_arm(tmp_path: Path, arm_mm: float) -> Path:
    text = (Path(__file__).parents[2] / "pipelines" / "dr_hand.toml").read_text()
    head, thumb = text.split('name = "thumb"', 1)
    thumb = thumb.replace("moment_arm_mm = 5.0", f"moment_arm_mm = {arm_mm}", 1)
    p = tmp_path / "hand.toml"
    p.write_text(head + 'name = "thumb"' + thumb)
    return p


def test_each_finger_under_its_own_model(tmp_path: Path, monkeypatch) -> None:
    from softcontact.estimate import commands as est_commands
    from softcontact.estimate.detect import EstimatorContext
    from softcontact.ingest.commands import run_ingest
    from softcontact.progress import NULL

    hand = load_pipeline(_hand_with_thumb_arm(tmp_path, 6.0))
    t, cur, phi = closing()
    log = write_joint_state_mcap(
        tmp_path / "two.mcap", {"rh_thumb": (t, cur, phi), "rh_index": (t, cur, phi)}
    )
    by = {f.finger: f for f in read_log(log, hand).fingers}
    ta_thumb = by["rh_thumb"].samples.column("ta_nmm").to_numpy()
    ta_index = by["rh_index"].samples.column("ta_nmm").to_numpy()
    np.testing.assert_allclose(ta_thumb, ta_index * 6.0 / 5.0)  # T_a is referred to r_1
    built = []
    real = EstimatorContext.from_pipeline.__func__

    def spy(cls, cfg):
        built.append(cfg.finger.name)
        return real(cls, cfg)

    monkeypatch.setattr(EstimatorContext, "from_pipeline", classmethod(spy))
    run_ingest([log], hand, tmp_path / "ing", force=False, progress=NULL)
    est_commands.run_estimate(tmp_path / "ing", hand, tmp_path / "est", force=False, progress=NULL)
    assert sorted(built) == ["index", "thumb"]


def test_decimal_comma_blank_and_padded_cells(tmp_path: Path) -> None:
    t, cur, phi = closing(n=300)
    lines = ["time_s;current_a;position_rad"] + [
        f"{a:.6f};{b:.6f};{c:.6f}".replace(".", ",") for a, b, c in zip(t, cur, phi, strict=True)
    ]
    lines[10] = "0,009;;3,0"
    lines[20] = "0,019; 0,05 ;3,0"
    p = tmp_path / "dc.csv"
    p.write_text("\n".join(lines) + "\n")
    f = read_log(p, _with_csv(delimiter=";", decimal=",")).fingers[0]
    assert f.status == "partial" and "line 11: current is empty" in f.message
    assert f.n_samples == 299
    assert f.samples.column("current_a").to_numpy()[18] == pytest.approx(0.05)


def test_noise_on_a_current_held_at_the_limit_is_not_warned(tmp_path: Path) -> None:
    """A servo that holds the current limit, measured with 5 mA of noise, reads up to ~7 %
    over it (the simulator's own logs did): that is the limit, not a current beyond it."""
    t, cur, phi = closing()
    limit = cfg().actuator.current_limit_a
    held = np.minimum(cur * 3.0, limit) + np.random.default_rng(0).normal(0.0, 0.005, cur.size)
    assert held.max() > 1.05 * limit
    p = write_csv(tmp_path / "held.csv", t, held, phi)
    assert not any("beyond" in w for w in read_log(p, cfg()).fingers[0].warnings)
