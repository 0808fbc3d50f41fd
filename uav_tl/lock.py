"""One writer per folder: an exclusive ``fcntl`` lock held for a run's life.

Two runs started into one run folder would otherwise both train and overwrite each other's
files. The lock is on ``.lock`` in the folder (it holds the owner's PID, for the message); the
kernel drops it when the process exits, so a run killed with ``kill -9`` leaves nothing stale.

A command line takes the lock before Hydra writes into the folder (its ``.hydra/*.yaml`` and
``train.log``; :func:`uav_tl.train.main`) and hands it over (:meth:`FolderLock.hand_over`) to the
run's :class:`~uav_tl.training.Experiment`, whose own lock of the same folder adopts it: a refused
second run changes nothing in the holder's folder. A lock is handed over once; any other lock of
the folder, in this process or another, is refused while it is held.
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

LOCK_FILE = ".lock"
# folder (its real path) -> the descriptor of a lock taken by a command line for the run to adopt
_HANDED_OVER: dict[str, int] = {}


class FolderLocked(RuntimeError):
    """Another process is writing into this folder, or it cannot be written at all."""


class FolderLock:
    def __init__(self, folder: str | os.PathLike, hint: str = "choose another folder"):
        self.folder, self.hint = Path(folder), hint
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "FolderLock":
        if self._fd is not None:
            return self
        handed = _HANDED_OVER.pop(_key(self.folder), None)
        if handed is not None:  # taken for this run before Hydra wrote into the folder
            self._fd = handed
            return self
        path = self.folder / LOCK_FILE
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise FolderLocked(
                f"run folder {self.folder} cannot be written ({err.strerror or err}); {self.hint}"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if err.errno not in (errno.EAGAIN, errno.EACCES):
                raise FolderLocked(f"run folder {self.folder} cannot be locked ({err.strerror}); {self.hint}") from None
            raise FolderLocked(
                f"run folder {self.folder} is in use by another run (PID {holder}); wait for it to "
                f"finish or {self.hint}"
            ) from None
        try:  # the PID, for the message of a refused second run
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError as err:  # a full disk: the file was made but holds no block
            os.close(fd)
            raise FolderLocked(f"run folder {self.folder} cannot be written ({err.strerror}); {self.hint}") from None
        self._fd = fd
        return self

    def hand_over(self) -> None:
        """Take the lock now and leave it held for the next :class:`FolderLock` of this folder in
        this process, which adopts it (and releases it when done); :class:`FolderLocked` if it is
        held elsewhere or cannot be taken."""
        self.acquire()
        fd, self._fd = self._fd, None
        _HANDED_OVER[_key(self.folder)] = fd

    def release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # closing the descriptor drops the lock

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:
        self.release()


def drop_handed_over(folder: str | os.PathLike) -> None:
    """Release a lock :meth:`FolderLock.hand_over` left for ``folder`` that no run adopted (the
    command stopped before its run began)."""
    fd = _HANDED_OVER.pop(_key(Path(folder)), None)
    if fd is not None:
        os.close(fd)


def _key(folder: Path) -> str:
    return os.path.realpath(folder)
