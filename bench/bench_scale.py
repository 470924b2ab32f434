"""The scale row of `make bench`: 10 000 closings ingested and estimated with --workers.

The corpus: ``--base`` closings simulated by ``softcontact simulate`` (CSV, ~6 s at 1 kHz
each), every one written again as ``n / base`` distinct logs, each with fresh current
noise (2 mA SD; the simulator's physics is what costs, not the noise). Then, as a user runs
them, ``softcontact ingest`` and ``softcontact estimate`` processes:

* with ``--workers`` = the core count over all ``n`` logs: wall time (target: ingest plus
  estimate under 2 minutes on 2 cores) and CPU time;
* with 1 worker and with N workers over the first ``--speedup-n`` logs: the speed-up;
* the peak memory (VmHWM, read from /proc while each process runs) of the main process
  and of each worker; a worker holds one log at a time, so its peak does not grow with the
  number of logs (compared between the small and the full run).

    python bench/bench_scale.py [--n 10000] [--base 64] [--speedup-n 1000]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

NOISE_A = 0.002
TARGET_S = 120.0


def _renoise(args: tuple[Path, Path, int, int]) -> int:
    """Write logs ``start, start + step, ...`` of the corpus from base closing ``src``."""
    import pyarrow.csv as pacsv

    from softcontact.config import load_pipeline
    from softcontact.sim.writers import write_csv

    src, dest, k0, copies = args
    finger = load_pipeline().finger.name
    with open(src, "rb") as f:
        comments = sum(1 for _ in iter(f.readline, b"") if _.startswith(b"#"))
    tbl = pacsv.read_csv(src, read_options=pacsv.ReadOptions(skip_rows=comments))
    t = tbl.column("time_s").to_numpy()
    cur = tbl.column("current_a").to_numpy()
    pos = tbl.column("position_rad").to_numpy()
    for j in range(copies):
        rng = np.random.default_rng([k0, j])
        write_csv(
            dest / f"closing_{k0 + j:05d}.csv",
            t,
            [finger],
            cur + rng.normal(0, NOISE_A, t.size),
            pos,
        )
    return copies


def build_corpus(work: Path, n: int, base: int, jobs: int) -> Path:
    """``n`` logs in ``work/logs`` from ``base`` simulated closings."""
    from softcontact.config import load_pipeline
    from softcontact.sim.commands import run_simulate

    run_simulate(
        load_pipeline(), work / "base", n=base, seed=13, fmt="csv", noise_ma=0.0, fingers=1
    )
    logs = work / "logs"
    logs.mkdir()
    srcs = sorted((work / "base" / "logs").glob("*.csv"))
    per = [n // base + (k < n % base) for k in range(base)]
    starts = np.concatenate([[0], np.cumsum(per)[:-1]])
    with ProcessPoolExecutor(jobs) as pool:
        list(
            pool.map(
                _renoise,
                [(s, logs, int(k0), c) for s, k0, c in zip(srcs, starts, per, strict=True)],
            )
        )
    return logs


def _tree(pid: int) -> dict[int, int]:
    """Every descendant of ``pid``, with its parent: walked down from ``pid`` through each
    thread's ``children`` list (a few reads, where scanning every process's stat under
    /proc cost the watcher 4 ms of each 50 ms, CPU taken from the run it measures)."""
    if not os.path.exists(f"/proc/{pid}/task/{pid}/children"):  # a kernel without it
        return _tree_by_scan(pid)
    found: dict[int, int] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except OSError:
            continue
        for t in tasks:
            try:
                kids = Path(f"/proc/{p}/task/{t}/children").read_text().split()
            except OSError:
                continue
            for c in map(int, kids):
                if c not in found:
                    found[c] = p
                    todo.append(c)
    return found


def _tree_by_scan(pid: int) -> dict[int, int]:
    """:func:`_tree` from every process's parent under /proc."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                parent[int(d)] = int(
                    Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1]
                )
            except (OSError, IndexError, ValueError):
                continue
    found: dict[int, int] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        for c, pp in parent.items():
            if pp == p and c not in found:
                found[c] = p
                todo.append(c)
    return found


_TICK = os.sysconf("SC_CLK_TCK")


def _sample(pid: int) -> tuple[float, float] | None:
    """Peak RSS (MB, VmHWM) and CPU seconds so far of one process."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    hwm = next((int(x.split()[1]) for x in status.splitlines() if x.startswith("VmHWM:")), 0)
    return hwm / 1024.0, (int(fields[11]) + int(fields[12])) / _TICK


def _watch(
    proc: subprocess.Popen, seen: dict[int, list], main: list[float], done: threading.Event
) -> None:
    """Record parent, peak RSS and CPU of ``proc``'s descendants while it runs, and in
    ``main`` the peak RSS of ``proc`` itself. (Its ``ru_maxrss`` would not do: Linux carries
    the forking parent's peak across the exec, so it reads the benchmark's own size.)"""
    while not done.is_set():
        got = _sample(proc.pid)
        if got is not None:
            main[0] = max(main[0], got[0])
        for pid, ppid in _tree(proc.pid).items():
            got = _sample(pid)
            if got is not None:
                seen[pid] = [ppid, max(seen.get(pid, [0, 0.0])[1], got[0]), got[1]]
        done.wait(0.05)


def timed(args: list[str]) -> dict:
    """Run one softcontact command: wall and CPU seconds (the main process's own, plus
    its descendants' as last sampled), peak MB of the main process and of each worker
    (the processes started by the pool's forkserver, or the main process alone)."""
    cmd = [sys.executable, "-m", "softcontact.cli", *args]
    seen: dict[int, list] = {}
    main = [0.0]
    done = threading.Event()
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        watcher = threading.Thread(target=_watch, args=(proc, seen, main, done), daemon=True)
        watcher.start()
        _, rusage = _wait(proc)
        wall = time.perf_counter() - t0
        done.set()
        watcher.join()
        if proc.returncode != 0:
            err.seek(0)
            msg = err.read()[-2000:].decode()
            raise RuntimeError(f"{args[0]} exited {proc.returncode}: {msg}")
    cpu = rusage.ru_utime + rusage.ru_stime + sum(v[2] for v in seen.values())
    workers = [v[1] for v in seen.values() if v[0] != proc.pid]
    return {
        "wall": wall,
        "cpu": cpu,
        "main_mb": main[0],
        "worker_mb": workers,
    }


def _wait(proc: subprocess.Popen) -> tuple[int, resource.struct_rusage]:
    _, status, rusage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, rusage


def _stage_pair(logs: Path, out: Path, workers: int) -> dict:
    ing = timed(["ingest", str(logs), "--out", str(out / "ingested"), "-j", str(workers)])
    est = timed(
        ["estimate", str(out / "ingested"), "--out", str(out / "estimates"), "-j", str(workers)]
    )
    return {"ingest": ing, "estimate": est}


def _subset(logs: Path, dest: Path, k: int) -> Path:
    dest.mkdir()
    for p in sorted(logs.glob("*.csv"))[:k]:
        os.link(p, dest / p.name)
    return dest


def _fmt_mb(r: dict) -> str:
    w = r["worker_mb"]
    top = f"{max(w):.0f}" if w else "-"
    return f"main {r['main_mb']:.0f} MB, largest of {len(w)} workers {top} MB"


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000, help="logs of the scale run")
    ap.add_argument("--base", type=int, default=64, help="simulated closings behind them")
    ap.add_argument("--speedup-n", type=int, default=1000, help="logs of the 1-vs-N run")
    ap.add_argument("--workers", type=int, default=0, help="N (default: the core count)")
    opts = ap.parse_args(argv)
    from softcontact.parallel import default_workers

    n_w = opts.workers or default_workers()
    print(f"== scale: {opts.n:,} closings, ingest + estimate with --workers {n_w}")
    ref_before = reference_s()
    with tempfile.TemporaryDirectory(prefix="softcontact-scale-") as tmp:
        work = Path(tmp)
        t0 = time.perf_counter()
        logs = build_corpus(work, opts.n, opts.base, n_w)
        size = sum(p.stat().st_size for p in logs.iterdir()) / 1e9
        print(
            f"corpus: {opts.n:,} CSV logs ({size:.1f} GB) from {opts.base} simulated closings, "
            f"re-noised; built in {time.perf_counter() - t0:.0f} s"
        )
        k = min(opts.speedup_n, opts.n)
        small = _subset(logs, work / "small", k)
        one = _stage_pair(small, work / "s1", 1)
        many = _stage_pair(small, work / "sn", n_w)
        shutil.rmtree(work / "s1")
        shutil.rmtree(work / "sn")
        full = _stage_pair(logs, work / "full", n_w)
    res = {"n": opts.n, "workers": n_w, "one": one, "many": many, "full": full, "k": k}
    res["reference_s"] = (ref_before, reference_s())
    _print(res)
    return res


def reference_s() -> float:
    """Seconds of a fixed workload that involves none of softcontact (a Python loop and a
    numpy sort), best of three: printed before and after the scale runs, so that runs on a
    machine whose speed drifts (a shared host) can be compared."""
    rng = np.random.default_rng(0)
    x = rng.random(2_000_000)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        sum(i * i for i in range(2_000_000))
        np.sort(x)
        best = min(best, time.perf_counter() - t0)
    return best


def _print(res: dict) -> None:
    n, n_w, k = res["n"], res["workers"], res["k"]
    print(f"{'':<34}{'wall s':>8}{'CPU s':>8}{'logs/s':>9}  peak memory")
    for label, run, m in (
        (f"{k:,} logs, 1 worker", res["one"], k),
        (f"{k:,} logs, {n_w} workers", res["many"], k),
        (f"{n:,} logs, {n_w} workers", res["full"], n),
    ):
        for stage in ("ingest", "estimate"):
            r = run[stage]
            print(
                f"{label + ' ' + stage:<34}{r['wall']:>8.1f}{r['cpu']:>8.1f}"
                f"{m / r['wall']:>9.0f}  {_fmt_mb(r)}"
            )
    for stage in ("ingest", "estimate"):
        sp = res["one"][stage]["wall"] / res["many"][stage]["wall"]
        print(f"speed-up 1 -> {n_w} workers, {stage}: {sp:.2f}x")
    total = res["full"]["ingest"]["wall"] + res["full"]["estimate"]["wall"]
    ok = total < TARGET_S
    print(
        f"{n:,} closings ingested + estimated with {n_w} workers: {total:.0f} s, "
        f"target < {TARGET_S:.0f} s: {'met' if ok else 'MISSED'}"
    )
    small_w = max([0.0, *res["many"]["estimate"]["worker_mb"], *res["many"]["ingest"]["worker_mb"]])
    full_w = max([0.0, *res["full"]["estimate"]["worker_mb"], *res["full"]["ingest"]["worker_mb"]])
    print(
        f"peak memory per worker: {small_w:.0f} MB at {k:,} logs, {full_w:.0f} MB at {n:,} "
        f"logs: {'bounded' if full_w < 1.5 * small_w else 'GROWS with the number of logs'}"
    )
    before, after = res["reference_s"]
    print(
        f"machine speed: a fixed Python and numpy workload took {before:.2f} s before and "
        f"{after:.2f} s after these runs (compare between runs)"
    )
    try:
        load = os.getloadavg()[0]
        print(f"(1-minute load average at the end: {load:.1f} on {os.cpu_count()} CPUs)")
    except OSError:
        pass


if __name__ == "__main__":
    main(sys.argv[1:])
