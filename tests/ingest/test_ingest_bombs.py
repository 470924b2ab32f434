"""Bounded decompression: a chunk never inflates beyond its declared size nor
beyond ``ingest.max_chunk_bytes``; a bomb fails that chunk with a message, in bounded memory
and time, and the honest chunks beside it are read."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import lz4.frame
import pytest

from softcontact.ingest import read_log
from tests.ingest.ingest_helpers import cfg, closing, write_joint_state_mcap
from tests.ingest.mcap_bombs import chunk_record, splice_before_data_end, zstd_zeros

GIB = 1 << 30
MIB = 1 << 20


def _good(tmp_path: Path) -> bytes:
    t, cur, phi = closing(n=600)
    p = write_joint_state_mcap(tmp_path / "good.mcap", {"index": (t, cur, phi)}, summary=False)
    return p.read_bytes()


def _bomb_file(tmp_path: Path, name: str, chunk: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(splice_before_data_end(_good(tmp_path), chunk))
    return p


def _read_in_subprocess(path: Path) -> dict:
    """The MCAP backend on ``path`` in a fresh interpreter (without scipy, to start fast): its
    status, messages, rows read, peak RSS above the interpreter's (MB) and CPU time."""
    code = textwrap.dedent(
        f"""
        import json, resource, sys, time
        from pathlib import Path
        from softcontact.config import load_pipeline
        from softcontact.ingest.backends import backend_for
        cfg = load_pipeline()
        path = Path({str(path)!r})
        backend = backend_for(path)
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.process_time()
        read = backend.read(path, cfg, "x")
        cpu = time.process_time() - t0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        json.dump(dict(status="partial" if read.problems else "ok",
                       messages=list(read.problems), n=read.table.num_rows,
                       base_mb=base, peak_mb=peak, cpu_s=cpu), sys.stdout)
        """
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert res.returncode == 0, res.stderr
    assert res.stderr == "", res.stderr
    return json.loads(res.stdout)


@pytest.mark.parametrize(
    ("name", "inflates", "declare_frame"),
    [("8gib_no_frame_size", 8 * GIB, None), ("2gib_frame_size", 2 * GIB, 2 * GIB)],
)
def test_zstd_bomb_bounded(tmp_path: Path, name: str, inflates: int, declare_frame) -> None:
    """The issue's reproduction: a 262 KB MCAP whose zstd chunk declares 1 MiB but holds 8 GiB
    of zeros peaked at 8.6 GB; now the chunk is skipped and the log is read (partial)."""
    bomb = chunk_record(
        zstd_zeros(inflates, declare=declare_frame), compression="zstd", uncompressed_size=MIB
    )
    p = _bomb_file(tmp_path, f"{name}.mcap", bomb)
    assert p.stat().st_size < 400_000
    r = _read_in_subprocess(p)
    assert r["status"] == "partial"
    assert r["n"] == 600
    assert "declares 1048576 uncompressed bytes but" in r["messages"][0]
    assert "chunk skipped" in r["messages"][0]
    # Far below the 8.6 GB: the input file, one bounded chunk and the reader.
    assert r["peak_mb"] - r["base_mb"] < 300, r
    assert r["cpu_s"] < 10, r


def test_lz4_bomb_bounded(tmp_path: Path) -> None:
    payload = lz4.frame.compress(bytes(256 * MIB), store_size=False)
    bomb = chunk_record(payload, compression="lz4", uncompressed_size=MIB)
    p = _bomb_file(tmp_path, "lz4.mcap", bomb)
    r = _read_in_subprocess(p)
    assert r["status"] == "partial"
    assert "inflates to more" in r["messages"][0]
    assert r["peak_mb"] - r["base_mb"] < 300, r


def test_lz4_frame_declaring_more_refused(tmp_path: Path) -> None:
    payload = lz4.frame.compress(bytes(4 * MIB), store_size=True)
    p = _bomb_file(
        tmp_path, "lz4b.mcap", chunk_record(payload, compression="lz4", uncompressed_size=MIB)
    )
    lr = read_log(p, cfg())
    assert lr.status == "partial"
    assert "its lz4 frame declares 4194304 bytes" in lr.fingers[0].message


def test_chunk_over_cap_skipped(tmp_path: Path) -> None:
    """A chunk declaring more than ingest.max_chunk_bytes is never inflated."""
    bomb = chunk_record(
        zstd_zeros(9 * MIB, declare=9 * MIB), compression="zstd", uncompressed_size=9 * MIB
    )
    p = _bomb_file(tmp_path, "cap.mcap", bomb)
    base = cfg()
    small = base.replace(ingest=dataclasses.replace(base.ingest, max_chunk_bytes=4 * MIB))
    lr = read_log(p, small)
    assert lr.status == "partial"
    msg = lr.fingers[0].message
    assert "more than ingest.max_chunk_bytes (4194304)" in msg
    assert str(p) in msg and "chunk" in msg
    # Under the default cap (256 MiB) the same honest chunk of zeros is read: nothing wrong.
    assert read_log(p, base).status == "ok"


def test_zero_chunk_skipped_without_python_loop(tmp_path: Path) -> None:
    """A chunk of zeros (empty records of opcode 0) was walked 9 bytes at a time in Python
    (158 s of CPU for 65 KB); its padding is now skipped in bulk."""
    bomb = chunk_record(
        zstd_zeros(180 * MIB, declare=180 * MIB), compression="zstd", uncompressed_size=180 * MIB
    )
    p = _bomb_file(tmp_path, "zeros.mcap", bomb)
    r = _read_in_subprocess(p)
    assert r["status"] == "ok", r
    assert r["cpu_s"] < 5, r
    # The honest 180 MiB chunk: within 2× the chunk plus 300 MB.
    assert r["peak_mb"] - r["base_mb"] < 2 * 180 + 300, r


def test_top_level_padding_skipped_in_bulk(tmp_path: Path) -> None:
    """90 MB of zero bytes between records (empty records of opcode 0) at the top level of the
    file: skipped in blocks (mcap's StreamReader took a Python step per 9 bytes, ~20 s)."""
    p = tmp_path / "padded.mcap"
    p.write_bytes(splice_before_data_end(_good(tmp_path), bytes(9 * 10_000_000)))
    r = _read_in_subprocess(p)
    assert r["status"] == "ok", r
    assert r["n"] == 600
    assert r["cpu_s"] < 3, r


def test_record_longer_than_file_is_truncation(tmp_path: Path) -> None:
    """A record claiming more bytes than the file has is read as a truncated file, without
    allocating what it claims."""
    data = bytearray(_good(tmp_path))
    bomb = chunk_record(b"", compression="", uncompressed_size=0)
    data = bytearray(splice_before_data_end(bytes(data), bomb))
    at = bytes(data).rindex(bomb)
    data[at + 1 : at + 9] = (2**62).to_bytes(8, "little")
    p = tmp_path / "long.mcap"
    p.write_bytes(bytes(data))
    r = _read_in_subprocess(p)
    assert r["status"] == "partial", r
    assert "file ends mid-record" in r["messages"][0]
    assert r["peak_mb"] - r["base_mb"] < 100, r


def test_footer_pointing_at_padding_not_walked(tmp_path: Path) -> None:
    """A footer whose summary_start points at 90 MB of padding: choosing the backend (which
    reads the summary with mcap's reader, a record at a time) stays fast."""
    good = _good(tmp_path)
    pad = bytes(9 * 10_000_000)
    data = bytearray(splice_before_data_end(good, pad))
    at = bytes(data).index(pad[:1024])
    footer = len(data) - 8 - 29
    assert data[footer] == 0x02
    data[footer + 9 : footer + 17] = at.to_bytes(8, "little")
    p = tmp_path / "summary.mcap"
    p.write_bytes(bytes(data))
    t0 = time.perf_counter()
    r = _read_in_subprocess(p)
    assert r["n"] == 600
    assert time.perf_counter() - t0 < 15
