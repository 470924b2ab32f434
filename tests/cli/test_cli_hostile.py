"""Hostile command lines: one line and an exit code, never a traceback."""

from __future__ import annotations

from typer.testing import CliRunner

from softcontact.cli import app
from tests.ingest.ingest_helpers import closing, write_csv


def _invoke(args):
    res = CliRunner().invoke(app, [str(a) for a in args])
    assert "Traceback" not in res.output, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def test_run_out_cannot_be_created(tmp_path):
    t, cur, phi = closing(600)
    log = write_csv(tmp_path / "a.csv", t, cur, phi)
    (tmp_path / "afile").write_text("a file, not a folder")
    res = _invoke(["run", log, "--out", tmp_path / "afile" / "sub"])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert lines == [
        f"softcontact: error: {tmp_path / 'afile' / 'sub'}: cannot create the "
        f"output folder ({tmp_path / 'afile'} is not a folder)"
    ]


def test_report_with_300_character_finger_name(tmp_path):
    """A 300-character finger name made report's trace file name too long (traceback)."""
    t, cur, phi = closing(3000)
    name = "F" * 300
    log = write_csv(tmp_path / "long.csv", t, cur, phi, finger=name)
    res = _invoke(["run", log, "--out", tmp_path / "out"])
    assert res.exit_code in (0, 3), res.output
    traces = list((tmp_path / "out" / "report" / "traces").glob("*.png"))
    assert traces and all(len(p.name.encode()) < 255 for p in traces)


def test_os_error_is_one_line(tmp_path, monkeypatch):
    """Any refusal of the system below a command is one line and exit 1."""
    import softcontact.tables as tables_mod

    def boom(*a, **k):
        raise OSError(28, "No space left on device", str(tmp_path / "x"))

    monkeypatch.setattr(tables_mod, "run_tables", boom)
    res = _invoke(["tables", "--out", tmp_path / "t"])
    assert res.exit_code == 1
    assert res.output.strip() == f"softcontact: error: {tmp_path / 'x'}: No space left on device"


def test_warnings_are_one_line(tmp_path, monkeypatch, capfd):
    import warnings

    import softcontact.tables as tables_mod

    def warn(*a, **k):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        raise OSError(1, "stop", None)

    monkeypatch.setattr(tables_mod, "run_tables", warn)
    res = _invoke(["tables", "--out", tmp_path / "t"])
    err = capfd.readouterr().err + res.output
    assert "softcontact: warning: RuntimeWarning: overflow encountered in multiply" in err
