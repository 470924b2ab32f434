"""What a command returns: an exit code, a machine summary and a human summary.

Every stage's ``run_*`` function returns a :class:`CommandResult`; the CLI prints ``text``
(or ``summary`` as JSON with ``--json``) on stdout and exits with ``exit_code``. Python
callers get the same object, so anything the CLI can do, code can too.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from softcontact.errors import EXIT_FAILED, EXIT_OK, EXIT_PARTIAL

__all__ = ["CommandResult", "exit_code_for", "warn_stderr"]


@dataclass(frozen=True)
class CommandResult:
    exit_code: int
    summary: dict[str, Any] = field(default_factory=dict)
    text: str = ""


def exit_code_for(n_ok: int, n_bad: int) -> int:
    """Ingest's rule: 0 when all inputs were read, 3 when some failed or were partial,
    1 when none was readable."""
    if n_bad == 0:
        return EXIT_OK
    return EXIT_PARTIAL if n_ok > 0 else EXIT_FAILED


#: -1 quiet (errors only), 0 normal, 1 verbose; set once by the CLI's -q / -v.
_VERBOSITY = [0]


def set_verbosity(level: int) -> None:
    """-1: no warnings, notes or progress on stderr; 0: the default; 1: also :func:`note`
    lines of level 1."""
    _VERBOSITY[0] = level


def verbosity() -> int:
    """The level :func:`set_verbosity` set (0 by default)."""
    return _VERBOSITY[0]


def note(line: str, *, level: int = 0) -> None:
    """A one-line note on stderr, shown when the verbosity is at least ``level``."""
    if _VERBOSITY[0] >= level:
        sys.stderr.write(f"softcontact: {line}\n")
        sys.stderr.flush()


def warn_stderr(line: str) -> None:
    """The default destination of a command's one-line warnings and notes: stderr (not
    with -q; the same lines are in the command's tables)."""
    note(line, level=0)
