"""``softcontact tables`` through typer's CliRunner, checked against an independent model.

The reference below is written from docs/model.md alone (its §1 parameter table and the formulas
of §3–5), not from the package: every row of both parquet files must match it to 1e-6.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from matplotlib import image as mpimg
from typer.testing import CliRunner

from softcontact.cli import app

# docs/model.md §1: name, elastic?, phalanx, r (mm), k (N·mm/rad), θ0 (rad), L (mm)
JOINTS = [
    ("MCP", True, "MCP", 5.0, 12.8, 0.9375, 14.0),
    ("soft1", False, "MCP", 2.5, 10.0 * 12.0 * 3.5**3 / 12.0 / 4.0, 0.0, 10.0),
    ("soft2", False, "MCP", 2.5, 10.0 * 12.0 * 3.5**3 / 12.0 / 4.0, 0.0, 10.0),
    ("soft3", False, "MCP", 2.5, 10.0 * 12.0 * 3.5**3 / 12.0 / 4.0, 0.0, 10.0),
    ("PIP", True, "PIP", 4.0, 10.24, 0.9375, 13.0),
    ("soft4", False, "PIP", 2.5, 10.0 * 12.0 * 3.5**3 / 12.0 / 4.0, 0.0, 12.0),
    ("DIP", True, "DIP", 3.0, 11.52, 0.625, 22.0),
]
R = np.array([j[3] for j in JOINTS])
K = np.array([j[4] for j in JOINTS])
TH0 = np.array([j[5] for j in JOINTS])
L = np.array([j[6] for j in JOINTS])
ELASTIC = np.array([j[1] for j in JOINTS])
X = R / R[0]


def ref_theta(ta: float) -> np.ndarray:
    return np.array([max(0.0, X[j] * ta / K[j] - TH0[j]) for j in range(7)])


def ref_kc(ta: float, link: int, frac: float) -> float:
    """1/K_c = XᵀCX − (XᵀCΓ)²/(ΓᵀCΓ), C_j = 0 for an elastic joint held on its stop."""
    th = ref_theta(ta)
    alpha = np.cumsum(th)
    i = link - 1
    c = frac * L[i]
    G = np.zeros(7)
    for k in range(i + 1):
        G[k] = c + sum(L[j] * math.cos(alpha[i] - alpha[j]) for j in range(k, i))
    C = np.array(
        [0.0 if (ELASTIC[j] and X[j] * ta <= K[j] * TH0[j]) else 1.0 / K[j] for j in range(7)]
    )
    xcx = float(np.sum(X * C * X))
    xcg = float(np.sum(X * C * G))
    gcg = float(np.sum(G * C * G))
    return 1.0 / (xcx - xcg**2 / gcg) if gcg > 0 else 1.0 / xcx


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tables") / "out"
    result = CliRunner().invoke(app, ["tables", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


EXPECTED_FILES = {
    "kc_table.parquet",
    "preshaping.parquet",
    "fig4_preshaping.png",
    "fig6_system_stiffness.png",
    "fig8_kc_vs_position.png",
    "fig9_kc_dip.png",
}


def test_files_exist(out_dir: Path) -> None:
    assert {p.name for p in out_dir.iterdir()} == EXPECTED_FILES


def test_kc_table_schema_and_grid(out_dir: Path) -> None:
    t = pq.read_table(out_dir / "kc_table.parquet")
    assert t.schema.names == ["ta_nmm", "link", "phalanx", "position_fraction", "kc_nmm_per_rad"]
    assert [f.type for f in t.schema] == [
        pa.float64(),
        pa.int64(),
        pa.string(),
        pa.float64(),
        pa.float64(),
    ]
    assert t.num_rows == 47 * 19 * 7
    df = t.to_pandas()
    # exact decimal grid values, no float accumulation
    assert sorted(df["ta_nmm"].unique()) == [12.5 + 0.25 * k for k in range(47)]
    assert sorted(df["position_fraction"].unique()) == [
        float(f"{0.05 * k:.2f}") for k in range(1, 20)
    ]
    assert sorted(df["link"].unique()) == list(range(1, 8))
    for link, phalanx in zip(range(1, 8), [j[2] for j in JOINTS], strict=True):
        assert set(df.loc[df["link"] == link, "phalanx"]) == {phalanx}
    assert not df.duplicated(["ta_nmm", "link", "position_fraction"]).any()


def test_kc_table_matches_independent_model(out_dir: Path) -> None:
    df = pq.read_table(out_dir / "kc_table.parquet").to_pandas()
    ref = np.array(
        [
            ref_kc(t, int(k), f)
            for t, k, f in zip(df["ta_nmm"], df["link"], df["position_fraction"], strict=True)
        ]
    )
    np.testing.assert_allclose(df["kc_nmm_per_rad"].to_numpy(), ref, rtol=1e-6)


def test_kc_table_golden_rows(out_dir: Path) -> None:
    df = pq.read_table(out_dir / "kc_table.parquet").to_pandas()
    row = df[(df["ta_nmm"] == 16.0) & (df["link"] == 7) & (df["position_fraction"] == 0.4)]
    assert len(row) == 1
    assert row["kc_nmm_per_rad"].iloc[0] == pytest.approx(35.758, abs=1e-3)
    row = df[(df["ta_nmm"] == 20.0) & (df["link"] == 7) & (df["position_fraction"] == 0.8)]
    assert row["kc_nmm_per_rad"].iloc[0] == pytest.approx(92.836, abs=1e-3)


def test_preshaping_table(out_dir: Path) -> None:
    t = pq.read_table(out_dir / "preshaping.parquet")
    names = t.schema.names
    required = [
        "ta_nmm",
        "theta_a_rad",
        "ka_nmm_per_rad",
        "tendon_displacement_mm",
        "tangent_stiffness_nmm_per_rad",
    ] + [f"theta_{j[0]}_rad" for j in JOINTS]
    assert set(required) <= set(names)
    assert all(t.schema.field(n).type == pa.float64() for n in names)
    df = t.to_pandas()
    # one step (0.25) to ta_max (24) in 0.25 steps: K_a is undefined at 0
    assert df["ta_nmm"].tolist() == [0.25 * k for k in range(1, 97)]
    for ta, row in zip(df["ta_nmm"], df.itertuples(index=False), strict=True):
        th = ref_theta(ta)
        theta_a = float(X @ th)
        assert row.theta_a_rad == pytest.approx(theta_a, rel=1e-6, abs=1e-15)
        assert row.ka_nmm_per_rad == pytest.approx(ta / theta_a, rel=1e-6)
        assert row.tendon_displacement_mm == pytest.approx(float(R @ th), rel=1e-6, abs=1e-15)
        moving = ~ELASTIC | (X * ta > K * TH0)
        assert row.tangent_stiffness_nmm_per_rad == pytest.approx(
            1.0 / float(np.sum((X**2 / K)[moving])), rel=1e-6
        )
        for j, joint in enumerate(JOINTS):
            assert getattr(row, f"theta_{joint[0]}_rad") == pytest.approx(
                th[j], rel=1e-6, abs=1e-15
            )
    at16 = df[df["ta_nmm"] == 16.0].iloc[0]
    assert at16["theta_a_rad"] == pytest.approx(0.83677, abs=1e-3)
    assert at16["ka_nmm_per_rad"] == pytest.approx(19.121, abs=1e-3)


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED_FILES if n.endswith(".png")))
def test_pngs_decode_and_are_not_blank(out_dir: Path, name: str) -> None:
    img = mpimg.imread(out_dir / name)
    assert img.ndim == 3
    assert img.shape[0] > 300
    assert img.shape[1] > 500
    assert float(np.std(img[..., :3])) > 0.01


def test_json_summary(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["tables", "--out", str(tmp_path / "o"), "--json"])
    assert result.exit_code == 0
    s = json.loads(result.stdout)
    assert s["kc_table"]["rows"] == 6251
    assert sorted(s["files"]) == sorted(EXPECTED_FILES)
    mcp = s["kc_range_per_phalanx_nmm_per_rad"]["16"]["MCP"]
    assert mcp[0] == pytest.approx(9.701, abs=1e-3)
    assert set(s["breakaway_torques_nmm"]) == {"MCP", "PIP", "DIP"}


def test_text_summary_lists_outputs(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["tables", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0
    for name in EXPECTED_FILES:
        assert name in result.stdout
    assert "6251 rows" in result.stdout
    assert "16 N·mm" in result.stdout


def test_rerun_replaces_outputs_without_leftovers(tmp_path: Path) -> None:
    out = tmp_path / "out"
    runner = CliRunner()
    assert runner.invoke(app, ["tables", "--out", str(out)]).exit_code == 0
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    # an outdated output and files of the user's, hidden ones with "temporary" names too
    users = {"notes.txt", ".tmp-notes.txt", ".staging-x"}
    (out / ".tmp-notes.txt").write_text("mine")
    (out / ".staging-x").mkdir()
    (out / "kc_table.parquet").write_bytes(b"stale")
    (out / "notes.txt").write_text("mine")
    result = runner.invoke(app, ["tables", "--out", str(out)])
    assert result.exit_code == 0, result.output
    names = {p.name for p in out.iterdir()}
    assert not [n for n in names if n.startswith(".softcontact-")]
    assert names == EXPECTED_FILES | users
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "kc_table.parquet").read_bytes() == first["kc_table.parquet"]
    assert pq.read_table(out / "kc_table.parquet").num_rows == 6251


def test_out_is_a_file_is_an_error(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("not a folder")
    result = CliRunner().invoke(app, ["tables", "--out", str(f)])
    assert result.exit_code == 1
    assert len(result.stderr.strip().splitlines()) == 1
    assert str(f) in result.stderr
    assert "Traceback" not in result.output
    assert f.read_text() == "not a folder"
