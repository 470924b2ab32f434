"""The stage-folder contract (softcontact.io.stagefolder): partition names, ownership,
marked staging and its cleanup, the folder lock."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from softcontact.config import load_pipeline
from softcontact.errors import OutputError
from softcontact.io.stagefolder import (
    LOCK_PREFIX,
    MAX_PARTITION_NAME,
    STAGING_MARKER,
    STAGING_PREFIX,
    atomic_file,
    check_ours,
    clean_stale,
    folder_lock,
    log_id_of,
    partition_name,
    read_manifest,
    staged,
    write_manifest,
)

CFG = load_pipeline()
ODD_IDS = ["run+1", "a@b", "p,q", "50%", "a=b", "x y", "001", "ünï", ".hidden", "_under", "~t"]


def _dead_pid() -> int:
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    return int(done.stdout)


@pytest.mark.parametrize("log_id", ODD_IDS)
def test_partition_names_round_trip_and_are_plain(log_id):
    name = partition_name(log_id)
    assert log_id_of(name) == log_id
    assert "=" not in name and "/" not in name
    assert not name.startswith((".", "_"))  # dataset readers skip those


def test_long_ids_get_a_bounded_name_with_a_hash():
    a, b = "x" * 190 + "+@,%= " * 10 + "a", "x" * 190 + "+@,%= " * 10 + "b"
    na, nb = partition_name(a), partition_name(b)
    assert len(na.encode()) <= MAX_PARTITION_NAME and len(nb.encode()) <= MAX_PARTITION_NAME
    assert na != nb and na.startswith("x" * 100)
    assert log_id_of(na) is None  # the id is in the files' log_id column
    assert partition_name("é" * 300) != partition_name("é" * 301)
    assert "%%" not in partition_name("x" * 60)


def _manifest(folder: Path, stage: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    write_manifest(folder, stage=stage, cfg=CFG, inputs=["in"])


def test_a_folder_is_ours_only_with_our_manifest(tmp_path):
    check_ours(tmp_path / "new", "ingest")
    (tmp_path / "empty").mkdir()
    check_ours(tmp_path / "empty", "ingest")
    hidden = tmp_path / "hidden"
    (hidden / ".git").mkdir(parents=True)
    (hidden / ".env").write_text("SECRET=1")
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "logs.parquet").write_bytes(b"mine")
    report_like = tmp_path / "report_like"
    report_like.mkdir()
    (report_like / "index.html").write_text("<html>")
    (report_like / "summary.parquet").write_bytes(b"x")
    (tmp_path / "foreign_manifest").mkdir()
    (tmp_path / "foreign_manifest" / "manifest.json").write_text('{"stage": "ingest"}')
    for d in (hidden, stray, report_like, tmp_path / "foreign_manifest"):
        with pytest.raises(OutputError, match="not written by softcontact"):
            check_ours(d, "ingest")
    _manifest(tmp_path / "est", "estimate")
    with pytest.raises(OutputError, match="written by `softcontact estimate`"):
        check_ours(tmp_path / "est", "ingest")
    check_ours(tmp_path / "est", "estimate")
    m = read_manifest(tmp_path / "est")
    assert m["stage"] == "estimate" and m["pipeline_digest"] == CFG.digest
    assert m["softcontact_version"] and m["inputs"] == ["in"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_ours(tmp_path / "file", "ingest")


def test_cleanup_removes_only_marked_staging_of_dead_processes(tmp_path):
    dead = _dead_pid()

    def marked(pid: int, name_pid: int | None = None) -> Path:
        d = tmp_path / f"{STAGING_PREFIX}{name_pid or pid}-{os.urandom(4).hex()}"
        d.mkdir()
        (d / STAGING_MARKER).write_text(json.dumps({"pid": pid}))
        return d

    stale = marked(dead)
    alive = marked(os.getpid())
    mismatch = marked(dead, name_pid=dead + 1)
    unmarked = tmp_path / f"{STAGING_PREFIX}{dead}-00000000"
    unmarked.mkdir()
    users = [tmp_path / ".staging-x", tmp_path / ".tmp-notes.txt"]
    users[0].mkdir()
    users[1].write_text("mine")
    assert clean_stale(tmp_path) == [stale]
    assert not stale.exists()
    assert all(p.exists() for p in [alive, mismatch, unmarked, *users])


def test_staged_publishes_whole_or_not_at_all(tmp_path):
    out = tmp_path / "out"
    with staged(out) as st:
        (st / "a.txt").write_text("1")
        _manifest(st, "ingest")
    assert (out / "a.txt").read_text() == "1"
    assert not (out / STAGING_MARKER).exists()

    def half_way() -> None:
        with staged(out) as st:
            (st / "a.txt").write_text("2")
            raise RuntimeError("half-way")

    with pytest.raises(RuntimeError):
        half_way()
    assert (out / "a.txt").read_text() == "1"
    with staged(out) as st:
        (st / "b.txt").write_text("3")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".softcontact-")]


def test_lock_refuses_a_second_writer_and_takes_over_a_dead_ones(tmp_path):
    out = tmp_path / "out"
    with folder_lock(out):
        lock = tmp_path / f"{LOCK_PREFIX}out"
        assert lock.read_text().strip() == str(os.getpid())
        second = folder_lock(out)
        with pytest.raises(OutputError, match=rf"another softcontact \(pid {os.getpid()}\) is"):
            second.__enter__()
    assert not lock.exists()
    dead = _dead_pid()
    lock.write_text(f"{dead}\n")  # a crashed run's lock
    notes: list[str] = []
    with folder_lock(out, notify=notes.append):
        assert lock.read_text().strip() == str(os.getpid())
    assert notes == [f"{out}: taking over the lock left by pid {dead}, which is gone"]


def test_a_signal_whose_exception_was_lost_still_stops_the_publish(tmp_path, monkeypatch):
    # CPython drops a handler's exception that interrupts compiling an imported module; the
    # signal is remembered, and nothing is published after it.
    import softcontact.errors as errors

    monkeypatch.setattr(errors, "_RECEIVED", [15])
    out = tmp_path / "out"

    def publish() -> None:
        with staged(out) as st:
            (st / "a.txt").write_text("1")

    with pytest.raises(errors.Interrupted) as caught:
        publish()
    assert caught.value.exit_code == 143
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".softcontact-")]


def test_a_single_file_write_killed_outright_leaves_nothing_after_the_next_write(tmp_path):
    out = tmp_path / "calibrated.toml"
    killed = (
        "import os, signal, sys\n"
        "from softcontact.io.stagefolder import atomic_file\n"
        "with atomic_file(sys.argv[1]) as tmp:\n"
        "    tmp.write_text('half')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    done = subprocess.run([sys.executable, "-c", killed, str(out)], check=False)
    assert done.returncode == -9
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".softcontact-tmp-")]
    assert len(left) == 1 and not out.exists()
    # what is not a dead writer's temporary file of this name stays
    mine = tmp_path / f".softcontact-tmp-{os.getpid()}-abcdefgh-calibrated.toml"
    other = tmp_path / f".softcontact-tmp-{_dead_pid()}-abcdefgh-other.toml"
    users = tmp_path / ".softcontact-tmp-notes-calibrated.toml"
    for p in (mine, other, users):
        p.write_text("keep")
    with atomic_file(out) as tmp:
        tmp.write_text("whole")
    assert out.read_text() == "whole"
    assert not left[0].exists()
    assert all(p.read_text() == "keep" for p in (mine, other, users))


def _signal_inside(monkeypatch, module, name: str) -> None:
    """Make ``module.name`` send this process a real SIGINT just after it has done its work:
    the interrupt lands between the creation of a staging folder or temporary file and the
    code that owns it."""
    import signal

    real = getattr(module, name)

    def then_interrupted(*args, **kwargs):
        got = real(*args, **kwargs)
        signal.raise_signal(signal.SIGINT)
        return got

    monkeypatch.setattr(module, name, then_interrupted)


@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler (KeyboardInterrupt), whatever an earlier test left."""
    import signal

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.mark.usefixtures("python_sigint")
def test_a_signal_while_the_staging_folder_is_made_leaves_nothing(tmp_path, monkeypatch):
    import softcontact.io.stagefolder as sf

    _signal_inside(monkeypatch, sf.json, "dumps")  # the marker is being written
    with pytest.raises(KeyboardInterrupt), staged(tmp_path / "out"):
        pytest.fail("the body must not run")  # pragma: no cover
    assert list(tmp_path.iterdir()) == []


@pytest.mark.usefixtures("python_sigint")
def test_a_signal_while_the_temporary_file_is_made_leaves_nothing(tmp_path, monkeypatch):
    import softcontact.io.stagefolder as sf

    _signal_inside(monkeypatch, sf.tempfile, "mkstemp")
    with pytest.raises(KeyboardInterrupt), atomic_file(tmp_path / "a.json"):
        pytest.fail("the body must not run")  # pragma: no cover
    assert list(tmp_path.iterdir()) == []
