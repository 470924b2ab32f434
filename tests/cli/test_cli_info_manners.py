"""``softcontact info`` and the CLI's manners: --version, -v / -q, completion, placeholders."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from softcontact import __version__
from softcontact.cli import app
from tests.ingest.ingest_helpers import closing, write_csv
from tests.ingest.test_ingest_rosbag2 import HAND, _hand_closing, write_bag


def _invoke(*args: str):
    return CliRunner().invoke(app, list(args))


def test_info_bag_json(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "hand_bag", _hand_closing(), mode="file")
    res = _invoke("info", str(bag), "--json", "-p", str(HAND))
    assert res.exit_code == 0, res.output
    (entry,) = json.loads(res.stdout)["logs"]
    assert entry["format"] == "rosbag2" and entry["log_id"] == "hand_bag"
    assert entry["files"] == ["hand_bag_0.mcap.zstd", "hand_bag_1.mcap.zstd"]
    assert entry["compression"] == "file zstd"
    by = {f["finger"]: f for f in entry["fingers"]}
    assert by["rh_thumb"]["model"] == "thumb" and by["rh_index"]["model"] == "index"
    assert by["wrist"]["model"] is None and by["wrist"]["status"] == "unmapped"
    ((t0, t1),) = by["rh_thumb"]["closings"]  # one closing, inside the log
    assert 0.0 <= t0 < t1 <= 1.999 + 1e-9
    assert abs(by["rh_thumb"]["rate_hz"] - 1000.0) < 1
    assert abs(by["rh_thumb"]["duration_s"] - 1.999) < 1e-6


def test_info_text_shows_warnings(tmp_path: Path) -> None:
    t, cur, phi = closing()
    p = write_csv(tmp_path / "hot.csv", t, cur * 3.0, phi)
    res = _invoke("info", str(p))
    assert res.exit_code == 0, res.output
    assert "columns:   time_s, current_a, position_rad" in res.stdout
    assert "warning: current beyond actuator.current_limit_a" in res.stdout
    assert "model index" in res.stdout


def test_info_bad_log_one_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    p.write_text("a,b\n1,2\n")
    res = _invoke("info", str(p))
    assert res.exit_code == 1
    assert "missing column 'time_s'" in res.stdout
    assert "Traceback" not in res.output


def test_version() -> None:
    res = _invoke("--version")
    assert res.exit_code == 0 and res.stdout.strip() == f"softcontact {__version__}"


def test_help_placeholders_read_well() -> None:
    for cmd in ("ingest", "run", "info", "simulate", "report"):
        out = _invoke(cmd, "--help").stdout
        assert "<bool>" not in out and "<list[" not in out and "<path>" not in out, cmd
    out = _invoke("ingest", "--help").stdout
    assert "DIR" in out and "FILE" in out
    assert "--install-completion" in _invoke("--help").stdout


def test_quiet_and_verbose(tmp_path: Path) -> None:
    t, cur, phi = closing()
    p = write_csv(tmp_path / "hot.csv", t, cur * 3.0, phi)
    loud = _invoke("-v", "ingest", str(p), "--out", str(tmp_path / "a"))
    assert "softcontact: pipeline " in loud.stderr
    assert "warning: current beyond" in loud.stderr
    quiet = _invoke("-q", "ingest", str(p), "--out", str(tmp_path / "b"))
    assert quiet.exit_code == 0 and quiet.stderr == ""
    both = _invoke("-v", "-q", "ingest", str(p), "--out", str(tmp_path / "c"))
    assert both.exit_code == 2


def test_info_counts_the_closings_estimate_will_cut(tmp_path: Path) -> None:
    """A simulated log of three grasps: info names three closings, in time order."""
    res = _invoke("simulate", "--out", str(tmp_path / "sim"), "--n", "1", "--grasps", "3")
    assert res.exit_code == 0, res.output
    (log,) = sorted((tmp_path / "sim" / "logs").iterdir())
    res = _invoke("info", str(log), "--json")
    assert res.exit_code == 0, res.output
    (finger,) = json.loads(res.stdout)["logs"][0]["fingers"]
    spans = finger["closings"]
    assert len(spans) == 3
    assert all(a < b for a, b in spans) and all(spans[i][1] <= spans[i + 1][0] for i in range(2))
    assert "3 closings" in _invoke("info", str(log)).stdout
