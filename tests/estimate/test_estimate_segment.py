"""Many grasps per log: the segmentation into closings and one contacts row per closing."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.estimate.segment import closing_bounds
from softcontact.sim.commands import Closing, simulate_grasps
from softcontact.sim.writers import write_csv
from tests.estimate.conftest import CFG

S, E = CFG.estimate.closing_start_rad, CFG.estimate.closing_end_rad


def _bumps(peaks, *, rate=200.0, noise=0.0, seed=0):
    """θ_a of closings to the given peaks (rad), each rest → ramp up → hold → ramp down."""
    rng = np.random.default_rng(seed)
    parts = []
    for p in peaks:
        parts += [np.zeros(int(rate)), np.linspace(0, p, int(rate)), np.full(int(rate), p)]
        parts.append(np.linspace(p, 0, int(rate)))
    parts.append(np.zeros(int(rate)))
    th = np.concatenate(parts)
    return th + noise * rng.standard_normal(th.size)


def _check_partition(b, n):
    assert b[0, 0] == 0 and b[-1, 1] == n
    assert np.all(b[1:, 0] == b[:-1, 1]) and np.all(b[:, 1] > b[:, 0])


def test_three_closings_each_in_its_own_segment_with_its_rest():
    th = _bumps([1.2, 0.6, 1.8], noise=0.01)
    b = closing_bounds(th, start_rad=S, end_rad=E)
    assert b.shape == (3, 2)
    _check_partition(b, th.size)
    for lo, hi in b:
        seg = th[lo:hi]
        assert seg.max() > 0.5
        assert np.all(np.abs(th[lo : lo + 50]) < E)  # every segment starts at rest


@pytest.mark.parametrize("n_closings", [0, 1])
def test_no_or_one_closing_is_the_whole_log(n_closings):
    th = _bumps([1.0] * n_closings, noise=0.005)
    assert closing_bounds(th, start_rad=S, end_rad=E).tolist() == [[0, th.size]]


def test_noise_pauses_and_reversals_inside_the_band_do_not_split():
    th = _bumps([1.0])
    # a reversal to 0.4 rad and a dip to just above the end threshold, then closing on
    th[500:560] = np.linspace(th[500], 0.4, 60)
    th[600:620] = 2.0 * E
    noisy = th + 0.01 * np.random.default_rng(1).standard_normal(th.size)
    assert closing_bounds(noisy, start_rad=S, end_rad=E).shape == (1, 2)


def test_a_log_starting_closed_counts_that_closing():
    th = _bumps([1.0, 1.0])[300:]  # starts in the first closing's hold
    b = closing_bounds(th, start_rad=S, end_rad=E)
    assert b.shape == (2, 2)
    _check_partition(b, th.size)


def test_non_finite_angles_count_as_open():
    th = _bumps([1.0, 1.0])
    th[:10] = np.nan
    assert closing_bounds(th, start_rad=S, end_rad=E).shape == (2, 2)


GRASPS = [  # three grasps with different contacts: DIP tip, MCP, PIP
    (Closing("index", 7, 0.8, 17.0, 8.0, "ramp"),),
    (Closing("index", 2, 0.5, 15.0, 10.0, "servo"),),
    (Closing("index", 5, 0.5, 16.0, 8.0, "ramp"),),
]


@pytest.fixture(scope="module")
def three_grasps(tmp_path_factory):
    """A CSV log of three grasps and its labels (the second closing labelled by a
    ``closing`` column), estimated and reported by ``softcontact run``."""
    root = tmp_path_factory.mktemp("grasps")
    logs, truths = simulate_grasps(CFG, GRASPS, seed=3)
    lg = logs[0]
    (root / "logs").mkdir()
    write_csv(
        root / "logs" / "three.csv", lg.t_s, ["index"], lg.current_a[None], lg.position_rad[None]
    )
    labels = pd.DataFrame(
        {
            "log_id": ["three"] * 3,
            "finger": ["index"] * 3,
            "closing": [0, 1, 2],
            "contact": ["true"] * 3,
            "link": [7, 2, 5],
            "phalanx": ["DIP", "MCP", "PIP"],
            "position_fraction": [0.8, 0.5, 0.5],
            "dip_position": ["B", "", ""],
        }
    )
    labels.to_csv(root / "labels.csv", index=False)
    res = CliRunner().invoke(
        app,
        ["run", str(root / "logs"), "--labels", str(root / "labels.csv"), "--out", str(root / "o")],
    )
    assert res.exit_code == 0, res.output
    return root, truths


def test_three_grasps_give_three_rows_with_the_right_phalanges(three_grasps):
    root, truths = three_grasps
    df = pd.read_parquet(root / "o" / "estimates" / "contacts.parquet")
    assert df["closing"].tolist() == [0, 1, 2]
    assert df["phalanx"].tolist() == ["DIP", "MCP", "PIP"]
    assert df["contact_detected"].all()
    assert str(df["closing"].dtype) == "int64"
    for row, (t,) in zip(df.itertuples(), truths, strict=True):
        assert row.t_start_s < t.t_contact_s < row.t_end_s
        assert row.t_contact_s == pytest.approx(t.t_contact_s, abs=0.05)
    assert np.all(df["t_start_s"].to_numpy()[1:] > df["t_end_s"].to_numpy()[:-1])


def test_traces_carry_the_closing_and_cover_the_log(three_grasps):
    root, _ = three_grasps
    tr = pd.read_parquet(root / "o" / "estimates" / "traces")
    df = pd.read_parquet(root / "o" / "estimates" / "contacts.parquet")
    for row in df.itertuples():
        seg = tr[tr["closing"] == row.closing]
        assert seg["t_s"].min() == row.t_start_s and seg["t_s"].max() == row.t_end_s
    assert tr["t_s"].is_monotonic_increasing


def test_the_report_counts_closings(three_grasps):
    root, _ = three_grasps
    per = pd.read_parquet(root / "o" / "report" / "per_log.parquet")
    assert per["closing"].tolist() == [0, 1, 2]
    assert per["labelled"].all() and (per["verdict"] == "correct").all()
    summary = json.loads((root / "o" / "report" / "summary.json").read_text())
    assert summary["coverage"]["estimates"] == 3
    assert summary["success"]["contact_detection"]["n"] == 3
    res = CliRunner().invoke(
        app, ["report", str(root / "o" / "estimates"), "--out", str(root / "r2")]
    )
    assert "3 closing(s)" in res.output
    names = sorted(p.name for p in (root / "o" / "report" / "traces").iterdir())
    assert names == ["three__index.png", "three__index__c1.png", "three__index__c2.png"]


def test_a_label_without_closing_column_is_of_closing_0(three_grasps, tmp_path):
    root, _ = three_grasps
    lab = pd.read_csv(root / "labels.csv").drop(columns="closing").iloc[[0]]
    lab.to_csv(tmp_path / "labels.csv", index=False)
    res = CliRunner().invoke(
        app,
        [
            "report",
            str(root / "o" / "estimates"),
            "--labels",
            str(tmp_path / "labels.csv"),
            "--out",
            str(tmp_path / "r"),
        ],
    )
    assert res.exit_code == 0, res.output
    per = pd.read_parquet(tmp_path / "r" / "per_log.parquet")
    assert per.loc[per["closing"] == 0, "labelled"].all()
    assert not per.loc[per["closing"] > 0, "labelled"].any()


def test_a_closing_labelled_twice_is_one_line_naming_it(three_grasps, tmp_path):
    root, _ = three_grasps
    lab = pd.read_csv(root / "labels.csv", dtype=str, keep_default_na=False)
    pd.concat([lab, lab.iloc[[1]]]).to_csv(tmp_path / "labels.csv", index=False)
    res = CliRunner().invoke(
        app,
        ["report", str(root / "o" / "estimates"), "--labels", str(tmp_path / "labels.csv"),
         "--out", str(tmp_path / "r")],
    )  # fmt: skip
    assert res.exit_code in (1, 2), res.output
    assert "line 5" in res.output and "closing 1" in res.output
    assert "Traceback" not in res.output


def _segments_of(lg):
    """How many closings the segmentation finds in a hand-built log, on the θ_a that ingest
    derives from its current and position."""
    from softcontact.signal.actuation import actuation_arrays

    th = actuation_arrays(lg.t_s, lg.current_a, lg.position_rad, CFG)["theta_a_rad"]
    return len(closing_bounds(th, start_rad=S, end_rad=E))


@pytest.mark.parametrize("name", ["mcp", "pip", "dip"])
def test_the_robust_suites_odd_closings_stay_one_closing(name):
    """Reversals, pauses, holds, an opening-only log and a log starting mid-motion (the
    estimator's own robustness cases) are one segment: the whole log, estimated as ever."""
    from tests.estimate import test_estimate_robust as rb

    path = rb.HAND_PATHS[name]
    th_end = rb._servo_end(path)
    logs = [
        rb._servo_with(path, at_rad=rb.BEFORE_CONTACT_RAD, back_rad=0.05, hold_s=0.3),
        rb._servo_with(path, at_rad=rb._after_contact_rad(path), back_rad=0.05, hold_s=0.3),
        rb._ramp_with(path, at_ta_nmm=14.5, back_nmm=0.5, pause_s=0.2),
        rb._ramp_with(path, at_ta_nmm=14.5),
        rb.servo_trace(path, [(0.001, th_end), (0.5, th_end), (th_end / 0.4, 0.0), (0.5, 0.0)]),
        rb.servo_trace(path, rb.closing_knots(th_end), ta_limit_nmm=rb.TA_LIMIT_NOMINAL).cut(800),
    ]
    assert [_segments_of(lg) for lg in logs] == [1] * len(logs)
