"""--workers and --dask: one worker, a process pool and a real Dask scheduler with a worker
give byte-identical outputs, and a log whose worker fails or dies fails alone."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from softcontact.config import load_pipeline
from softcontact.estimate.commands import run_estimate
from softcontact.ingest import commands as ingest_commands
from softcontact.ingest.commands import run_ingest
from softcontact.parallel import Runner, Workers, default_workers, run_each
from softcontact.progress import NULL

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "logs"
CFG = load_pipeline()


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """Eight sample logs (CSV and MCAP), one of them damaged so that it fails."""
    d = tmp_path_factory.mktemp("wlogs") / "logs"
    d.mkdir()
    for src in sorted(SAMPLE.iterdir())[:7]:
        shutil.copy(src, d / src.name)
    (d / "broken.csv").write_text("time_s,current_a,position_rad\n0,abc,1\n")
    return d


def _pipeline(logs: Path, out: Path, workers: Workers) -> None:
    ing = run_ingest([logs], CFG, out / "ingested", force=True, progress=NULL, workers=workers)
    assert ing.exit_code == 3, ing.text  # the broken log fails, the rest are read
    est = run_estimate(out / "ingested", CFG, out / "estimates", force=True, workers=workers)
    assert est.summary["n"] == 8


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*.parquet"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def one_worker(logs, tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("w1")
    _pipeline(logs, out, Workers(1))
    return _files(out)


def test_pool_gives_the_same_bytes_as_one_worker(logs, one_worker, tmp_path):
    _pipeline(logs, tmp_path, Workers(3))
    got = _files(tmp_path)
    assert list(got) == list(one_worker)
    assert got == one_worker  # contacts, logs, every samples and traces partition


def _start_dask(folder: Path) -> tuple[str, list[subprocess.Popen]]:
    """A real `dask scheduler` and one `dask worker`, as a user starts them."""
    pytest.importorskip("distributed")
    sched_file = folder / "scheduler.json"
    local = ["--no-dashboard", "--host", "127.0.0.1"]
    scheduler = [sys.executable, "-m", "distributed.cli.dask_scheduler", *local]
    worker = [sys.executable, "-m", "distributed.cli.dask_worker", *local]
    procs = [
        subprocess.Popen(
            [*scheduler, "--port", "0", "--scheduler-file", str(sched_file)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    end = time.monotonic() + 60
    while not sched_file.exists():
        assert procs[0].poll() is None and time.monotonic() < end, "no dask scheduler"
        time.sleep(0.1)
    time.sleep(0.2)
    address = json.loads(sched_file.read_text())["address"]
    procs.append(
        subprocess.Popen(
            [*worker, address, "--nworkers", "1", "--nthreads", "1"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    )
    return address, procs


def test_dask_scheduler_and_worker_give_the_same_contacts(logs, one_worker, tmp_path):
    address, procs = _start_dask(tmp_path)
    try:
        out = tmp_path / "dask"
        _pipeline(logs, out, Workers(1, dask=address))
        got = _files(out)
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert got["estimates/contacts.parquet"] == one_worker["estimates/contacts.parquet"]
    assert got == one_worker


def test_cli_workers_and_dask_local(logs, one_worker, tmp_path):
    pytest.importorskip("distributed")
    cli = [sys.executable, "-m", "softcontact.cli", "run", str(logs), "--max-traces", "0"]
    for name, extra in (("pool", ["--workers", "2"]), ("local", ["--dask", "local", "-j", "2"])):
        res = subprocess.run(
            [*cli, "--out", str(tmp_path / name), *extra], capture_output=True, text=True
        )
        assert res.returncode == 3, res.stderr
        assert "Traceback" not in res.stderr
        contacts = tmp_path / name / "estimates" / "contacts.parquet"
        assert contacts.read_bytes() == one_worker["estimates/contacts.parquet"]


def test_unknown_dask_scheduler_is_one_line(logs, tmp_path):
    cli = [sys.executable, "-m", "softcontact.cli", "ingest", str(logs), "--out"]
    res = subprocess.run(
        [*cli, str(tmp_path / "out"), "--dask", "tcp://127.0.0.1:9"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert res.stderr.startswith("softcontact: error: --dask tcp://127.0.0.1:9: cannot reach")
    assert len(res.stderr.strip().splitlines()) == 1


def _dies_on_three(k: int) -> int:
    if k == 3:
        os._exit(9)  # the worker process dies, as under the OOM killer
    if k == 5:
        raise ValueError("bad value")
    return k * 10


def _crashed(k: int, reason: str) -> str:
    return f"{k}: {reason}"


@pytest.mark.parametrize("n", [1, 2])
def test_a_task_that_raises_fails_alone(n):
    tasks = [0, 1, 2, 5, 4]
    got = list(run_each(_dies_on_three, tasks, Workers(n), _crashed))
    assert got == [0, 10, 20, "5: failed in the worker (ValueError: bad value)", 40]


def test_a_worker_that_dies_fails_its_log_alone():
    got = list(run_each(_dies_on_three, list(range(7)), Workers(2), _crashed))
    assert got[3] == "3: its worker process died (crashed or was killed)"
    assert got[5] == "5: failed in the worker (ValueError: bad value)"
    assert [g for k, g in enumerate(got) if k not in (3, 5)] == [0, 10, 20, 40, 60]


def _pid(_k: int) -> int:
    return os.getpid()


def test_a_runner_keeps_its_workers_from_one_round_to_the_next():
    """Estimate's second round (the run's second classification) is to find the model
    tables its workers built in the first: the same worker processes serve both rounds,
    none of them this process; a round closed before its end stops them, and the next
    round starts others."""
    with Runner(Workers(2)) as runner:
        first = set(runner.each(_pid, list(range(8)), _crashed))
        second = set(runner.each(_pid, list(range(8)), _crashed))
        assert second <= first and os.getpid() not in first, (first, second)
        cut = runner.each(_pid, list(range(8)), _crashed)
        next(cut)
        cut.close()
        third = set(runner.each(_pid, list(range(8)), _crashed))
        assert third and not third & first, (first, third)
    assert list(run_each(_dies_on_three, [0, 1], Workers(2), _crashed)) == [0, 10]


def test_a_log_whose_work_fails_is_failed_with_a_message(logs, tmp_path, monkeypatch):
    real = ingest_commands._ingest_one

    def flaky(path, *args, **kwargs):
        if path.name == "closing_001.csv":
            raise RuntimeError("disk on fire")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(ingest_commands, "_ingest_one", flaky)
    res = run_ingest([logs], CFG, tmp_path / "out", force=True, progress=NULL, warn=lambda _: None)
    assert res.exit_code == 3
    bad = next(e for e in res.summary["logs"] if e["log_id"] == "closing_001")
    assert bad["status"] == "failed"
    assert (
        "failed in the worker (RuntimeError: disk on fire); log not ingested"
        in (bad["fingers"][0]["message"])
    )
    assert not (tmp_path / "out" / "samples" / "closing_001").exists()
    assert sum(e["status"] == "ok" for e in res.summary["logs"]) == 6


def test_workers_default_to_every_core():
    assert Workers.from_options(None, None).n == default_workers() >= 1
