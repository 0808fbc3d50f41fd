"""Atomic file writes: a reader (or a process killed mid-write) sees the old file or the new one."""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import BinaryIO, Iterator


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """``with atomic_write(p) as fh: ...`` writes a temporary file beside ``p``, syncs it and
    renames it over ``p``; on any error the temporary file is removed and ``p`` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # if this fails (a read-only file system, a full disk) no temporary file exists
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)  # fails if path is a folder: the temporary file is removed below
    except BaseException:
        with suppress(OSError):  # a failed clean-up must not hide the error that caused it
            os.unlink(tmp)
        raise


# a write that fails for want of space or of a writable file system, not for a bug
STORAGE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


class StorageError(RuntimeError):
    """A file could not be written: the disk is full or the file system is read-only."""


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically; on a full disk or a read-only file system raise
    :class:`StorageError` naming the path, the space needed and the space free (``path`` is
    untouched either way)."""
    try:
        with atomic_write(path) as fh:
            fh.write(data)
    except OSError as err:
        if err.errno not in STORAGE_ERRNOS:
            raise
        raise StorageError(_storage_message(err, Path(path), len(data))) from None


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`write_bytes`)."""
    write_bytes(path, text.encode())


def _storage_message(err: OSError, path: Path, needed: int) -> str:
    if err.errno == errno.EROFS:
        return f"cannot write {path}: the file system is read-only"
    try:
        free = f", {_mb(shutil.disk_usage(path.parent).free)} free"
    except OSError:
        free = ""
    return f"no space left to write {path} (needs {_mb(needed)}{free})"


def _mb(n_bytes: int) -> str:
    return f"{n_bytes / 1e6:.1f} MB"
