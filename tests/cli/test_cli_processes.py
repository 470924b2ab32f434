"""Real processes on one output folder: the lock (a second writer fails or waits, a dead
one's lock is taken over) and SIGINT / SIGTERM (nothing half-done is published)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from softcontact.io.stagefolder import LOCK_PREFIX, STAGING_PREFIX

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "logs"
N_LOGS = 24


def _cli(*args: str | Path) -> list[str]:
    return [sys.executable, "-m", "softcontact.cli", *map(str, args)]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("many") / "logs"
    d.mkdir()
    src = sorted(SAMPLE.glob("*.csv"))
    for k in range(N_LOGS):
        shutil.copy(src[k % len(src)], d / f"log_{k:03d}.csv")
    return d


def _start(*args: str | Path) -> subprocess.Popen:
    return subprocess.Popen(_cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"{path} never appeared"
        time.sleep(0.02)


def _staging(parent: Path) -> list[Path]:
    return [p for p in parent.iterdir() if p.name.startswith(STAGING_PREFIX)]


def test_second_writer_fails_or_waits_and_no_log_is_lost(logs, tmp_path):
    small = tmp_path / "small"
    subprocess.run(_cli("ingest", logs / "log_000.csv", "--out", small), check=True)
    out = tmp_path / "out"
    first = _start("ingest", logs, "--out", out)
    _wait_for(tmp_path / f"{LOCK_PREFIX}out", first)
    _wait_for_staging(tmp_path, first)
    os.kill(first.pid, signal.SIGSTOP)  # hold it mid-write while the others try
    try:
        second = subprocess.run(_cli("ingest", logs, "--out", out), capture_output=True, text=True)
        # an estimate beside it leaves the running ingest's staging alone
        estimate = subprocess.run(
            _cli("estimate", small, "--out", tmp_path / "est"), capture_output=True, text=True
        )
        assert estimate.returncode == 0, estimate.stderr
        assert _staging(tmp_path)
        waiter = _start("ingest", logs, "--out", out, "--wait")
        time.sleep(1.5)
        assert waiter.poll() is None  # still waiting
    finally:
        os.kill(first.pid, signal.SIGCONT)
    assert second.returncode == 1, second.stderr
    assert f"another softcontact (pid {first.pid}) is writing {out}" in second.stderr
    assert "Traceback" not in second.stderr
    assert first.wait(60) == 0, first.communicate()
    assert waiter.wait(60) == 0, waiter.communicate()
    assert "waiting: another softcontact" in waiter.communicate()[1]
    samples = pd.read_parquet(out / "samples")
    assert samples["log_id"].nunique() == N_LOGS
    assert not _staging(tmp_path)


def test_a_killed_writer_leaves_a_stale_lock_the_next_run_takes_over(logs, tmp_path):
    out = tmp_path / "out"
    victim = _start("ingest", logs, "--out", out)
    _wait_for(tmp_path / f"{LOCK_PREFIX}out", victim)
    _wait_for_staging(tmp_path, victim)
    victim.kill()
    victim.wait()
    assert (tmp_path / f"{LOCK_PREFIX}out").exists() and _staging(tmp_path)
    again = subprocess.run(_cli("ingest", logs, "--out", out), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert f"taking over the lock left by pid {victim.pid}" in again.stderr
    assert not _staging(tmp_path)
    assert pd.read_parquet(out / "samples")["log_id"].nunique() == N_LOGS


def _wait_for_staging(parent: Path, proc: subprocess.Popen) -> None:
    end = time.monotonic() + 30
    while not (parent.is_dir() and _staging(parent)):
        assert proc.poll() is None and time.monotonic() < end
        time.sleep(0.01)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signals_publish_nothing_half_done(logs, tmp_path, sig, code):
    out = tmp_path / "out"
    proc = _start("run", logs, "--out", out)
    _wait_for_staging(out, proc)  # ingest is writing OUT/ingested
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "interrupted: nothing of this run was published" in err
    assert "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"]
    assert not _staging(tmp_path)


def test_an_interrupted_run_says_which_stages_it_published(logs, tmp_path):
    out = tmp_path / "out"
    proc = _start("run", logs, "--out", out, "--max-traces", "24")
    _wait_for(out / "ingested" / "manifest.json", proc, timeout=60)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert f"interrupted: published {out / 'ingested'}" in err
    assert "nothing else of this run was" in err
    published = [p.name for p in out.iterdir() if (p / "manifest.json").is_file()]
    assert "ingested" in published and "report" not in published
    assert not _staging(out) and not _staging(tmp_path)


def test_a_signal_while_a_worker_starts_is_handled_after_the_start():
    """A Ctrl-C that lands inside ``pool.submit`` (which may be starting a worker) is handed
    to the CLI's handler once the submit returns, not in the middle of it."""
    from softcontact.parallel import _signals_deferred

    seen: list[str] = []

    def handler(signum, _frame):
        seen.append(f"handled {signal.Signals(signum).name}")

    old = signal.signal(signal.SIGINT, handler)
    try:
        with _signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the signal has certainly arrived by now
            seen.append("submit done")
        assert seen == ["submit done", "handled SIGINT"]
        assert signal.getsignal(signal.SIGINT) is handler
    finally:
        signal.signal(signal.SIGINT, old)
