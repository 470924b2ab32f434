"""`make bench`: every speed and accuracy figure of softcontact, printed in one run.

1. ingest throughput and peak memory against pyarrow's and mcap's bare readers
   (bench/bench_ingest.py);
2. estimator accuracy on simulated real-finger effects, before and after calibrate, and the
   estimation time of one log (bench/bench_estimate.py);
3. the estimator on logs of an independent contact engine (tests/engine/contact_engine.py,
   physics we did not write into our simulator), after calibrate and with the true finger
   (bench/bench_engine.py);
4. the online estimator against offline `estimate`: agreement, latency and per-sample cost
   on simulated closings (bench/bench_online.py);
5. the scale row: 10 000 closings ingested and estimated with --workers equal to the core
   count, the speed-up from 1 to N workers and the peak memory per worker
   (bench/bench_scale.py).

    python bench/bench.py [--quick] [--scale-only]

``--scale-only`` runs the scale row alone (``make bench ARGS=--scale-only``).
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))


def _machine() -> str:
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.system()} {platform.release()}"
    )


def main() -> int:
    quick = "--quick" in sys.argv[1:]
    scale_only = "--scale-only" in sys.argv[1:]
    import bench_engine
    import bench_estimate
    import bench_ingest
    import bench_online
    import bench_scale

    print(f"softcontact benchmark, {time.strftime('%Y-%m-%d %H:%M')}; machine: {_machine()}\n")
    t0 = time.perf_counter()
    rc = 0
    if not scale_only:
        bench_ingest.main(["--n", "200000", "--big", "0"] if quick else [])
        print()
        rc = bench_estimate.main(["--quick"] if quick else [])
        print()
        bench_engine.main(["--n", "12", "--dip", "8"] if quick else [])
        print()
        bench_online.main(["--quick"] if quick else [])
        print()
    bench_scale.main(["--n", "1000", "--speedup-n", "200"] if quick else [])
    print(f"\nbenchmark finished in {time.perf_counter() - t0:.0f} s")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
