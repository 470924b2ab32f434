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


def warn_stderr(line: str) -> None:
    """The default destination of a command's one-line warnings and notes: stderr."""
    sys.stderr.write(f"softcontact: {line}\n")
    sys.stderr.flush()
