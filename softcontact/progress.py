"""Progress display on stderr (rich), or nothing.

Stages report progress through a :class:`Progress` so that ``softcontact run`` can show one
display across ingest, estimate and report, and library callers can pass :data:`NULL`.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

__all__ = ["NULL", "Progress", "RichProgress"]

T = TypeVar("T")


class Progress:
    """No-op progress: the base class and the quiet default."""

    def track(self, items: Iterable[T], *, total: int | None, description: str) -> Iterator[T]:
        yield from items

    def close(self) -> None:
        pass

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


NULL = Progress()


class RichProgress(Progress):
    """A rich progress bar on stderr, shown only when stderr is a terminal (or forced)."""

    def __init__(self, *, force: bool = False) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TextColumn,
            TimeElapsedColumn,
        )
        from rich.progress import Progress as RichBar

        from softcontact.results import verbosity

        self._enabled = force or (sys.stderr.isatty() and verbosity() >= 0)
        self._rp = (
            RichBar(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=False,
            )
            if self._enabled
            else None
        )
        if self._rp is not None:
            self._rp.start()

    def track(self, items: Iterable[T], *, total: int | None, description: str) -> Iterator[T]:
        if self._rp is None:
            yield from items
            return
        task = self._rp.add_task(description, total=total)
        for item in items:
            yield item
            self._rp.advance(task)

    def close(self) -> None:
        if self._rp is not None:
            self._rp.stop()
            self._rp = None
