"""One writer per results file: the OS lock a run holds on its file while it writes it.

A run writing ``FILE`` (``ResultWriter``, new or reopened by ``run --resume``) first takes
an exclusive, non-blocking ``flock`` on the sidecar ``FILE.lock`` (created if missing,
holding the writer's pid) and keeps it until the writer is closed, when the sidecar is
removed. So of two runs for the same file exactly one writes it; the other is refused
before it opens, let alone truncates, anything (:class:`ResultsFileInUse`). A sidecar
left by a run that was killed (kill -9) has a free lock: it is stale, and the next writer
takes it over at once. The lock is on the sidecar, not on the HDF5 file itself, because
HDF5's own file locking (``flock`` of the file, h5py's default) would then refuse every
reader that uses it while the run goes.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from coordinator.run import pid_lock

__all__ = ["ResultsFileInUse", "WriterLock", "lock_path", "writer_pid"]


class ResultsFileInUse(ValueError):
    """Another live process writes the results file (it holds the file's lock)."""


def lock_path(path: str | os.PathLike) -> Path:
    """The sidecar of the results file ``path``: ``<resolved path>.lock``, so that two
    names of one file (relative, through a symbolic link) share it."""
    resolved = Path(path).resolve()
    return resolved.with_name(resolved.name + ".lock")


def writer_pid(path: str | os.PathLike) -> int | None:
    """The pid of the live process that writes ``path`` (holds its lock; -1 if its pid
    cannot be read); None if none does (no sidecar, or a stale one)."""
    try:
        fd = os.open(lock_path(path), os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return pid_lock.holder_pid(fd) or -1
        return None
    finally:
        os.close(fd)


class WriterLock(pid_lock.HeldLock):
    """This process's lock of a results file (:meth:`acquire`); :meth:`release` ends it,
    removing the sidecar."""

    def __init__(self, results: Path, sidecar: Path, fd: int) -> None:
        super().__init__(sidecar, fd)
        self.results = results

    @classmethod
    def acquire(cls, path: str | os.PathLike) -> WriterLock:
        """Lock the results file ``path`` for this process (module docstring).

        Raises
        ------
        ResultsFileInUse
            Another live process holds the lock; the message names the file, the
            process and what to do.
        OSError
            The sidecar cannot be created (the folder is missing or not writable).
        """
        sidecar = lock_path(path)
        try:
            fd = pid_lock.acquire(sidecar)
        except pid_lock.PidLockHeld as held:
            owner = f"process {held.pid}" if held.pid else "another process"
            raise ResultsFileInUse(
                f"results file {str(path)!r} is being written by another run ({owner} "
                f"holds {sidecar}); wait for it to end or stop it, or write another "
                "file with --out") from None
        pid_lock.write_pid(fd)
        return cls(Path(path), sidecar, fd)
