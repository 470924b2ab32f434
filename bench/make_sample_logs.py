"""Regenerate ``sample_logs/``: about two dozen simulated logs with known truth.

    .venv/bin/python bench/make_sample_logs.py [OUT]      (default: sample_logs)

The folder is the default mix of ``softcontact simulate --n 22 --seed 1 --format mixed``
(CSV, MCAP-ROS 2, MCAP-JSON; every link, DIP A and B, closings without contact, both drives)
plus two four-finger logs (one MCAP-ROS 2, one MCAP-JSON), all in one ``logs/`` folder with
one ``labels.csv`` and ``truth.csv``. To stay small and to vary what readers see, logs use
sample rates of 1000, 500 and 250 Hz, and every fourth single-finger log has 50 µs of clock
jitter. Deterministic: the same script gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from softcontact.config import load_pipeline
from softcontact.sim.commands import plan_simulation, write_simulation

RATES_HZ = (1000.0, 500.0, 250.0, 500.0)


def main(out: Path) -> dict:
    cfg = load_pipeline()
    single = plan_simulation(cfg, n=22, seed=1, fmt="mixed")
    single = [
        dataclasses.replace(
            p,
            sample_rate_hz=RATES_HZ[k % len(RATES_HZ)],
            jitter_s=5e-5 if k % 4 == 3 else None,
        )
        for k, p in enumerate(single)
    ]
    hands = plan_simulation(cfg, n=2, seed=2, fmt="mcap", fingers=4, first_index=23)
    hands = [
        dataclasses.replace(p, fmt=fmt, sample_rate_hz=250.0)
        for p, fmt in zip(hands, ("mcap", "json"), strict=True)
    ]
    return write_simulation(cfg, out, [*single, *hands])


if __name__ == "__main__":
    target = (
        Path(sys.argv[1])
        if len(sys.argv) > 1
        else Path(__file__).resolve().parent.parent / "sample_logs"
    )
    print(main(target))
