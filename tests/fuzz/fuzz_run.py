"""Run mutants (tests/fuzz/mutate.py) through ``softcontact ingest`` and judge each one.

A mutant fails the oracle when:

* **traceback** — an exception other than the CLI's exit escapes, or stderr shows a
  traceback or ``Exception ignored``;
* **warning** — a Python warning (numpy's included) reaches stderr (plausibility warnings
  about the data, ``<file>: warning: ...``, are not faults);
* **exit** — the exit code is not 0, 1 or 3;
* **hang** — it runs longer than the time limit (interrupted by SIGALRM);
* **silent change** — its log is ``ok`` but its samples are not those of the file: for
  MCAP, the seed's samples (every byte that reaches a sample is CRC-covered, so a mutant is
  either read as the seed or not ``ok``); for CSV, which has no CRC, the samples an
  independent reading of the mutated bytes gives (stdlib ``csv``, strict numbers): a changed
  digit is a changed measurement, but a row that is not three clean numbers, or a number
  read as another, must never give ``ok``.

``python tests/fuzz/fuzz_run.py --n 1000`` (``make fuzz``) prints the counts per format and
exits 1 when any mutant failed.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from typer.testing import CliRunner

from softcontact.cli import app
from softcontact.io.partitions import partition_dir
from tests.fuzz.mutate import FORMATS, mutant, reference_csv, write_seed

#: Seconds a mutant may take (a seed takes well under one).
TIME_LIMIT_S = 20.0
FAULTS = ("traceback", "warning", "exit", "hang", "silent change")


class _HangError(BaseException):
    """Raised by SIGALRM when a mutant runs past the time limit."""


@dataclass
class Outcome:
    status: str  # ok | partial | failed | none (no log row)
    exit_code: int
    faults: list[str] = field(default_factory=list)
    detail: str = ""
    seconds: float = 0.0


def _samples(out: Path, log_id: str) -> np.ndarray:
    t = pq.read_table(partition_dir(out / "samples", log_id) / "part-0.parquet")
    cols = [t.column(c).to_numpy() for c in ("t_s", "current_a", "motor_position_rad")]
    return np.column_stack(cols)


def run_one(
    data: bytes, fmt: str, work: Path, expected: np.ndarray | None, *, judge: bool = True
) -> Outcome:
    """Ingest one mutant in a fresh folder of ``work`` and judge it (see the module doc);
    ``judge=False`` skips the sample comparison (for a seed)."""
    work.mkdir(parents=True)
    log = work / ("log.csv" if fmt == "csv" else "log.mcap")
    log.write_bytes(data)
    out = work / "out"

    def on_alarm(*_):
        raise _HangError

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, TIME_LIMIT_S)
    t0 = time.perf_counter()
    try:
        res = CliRunner().invoke(app, ["ingest", str(log), "--out", str(out)])
    except _HangError:
        return Outcome("none", -1, ["hang"], "over the time limit", TIME_LIMIT_S)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    o = Outcome("none", res.exit_code, seconds=time.perf_counter() - t0)
    if isinstance(res.exception, _HangError):
        o.faults.append("hang")
        return o
    err = res.stderr
    if (res.exception is not None and not isinstance(res.exception, SystemExit)) or any(
        s in err for s in ("Traceback", "Exception ignored")
    ):
        o.faults.append("traceback")
        crashed = res.exception is not None and not isinstance(res.exception, SystemExit)
        o.detail = repr(res.exception) if crashed else " ".join(err[-300:].split())
    # A Python warning shows as "softcontact: warning: <Category>: ..."; a plausibility
    # warning about the data ("<file>: warning: current beyond ...") is a finding, not a fault.
    if "softcontact: warning:" in err or "Warning:" in err:
        o.faults.append("warning")
        o.detail = err[-300:]
    if res.exit_code not in (0, 1, 3):
        o.faults.append("exit")
        o.detail = o.detail or err[-300:]
    if not (out / "logs.parquet").exists():
        return o
    rows = pq.read_table(out / "logs.parquet").to_pylist()
    states = {r["status"] for r in rows}
    o.status = "ok" if states == {"ok"} else ("failed" if states == {"failed"} else "partial")
    if o.status == "ok" and judge:
        got = _samples(out, "log")
        want = reference_csv(data) if fmt == "csv" else expected
        if want is None or got.shape != want.shape or not np.array_equal(got, want):
            o.faults.append("silent change")
            o.detail = f"ok with {got.shape[0]} samples, expected " + (
                "a fault" if want is None else f"{want.shape[0]} (or values differ)"
            )
    return o


def seed_bytes(fmt: str, work: Path, variant: int) -> tuple[bytes, np.ndarray]:
    """A seed of ``fmt`` and its samples as ingest reads them (the seed must be ok)."""
    p = write_seed(fmt, work / f"seed-{fmt}-{variant}.{'csv' if fmt == 'csv' else 'mcap'}", variant)
    data = p.read_bytes()
    o = run_one(data, fmt, work / f"seed-run-{fmt}-{variant}", None, judge=False)
    assert o.status == "ok" and not o.faults, (fmt, variant, o)
    return data, _samples(work / f"seed-run-{fmt}-{variant}" / "out", "log")


def fuzz(fmt: str, n: int, base_seed: int = 0) -> tuple[Counter, list[tuple[int, Outcome]]]:
    """``n`` mutants of ``fmt``: counts (statuses, exit codes, faults) and the failures."""
    counts: Counter = Counter()
    bad: list[tuple[int, Outcome]] = []
    with tempfile.TemporaryDirectory(prefix=f"softcontact-fuzz-{fmt}-") as tmp:
        work = Path(tmp)
        seeds = [seed_bytes(fmt, work, v) for v in range(3 if fmt != "csv" else 1)]
        for k in range(n):
            seed = base_seed + k
            data0, samples = seeds[seed % len(seeds)]
            o = run_one(mutant(data0, fmt, seed), fmt, work / f"m{k}", samples)
            counts[o.status] += 1
            counts[f"exit {o.exit_code}"] += 1
            counts["max_s"] = max(counts["max_s"], o.seconds)
            for f in o.faults:
                counts[f] += 1
            if o.faults:
                bad.append((seed, o))
    return counts, bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="mutants per format")
    ap.add_argument("--seed", type=int, default=0, help="first mutation seed")
    ap.add_argument("--formats", nargs="*", default=list(FORMATS))
    args = ap.parse_args(argv)
    total_bad = 0
    head = f"{'format':<10} {'mutants':>7} {'ok':>5} {'partial':>7} {'failed':>6}"
    print(head + "".join(f" {f:>13}" for f in FAULTS) + f" {'max s':>6}")
    for fmt in args.formats:
        t0 = time.perf_counter()
        counts, bad = fuzz(fmt, args.n, args.seed)
        total_bad += len(bad)
        print(
            f"{fmt:<10} {args.n:>7} {counts['ok']:>5} {counts['partial']:>7} "
            f"{counts['failed'] + counts['none']:>6}"
            + "".join(f" {counts[f]:>13}" for f in FAULTS)
            + f" {counts['max_s']:>6.2f}   ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        for seed, o in bad[:10]:
            print(f"    seed {seed}: {', '.join(o.faults)}: {o.detail}", flush=True)
    print("exit codes are all in {0, 1, 3}" if total_bad == 0 else f"{total_bad} mutants failed")
    return 1 if total_bad else 0


if __name__ == "__main__":
    sys.exit(main())
