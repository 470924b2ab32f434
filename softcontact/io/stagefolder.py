"""The stage-folder contract: how every softcontact stage writes, owns and names its folders.

One module, used by every command (docs/formats.md: Stage folders):

* **Partition names.** A per-log sub-folder is named by :func:`partition_name` (the log id
  %-encoded, a bounded readable prefix plus a hash for long ids) and read back by
  :func:`log_id_of`; the full id is always in the parquet files' ``log_id`` column too.
* **Ownership.** Every stage writes ``manifest.json`` (:func:`write_manifest`: stage,
  softcontact version, pipeline file and digest, inputs). A folder is ours only when it
  holds such a manifest (:func:`check_ours`); anything else is never replaced.
* **Lock.** :func:`folder_lock` takes ``.softcontact-lock-<name>`` beside the output folder
  (``flock``, with the holder's pid inside): a second command on the same folder fails with
  ``another softcontact (pid N) is writing DIR`` or waits; a lock left by a dead process is
  taken over.
* **Staging and publish.** :func:`staged` builds the output in
  ``.softcontact-staging-<pid>-<random>`` beside it, marked by a ``.softcontact-staging``
  file holding the pid, and swaps it in with renames only on success. :func:`clean_stale`
  removes only such marked staging folders, and only once their pid is gone. SIGINT and
  SIGTERM are held back while a folder is swapped in, so a folder is either published
  whole or not at all; :func:`published` lists what this process has published.
* :func:`atomic_file` writes one file to a temporary sibling and renames it into place; a
  sibling left for the same file by a process that is gone is removed
  (:func:`clean_stale_tmp`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
import signal
import tempfile
import time
import urllib.parse
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from softcontact.errors import InputError, OutputError, check_interrupted
from softcontact.results import warn_stderr

if TYPE_CHECKING:
    from softcontact.config import PipelineConfig

__all__ = [
    "LOCK_PREFIX",
    "MANIFEST",
    "STAGING_MARKER",
    "STAGING_PREFIX",
    "atomic_file",
    "check_ours",
    "clean_stale",
    "clean_stale_tmp",
    "folder_lock",
    "log_id_of",
    "partition_name",
    "pid_alive",
    "published",
    "read_manifest",
    "stage_manifest",
    "staged",
    "write_manifest",
]

MANIFEST = "manifest.json"
STAGING_PREFIX = ".softcontact-staging-"
STAGING_MARKER = ".softcontact-staging"
LOCK_PREFIX = ".softcontact-lock-"
_TMP_PREFIX = ".softcontact-tmp-"
#: ``written_by`` of every manifest: what makes a folder ours.
WRITER = "softcontact"

# --------------------------------------------------------------------------------------
# partition names
# --------------------------------------------------------------------------------------

#: Longest partition name written whole (bytes); longer ids get a prefix and a hash.
MAX_PARTITION_NAME = 200
_HASH_MARK = "%%"  # never produced by %-encoding: marks a bounded (hashed) name
_HASH_CHARS = 16


def partition_name(log_id: str) -> str:
    """The folder name of one log's partition: the id %-encoded (every character but
    letters, digits and ``_.-~``, and a leading ``.`` or ``_``, which dataset readers
    skip). An encoding longer than :data:`MAX_PARTITION_NAME` bytes becomes its readable
    prefix, ``%%`` and a hash of the id. The name holds no ``=``, so parquet readers infer
    no partition column and read ``log_id`` from the files as a string."""
    enc = urllib.parse.quote(log_id, safe="")
    if enc[:1] in (".", "_"):
        enc = f"%{ord(enc[0]):02X}{enc[1:]}"
    if len(enc) <= MAX_PARTITION_NAME:
        return enc
    digest = hashlib.sha256(log_id.encode("utf-8")).hexdigest()[:_HASH_CHARS]
    cut = MAX_PARTITION_NAME - len(_HASH_MARK) - _HASH_CHARS
    while "%" in enc[cut - 2 : cut]:  # do not split a %XX escape
        cut -= 1
    return enc[:cut] + _HASH_MARK + digest


def log_id_of(name: str) -> str | None:
    """The log id of a partition folder name (the inverse of :func:`partition_name`), or
    None for a bounded name (the id is then only in the files' ``log_id`` column) and for
    names that are not partition folders (hidden ones)."""
    if not name or name.startswith(".") or _HASH_MARK in name:
        return None
    return urllib.parse.unquote(name)


# --------------------------------------------------------------------------------------
# ownership
# --------------------------------------------------------------------------------------


def write_manifest(
    folder: Path,
    *,
    stage: str,
    cfg: PipelineConfig,
    inputs: list[str],
    **extra: Any,
) -> dict[str, Any]:
    """Write ``folder/manifest.json`` (atomically) and return it: ``written_by``, ``stage``,
    ``softcontact_version``, ``pipeline`` (file), ``pipeline_digest``, ``inputs``,
    ``created_utc`` and the stage's own ``extra`` entries."""
    from softcontact import __version__

    content = {
        "written_by": WRITER,
        "stage": stage,
        "softcontact_version": __version__,
        "pipeline": cfg.source,
        "pipeline_digest": cfg.digest,
        "inputs": [str(p) for p in inputs],
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **extra,
    }
    with atomic_file(Path(folder) / MANIFEST) as tmp:
        tmp.write_text(json.dumps(content, indent=2, default=str) + "\n", encoding="utf-8")
    return content


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The manifest of a folder we wrote, or None (no manifest, unreadable, not ours)."""
    try:
        m = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(m, dict) or m.get("written_by") != WRITER or "stage" not in m:
        return None
    return m


def stage_manifest(folder: Path, stage: str) -> dict[str, Any]:
    """The manifest of ``folder``, a ``stage`` output of ours; InputError (one line, naming
    the folder and the command to run first) when it is not one."""
    m = read_manifest(folder)
    if m is None or m.get("stage") != stage:
        raise InputError(
            f"{folder}: not a folder written by `softcontact {stage}` (no {MANIFEST} of "
            f"ours); run {stage} first"
        )
    return m


def check_ours(out: Path, stage: str) -> None:
    """Raise :class:`OutputError` unless ``out`` may be replaced by ``stage``: it is missing,
    an empty folder, or holds our manifest of that stage. A folder with anything else
    (hidden files, a stray ``logs.parquet``) is the user's."""
    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if not any(out.iterdir()):
        return
    m = read_manifest(out)
    if m is None:
        raise OutputError(
            f"{out}: exists, is not empty and was not written by softcontact (no {MANIFEST} "
            "of ours); choose another --out or remove it"
        )
    if m["stage"] != stage:
        raise OutputError(
            f"{out}: written by `softcontact {m['stage']}`, not `softcontact {stage}`; "
            "choose another --out"
        )


# --------------------------------------------------------------------------------------
# lock
# --------------------------------------------------------------------------------------


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _lock_path(out: Path) -> Path:
    out = Path(os.path.abspath(out))
    return Path(os.path.realpath(out.parent)) / f"{LOCK_PREFIX}{out.name}"


def _pid_in(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).decode("ascii").strip() or "x")
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _open_locked(path: Path) -> tuple[int | None, int | None]:
    """(fd, None) with the lock held on the file now at ``path``, or (None, holder pid)."""
    import fcntl

    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _pid_in(fd)
            os.close(fd)
            return None, holder
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd, None
        os.close(fd)  # the holder removed it while we opened it: take the new one


def _make_parent(out: Path, parent: Path) -> None:
    """Create the folder that will hold ``out`` (and its lock), or say why it cannot be."""
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = next((a for a in (parent, *parent.parents) if a.exists()), None)
        why = (
            f"{blocker} is not a folder"
            if blocker is not None and not blocker.is_dir()
            else exc.strerror or str(exc)
        )
        raise OutputError(f"{out}: cannot create the output folder ({why})") from None


@contextlib.contextmanager
def folder_lock(
    out: Path, *, wait: bool = False, notify: Callable[[str], None] | None = None
) -> Iterator[None]:
    """Hold the lock of output folder ``out`` (see the module docstring).

    Raises
    ------
    OutputError
        ``another softcontact (pid N) is writing DIR`` when another process holds it and
        ``wait`` is false; or the lock file cannot be created.
    """
    notify = notify or warn_stderr
    path = _lock_path(out)
    told, tries = False, 0
    _make_parent(out, path.parent)
    try:
        while True:
            fd, holder = _open_locked(path)
            if fd is not None:
                break
            tries += 1
            if holder is None and tries < 5:  # the holder has not written its pid yet
                time.sleep(0.02)
                continue
            msg = f"another softcontact (pid {holder or '?'}) is writing {out}"
            if not wait:
                raise OutputError(msg)
            if not told:
                notify(f"waiting: {msg}")
                told = True
            time.sleep(0.1)
    except OSError as exc:
        raise OutputError(f"{out}: cannot take the lock {path} ({exc.strerror})") from None
    stale = _pid_in(fd)
    if stale is not None and stale != os.getpid():
        notify(f"{out}: taking over the lock left by pid {stale}, which is gone")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


# --------------------------------------------------------------------------------------
# staging, publish, stale cleanup
# --------------------------------------------------------------------------------------

_PUBLISHED: list[Path] = []


def published() -> list[Path]:
    """The folders this process has published so far (oldest first)."""
    return list(_PUBLISHED)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back (they are delivered on exit): a swap or a cleanup is
    never cut in half."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, OSError, ValueError):  # pragma: no cover - not POSIX
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _new_staging(parent: Path, target: str) -> Path:
    """A new, marked staging folder in ``parent`` (its marker holds our pid)."""
    pid = os.getpid()
    for _ in range(100):
        d = parent / f"{STAGING_PREFIX}{pid}-{secrets.token_hex(4)}"
        try:
            d.mkdir(mode=0o777 & ~_umask())
        except FileExistsError:
            continue
        try:
            marker = {"pid": pid, "for": target}
            (d / STAGING_MARKER).write_text(json.dumps(marker) + "\n", encoding="utf-8")
        except BaseException:
            shutil.rmtree(d, ignore_errors=True)
            raise
        return d
    raise OutputError(f"{parent}: cannot create a staging folder")  # pragma: no cover


def _staging_pid(d: Path) -> int | None:
    """The pid of a marked staging folder of ours, or None when ``d`` is not one."""
    if not d.name.startswith(STAGING_PREFIX) or not d.is_dir() or d.is_symlink():
        return None
    try:
        marker = json.loads((d / STAGING_MARKER).read_text(encoding="utf-8"))
        pid = int(marker["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not d.name[len(STAGING_PREFIX) :].startswith(f"{pid}-"):
        return None
    return pid


def clean_stale(parent: Path) -> list[Path]:
    """Remove the staging folders in ``parent`` that softcontact made and marked, whose
    process is gone; return them. Nothing else is ever removed."""
    removed: list[Path] = []
    try:
        entries = list(Path(parent).iterdir())
    except OSError:
        return removed
    for d in entries:
        pid = _staging_pid(d)
        if pid is not None and not pid_alive(pid):
            with _signals_held():
                shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def _publish(staging: Path, final: Path) -> None:
    """Swap ``staging`` in as ``final``: the old ``final`` is renamed into a marked
    staging folder first (so a crash mid-way leaves it to :func:`clean_stale`)."""
    trash = None
    try:
        if final.exists() or final.is_symlink():
            trash = _new_staging(final.parent, final.name)
            os.replace(final, trash / "previous")
        os.replace(staging, final)
    except OSError as exc:
        if trash is not None and (trash / "previous").exists() and not final.exists():
            os.replace(trash / "previous", final)
        raise OutputError(f"{final}: cannot move output into place ({exc.strerror})") from None
    with contextlib.suppress(OSError):
        (final / STAGING_MARKER).unlink()
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)


@contextlib.contextmanager
def staged(out: Path) -> Iterator[Path]:
    """Yield a new marked staging folder beside ``out``; on success it replaces ``out``
    whole. On any exception (an interrupt included) the staging folder is removed and
    ``out`` is left as it was. Call it under :func:`folder_lock` after :func:`check_ours`."""
    final = Path(os.path.abspath(out))
    staging: Path | None = None
    try:
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            with _signals_held():  # a signal lands once ``staging`` is known, so it is removed
                staging = _new_staging(final.parent, final.name)
        except OSError as exc:
            raise OutputError(f"{final}: cannot create output folder ({exc.strerror})") from None
        yield staging
        with _signals_held():
            check_interrupted()
            _publish(staging, final)
            _PUBLISHED.append(final)
    except BaseException:
        if staging is not None:
            with _signals_held():
                shutil.rmtree(staging, ignore_errors=True)
        raise


def _tmp_suffix(final: Path) -> str:
    return f"-{final.name}"[:80]


def clean_stale_tmp(final: Path) -> list[Path]:
    """Remove the temporary files of :func:`atomic_file` for ``final`` whose process is
    gone (a write killed outright, e.g. by SIGKILL); return them. Only regular files named
    ``.softcontact-tmp-<pid>-<random><suffix of final>`` are candidates."""
    removed: list[Path] = []
    suffix = _tmp_suffix(final)
    try:
        entries = list(final.parent.iterdir())
    except OSError:
        return removed
    for f in entries:
        name = f.name
        if not (name.startswith(_TMP_PREFIX) and name.endswith(suffix)):
            continue
        pid_text = name[len(_TMP_PREFIX) :].split("-", 1)[0]
        if not pid_text.isdigit() or pid_alive(int(pid_text)):
            continue
        if f.is_file() and not f.is_symlink():
            with contextlib.suppress(OSError):
                f.unlink()
                removed.append(f)
    return removed


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was. A
    temporary file for the same ``path`` left by a process that is gone is removed first.
    """
    final = Path(path)
    tmp: Path | None = None
    try:
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            clean_stale_tmp(final)
            with _signals_held():  # a signal lands once ``tmp`` is known, so it is removed
                tmp = _new_tmp(final)
        except OSError as exc:
            raise OutputError(f"{final}: cannot write ({exc.strerror})") from None
        yield tmp
        # mkstemp makes the file private (0600); give it the permissions of a normal file.
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, final)
    except OSError as exc:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise OutputError(f"{final}: cannot write ({exc.strerror})") from None
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise


def _new_tmp(final: Path) -> Path:
    """A new empty temporary file beside ``final``, named for :func:`clean_stale_tmp`."""
    fd, name = tempfile.mkstemp(
        prefix=f"{_TMP_PREFIX}{os.getpid()}-", suffix=_tmp_suffix(final), dir=final.parent
    )
    os.close(fd)
    return Path(name)
