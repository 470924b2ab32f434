"""The one exception hierarchy of softcontact, and the exit codes the CLI maps it to.

Every error the package raises on purpose derives from :class:`SoftcontactError`; the CLI
catches that family only, prints its one-line message to stderr and exits with its
``exit_code``. Anything else escaping is a bug.

Exit codes (as the mcap CLI): 0 all good, 1 failed, 2 bad usage or configuration,
3 partial (some inputs unreadable; what was readable was processed and reported), 128 + the
signal's number when interrupted (130 SIGINT, 143 SIGTERM).

Hierarchy::

    SoftcontactError            exit 1
    ├── ConfigError             exit 2   pipeline file or option invalid
    ├── UsageError              exit 2   command-line misuse (paths, flags)
    ├── InputError              exit 1   an input file cannot be used
    │   └── ReaderError         exit 1   a motor log cannot be parsed
    ├── ModelError              exit 1   a model quantity is undefined for these arguments
    └── OutputError             exit 1   an output cannot be written

    Interrupted (a BaseException, like KeyboardInterrupt, so that no ``except Exception``
    swallows it): SIGINT or SIGTERM arrived; exit 128 + signal number.
"""

from __future__ import annotations

__all__ = [
    "EXIT_FAILED",
    "EXIT_OK",
    "EXIT_PARTIAL",
    "EXIT_USAGE",
    "ConfigError",
    "InputError",
    "Interrupted",
    "ModelError",
    "OutputError",
    "ReaderError",
    "SoftcontactError",
    "UsageError",
    "check_interrupted",
    "raise_interrupted",
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_PARTIAL = 3


class SoftcontactError(Exception):
    """Base of every error softcontact raises on purpose."""

    exit_code: int = EXIT_FAILED


class ConfigError(SoftcontactError):
    """The pipeline file (or an option that overrides it) is invalid.

    The message names the file and the dotted key, e.g.
    ``pipelines/x.toml: finger.joints[2].stiffness_nmm_per_rad: must be > 0, got -1``.
    """

    exit_code = EXIT_USAGE

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        parts = [p for p in (source, key) if p]
        super().__init__(": ".join([*parts, message]))


class UsageError(SoftcontactError):
    """The command line asks for something impossible (missing path, bad option)."""

    exit_code = EXIT_USAGE


class InputError(SoftcontactError):
    """An input file (log, labels, ingested table) cannot be used."""


class ReaderError(InputError):
    """A motor log cannot be parsed. The message names file, record or row, and the fault."""


class ModelError(SoftcontactError):
    """A model quantity is undefined for the arguments (e.g. a link index out of range)."""


class OutputError(SoftcontactError):
    """An output cannot be written (existing non-empty folder without --force, disk full)."""


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: unwind (staging is removed on the way) and exit."""

    def __init__(self, signum: int):
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"signal {signum}")


#: Signals received (by :func:`raise_interrupted`), kept because the exception a signal
#: handler raises can be lost: CPython drops it when it interrupts the compiling of a module
#: being imported.
_RECEIVED: list[int] = []


def raise_interrupted(signum: int, _frame: object = None) -> None:
    """The CLI's SIGINT / SIGTERM handler: remember the signal and raise :class:`Interrupted`."""
    _RECEIVED.append(signum)
    raise Interrupted(signum)


def check_interrupted() -> None:
    """Raise :class:`Interrupted` again if a signal arrived whose exception was lost; called
    before anything is published and when a command ends."""
    if _RECEIVED:
        raise Interrupted(_RECEIVED[-1])


def forget_interrupted() -> None:
    """Forget the signals received: for a command whose normal end is Ctrl-C (``watch
    --follow``), which has handled it."""
    _RECEIVED.clear()
