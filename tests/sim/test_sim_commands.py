"""``softcontact simulate``: the folder, the labels, the mix, determinism."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.errors import OutputError, UsageError
from softcontact.sim.commands import plan_simulation, run_simulate


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def sim_cfg(cfg):
    """The nominal pipeline at 200 Hz: fewer bytes, same physics."""
    import dataclasses

    return cfg.replace(simulate=dataclasses.replace(cfg.simulate, sample_rate_hz=200.0))


@pytest.fixture(scope="module")
def small(tmp_path_factory, sim_cfg):
    out = tmp_path_factory.mktemp("sim") / "out"
    res = run_simulate(sim_cfg, out, n=4, seed=7, fmt="mixed", noise_ma=None, fingers=1)
    return out, res


def test_folder_and_labels(small):
    out, res = small
    assert res.exit_code == 0
    names = sorted(p.name for p in (out / "logs").iterdir())
    assert names == ["closing_001.csv", "closing_002.mcap", "closing_003.mcap", "closing_004.csv"]
    labels = pd.read_csv(out / "labels.csv", dtype=str, keep_default_na=False)
    assert list(labels.columns) == [
        "log_id",
        "finger",
        "contact",
        "link",
        "phalanx",
        "position_fraction",
        "dip_position",
    ]
    assert sorted(labels.log_id) == [n.rsplit(".", 1)[0] for n in names]
    for _, r in labels.iterrows():
        assert r.contact in ("true", "false")
        if r.contact == "false":
            assert (r.link, r.phalanx, r.position_fraction, r.dip_position) == ("", "none", "", "")
        else:
            link = int(r.link)
            assert 1 <= link <= 7
            assert (
                r.phalanx
                == {1: "MCP", 2: "MCP", 3: "MCP", 4: "MCP", 5: "PIP", 6: "PIP", 7: "DIP"}[link]
            )
            frac = float(r.position_fraction)
            assert 0 < frac < 1
            assert r.dip_position == ("" if link != 7 else ("A" if frac < 0.6 else "B"))
    truth = pd.read_csv(out / "truth.csv")
    assert len(truth) == len(labels)
    assert res.summary["logs"] == 4


def test_same_seed_same_bytes(tmp_path, small, sim_cfg):
    out, _ = small
    again = tmp_path / "again"
    run_simulate(sim_cfg, again, n=4, seed=7, fmt="mixed", noise_ma=None, fingers=1)
    assert _digest(again) == _digest(out)
    other = tmp_path / "other"
    run_simulate(sim_cfg, other, n=4, seed=8, fmt="mixed", noise_ma=None, fingers=1)
    assert _digest(other) != _digest(out)


def test_rerun_replaces_own_folder_and_refuses_foreign(tmp_path, sim_cfg):
    out = tmp_path / "o"
    run_simulate(sim_cfg, out, n=1, seed=1, fmt="csv", noise_ma=0.0, fingers=1)
    run_simulate(sim_cfg, out, n=1, seed=2, fmt="json", noise_ma=0.0, fingers=1)
    assert [p.suffix for p in (out / "logs").iterdir()] == [".mcap"]
    (out / "mine.txt").write_text("keep me")
    with pytest.raises(OutputError):
        run_simulate(sim_cfg, out, n=1, seed=3, fmt="csv", noise_ma=0.0, fingers=1)
    assert (out / "mine.txt").read_text() == "keep me"
    with pytest.raises(UsageError):
        run_simulate(sim_cfg, tmp_path / "x", n=1, seed=3, fmt="xml", noise_ma=0.0, fingers=1)


def test_multi_finger_mcap_carries_every_finger(tmp_path, sim_cfg):
    out = tmp_path / "hand"
    run_simulate(sim_cfg, out, n=1, seed=4, fmt="mcap", noise_ma=None, fingers=4)
    (log,) = list((out / "logs").iterdir())
    with open(log, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        names = {tuple(ros.name) for _, _, _, ros in reader.iter_decoded_messages()}
    assert names == {("index", "middle", "ring", "little")}
    labels = pd.read_csv(out / "labels.csv")
    assert sorted(labels.finger) == sorted(["index", "middle", "ring", "little"])
    assert set(labels.log_id) == {log.stem}


def test_multi_finger_csv_and_json(tmp_path, sim_cfg):
    out = tmp_path / "hand2"
    run_simulate(sim_cfg, out, n=3, seed=5, fmt="mixed", noise_ma=None, fingers=2)
    csv_log = out / "logs" / "hand_001.csv"
    d = pd.read_csv(csv_log, comment="#")
    assert set(d.finger) == {"index", "middle"}
    with open(out / "logs" / "hand_003.mcap", "rb") as fh:
        fingers = {json.loads(m.data)["finger"] for _, _, m in make_reader(fh).iter_messages()}
    assert fingers == {"index", "middle"}


def test_default_mix(cfg):
    plans = plan_simulation(cfg, n=24, seed=1, fmt="mixed")
    closings = [c for p in plans for c in p.closings]
    links = {c.link for c in closings}
    assert links == {None, 1, 2, 3, 4, 5, 6, 7}
    none = sum(c.link is None for c in closings)
    assert 0.1 <= none / len(closings) <= 0.2
    dip = [c.fraction for c in closings if c.link == 7]
    assert any(0.35 <= f <= 0.45 for f in dip)
    assert any(0.75 <= f <= 0.85 for f in dip)
    touching = [c for c in closings if c.link is not None]
    assert all(14.0 <= c.ta_contact_nmm <= 21.0 for c in touching)
    assert all(3.0 <= c.radius_mm <= 25.0 for c in touching)
    assert {c.drive for c in closings} == {"ramp", "servo"}
    assert {p.fmt for p in plans} == {"csv", "mcap", "json"}


def test_cli_simulate(tmp_path):
    out = tmp_path / "cli"
    r = CliRunner().invoke(
        app,
        [
            "simulate",
            "--out",
            str(out),
            "--n",
            "1",
            "--seed",
            "3",
            "--format",
            "csv",
            "--noise-ma",
            "0",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output)
    assert summary["logs"] == 1
    d = pd.read_csv(out / "logs" / "closing_001.csv", comment="#")
    assert np.all(np.isfinite(d.to_numpy()))


def test_grasps_write_several_closings_per_log_with_labels_per_closing(tmp_path, sim_cfg):
    out = tmp_path / "g"
    res = run_simulate(sim_cfg, out, n=2, seed=4, fmt="mixed", noise_ma=None, fingers=1, grasps=3)
    assert res.summary["logs"] == 2 and res.summary["closings"] == 6
    lab = pd.read_csv(out / "labels.csv", dtype=str, keep_default_na=False)
    assert list(lab.columns[:3]) == ["log_id", "finger", "closing"]
    assert lab.groupby("log_id")["closing"].apply(list).tolist() == [["0", "1", "2"]] * 2
    truth = pd.read_csv(out / "truth.csv")
    for _, g in truth.groupby("log_id"):
        t = g["t_contact_s"].dropna().to_numpy()
        assert np.all(np.diff(t) > 1.0)  # the grasps follow one another
    again = tmp_path / "g2"
    run_simulate(sim_cfg, again, n=2, seed=4, fmt="mixed", noise_ma=None, fingers=1, grasps=3)
    assert _digest(out / "logs") == _digest(again / "logs")


def test_one_grasp_plans_as_before(sim_cfg):
    assert plan_simulation(sim_cfg, n=5, seed=1, fmt="mixed") == plan_simulation(
        sim_cfg, n=5, seed=1, fmt="mixed", grasps=1
    )
    assert all(not p.later_grasps for p in plan_simulation(sim_cfg, n=5, seed=1, fmt="csv"))


def test_grasps_refuse_the_damped_finger(tmp_path, sim_cfg):
    with pytest.raises(UsageError, match="--grasps"):
        run_simulate(
            sim_cfg, tmp_path / "o", n=1, seed=0, fmt="csv", noise_ma=None, fingers=1,
            grasps=2, lag_s=0.05,
        )  # fmt: skip
