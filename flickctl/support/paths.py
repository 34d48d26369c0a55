"""Output paths, checked before the work starts.

Every file or folder a command will write (``--out``, ``--plot``, ``--trace``, ``--video``, ``--append``, a store
it records into) is tried here first, so that a typo or a read-only place is a one-line error (exit 2, naming the
option and the path) before any throw, training or collection, not a traceback after it.

"Writable" is established by trying, not by reading permission bits: a folder is writable when a probe file can be
created in it (and removed again), an existing file when it can be opened for appending (which changes nothing).
That gives the kernel's answer for every case at once: permission bits, ACLs, a read-only mount (EROFS), and root,
whose permission bits are only advisory.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

from ..errors import FlickctlError

_PROBE_PREFIX = ".flickctl-probe-"


class OutputPathError(FlickctlError):
    """An output path that cannot be written (names the option and the path)."""


def _why(e: OSError) -> str:
    if e.errno in (errno.EACCES, errno.EPERM):
        return "no permission to write there"
    if e.errno == errno.EROFS:
        return "it is on a read-only file system"
    if e.errno == errno.ENOSPC:
        return "the disk is full"
    if e.errno == errno.ENOTDIR:
        return "a part of the path is a file, not a folder"
    return e.strerror or str(e)


def _is_dir(p: Path) -> bool:
    try:
        return p.is_dir()
    except OSError:
        return False


def _exists(p: Path) -> bool:
    try:
        os.stat(p)
        return True
    except OSError:
        return False


def folder_write_error(folder: Path) -> str | None:
    """Why nothing can be created in ``folder`` (an existing folder), or None when a probe file can be."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=_PROBE_PREFIX)
    except OSError as e:
        return _why(e)
    os.close(fd)
    try:
        os.unlink(name)
    except OSError:  # pragma: no cover - created a moment ago in a folder we may write
        pass
    return None


def file_write_error(path: Path) -> str | None:
    """Why the existing file ``path`` cannot be written, or None. Opening to append writes nothing."""
    try:
        with open(path, "ab"):
            pass
    except OSError as e:
        return _why(e)
    return None


def _nearest_existing(p: Path) -> Path:
    q = p
    while not _exists(q) and q != q.parent:
        q = q.parent
    return q


def _err(path, option: str, reason: str) -> OutputPathError:
    return OutputPathError(reason, file=str(path), field=option)


def _check_parent(p: Path, option: str, *, parents: bool) -> None:
    parent = p.absolute().parent
    if _is_dir(parent):
        why = folder_write_error(parent)
        if why is not None:
            raise _err(p, option, f"cannot write in the folder {str(parent)!r}: {why}")
        return
    base = _nearest_existing(parent)
    if _exists(base) and not _is_dir(base):
        raise _err(p, option, f"{str(base)!r} is a file, not a folder")
    if not parents:
        raise _err(p, option, f"the folder {str(parent)!r} does not exist")
    why = folder_write_error(base)
    if why is not None:
        raise _err(p, option, f"cannot create the folder {str(parent)!r} in {str(base)!r}: {why}")


def check_output_file(path, option: str, *, parents: bool = False, append: bool = False) -> Path | None:
    """Check that the file ``path`` (given as ``option``) can be written; returns it as a Path (None stays None).

    ``parents``: the command creates missing folders, so only the nearest existing one must be writable.
    ``append``: the command appends to an existing file in place (no temp file beside it), so an existing writable
    file is enough even in a folder that is not writable.
    """
    if path is None:
        return None
    p = Path(path)
    if _is_dir(p):
        raise _err(p, option, "is a folder; give a file name")
    if _exists(p):
        why = file_write_error(p)
        if why is not None:
            raise _err(p, option, f"cannot write the file: {why}")
        if append:
            return p
    _check_parent(p, option, parents=parents)
    return p


def check_output_folder(path, option: str) -> Path | None:
    """Check that the folder ``path`` can be written into, or (when it does not exist yet) created in its parent
    folder. Nothing is created here: :func:`make_output_folder` does that when the output is written."""
    if path is None:
        return None
    p = Path(path)
    if _exists(p):
        if not _is_dir(p):
            raise _err(p, option, "is a file; this option takes a folder")
        why = folder_write_error(p)
        if why is not None:
            raise _err(p, option, f"cannot write in the folder: {why}")
        return p
    _check_parent(p, option, parents=False)
    return p


def make_output_folder(path, option: str) -> Path:
    """Create the output folder ``path`` if needed (its parent must exist, see :func:`check_output_folder`)."""
    p = Path(path)
    try:
        p.mkdir(exist_ok=True)
    except OSError as e:
        raise _err(p, option, f"cannot create the folder: {_why(e)}") from None
    return p


def store_write_error(path: Path) -> str | None:
    """Why a trial store at ``path`` cannot be written (or, when absent, created), or None.

    An existing store needs its file and its folder writable: in WAL mode SQLite keeps ``-wal`` and ``-shm`` files
    beside it. A missing store is created with its missing folders, so the nearest existing folder must be writable.
    """
    if _is_dir(path):
        return "is a folder, not a store file"
    if _exists(path):
        why = file_write_error(path)
        if why is None:
            why = folder_write_error(path.absolute().parent)
        return why
    base = _nearest_existing(path.absolute().parent)
    if _exists(base) and not _is_dir(base):
        return f"{str(base)!r} is a file, not a folder"
    return folder_write_error(base)


def check_store_writable(path, option: str, *, action: str) -> Path:
    """A store a command records into (``action``, e.g. "batch records every trial in it"): refused up front,
    in one line, when it cannot be written. ``path`` None is the default store."""
    from .store import default_store_path

    p = Path(path) if path is not None else default_store_path()
    why = store_write_error(p)
    if why is not None:
        if _exists(p) and not _is_dir(p):
            raise _err(p, option, f"the store is read-only ({why}); {action}: copy it somewhere writable or give "
                                  f"another {option}")
        raise _err(p, option, f"cannot create a store here: {why}")
    return p
