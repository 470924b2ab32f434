"""A bounded buffer of one finger's recent samples: raw and causally conditioned columns.

Samples are appended at the end and dropped from the front (everything before the closing
being estimated); absolute sample indices stay valid across drops. Storage doubles when
full and is compacted when half of it is dropped samples, so appending is amortised O(1)
and memory follows what is kept, not what was seen.
"""

from __future__ import annotations

import numpy as np

__all__ = ["COLUMNS", "SampleBuffer"]

#: Raw time, current and motor angle; causal θ_a, T_a and direction.
COLUMNS = ("t", "cur", "phi", "th", "ta", "dir")


class SampleBuffer:
    """Columns :data:`COLUMNS` of the samples ``[start, stop)`` of a stream."""

    def __init__(self, capacity: int = 4096) -> None:
        self._data = np.empty((len(COLUMNS), capacity))
        self._lo = 0  # row of sample `start` in storage
        self._hi = 0
        self.start = 0  # absolute index of the first kept sample

    @property
    def stop(self) -> int:
        return self.start + self._hi - self._lo

    def __len__(self) -> int:
        return self._hi - self._lo

    def append(self, rows: np.ndarray) -> None:
        """Append samples: ``rows`` of shape (len(COLUMNS), k)."""
        k = rows.shape[1]
        if self._hi + k > self._data.shape[1]:
            self._grow(k)
        self._data[:, self._hi : self._hi + k] = rows
        self._hi += k

    def append1(self, t: float, cur: float, phi: float) -> None:
        """Append one sample's raw columns (its conditioned ones follow by :meth:`set`)."""
        if self._hi >= self._data.shape[1]:
            self._grow(1)
        d, j = self._data, self._hi
        d[0, j] = t
        d[1, j] = cur
        d[2, j] = phi
        self._hi = j + 1

    def _grow(self, k: int) -> None:
        kept = self._data[:, self._lo : self._hi]
        cap = max(2 * (kept.shape[1] + k), 4096)
        data = np.empty((len(COLUMNS), cap))
        data[:, : kept.shape[1]] = kept
        self._data, self._hi, self._lo = data, kept.shape[1], 0

    def set(self, index: int, th: float, ta: float, direction: float) -> None:
        """The conditioned columns of sample ``index`` (absolute)."""
        j = self._lo + index - self.start
        self._data[3, j] = th
        self._data[4, j] = ta
        self._data[5, j] = direction

    def view(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Column ``name`` of the absolute samples ``[lo, hi)`` (a view: copy to keep)."""
        i = COLUMNS.index(name)
        a = self._lo + lo - self.start
        return self._data[i, a : a + hi - lo]

    def drop_before(self, index: int) -> None:
        """Forget the samples before absolute ``index``."""
        n = min(max(index - self.start, 0), len(self))
        self._lo += n
        self.start += n
        if self._lo > self._data.shape[1] // 2:
            kept = self._data[:, self._lo : self._hi].copy()
            self._data[:, : kept.shape[1]] = kept
            self._hi, self._lo = kept.shape[1], 0
