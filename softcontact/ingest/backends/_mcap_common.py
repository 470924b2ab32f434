"""What the MCAP backends share after decoding: per-finger parts → the canonical table.

Decoders append numpy parts per finger as batches arrive (:class:`FingerParts`);
:func:`finish_mcap` drops parts that failed the data-section CRC, orders each finger's samples
by log time (as mcap's own reader does), and assembles the canonical table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from softcontact.errors import ReaderError
from softcontact.ingest.backends import Problems, ReadResult, canonical_table
from softcontact.ingest.backends._mcap import McapStats

__all__ = ["FingerParts", "finish_mcap"]


@dataclass
class FingerParts:
    """Decoded samples of one finger, as lists of numpy parts (one per batch)."""

    t_s: list[np.ndarray] = field(default_factory=list)
    current_a: list[np.ndarray] = field(default_factory=list)
    position_rad: list[np.ndarray] = field(default_factory=list)
    msg_no: list[np.ndarray] = field(default_factory=list)
    log_time_ns: list[np.ndarray] = field(default_factory=list)
    verified: list[bool] = field(default_factory=list)

    def append(
        self,
        t_s: np.ndarray,
        current_a: np.ndarray,
        position_rad: np.ndarray,
        msg_no: np.ndarray,
        log_time_ns: np.ndarray,
        verified: bool,
    ) -> None:
        """Add one batch's samples (copied: inputs may be views of a chunk)."""
        self.t_s.append(np.array(t_s, dtype=np.float64))
        self.current_a.append(np.array(current_a, dtype=np.float64))
        self.position_rad.append(np.array(position_rad, dtype=np.float64))
        self.msg_no.append(np.array(msg_no, dtype=np.int64))
        self.log_time_ns.append(np.array(log_time_ns, dtype=np.uint64))
        self.verified.append(verified)

    def drop_unverified(self) -> int:
        """Remove parts read outside chunks; returns how many samples were removed."""
        keep = [i for i, v in enumerate(self.verified) if v]
        dropped = sum(len(self.t_s[i]) for i in range(len(self.t_s)) if i not in keep)
        for name in ("t_s", "current_a", "position_rad", "msg_no", "log_time_ns", "verified"):
            items = getattr(self, name)
            setattr(self, name, [items[i] for i in keep])
        return dropped


def _cat(parts: list[np.ndarray], dtype: type) -> np.ndarray:
    if not parts:
        return np.zeros(0, dtype=dtype)
    out = parts[0] if len(parts) == 1 else np.concatenate(parts)
    parts.clear()  # free the parts as soon as they are joined
    return out


def finish_mcap(
    path: Path,
    log_id: str,
    parts: dict[str, FingerParts],
    problems: Problems,
    stats: McapStats,
    fmt: str,
    period_rad: float = 0.0,
) -> ReadResult:
    """Assemble the canonical table of an MCAP log from its decoded per-finger parts.

    Raises
    ------
    ReaderError
        Nothing was read (the message lists what went wrong).
    """
    if stats.unverified_corrupt:
        for fp in parts.values():
            fp.drop_unverified()
    names = [n for n, fp in parts.items() if sum(len(a) for a in fp.t_s) > 0]
    if not names:
        detail = "; ".join(problems.lines()) or f"{stats.n_messages} messages, none usable"
        raise ReaderError(f"{path}: no samples read ({detail})")
    cols: dict[str, list[np.ndarray]] = {"t": [], "i": [], "p": [], "no": [], "f": []}
    for k, name in enumerate(names):
        fp = parts[name]
        lt = _cat(fp.log_time_ns, np.uint64)
        t, cur, pos, no = (
            _cat(fp.t_s, np.float64),
            _cat(fp.current_a, np.float64),
            _cat(fp.position_rad, np.float64),
            _cat(fp.msg_no, np.int64),
        )
        if len(lt) > 1 and not bool(np.all(lt[1:] >= lt[:-1])):
            order = np.argsort(lt, kind="stable")
            t, cur, pos, no = t[order], cur[order], pos[order], no[order]
        del lt
        cols["t"].append(t)
        cols["i"].append(cur)
        cols["p"].append(pos)
        cols["no"].append(no)
        if len(names) > 1:
            cols["f"].append(np.full(len(t), k, dtype=np.int32))
    table = canonical_table(
        log_id,
        names,
        _cat(cols["f"], np.int32) if len(names) > 1 else None,
        _cat(cols["t"], np.float64),
        _cat(cols["i"], np.float64),
        _cat(cols["p"], np.float64),
    )
    no = _cat(cols["no"], np.int64)
    return ReadResult(table, no, "message", fmt, problems.lines(), period_rad)
