"""MCAP record streaming shared by the MCAP backends: chunks in, batches of messages out.

The file is read front to back (:func:`_records`, which yields mcap's own record objects as
its ``StreamReader`` does, checking the data section CRC), so it works with or without a
summary section, chunked or not, and on a truncated file up to the point where it breaks.
Memory and time stay bounded: one decompressed chunk at a time, never more than its declared
size nor ``ingest.max_chunk_bytes`` (zstd and lz4 alike), never a Python object per message,
no record allowed more bytes than the file has, runs of padding skipped in bulk.

Each chunk is decompressed (zstd, lz4 or none), checked against its declared size and its
CRC-32 (``uncompressed_crc``; a chunk failing it is skipped whole, so corrupted bytes never
become numbers), and its records are cut into runs of message records of equal length. A run
is a zero-copy ``(k, W)`` uint8 view over the chunk bytes — the message payloads as rows — and
the decoders (:mod:`.mcap_ros2`, :mod:`.mcap_json`) turn it into numbers with numpy. Messages
outside chunks (unchunked files) are gathered into the same kind of batches; they carry no
CRC of their own, and are thrown away when the data section's CRC (DataEnd) fails.

Damage is reported through :class:`~softcontact.ingest.backends.Problems`, never raised as
mcap's own exceptions: what was read before the damage is kept (status ``partial``).
"""

from __future__ import annotations

import contextlib
import os
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from softcontact.config import IngestConfig
from softcontact.errors import ReaderError
from softcontact.ingest.backends import MCAP_MAGIC, Problems

__all__ = [
    "Batch",
    "ChannelInfo",
    "McapStats",
    "describe_channels",
    "scan_channels",
    "stream_batches",
]

_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 3, 4, 5, 6
#: Unchunked messages are decoded in batches of about this many bytes.
_LOOSE_BATCH_BYTES = 1 << 22


@dataclass(frozen=True)
class ChannelInfo:
    """A channel and its schema (empty strings when the channel has no schema)."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes = field(repr=False)

    def describe(self) -> str:
        """``/topic (schema name, schema encoding/message encoding)`` for messages."""
        name = self.schema_name or "no schema"
        enc = f"{self.schema_encoding or '-'}/{self.message_encoding or '-'}"
        return f"{self.topic} ({name}, {enc})"


@dataclass
class Batch:
    """Messages of one channel, in file order.

    Exactly one of ``data`` (a ``(k, W)`` uint8 array of equal-length payloads; a view into
    the current chunk, valid only during the callback) and ``blobs`` (payloads of any length)
    is set.
    """

    channel: ChannelInfo
    msg_no: np.ndarray  # int64 (k,), 1-based message number in the file (all channels)
    log_time_ns: np.ndarray  # uint64 (k,)
    data: np.ndarray | None
    blobs: list[bytes] | None
    #: False for messages outside chunks (no CRC of their own).
    verified: bool


@dataclass
class McapStats:
    """What streaming saw: channels, message count, whether unchunked data failed its CRC."""

    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    n_messages: int = 0
    truncated: bool = False
    #: The data section CRC failed and messages outside chunks were read: drop them.
    unverified_corrupt: bool = False


def _schema_from(buf: bytes | memoryview, start: int, end: int) -> tuple[int, str, str, bytes]:
    mv = memoryview(buf)[start:end]
    (sid,) = struct.unpack_from("<H", mv, 0)
    (nlen,) = struct.unpack_from("<I", mv, 2)
    name = bytes(mv[6 : 6 + nlen]).decode("utf-8")
    p = 6 + nlen
    (elen,) = struct.unpack_from("<I", mv, p)
    enc = bytes(mv[p + 4 : p + 4 + elen]).decode("utf-8")
    p += 4 + elen
    (dlen,) = struct.unpack_from("<I", mv, p)
    data = bytes(mv[p + 4 : p + 4 + dlen])
    if p + 4 + dlen > len(mv) or 6 + nlen > len(mv):
        raise ValueError("schema record overruns its length")
    return sid, name, enc, data


def _channel_from(buf: bytes | memoryview, start: int, end: int) -> tuple[int, int, str, str]:
    mv = memoryview(buf)[start:end]
    cid, sid = struct.unpack_from("<HH", mv, 0)
    (tlen,) = struct.unpack_from("<I", mv, 4)
    topic = bytes(mv[8 : 8 + tlen]).decode("utf-8")
    p = 8 + tlen
    (elen,) = struct.unpack_from("<I", mv, p)
    enc = bytes(mv[p + 4 : p + 4 + elen]).decode("utf-8")
    if p + 4 + elen > len(mv):
        raise ValueError("channel record overruns its length")
    return cid, sid, topic, enc


class _State:
    """Schemas and channels seen so far, and the message counter."""

    def __init__(self, select: Callable[[ChannelInfo], bool]) -> None:
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.stats = McapStats()
        self.selected: dict[int, bool] = {}
        self.select = select

    def add_schema(self, sid: int, name: str, enc: str, data: bytes) -> None:
        self.schemas[sid] = (name, enc, data)

    def add_channel(self, cid: int, sid: int, topic: str, enc: str) -> None:
        name, senc, data = self.schemas.get(sid, ("", "", b""))
        info = ChannelInfo(cid, topic, enc, name, senc, data)
        self.stats.channels[cid] = info
        self.selected[cid] = bool(self.select(info))


class _ChunkTooLargeError(ValueError):
    """A chunk inflates (or says it inflates) beyond what may be inflated."""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """Inflate a chunk's records, never producing more than ``size + 1`` bytes.

    ``size`` is the chunk's declared ``uncompressed_size`` (already within
    ``ingest.max_chunk_bytes``). A frame header declaring more, or output going past it,
    raises :class:`_ChunkTooLargeError` after at most ``size + 1`` bytes were produced: a
    small file inflating to gigabytes costs no more memory or time than an honest chunk."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        declared = zstandard.frame_content_size(data)
        if declared > size:  # -1: the frame does not say
            raise _ChunkTooLargeError(f"its zstd frame declares {declared} bytes")
        parts, got = [], 0
        with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as r:
            while got <= size:
                part = r.read(size + 1 - got)
                if not part:
                    break
                parts.append(part)
                got += len(part)
        out = parts[0] if len(parts) == 1 else b"".join(parts)
    elif compression == "lz4":
        import lz4.frame

        declared = lz4.frame.get_frame_info(data).get("content_size") or 0
        if declared > size:  # 0: the frame does not say
            raise _ChunkTooLargeError(f"its lz4 frame declares {declared} bytes")
        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    else:
        raise ValueError(f"unknown chunk compression {compression!r}")
    if len(out) > size:
        raise _ChunkTooLargeError("it inflates to more")
    return out


def _run_length(
    buf: bytes, pos: int, end: int, stride: int, length: int, op: int = _OP_MESSAGE
) -> int:
    """How many records of opcode ``op`` and this same length follow each other from ``pos``
    (≥ 1).

    Checked in growing windows (16, 128, 1024, ... records), so that a chunk of records of
    varying lengths costs O(records), not O(records²), and a run of padding (zero bytes are
    empty records of opcode 0) is skipped without a Python step per record."""
    n_fit = (end - pos) // stride
    if n_fit < 2 or buf[pos + stride] != op:
        return 1
    if struct.unpack_from("<Q", buf, pos + stride + 1)[0] != length:
        return 1
    k, window = 0, 16
    while k < n_fit:
        m = min(n_fit - k, window)
        at = pos + k * stride
        ops = np.ndarray((m,), np.uint8, buffer=buf, offset=at, strides=(stride,))
        lens = np.ndarray((m,), "<u8", buffer=buf, offset=at + 1, strides=(stride,))
        ok = (ops == op) & (lens == length)
        if not ok.all():
            return k + int(np.argmin(ok))
        k += m
        window *= 8
    return k


def _walk(
    buf: bytes,
    state: _State,
    emit: Callable[[Batch], None],
    problems: Problems,
    where: str,
    verified: bool,
) -> None:
    """Cut the records of a decompressed chunk (or of re-serialised loose messages) into
    batches. Schema and channel records update ``state``; others are skipped."""
    arr = np.frombuffer(buf, dtype=np.uint8)
    end = len(buf)
    pos = 0
    stats = state.stats
    loose: dict[int, tuple[list[int], list[int], list[bytes]]] = {}
    while pos < end:
        if end - pos < 9:
            problems.add("records end mid-header; rest of chunk skipped", where)
            break
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        rec_end = pos + 9 + length
        if rec_end > end:
            problems.add("a record overruns its chunk; rest of chunk skipped", where)
            break
        if op == _OP_MESSAGE:
            if length < 22:
                problems.add("message record too short; rest of chunk skipped", where)
                break
            stride = 9 + length
            k = _run_length(buf, pos, end, stride, length)
            if k >= 2:
                _emit_run(buf, arr, pos, k, stride, state, emit, problems, where, verified)
            else:
                (cid,) = struct.unpack_from("<H", buf, pos + 9)
                stats.n_messages += 1
                if state.selected.get(cid):
                    (lt,) = struct.unpack_from("<Q", buf, pos + 15)
                    slot = loose.setdefault(cid, ([], [], []))
                    slot[0].append(stats.n_messages)
                    slot[1].append(lt)
                    slot[2].append(buf[pos + 31 : rec_end])
                elif cid not in stats.channels:
                    problems.add(
                        f"message on unknown channel id {cid}; skipped",
                        f"message {stats.n_messages}",
                    )
                k = 1
            pos += k * stride
            continue
        if op == _OP_SCHEMA:
            state.add_schema(*_schema_from(buf, pos + 9, rec_end))
        elif op == _OP_CHANNEL:
            _flush_loose(loose, state, emit, verified)
            state.add_channel(*_channel_from(buf, pos + 9, rec_end))
        else:  # a record skipped here (padding, unknown opcode): skip its whole run at once
            pos += _run_length(buf, pos, end, 9 + length, length, op) * (9 + length)
            continue
        pos = rec_end
    _flush_loose(loose, state, emit, verified)


def _flush_loose(
    loose: dict[int, tuple[list[int], list[int], list[bytes]]],
    state: _State,
    emit: Callable[[Batch], None],
    verified: bool,
) -> None:
    for cid, (nos, lts, blobs) in loose.items():
        emit(
            Batch(
                state.stats.channels[cid],
                np.asarray(nos, dtype=np.int64),
                np.asarray(lts, dtype=np.uint64),
                None,
                blobs,
                verified,
            )
        )
    loose.clear()


def _emit_run(
    buf: bytes,
    arr: np.ndarray,
    pos: int,
    k: int,
    stride: int,
    state: _State,
    emit: Callable[[Batch], None],
    problems: Problems,
    where: str,
    verified: bool,
) -> None:
    stats = state.stats
    cids = np.ndarray((k,), "<u2", buffer=buf, offset=pos + 9, strides=(stride,))
    lts = np.ndarray((k,), "<u8", buffer=buf, offset=pos + 15, strides=(stride,))
    width = stride - 31
    data = np.ndarray((k, width), np.uint8, buffer=buf, offset=pos + 31, strides=(stride, 1))
    nos = np.arange(stats.n_messages + 1, stats.n_messages + 1 + k, dtype=np.int64)
    stats.n_messages += k
    first = int(cids[0])
    if (cids == first).all():
        groups = [(first, None)]
    else:
        groups = [(int(c), cids == c) for c in np.unique(cids)]
    for cid, mask in groups:
        if not state.selected.get(cid):
            if cid not in stats.channels:
                n_bad = k if mask is None else int(mask.sum())
                first_no = int(nos[0] if mask is None else nos[mask][0])
                problems.add(
                    f"message on unknown channel id {cid}; skipped", f"message {first_no}", n_bad
                )
            continue
        if mask is None:
            emit(Batch(stats.channels[cid], nos, lts.astype(np.uint64), data, None, verified))
        else:
            emit(
                Batch(
                    stats.channels[cid],
                    nos[mask],
                    lts[mask].astype(np.uint64),
                    data[mask],
                    None,
                    verified,
                )
            )


#: The top-level records :func:`stream_batches` uses; every other record is skipped unread.
_TOP_LEVEL = {3: "Schema", 4: "Channel", 5: "Message", 6: "Chunk", 0x0F: "DataEnd", 2: "Footer"}
#: Bytes looked at, at once, when skipping a run of empty records (padding).
_PADDING_BLOCK = 1 << 20


class _CrcFile:
    """Reads a file front to back, keeping the CRC-32 of every byte read (the data section
    CRC of DataEnd covers the file from its magic to the DataEnd record)."""

    def __init__(self, f, size: int) -> None:
        self.f, self.size, self.pos, self.crc = f, size, 0, 0

    def read(self, n: int) -> bytes:
        from mcap.exceptions import EndOfFile

        if n > self.size - self.pos:  # never allocate past the end of the file
            raise EndOfFile("file ends mid-record")
        data = self.f.read(n)
        if len(data) < n:  # pragma: no cover - the file shrank while being read
            raise EndOfFile("file ends mid-record")
        self.crc = zlib.crc32(data, self.crc)
        self.pos += n
        return data

    def skip(self, n: int) -> None:
        """Skip ``n`` bytes (an attachment, an index), reading them in blocks for the CRC."""
        from mcap.exceptions import EndOfFile

        if n > self.size - self.pos:
            raise EndOfFile("file ends mid-record")
        while n > 0:
            n -= len(self.read(min(n, _PADDING_BLOCK)))

    def skip_padding(self, head: bytes) -> None:
        """After an empty record ``head`` (9 bytes), skip the run of identical empty records
        that follows it in blocks, with numpy: a megabyte of zero bytes costs no Python loop
        per record."""
        pattern = np.frombuffer(head, np.uint8)
        while self.pos < self.size:
            block = self.f.read(min(_PADDING_BLOCK, self.size - self.pos) // 9 * 9)
            if not block:
                return
            rows = np.frombuffer(block, np.uint8).reshape(-1, 9)
            same = (rows == pattern).all(axis=1)
            k = len(same) if same.all() else int(np.argmin(same))
            self.crc = zlib.crc32(block[: 9 * k], self.crc)
            self.pos += 9 * k
            if k < len(same):
                self.f.seek(self.pos)
                return


def _records(f, size: int):
    """The top-level records of an MCAP file (after its magic), as mcap's record objects:
    Schema, Channel, Message, Chunk (compressed, unparsed), DataEnd (its CRC checked) and
    Footer; anything else is skipped unread, runs of padding in bulk. Damage raises mcap's
    exceptions (EndOfFile, CRCValidationError with the DataEnd record), as its
    StreamReader does, but no record may claim more bytes than the file has."""
    import io

    from mcap import records as mcap_records
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import InvalidMagic
    from mcap.stream_reader import CRCValidationError

    src = _CrcFile(f, size)
    src.read(8)
    while True:
        crc_before = src.crc
        head = src.read(9)
        op = head[0]
        (length,) = struct.unpack_from("<Q", head, 1)
        if op not in _TOP_LEVEL:
            if length == 0:
                src.skip_padding(head)
            else:
                src.skip(length)
            continue
        body = ReadDataStream(io.BytesIO(src.read(length)))
        cls = getattr(mcap_records, _TOP_LEVEL[op])
        rec = cls.read(body, length) if op == _OP_MESSAGE else cls.read(body)
        if op == 0x0F and rec.data_section_crc not in (0, crc_before):
            raise CRCValidationError(expected=rec.data_section_crc, actual=crc_before, record=rec)
        yield rec
        if op == 2:
            magic = src.read(8)
            if magic != MCAP_MAGIC:  # pragma: no cover - rare: damage after the footer
                raise InvalidMagic(magic)
            return


def stream_batches(
    path: Path,
    select: Callable[[ChannelInfo], bool],
    emit: Callable[[Batch], None],
    problems: Problems,
    *,
    stats: McapStats | None = None,
    max_chunk_bytes: int = IngestConfig.max_chunk_bytes,
) -> McapStats:
    """Read ``path`` front to back and call ``emit`` with every batch of selected messages.

    Parameters
    ----------
    path : Path
        An MCAP file.
    select : callable
        ``select(channel) -> bool``: whether the messages of a channel are wanted.
    emit : callable
        Receives each :class:`Batch` (its ``data`` view is only valid during the call).
    problems : Problems
        Damage found (truncation, CRC failures, bad records) is added here.
    stats : McapStats, optional
        Filled in place as reading goes (useful when ``emit`` stops the reading by raising).
    max_chunk_bytes : int
        Chunks declaring more uncompressed bytes are skipped (``ingest.max_chunk_bytes``).

    Returns
    -------
    McapStats

    Raises
    ------
    ReaderError
        The file cannot be opened or does not start with the MCAP magic.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
    from mcap.stream_reader import CRCValidationError

    state = _State(select)
    if stats is not None:
        state.stats = stats
    stats = state.stats
    try:
        f = open(path, "rb", buffering=1 << 20)  # noqa: SIM115 - closed below
    except OSError as exc:
        raise ReaderError(f"{path}: cannot open ({exc.strerror})") from None
    with f:
        if f.read(8) != MCAP_MAGIC:
            raise ReaderError(f"{path}: not an MCAP file (bad magic)")
        f.seek(0)
        records = _records(f, os.fstat(f.fileno()).st_size)
        loose = bytearray()
        saw_footer = False
        saw_loose = False
        n_chunk = 0
        while True:
            try:
                rec = next(records)
            except StopIteration:
                break
            except CRCValidationError as exc:
                if isinstance(exc.record, DataEnd):
                    if saw_loose:
                        stats.unverified_corrupt = True
                        problems.add(
                            "data section CRC mismatch: messages outside chunks cannot be "
                            "trusted and were dropped",
                            "DataEnd record",
                        )
                    # Chunked data was checked chunk by chunk; keep reading to the footer.
                    continue
                raise  # pragma: no cover - only chunks and DataEnd carry CRCs here
            except (
                McapError,
                struct.error,
                ValueError,
                UnicodeDecodeError,
                EOFError,
                MemoryError,
                OverflowError,
            ) as exc:
                if not saw_footer:
                    stats.truncated = True
                    detail = type(exc).__name__ if not str(exc) else str(exc)
                    if type(exc).__name__ in ("EndOfFile",):
                        detail = "file ends mid-record"
                    problems.add(
                        f"file is truncated or damaged ({' '.join(detail.split())[:100]}); "
                        "read up to there",
                        "",
                    )
                break
            if isinstance(rec, Chunk):
                n_chunk += 1
                where = f"chunk {n_chunk} (log time {rec.message_start_time} ns)"
                if len(loose):
                    _walk(bytes(loose), state, emit, problems, "unchunked messages", False)
                    loose.clear()
                size = rec.uncompressed_size
                if size > max_chunk_bytes:
                    problems.add(
                        f"declares {size} uncompressed bytes, more than ingest.max_chunk_bytes "
                        f"({max_chunk_bytes}); chunk skipped",
                        where,
                    )
                    continue
                try:
                    buf = _decompress(rec.compression, rec.data, size)
                except _ChunkTooLargeError as exc:
                    problems.add(
                        f"declares {size} uncompressed bytes but {exc} (a decompression bomb "
                        "or corrupt size); chunk skipped",
                        where,
                    )
                    continue
                except ValueError as exc:
                    if "unknown chunk compression" in str(exc):
                        problems.add(f"{exc}; chunk skipped", where)
                    else:
                        problems.add("does not decompress; chunk skipped", where)
                    continue
                except Exception:
                    problems.add("does not decompress; chunk skipped", where)
                    continue
                if len(buf) != size:
                    problems.add(
                        f"decompresses to {len(buf)} bytes, not {size}; chunk skipped", where
                    )
                    continue
                if rec.uncompressed_crc != 0 and zlib.crc32(buf) != rec.uncompressed_crc:
                    problems.add("CRC mismatch (corrupted bytes); chunk skipped", where)
                    continue
                try:
                    _walk(buf, state, emit, problems, where, True)
                except (ValueError, struct.error, UnicodeDecodeError):
                    problems.add("malformed record; rest of chunk skipped", where)
            elif isinstance(rec, Schema):
                state.add_schema(rec.id, rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if len(loose):
                    _walk(bytes(loose), state, emit, problems, "unchunked messages", False)
                    loose.clear()
                state.add_channel(rec.id, rec.schema_id, rec.topic, rec.message_encoding)
            elif isinstance(rec, Message):
                saw_loose = True
                loose += struct.pack(
                    "<BQHIQQ",
                    _OP_MESSAGE,
                    22 + len(rec.data),
                    rec.channel_id,
                    rec.sequence,
                    rec.log_time,
                    rec.publish_time,
                )
                loose += rec.data
                if len(loose) >= _LOOSE_BATCH_BYTES:
                    _walk(bytes(loose), state, emit, problems, "unchunked messages", False)
                    loose.clear()
            elif isinstance(rec, Footer):
                saw_footer = True
        if len(loose):
            _walk(bytes(loose), state, emit, problems, "unchunked messages", False)
    return stats


#: A summary section larger than this is not read for sniffing (mcap's reader walks it a
#: record at a time; a hostile footer may point it at a gigabyte of padding).
_MAX_SUMMARY_BYTES = 64 << 20


def _small_summary(f) -> bool:
    """Whether the footer of an MCAP file points to a summary section of sane size."""
    size = os.fstat(f.fileno()).st_size
    if size < 8 + 29 + 8:
        return False
    f.seek(size - 8 - 29)
    footer = f.read(29)
    f.seek(0)
    if footer[0] != 0x02:
        return False
    (start,) = struct.unpack_from("<Q", footer, 9)
    return 0 < start <= size and size - start <= _MAX_SUMMARY_BYTES


def scan_channels(path: Path, *, max_chunks: int = 4) -> list[ChannelInfo]:
    """The channels of an MCAP file, for choosing a backend: from the summary section when
    there is one, else from the records before the first ``max_chunks`` chunks' end (channels
    precede their messages). Damage is ignored here; the backend reports it."""
    try:
        from mcap.reader import SeekingReader

        with open(path, "rb") as f:
            summary = SeekingReader(f).get_summary() if _small_summary(f) else None
        if summary is not None and summary.channels:
            out = []
            for ch in summary.channels.values():
                sc = summary.schemas.get(ch.schema_id)
                out.append(
                    ChannelInfo(
                        ch.id,
                        ch.topic,
                        ch.message_encoding,
                        sc.name if sc else "",
                        sc.encoding if sc else "",
                        sc.data if sc else b"",
                    )
                )
            return out
    except Exception:
        pass
    stats = McapStats()
    count = [0]

    class _StopError(Exception):
        """Raised by the callback to end the scan early."""

    def on_batch(batch: Batch) -> None:
        count[0] += 1
        if count[0] >= max_chunks:
            raise _StopError

    with contextlib.suppress(_StopError, ReaderError):
        stream_batches(path, lambda ch: True, on_batch, Problems(), stats=stats)
    return list(stats.channels.values())


def describe_channels(path: Path) -> str:
    """``channels: /a (schema, enc/enc), ...`` or ``no channels`` for an error message."""
    chans = scan_channels(path)
    if not chans:
        return "no channels"
    text = ", ".join(c.describe() for c in chans[:6])
    return f"channels: {text}{', ...' if len(chans) > 6 else ''}"
