"""Files that a live process holds with an exclusive ``flock`` and its pid in them: the
claim of a run id (``coordinator.run.claims``) and the lock of a results file
(``coordinator.run.results.lock``).

The holder opens the file (creating it), takes a non-blocking exclusive ``flock``, checks
that the file it locked is still the one at the path (its previous holder may have removed
it between the open and the lock: then again), and writes its pid. It releases by removing
the file and then closing it, so that a waiter that opened the removed file sees that it
was removed. The kernel drops the lock of a process that dies (kill -9): its file is stale,
its lock free, and the next holder takes it over.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path

__all__ = ["HeldLock", "PidLockHeld", "acquire", "holder_pid", "release", "write_pid"]


class PidLockHeld(BlockingIOError):
    """Another live process holds the lock; ``pid`` is its pid (None if unreadable)."""

    def __init__(self, path: Path, pid: int | None) -> None:
        super().__init__(errno.EWOULDBLOCK, f"{path} is locked by "
                         + (f"process {pid}" if pid else "another process"))
        self.path, self.pid = path, pid


def holder_pid(fd: int) -> int | None:
    """The pid written in the open lock file ``fd`` (None if it holds none)."""
    with contextlib.suppress(OSError, ValueError):
        return int(os.pread(fd, 32, 0).decode().strip())
    return None


def acquire(path: Path) -> int:
    """Lock ``path`` for this process (module docstring); the open file descriptor.

    Raises
    ------
    PidLockHeld
        Another live process holds it.
    OSError
        The file cannot be created or opened (a missing folder, another user's file).
    """
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            pid = holder_pid(fd)
            os.close(fd)
            if error.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                raise
            raise PidLockHeld(path, pid) from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # its holder removed it between our open and our lock: again


def write_pid(fd: int) -> None:
    """Write this process's pid into the lock file ``fd`` (replacing what it held)."""
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)


def release(fd: int, *paths: Path) -> None:
    """Remove ``paths`` (the lock file last among them), then close ``fd``."""
    try:
        for path in paths:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
    finally:
        os.close(fd)  # after the unlink: a waiter that opened it sees a removed file


class HeldLock:
    """A lock file that this process holds (its descriptor from :func:`acquire`);
    :meth:`release` removes it, and the files of :meth:`leftovers` before it, then drops
    the lock (idempotent; also when the object is garbage collected)."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def leftovers(self) -> tuple[Path, ...]:
        """Files of the holder's to remove with the lock file (none by default)."""
        return ()

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            release(fd, *self.leftovers(), self.path)

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.release()
