"""The state directory has one owner: an exclusive lock held while the daemon runs.

``<state_dir>/celld.lock`` is locked with ``flock(LOCK_EX | LOCK_NB)`` and holds the
owner's pid. A second daemon given the same directory fails at once with
:class:`StateDirBusy` (an ``OSError``: ``celld run`` exits 1) naming the directory and
the holder's pid, before it opens Zenoh or any device, so two daemons never overwrite
each other's counters and plan cache. The kernel drops the lock when the owner exits,
however it exits (``kill -9`` included); the file itself stays, and a stale pid in it
means nothing to the next owner.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from types import TracebackType

__all__ = ["LOCK_NAME", "StateDirBusy", "StateDirLock", "lock_state_dir"]

#: The lock file's name inside the state directory.
LOCK_NAME = "celld.lock"


class StateDirBusy(OSError):
    """Another process holds the state directory's lock."""


class StateDirLock:
    """A held lock on a state directory; :meth:`release` (or ``with``) gives it up."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Unlock (closing the file unlocks it); a second call does nothing."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    def __enter__(self) -> StateDirLock:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()


def _holder(fd: int) -> str:
    with contextlib.suppress(OSError, ValueError):
        text = os.pread(fd, 32, 0).decode("ascii").strip()
        if text.isdigit():
            return f"pid {int(text)}"
    return "pid not written yet"


def lock_state_dir(directory: str | os.PathLike[str]) -> StateDirLock:
    """Create ``directory`` if needed and take its lock, or raise :class:`StateDirBusy`.

    Raises
    ------
    StateDirBusy
        Another process holds the lock; the message names the directory and its pid.
    OSError
        The directory or the lock file cannot be created or opened.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _holder(fd)
        os.close(fd)
        raise StateDirBusy(f"state directory {d} is in use by another celld ({holder}, "
                           f"lock file {path}); stop that daemon or give this one another "
                           "state directory ([cell].state_dir or --state-dir)") from None
    except BaseException:
        os.close(fd)
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    return StateDirLock(path, fd)
