"""Atomic outputs: nothing a run writes is ever seen half-written.

Every output file is written to a temporary sibling and renamed into place (``os.replace`` is
atomic on one file system); a folder of outputs is written to a staging folder beside its
destination and swapped in at the end. An interrupted run leaves at most a hidden
``.staging-*`` folder or ``.tmp-*`` file, which the next run removes.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from softcontact.errors import OutputError

__all__ = [
    "MANIFEST",
    "atomic_file",
    "check_output_dir",
    "clean_stale",
    "staged_dir",
    "swap_dir_into_place",
]

_TMP_PREFIX = ".tmp-"
_STAGING_PREFIX = ".staging-"


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    final = Path(path)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=_TMP_PREFIX + final.name + ".", dir=final.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"{final}: cannot write ({exc.strerror})") from None
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp makes the file private (0600); give it the permissions of a normal file.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, final)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{final}: cannot write ({exc.strerror})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def staged_dir(path: str | Path) -> Iterator[Path]:
    """Yield an empty staging folder beside ``path``; on success it replaces ``path``.

    Whatever ``path`` held before is replaced whole (so call it on a folder the command owns).
    On an exception the staging folder is removed and ``path`` is untouched.
    """
    final = Path(path)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(
            tempfile.mkdtemp(prefix=_STAGING_PREFIX + final.name + ".", dir=final.parent)
        )
        os.chmod(staging, 0o777 & ~_umask())
    except OSError as exc:
        raise OutputError(f"{final}: cannot create output folder ({exc.strerror})") from None
    try:
        yield staging
        swap_dir_into_place(staging, final)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def swap_dir_into_place(staging: Path, final: Path) -> None:
    """Replace folder ``final`` by ``staging`` with two renames (the old copy is then removed)."""
    old = None
    try:
        if final.exists():
            old = final.with_name(f"{_STAGING_PREFIX}{final.name}.old-{os.getpid()}")
            if old.exists():
                shutil.rmtree(old)
            os.replace(final, old)
        os.replace(staging, final)
    except OSError as exc:
        if old is not None and old.exists() and not final.exists():
            os.replace(old, final)
        raise OutputError(f"{final}: cannot move output into place ({exc.strerror})") from None
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def clean_stale(folder: str | Path) -> None:
    """Remove temporary files and staging folders left in ``folder`` by an interrupted run."""
    d = Path(folder)
    if not d.is_dir():
        return
    for p in d.iterdir():
        if p.name.startswith(_STAGING_PREFIX):
            shutil.rmtree(p, ignore_errors=True)
        elif p.name.startswith(_TMP_PREFIX):
            p.unlink(missing_ok=True)


MANIFEST = "manifest.json"


def check_output_dir(path: str | Path, kind: str) -> None:
    """Refuse to replace a folder softcontact did not write.

    ``path`` may be missing, empty, or hold a ``manifest.json`` whose ``"written_by"`` is
    ``kind`` (e.g. ``"softcontact estimate"``); anything else is an :class:`OutputError`,
    so a mistyped ``--out`` can never wipe a user's folder.
    """
    import json

    p = Path(path)
    if not p.exists():
        return
    if not p.is_dir():
        raise OutputError(f"{p}: exists and is not a folder")
    if not any(p.iterdir()):
        return
    m = p / MANIFEST
    try:
        written_by = json.loads(m.read_text(encoding="utf-8")).get("written_by")
    except (OSError, ValueError, AttributeError):
        written_by = None
    if written_by != kind:
        raise OutputError(
            f"{p}: folder exists and was not written by `{kind}`; choose another --out or remove it"
        )
