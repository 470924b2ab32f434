"""Reader backends: every motor-log format of docs/formats.md behind one small interface.

Each backend module (:mod:`.csv_`, :mod:`.mcap_ros2`, :mod:`.mcap_json`) exposes one
:class:`Backend` instance named ``BACKEND`` whose ``read(path, cfg, log_id=...)`` returns a
:class:`ReadResult` holding the canonical table :data:`softcontact.schema.CANONICAL`
(``log_id, finger, t_s, current_a, motor_position_rad``; SI units, motor side) — so that
nothing downstream knows which reader ran. Units and names are converted here, from the
pipeline file (``[ingest.csv]``, ``[ingest.mcap]``); signal conditioning is not
(:mod:`softcontact.signal.actuation`).

A backend raises :class:`~softcontact.errors.ReaderError` when nothing usable can be read,
with a one-line message naming the file, the row or record, and the fault. When only part of
a file is usable (a truncated MCAP, a chunk failing its CRC, messages with missing fields),
it returns what it could read and lists what it skipped in ``ReadResult.problems``: the log's
status then becomes ``partial``.

Adding a format touches one new module and :data:`BACKENDS`.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from softcontact.schema import CANONICAL

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = [
    "MCAP_MAGIC",
    "Backend",
    "Problems",
    "ReadResult",
    "all_backends",
    "backend_for",
    "canonical_table",
    "repeat_string",
    "special_kind",
    "wrap_period_rad",
]

#: The 8 bytes every MCAP file starts with.
MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class ReadResult:
    """What a backend read from one log.

    Attributes
    ----------
    table : pyarrow.Table
        Schema :data:`~softcontact.schema.CANONICAL`, one row per sample and finger, in the
        order the samples were recorded (MCAP: by log time).
    source_index : numpy.ndarray of int64, shape (n,), or a callable returning one
        Where each row came from, to name it in messages: the physical line of a CSV file
        or the 1-based message number of an MCAP file (all channels, in file order). A
        callable is evaluated only when a message needs it (see :meth:`index`).
    unit : str
        ``"line"`` or ``"message"``: the noun for ``source_index``.
    format : str
        ``csv``, ``mcap-ros2`` or ``mcap-json`` (the ``format`` column of logs.parquet).
    problems : tuple of str
        ``"<where>: <what>"`` phrases for parts of the file that were skipped; empty when the
        whole file was read.
    position_period_rad : float
        The motor-side angle (rad) at which the position sensor wraps (0: it does not);
        each finger's position is unwrapped after validation.
    single_finger : str or None
        The finger id of every row when the reader knows the log holds one finger (a CSV
        file without a finger column): the rows are then not grouped by finger again.
    """

    table: pa.Table
    source_index: np.ndarray | Callable[[], np.ndarray]
    unit: str
    format: str
    problems: tuple[str, ...] = ()
    position_period_rad: float = 0.0
    single_finger: str | None = None

    def index(self) -> np.ndarray:
        """``source_index`` as an array (computing it if it is lazy)."""
        src = self.source_index
        return src() if callable(src) else src


@dataclass(frozen=True)
class Backend:
    """One log format: a name, a test for whether it reads a file, and the reader itself."""

    #: The ``format`` value of logs.parquet.
    name: str
    #: ``sniff(path, head)`` → True when this backend reads the file (``head``: its first
    #: bytes, up to 64 KiB). May open the file (the MCAP backends look at channel schemas).
    sniff: Callable[[Path, bytes], bool]
    #: ``read(path, cfg, log_id)`` → :class:`ReadResult`, or raises ReaderError.
    read: Callable[[Path, PipelineConfig, str], ReadResult]


@dataclass
class Problems:
    """Collects skipped parts of a file, one entry per kind with its first place and a count.

    ``add("missing effort", "message 17")`` twice renders as
    ``"message 17: missing effort (2 messages)"``.
    """

    unit: str = "message"
    _items: dict[str, list] = field(default_factory=dict)

    def add(self, what: str, where: str, count: int = 1) -> None:
        """Record ``count`` occurrences of fault ``what``, first seen at ``where``."""
        if count <= 0:
            return
        item = self._items.get(what)
        if item is None:
            self._items[what] = [where, count]
        else:
            item[1] += count

    def __bool__(self) -> bool:
        return bool(self._items)

    def lines(self) -> tuple[str, ...]:
        """The problems as ``"<first where>: <what> (<count> <unit>s)"`` phrases."""
        out = []
        for what, (where, count) in self._items.items():
            tail = f" ({count} {self.unit}s)" if count > 1 else ""
            out.append(f"{where}: {what}{tail}" if where else f"{what}{tail}")
        return tuple(out)


def wrap_period_rad(wrap_counts: float, cfg: PipelineConfig, side: str) -> float:
    """The motor-side angle (rad) of ``wrap_counts`` encoder counts (0: no wrap), with
    ``actuator.counts_per_rev`` counts per revolution of the shaft on ``side``."""
    if wrap_counts <= 0:
        return 0.0
    gain = cfg.actuator.gear_ratio if side == "output" else 1.0
    return float(wrap_counts * 2.0 * np.pi / cfg.actuator.counts_per_rev * gain)


def repeat_string(value: str, n: int) -> pa.Array:
    """A pyarrow string array of ``n`` copies of ``value``, built without Python objects."""
    raw = value.encode("utf-8")
    offsets = (np.arange(n + 1, dtype=np.int64) * len(raw)).astype(np.int32, copy=False)
    if len(raw) * n >= 2**31:
        return pa.array(np.full(n, value, dtype=object), type=pa.string())  # pragma: no cover
    data = np.frombuffer(raw * n, dtype=np.uint8) if n and raw else np.zeros(0, np.uint8)
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(data))


def canonical_table(
    log_id: str,
    finger_names: list[str],
    finger_index: np.ndarray | None,
    t_s: np.ndarray,
    current_a: np.ndarray,
    motor_position_rad: np.ndarray,
) -> pa.Table:
    """Assemble a :data:`~softcontact.schema.CANONICAL` table from numpy columns.

    Parameters
    ----------
    log_id : str
        The log's id (file name without extension).
    finger_names : list of str
        The distinct finger ids.
    finger_index : numpy.ndarray of int, shape (n,), or None
        Index into ``finger_names`` per row; None when there is one finger.
    t_s, current_a, motor_position_rad : numpy.ndarray of float64, shape (n,)
        Time (s, the log's clock), motor current (A), motor shaft angle (rad).
    """
    n = len(t_s)
    if finger_index is None:
        finger = repeat_string(finger_names[0] if finger_names else "", n)
    else:
        finger = pa.array(finger_names, type=pa.string()).take(
            pa.array(np.asarray(finger_index, dtype=np.int32))
        )
    cols = [
        repeat_string(log_id, n),
        finger,
        pa.array(np.asarray(t_s, dtype=np.float64)),
        pa.array(np.asarray(current_a, dtype=np.float64)),
        pa.array(np.asarray(motor_position_rad, dtype=np.float64)),
    ]
    return pa.Table.from_arrays(cols, schema=CANONICAL)


def backend_for(path: Path) -> Backend:
    """Choose the backend that reads ``path``: a rosbag2 folder (or its ``metadata.yaml``)
    is one recording; a file by its first bytes and, for an MCAP file, by its channels'
    schemas (JointState before MotorSample JSON). Raises ReaderError when the
    file cannot be opened or no backend reads it."""
    from softcontact.errors import ReaderError
    from softcontact.ingest.backends import rosbag2

    if rosbag2.bag_root(path) is not None:
        return rosbag2.BACKEND
    try:
        # Non-blocking: opening a FIFO must not wait for a writer; fstat then refuses it.
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
        with os.fdopen(fd, "rb") as f:
            kind = special_kind(os.fstat(f.fileno()).st_mode)
            if kind:
                raise ReaderError(f"{path}: {kind}, not a regular file; not read")
            head = f.read(65536)
    except OSError as exc:
        raise ReaderError(f"{path}: cannot open ({exc.strerror})") from None
    for backend in all_backends():
        if backend.sniff(path, head):
            return backend
    # The CSV backend takes every file without the MCAP magic: this is an MCAP file.
    from softcontact.ingest.backends._mcap import describe_channels

    raise ReaderError(f"{path}: no usable channel ({describe_channels(path)})")


def special_kind(mode: int) -> str:
    """``""`` for a regular file, else what it is (``a FIFO``, ``a socket``, ...): only regular
    files are read (opening a FIFO blocks, a device never ends)."""
    if stat.S_ISREG(mode):
        return ""
    for test, kind in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISDIR, "a folder"),
    ):
        if test(mode):
            return kind
    return "not a regular file"  # pragma: no cover


def all_backends() -> tuple[Backend, ...]:
    """Every backend, in sniffing order (imported on first use)."""
    from softcontact.ingest.backends import csv_, mcap_json, mcap_ros2

    return (mcap_ros2.BACKEND, mcap_json.BACKEND, csv_.BACKEND)
