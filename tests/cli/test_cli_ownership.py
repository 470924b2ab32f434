"""User files are never deleted or replaced: a folder is softcontact's only with its
manifest, and cleanup touches only softcontact's own marked staging."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softcontact.cli import app

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "logs"


@pytest.fixture(scope="module")
def stages(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("own")
    logs = root / "logs"
    logs.mkdir()
    shutil.copy(SAMPLE / "closing_001.csv", logs)
    runner = CliRunner()
    assert runner.invoke(app, ["ingest", str(logs), "--out", str(root / "ing")]).exit_code == 0
    r = runner.invoke(app, ["estimate", str(root / "ing"), "--out", str(root / "est")])
    assert r.exit_code == 0, r.output
    return root


def _snapshot(d: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(d)): p.read_bytes() if p.is_file() else None for p in d.rglob("*")}


@pytest.mark.parametrize(
    ("command", "files"),
    [
        ("ingest", {".git/HEAD": "ref", ".env": "SECRET=1"}),  # only hidden files
        ("ingest", {"logs.parquet": "my own table"}),  # a stray logs.parquet
        ("estimate", {"contacts.parquet": "mine", "notes.txt": "mine"}),
        ("report", {"index.html": "<p>mine</p>", "summary.parquet": "mine"}),
    ],
)
def test_foreign_out_folders_are_refused_untouched(stages, tmp_path, command, files):
    out = tmp_path / "out"
    for name, text in files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)
    before = _snapshot(out)
    src = {"ingest": stages / "logs", "estimate": stages / "ing", "report": stages / "est"}
    r = CliRunner().invoke(app, [command, str(src[command]), "--out", str(out)])
    assert r.exit_code == 1, r.output
    assert "not written by softcontact" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert _snapshot(out) == before


def test_users_hidden_files_beside_out_survive_every_stage(stages, tmp_path):
    mine = {".tmp-notes.txt": "notes", ".staging-x/keep.txt": "keep", ".softcontact-x": "x"}
    for name, text in mine.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    runner = CliRunner()
    for args in (
        ["ingest", str(stages / "logs"), "--out", str(tmp_path / "ing")],
        ["estimate", str(tmp_path / "ing"), "--out", str(tmp_path / "est")],
        ["report", str(tmp_path / "est"), "--out", str(tmp_path / "rep"), "--max-traces", "0"],
        ["estimate", str(tmp_path / "ing"), "--out", str(tmp_path / "est"), "--force"],
    ):
        assert runner.invoke(app, args).exit_code == 0
    for name, text in mine.items():
        assert (tmp_path / name).read_text() == text
