"""The events of the online estimator: what became certain at one sample of the stream."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Event"]


@dataclass(frozen=True)
class Event:
    """One event of one finger.

    ``kind`` is ``contact`` (the stiffness jump is confirmed: ``t_s``, ``ta_nmm``,
    ``theta_a_rad`` of the estimated contact instant), ``classified`` (the K_c window is
    complete: the offline estimator's columns of contacts.parquet on the closing so far),
    ``reclassified`` (the finger opened and its opening changed the call: the same
    columns on the closing with its opening, as ``estimate`` gives them) or ``released``
    (the finger opened). ``emitted_at_s`` is the time stamp of the last sample
    seen when the event was emitted; ``sample`` that sample's 0-based index in the finger's
    stream; ``closing`` the 0-based closing of the stream it belongs to.
    """

    kind: str
    finger: str
    closing: int
    emitted_at_s: float
    sample: int
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A flat dict, non-finite floats as None (JSON has no NaN)."""
        out: dict[str, Any] = {
            "event": self.kind,
            "finger": self.finger,
            "closing": self.closing,
            "emitted_at_s": self.emitted_at_s,
            "sample": self.sample,
        }
        for k, v in self.data.items():
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out

    def json(self) -> str:
        """The event as one line of JSON."""
        return json.dumps(self.to_dict(), separators=(",", ":"))
