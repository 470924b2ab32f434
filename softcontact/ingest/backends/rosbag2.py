"""rosbag2 recordings (docs/formats.md: rosbag2) → the canonical table, one log per bag.

A rosbag2 recording is a folder holding ``metadata.yaml`` and its storage files
(``relative_file_paths``, in recording order; ``ros2 bag record --max-bag-size`` splits a
recording into several). The folder, or its ``metadata.yaml`` given by name, is one log whose
id is the folder's name; its files are read in the order the metadata lists them, each with
the JointState MCAP reader (:mod:`.mcap_ros2`, so with its bounded decompression, CRC
checks and bulk decoding), and joined into one table. A problem is named by its file and
that file's message number; the rows' message numbers go on from one file to the next.

Compression as rosbag2 writes it (``compression_format: zstd``):

* ``compression_mode: file``: each storage file is one zstd stream (``*.mcap.zstd``); it is
  inflated to a temporary file, never past :data:`MAX_INFLATE_RATIO` times its size;
* ``compression_mode: message``: each message's payload is a zstd frame, inflated before
  decoding, never past ``ingest.max_chunk_bytes``.

Only the ``mcap`` storage is read; a ``sqlite3`` bag fails with a message saying how to
convert it (``ros2 bag convert``).
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from softcontact.errors import ReaderError
from softcontact.ingest.backends import Backend, ReadResult

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = ["BACKEND", "METADATA", "BagInfo", "bag_info", "bag_root", "bag_sha256", "log_id_of"]

METADATA = "metadata.yaml"
#: A file-compressed storage file is never inflated to more than this many times its size.
MAX_INFLATE_RATIO = 1000


def bag_root(path: Path) -> Path | None:
    """The bag folder ``path`` names (the folder holding ``metadata.yaml``, or that file
    itself), or None when it is not a rosbag2 recording."""
    path = Path(path)
    if path.name == METADATA and path.is_file():
        return path.parent
    if path.is_dir() and (path / METADATA).is_file():
        return path
    return None


def log_id_of(path: Path) -> str:
    """A log's id: a rosbag2 folder's name, else the file name without its extension."""
    path = Path(path)
    root = bag_root(path)
    return root.name if root is not None else path.stem


@dataclass(frozen=True)
class BagInfo:
    """What ``metadata.yaml`` says: the storage files in order and how they are stored."""

    root: Path
    files: tuple[Path, ...]
    storage: str
    compression_mode: str  # "" (none), "file" or "message"
    compression_format: str
    topics: tuple[str, ...] = ()


def _metadata(root: Path) -> dict[str, Any]:
    import yaml

    meta = root / METADATA
    try:
        data = yaml.safe_load(meta.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ReaderError(f"{meta}: cannot read ({exc.strerror})") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = " ".join(str(exc).split())[:120]
        raise ReaderError(f"{meta}: not valid YAML ({first})") from None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise ReaderError(f"{meta}: no rosbag2_bagfile_information; not a rosbag2 metadata file")
    return info


def bag_info(root: Path) -> BagInfo:
    """Parse a bag's ``metadata.yaml``. Raises ReaderError naming the file and the fault."""
    meta = root / METADATA
    info = _metadata(root)
    rel = info.get("relative_file_paths")
    if not isinstance(rel, list) or not rel or not all(isinstance(r, str) for r in rel):
        raise ReaderError(f"{meta}: relative_file_paths: must list the bag's storage files")
    files = []
    for r in rel:
        f = root / r
        if Path(r).is_absolute() or ".." in Path(r).parts:
            raise ReaderError(f"{meta}: relative_file_paths: {r!r} is outside the bag folder")
        if not f.is_file():
            raise ReaderError(f"{meta}: relative_file_paths: {r!r} is missing from {root}")
        files.append(f)
    mode = str(info.get("compression_mode") or "").lower()
    fmt = str(info.get("compression_format") or "").lower()
    if mode not in ("", "none", "file", "message"):
        raise ReaderError(f"{meta}: compression_mode: unknown mode {mode!r}")
    if mode in ("file", "message") and fmt != "zstd":
        raise ReaderError(f"{meta}: compression_format: {fmt!r} is not read (only zstd)")
    topics = tuple(
        str(t.get("topic_metadata", {}).get("name", ""))
        for t in info.get("topics_with_message_count") or []
        if isinstance(t, dict)
    )
    storage = str(info.get("storage_identifier") or "mcap")
    return BagInfo(root, tuple(files), storage, "" if mode == "none" else mode, fmt, topics)


def bag_sha256(root: Path) -> str:
    """sha256 over ``metadata.yaml`` and every file of the bag folder (sorted by name)."""
    h = hashlib.sha256()
    for f in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        h.update(str(f.relative_to(root)).encode("utf-8") + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(1 << 20):
                h.update(block)
    return h.hexdigest()


def _inflate_file(src: Path, dest: Path) -> None:
    """One zstd-compressed storage file into ``dest``, bounded by :data:`MAX_INFLATE_RATIO`."""
    import zstandard

    limit = MAX_INFLATE_RATIO * max(src.stat().st_size, 1) + (1 << 20)
    written = 0
    try:
        with (
            open(src, "rb") as fin,
            zstandard.ZstdDecompressor().stream_reader(fin, read_across_frames=True) as r,
            open(dest, "wb") as out,
        ):
            while block := r.read(1 << 20):
                written += len(block)
                if written > limit:
                    raise ReaderError(
                        f"{src}: inflates to over {MAX_INFLATE_RATIO}× its size; not read"
                    )
                out.write(block)
    except zstandard.ZstdError as exc:
        raise ReaderError(f"{src}: not a zstd file ({exc}); not read") from None


def _read_part(path: Path, cfg: PipelineConfig, log_id: str, mode: str) -> ReadResult:
    from softcontact.ingest.backends.mcap_ros2 import read_mcap_ros2_log

    return read_mcap_ros2_log(path, cfg, log_id, message_zstd=mode == "message")


def read_rosbag2_log(path: Path, cfg: PipelineConfig, log_id: str) -> ReadResult:
    """Read a whole rosbag2 recording (its folder or its ``metadata.yaml``) as one log.

    Raises
    ------
    ReaderError
        Bad metadata, an unsupported storage or compression, or no file readable.
    """
    root = bag_root(path)
    if root is None:
        raise ReaderError(f"{path}: not a rosbag2 folder (no {METADATA})")
    info = bag_info(root)
    if info.storage != "mcap":
        raise ReaderError(
            f"{root / METADATA}: storage {info.storage!r} is not read; convert the bag to mcap "
            "(ros2 bag convert, storage_id: mcap)"
        )
    reads: list[tuple[str, ReadResult]] = []
    problems: list[str] = []
    with tempfile.TemporaryDirectory(prefix="softcontact-bag-") as tmp:
        for k, f in enumerate(info.files):
            src = Path(tmp) / f"part-{k}.mcap" if info.compression_mode == "file" else f
            try:
                if src != f:
                    _inflate_file(f, src)
                reads.append((f.name, _read_part(src, cfg, log_id, info.compression_mode)))
            except ReaderError as exc:
                msg = str(exc).replace(str(src), str(f)).removeprefix(f"{f}: ")
                problems.append(f"{f.name}: {msg}")
            finally:
                if src != f:
                    src.unlink(missing_ok=True)
    if not reads:
        raise ReaderError(f"{root}: no file of the bag is readable ({'; '.join(problems)})")
    return _joined(reads, problems)


def _joined(reads: list[tuple[str, ReadResult]], problems: list[str]) -> ReadResult:
    """The reads of a bag's files as one: tables in file order, message numbers going on
    from file to file, every file's problems named by its file."""
    offset = 0
    indices = []
    for name, r in reads:
        idx = r.index()
        indices.append(idx + offset)
        offset += int(idx.max()) if len(idx) else 0
        problems.extend(f"{name}: {p}" for p in r.problems)
    first = reads[0][1]
    table = pa.concat_tables([r.table for _, r in reads])
    return replace(
        first,
        table=table,
        source_index=np.concatenate(indices),
        format="rosbag2",
        problems=tuple(problems),
    )


def _sniff(path: Path, head: bytes) -> bool:
    return bag_root(path) is not None


BACKEND = Backend(name="rosbag2", sniff=_sniff, read=read_rosbag2_log)
