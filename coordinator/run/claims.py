"""The claim of a run id: exactly one live process runs a given id.

The run id names the run's unix socket ``/tmp/inflatables-<run_id>.sock`` (:func:`socket_path`)
and its key expressions. It is claimed first (:func:`claim_run`): the claim file
``/tmp/inflatables-<run_id>.claim`` holds the claimant's pid and an exclusive ``flock``
that the claimant keeps until the run's end, so of two runs started with the same id
exactly one gets it, the other gets :class:`RunIdInUse`. A claim file, socket or ``.lock``
left by a run that died (kill -9) is stale, its lock being free, and is removed by the next
claim. Only the claimant removes the run's socket and its ``.lock`` (zenoh's own lock file:
empty, ``flock``-ed by the listening process).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
import uuid
from pathlib import Path

from inflatables.wire.keys import call_key

from . import pid_lock

__all__ = ["SOCKET_DIR", "UNIX_PATH_MAX", "RunClaim", "RunIdInUse", "claim_path", "claim_run",
           "new_run_id", "socket_path"]

SOCKET_DIR = Path(tempfile.gettempdir())

UNIX_PATH_MAX = 107
"""Bytes of a unix socket path (``sun_path`` is 108 bytes with its NUL on Linux)."""


class RunIdInUse(FileExistsError):
    """The run id is claimed by a live process (or its socket is listened on)."""


def new_run_id() -> str:
    """A fresh run id: 12 hex digits of a random UUID (safe in key expressions and paths)."""
    return uuid.uuid4().hex[:12]


def socket_path(run_id: str) -> Path:
    """Path of the run's unix socket, ``/tmp/inflatables-<run_id>.sock``.

    Raises ``ValueError`` for a run id that is not a valid name or makes the path longer
    than a unix socket path can be (:data:`UNIX_PATH_MAX` bytes).
    """
    call_key(run_id, "launcher", "check")  # validates run_id for a path
    path = SOCKET_DIR / f"inflatables-{run_id}.sock"
    size = len(os.fsencode(path))
    if size > UNIX_PATH_MAX:
        raise ValueError(
            f"run id {run_id!r} is too long: its socket path {path} has {size} bytes, a "
            f"unix socket path at most {UNIX_PATH_MAX} (run ids up to "
            f"{len(run_id) - (size - UNIX_PATH_MAX)} characters here)"
        )
    return path


def claim_path(run_id: str) -> Path:
    """Path of the run's claim file, ``/tmp/inflatables-<run_id>.claim`` (see :func:`claim_run`)."""
    return socket_path(run_id).with_suffix(".claim")


def _locked_by_other(path: Path) -> bool:
    """Whether another open file holds a ``flock`` on ``path`` (False if there is no file)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    except PermissionError:
        return True  # another user's file: not ours to judge or remove
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _listened_on(path: Path) -> bool:
    """Whether a live process listens on the unix socket ``path``: zenoh's ``.lock`` next
    to it is ``flock``-ed, or (no lock file) a connection is accepted."""
    lock = Path(f"{path}.lock")
    if lock.exists():
        return _locked_by_other(lock)
    if not path.exists():
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        try:
            probe.connect(os.fspath(path))
        except OSError:
            return False
    return True


class RunClaim(pid_lock.HeldLock):
    """This process's claim of a run id (:func:`claim_run`); :meth:`release` ends it.

    Releasing removes the run's socket and its ``.lock`` (this run's, or a dead one's),
    then the claim file, and last drops the ``flock``. A claim dropped without
    :meth:`release` is released when it is garbage collected, and its lock by the kernel
    when the process ends (a claim file left so is stale, taken over by the next claim).
    """

    def __init__(self, run_id: str, path: Path, fd: int) -> None:
        super().__init__(path, fd)
        self.run_id = run_id

    def leftovers(self) -> tuple[Path, ...]:
        """The run's socket and its ``.lock``, removed before the claim file."""
        sock = socket_path(self.run_id)
        return sock, Path(f"{sock}.lock")

    def __enter__(self) -> RunClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __repr__(self) -> str:
        return f"RunClaim({self.run_id!r}, {str(self.path)!r}, held={self.held})"


def claim_run(run_id: str) -> RunClaim:
    """Claim ``run_id`` for this process, atomically; release with :meth:`RunClaim.release`.

    The claim is an exclusive, non-blocking ``flock`` on the claim file
    :func:`claim_path` (created if missing, then holding this process's pid). If another
    live process holds it, or a live process listens on the run's socket without a
    claim, the id is in use. A claim file, socket or ``.lock`` whose lock is free belongs
    to a run that died: the socket and ``.lock`` are removed, the claim file reused.

    Raises
    ------
    ValueError
        For an invalid or too long run id (:func:`socket_path`).
    RunIdInUse
        If the run id is in use.
    """
    sock = socket_path(run_id)
    path = claim_path(run_id)
    try:
        fd = pid_lock.acquire(path)
    except pid_lock.PidLockHeld as held:
        owner = f"process {held.pid}" if held.pid else "a live process"
        raise RunIdInUse(f"run id {run_id!r} is in use by {owner} ({path} is locked)") from None
    except PermissionError as error:
        raise RunIdInUse(f"run id {run_id!r} is in use: {path} belongs to another user"
                         ) from error
    claim = RunClaim(run_id, path, fd)
    try:
        if _listened_on(sock):
            claim._fd = None
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
            os.close(fd)
            raise RunIdInUse(f"run id {run_id!r} is in use: a live process listens on {sock}")
        for stale in (sock, Path(f"{sock}.lock")):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(stale)
        pid_lock.write_pid(fd)
    except RunIdInUse:
        raise
    except BaseException:
        claim.release()
        raise
    return claim
