"""Ingest throughput and memory against the bare readers.

Builds, in a temporary folder, a closing of ``N`` samples (default 1 M) as a CSV file and as
an MCAP-ROS 2 file (zstd chunks of 1 MiB, JointState on ``/joint_states``, with a summary),
then measures in one run, side by side:

* CSV: our reader (``read_csv_log``) and our whole ingest (``run_ingest``: hashing, reading,
  validation, filtering, parquet) against ``pyarrow.csv.read_csv`` on the same file;
* MCAP: our reader (``read_mcap_ros2_log``) and our whole ingest against mcap's bare message
  iteration (``make_reader(f).iter_messages()``, touching each payload) and against
  mcap-ros2-support's generic decoder (``iter_decoded_messages`` with its DecoderFactory; run
  on the first ``GENERIC_N`` messages and reported as a rate, it is the slowest by far);
* peak memory (``ru_maxrss`` of a fresh subprocess running ``run_ingest``) on the 1 M-sample
  logs and on a 10 M-sample MCAP and CSV log;
* whole processes, as a user runs them: ``softcontact ingest`` (CLI start-up, imports,
  hashing, reading, filtering, parquet, publish; ``--workers 1``) on a ``--fleet``-message
  ROS 2 MCAP with six joints per message (default 200 k messages, 1.2 M samples) against a
  fresh Python process iterating the same file with mcap's ``make_reader(f).iter_messages()``
  and touching each payload; wall time, best of ``PROCESS_REPEATS``, the two alternated so
  that a busy machine slows both alike. Also the start-up alone (``softcontact --help``).

Rates are samples per second (one finger: one sample per message or row), best of
``REPEATS`` runs. Prints the table and whether each target is met:
the ingest process ≥ 1.0× the bare-iteration process on the six-joint MCAP, CSV ingest
≥ 0.5× pyarrow (both in this process), MCAP ingest ≥ 0.7× bare iteration and ≥ 4× the
generic decoder, peak memory for 10 M samples < 2 GB.

Run: ``.venv/bin/python bench/bench_ingest.py [--n 1000000] [--big 10000000] [--fleet 200000]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

REPEATS = 3
PROCESS_REPEATS = 5
GENERIC_N = 100_000
#: Joint names of the six-actuator log of the process comparison.
SIX_JOINTS = tuple(f"rh_joint{i}" for i in range(6))
#: A fresh process iterating an MCAP file with mcap alone, touching each payload.
_BARE_ITERATION = """
import sys
from mcap.reader import make_reader
total = 0
with open(sys.argv[1], "rb") as f:
    for _s, _c, m in make_reader(f).iter_messages():
        total += len(m.data)
assert total > 0
"""

# The schema text rosbag2 stores for JointState (shared with the simulator's writer).
from softcontact.sim.writers import JOINT_STATE_MSGDEF as JOINT_STATE_DEF  # noqa: E402


def _signals(n: int, fs: float = 1000.0):
    rng = np.random.default_rng(0)
    t = 1_700_000_000.0 + np.arange(n) / fs
    moving = np.clip(np.arange(n) / fs - 0.5, 0.0, None)
    phi = 3.0 + 0.01 * np.sin(moving) + 2.0 * moving
    cur = 0.05 + 0.01 * np.sin(0.3 * moving) + rng.normal(0.0, 0.002, n)
    return t, cur, phi


def build_csv(path: Path, n: int) -> None:
    """A CSV log: two comment lines, header, n rows (written with pyarrow)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    t, cur, phi = _signals(n)
    t = t - 1_700_000_000.0
    with open(path, "wb") as f:
        f.write(b"# softcontact bench log\n# rate 1000 Hz\n")
        pacsv.write_csv(
            pa.table({"time_s": t, "current_a": cur, "position_rad": phi}),
            f,
            pacsv.WriteOptions(quoting_style="none"),
        )


def build_mcap(
    path: Path, n: int, chunk_bytes: int = 1 << 20, joints: tuple[str, ...] = ("index",)
) -> None:
    """An MCAP-ROS 2 log of n JointState messages of ``joints`` (one sample each per
    message), records laid out with numpy.

    The template payload comes from mcap-ros2-support's own encoder; per message the stamp,
    position and effort bytes are patched in (located by encoding sentinel values). Chunks
    are zstd-compressed and indexed in a summary section, like rosbag2 writes them.
    """
    import zstandard
    from mcap.data_stream import RecordBuilder
    from mcap.records import (
        Channel,
        Chunk,
        ChunkIndex,
        DataEnd,
        Footer,
        Header,
        Schema,
        Statistics,
    )
    from mcap_ros2._dynamic import serialize_dynamic

    enc = serialize_dynamic("sensor_msgs/msg/JointState", JOINT_STATE_DEF)[
        "sensor_msgs/msg/JointState"
    ]
    s_pos, s_eff = 1.2345678901234567e-7, 7.654321098765432e-3
    template = enc(
        {
            "header": {"stamp": {"sec": 0x7A7B7C7D, "nanosec": 0x1A1B1C1D}, "frame_id": ""},
            "name": list(joints),
            "position": [s_pos] * len(joints),
            "velocity": [],
            "effort": [s_eff] * len(joints),
        }
    )
    raw = np.frombuffer(template, np.uint8)
    o_sec = template.find(np.int32(0x7A7B7C7D).tobytes())
    o_ns = template.find(np.uint32(0x1A1B1C1D).tobytes())
    o_pos = template.find(np.float64(s_pos).tobytes())
    o_eff = template.find(np.float64(s_eff).tobytes())
    assert min(o_sec, o_ns, o_pos, o_eff) >= 0
    w = len(template)
    nj = len(joints)
    t, cur, phi = _signals(n)
    # Joint j: the same closing, scaled a little, so that the fingers differ.
    scale = 1.0 + 0.05 * np.arange(nj)
    cur = cur[:, None] * scale
    phi = phi[:, None] * scale
    sec = np.floor(t).astype(np.int64)
    nsec = np.round((t - sec) * 1e9).astype(np.int64)
    log_ns = (sec * 10**9 + nsec).astype(np.uint64)
    rec_len = 31 + w
    per_chunk = max(1, chunk_bytes // rec_len)
    cctx = zstandard.ZstdCompressor(level=1)

    b = RecordBuilder()
    with open(path, "wb") as f:
        f.write(b"\x89MCAP0\r\n")
        Header(profile="ros2", library="softcontact-bench").write(b)
        schema = Schema(
            id=1,
            name="sensor_msgs/msg/JointState",
            encoding="ros2msg",
            data=JOINT_STATE_DEF.encode(),
        )
        channel = Channel(
            id=1, topic="/joint_states", message_encoding="cdr", schema_id=1, metadata={}
        )
        schema.write(b)
        channel.write(b)
        f.write(b.end())
        indexes = []
        for start in range(0, n, per_chunk):
            stop = min(n, start + per_chunk)
            k = stop - start
            rec = np.zeros((k, rec_len), np.uint8)
            rec[:, 0] = 5
            rec[:, 1:9] = np.frombuffer(np.uint64(rec_len - 9).tobytes(), np.uint8)
            rec[:, 9:11] = np.frombuffer(np.uint16(1).tobytes(), np.uint8)
            rec[:, 11:15] = np.arange(start, stop, dtype="<u4").view(np.uint8).reshape(k, 4)
            lt = log_ns[start:stop].astype("<u8").view(np.uint8).reshape(k, 8)
            rec[:, 15:23] = lt
            rec[:, 23:31] = lt
            rec[:, 31:] = raw
            body = rec[:, 31:]
            body[:, o_sec : o_sec + 4] = sec[start:stop].astype("<i4").view(np.uint8).reshape(k, 4)
            body[:, o_ns : o_ns + 4] = nsec[start:stop].astype("<u4").view(np.uint8).reshape(k, 4)
            pos_b = np.ascontiguousarray(phi[start:stop], "<f8").view(np.uint8)
            eff_b = np.ascontiguousarray(cur[start:stop], "<f8").view(np.uint8)
            body[:, o_pos : o_pos + 8 * nj] = pos_b.reshape(k, 8 * nj)
            body[:, o_eff : o_eff + 8 * nj] = eff_b.reshape(k, 8 * nj)
            data = rec.tobytes()
            comp = cctx.compress(data)
            chunk = Chunk(
                compression="zstd",
                data=comp,
                message_start_time=int(log_ns[start]),
                message_end_time=int(log_ns[stop - 1]),
                uncompressed_crc=zlib.crc32(data),
                uncompressed_size=len(data),
            )
            offset = f.tell()
            chunk.write(b)
            blob = b.end()
            f.write(blob)
            indexes.append(
                ChunkIndex(
                    message_start_time=chunk.message_start_time,
                    message_end_time=chunk.message_end_time,
                    chunk_start_offset=offset,
                    chunk_length=len(blob),
                    message_index_offsets={},
                    message_index_length=0,
                    compression="zstd",
                    compressed_size=len(comp),
                    uncompressed_size=len(data),
                )
            )
        DataEnd(data_section_crc=0).write(b)
        f.write(b.end())
        summary_start = f.tell()
        schema.write(b)
        channel.write(b)
        Statistics(
            message_count=n,
            schema_count=1,
            channel_count=1,
            attachment_count=0,
            metadata_count=0,
            chunk_count=len(indexes),
            message_start_time=int(log_ns[0]),
            message_end_time=int(log_ns[-1]),
            channel_message_counts={1: n},
        )
        for ix in indexes:
            ix.write(b)
        f.write(b.end())
        Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(b)
        f.write(b.end())
        f.write(b"\x89MCAP0\r\n")


def _best(fn, repeats: int = REPEATS) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _peak_rss_mb(kind: str, path: Path, out: Path) -> float:
    """Peak RSS (MB) of a fresh interpreter running run_ingest on one log."""
    code = (
        "import resource, sys\n"
        f"sys.path.insert(0, {str(ROOT)!r})\n"
        "from pathlib import Path\n"
        "from softcontact.config import load_pipeline\n"
        "from softcontact.ingest.commands import run_ingest\n"
        "from softcontact.progress import NULL\n"
        f"r = run_ingest([Path({str(path)!r})], load_pipeline(), Path({str(out)!r}), "
        "force=True, progress=NULL)\n"
        "assert r.exit_code == 0, r.summary\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{kind} memory run failed: {res.stderr[-2000:]}")
    return int(res.stdout.strip().splitlines()[-1]) / 1024.0


def _cli() -> list[str]:
    """The ``softcontact`` command of this interpreter's environment."""
    exe = Path(sys.executable).with_name("softcontact")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "softcontact.cli"]


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - t0


def process_times(mcap: Path, out: Path, repeats: int = PROCESS_REPEATS) -> dict[str, float]:
    """Best wall times (s) of the whole ``softcontact ingest`` process and of a bare mcap
    iteration process on ``mcap``, alternated, and of ``softcontact --help``."""
    ingest = [*_cli(), "-q", "ingest", str(mcap), "--out", str(out), "--force", "--workers", "1"]
    bare = [sys.executable, "-c", _BARE_ITERATION, str(mcap)]
    best = {"ingest process": float("inf"), "bare iteration process": float("inf")}
    for _ in range(repeats):
        best["bare iteration process"] = min(best["bare iteration process"], _wall(bare))
        best["ingest process"] = min(best["ingest process"], _wall(ingest))
    best["softcontact --help"] = min(_wall([*_cli(), "--help"]) for _ in range(repeats))
    return best


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark, print the table and the targets; return the figures as a dict."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="samples of the speed logs")
    ap.add_argument("--big", type=int, default=10_000_000, help="samples of the memory logs")
    ap.add_argument(
        "--fleet", type=int, default=200_000, help="messages of the six-joint process log"
    )
    ap.add_argument("--json", action="store_true", help="also print the figures as JSON")
    args = ap.parse_args([] if argv is None else argv)

    import pyarrow.csv as pacsv
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from softcontact.config import load_pipeline
    from softcontact.ingest.backends.csv_ import read_csv_log
    from softcontact.ingest.backends.mcap_ros2 import read_mcap_ros2_log
    from softcontact.ingest.commands import run_ingest
    from softcontact.progress import NULL

    cfg = load_pipeline()
    n = args.n
    res: dict = {"n": n, "big": args.big}
    with tempfile.TemporaryDirectory(prefix="softcontact-bench-") as tmp:
        d = Path(tmp)
        csv_p, mcap_p = d / "csv" / "closing.csv", d / "mcap" / "closing.mcap"
        csv_p.parent.mkdir()
        mcap_p.parent.mkdir()
        t0 = time.perf_counter()
        build_csv(csv_p, n)
        build_mcap(mcap_p, n)
        res["build_s"] = time.perf_counter() - t0
        res["csv_mb"] = csv_p.stat().st_size / 1e6
        res["mcap_mb"] = mcap_p.stat().st_size / 1e6

        # Sanity: our reader returns every sample, and its numbers are the generic decoder's.
        r = read_mcap_ros2_log(mcap_p, cfg, "closing")
        assert r.table.num_rows == n, r.problems
        with open(mcap_p, "rb") as f:
            first = next(
                make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
            )
        assert first.decoded_message.effort[0] == r.table.column("current_a")[0].as_py()
        del r

        def bare_csv() -> None:
            pacsv.read_csv(csv_p, read_options=pacsv.ReadOptions(skip_rows=2))

        def bare_iter() -> None:
            total = 0
            with open(mcap_p, "rb") as f:
                for _s, _c, m in make_reader(f).iter_messages():
                    total += len(m.data)
            assert total > 0

        def generic() -> None:
            with open(mcap_p, "rb") as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                for i, item in enumerate(reader.iter_decoded_messages()):
                    _ = item.decoded_message.effort[0]
                    if i + 1 >= min(n, GENERIC_N):
                        break

        def ingest(p: Path) -> None:
            out = d / ("out-" + p.stem + p.suffix.replace(".", "-"))
            rr = run_ingest([p], cfg, out, force=True, progress=NULL)
            assert rr.exit_code == 0, rr.summary

        times = {
            "pyarrow read_csv": _best(bare_csv),
            "our CSV reader": _best(lambda: read_csv_log(csv_p, cfg, "closing")),
            "our CSV ingest": _best(lambda: ingest(csv_p)),
            "mcap iter_messages": _best(bare_iter, 2),
            "mcap-ros2 decoder": _best(generic, 1),
            "our MCAP reader": _best(lambda: read_mcap_ros2_log(mcap_p, cfg, "closing")),
            "our MCAP ingest": _best(lambda: ingest(mcap_p)),
        }
        rates = {k: n / v for k, v in times.items()}
        rates["mcap-ros2 decoder"] = min(n, GENERIC_N) / times["mcap-ros2 decoder"]
        res["rates"] = rates

        mem = {
            "CSV 1M ingest": _peak_rss_mb("csv", csv_p, d / "m1"),
            "MCAP 1M ingest": _peak_rss_mb("mcap", mcap_p, d / "m2"),
        }
        big_keys: list[str] = []
        if args.big:
            big_keys = [f"MCAP {args.big / 1e6:g}M ingest", f"CSV {args.big / 1e6:g}M ingest"]
            big_m = d / "big" / "big.mcap"
            big_m.parent.mkdir()
            build_mcap(big_m, args.big)
            mem[big_keys[0]] = _peak_rss_mb("mcap", big_m, d / "m3")
            big_m.unlink()
            big_c = d / "bigc" / "big.csv"
            big_c.parent.mkdir()
            build_csv(big_c, args.big)
            mem[big_keys[1]] = _peak_rss_mb("csv", big_c, d / "m4")
        res["peak_rss_mb"] = mem

        six = d / "six" / "six_joints.mcap"
        six.parent.mkdir()
        build_mcap(six, args.fleet, joints=SIX_JOINTS)
        proc = process_times(six, d / "out-six")
        res["process_s"] = proc

    print(
        f"Ingest benchmark: {n:,} samples (CSV {res['csv_mb']:.0f} MB, "
        f"MCAP zstd {res['mcap_mb']:.0f} MB), best of {REPEATS}; {os.cpu_count()} CPUs"
    )
    print(f"{'':<22}{'samples/s':>14}")
    for k, v in rates.items():
        note = f"  (first {min(n, GENERIC_N):,} messages)" if k == "mcap-ros2 decoder" else ""
        print(f"{k:<22}{v:>14,.0f}{note}")
    print(f"{'peak memory':<22}{'MB (ru_maxrss)':>14}")
    for k, v in mem.items():
        print(f"{k:<22}{v:>14,.0f}")
    targets = [
        (
            "MCAP ingest >= 0.7x mcap iter_messages",
            rates["our MCAP ingest"] / rates["mcap iter_messages"],
            0.7,
        ),
        (
            "MCAP ingest >= 4x mcap-ros2 decoder",
            rates["our MCAP ingest"] / rates["mcap-ros2 decoder"],
            4.0,
        ),
        (
            "CSV ingest >= 0.5x pyarrow read_csv (in this process)",
            rates["our CSV ingest"] / rates["pyarrow read_csv"],
            0.5,
        ),
    ]
    # For reference: the reading stage alone (file → canonical table), without hashing,
    # filtering and writing parquet, which the bare readers do not do.
    targets += [
        (
            "(reader only) MCAP >= 0.7x mcap iter_messages",
            rates["our MCAP reader"] / rates["mcap iter_messages"],
            0.7,
        ),
        (
            "(reader only) CSV >= 0.5x pyarrow read_csv",
            rates["our CSV reader"] / rates["pyarrow read_csv"],
            0.5,
        ),
    ]
    n_six = args.fleet * len(SIX_JOINTS)
    print(
        f"whole processes on a {args.fleet:,}-message ROS 2 MCAP with {len(SIX_JOINTS)} joints "
        f"({n_six:,} samples), wall time, best of {PROCESS_REPEATS}, alternated:"
    )
    for k, v in proc.items():
        print(f"  {k:<28}{v:>8.3f} s")
    targets.insert(
        0,
        (
            f"ingest process >= 1.0x bare iteration process ({len(SIX_JOINTS)} joints)",
            proc["bare iteration process"] / proc["ingest process"],
            1.0,
        ),
    )
    print("targets:")
    met = {}
    for name, ratio, goal in targets:
        met[name] = ratio >= goal
        print(f"  {name:<58} {ratio:8.2f}x  {'met' if met[name] else 'NOT met'}")
    for k in big_keys:
        name = f"{k} peak < 2 GB"
        met[name] = mem[k] < 2048
        print(f"  {name:<58} {mem[k]:7.0f} MB  {'met' if met[name] else 'NOT met'}")
    res["targets_met"] = met
    if args.json:
        print(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
