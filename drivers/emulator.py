"""What the device emulators share: a far side on its own thread, started and closed once.

:class:`Emulator` is the template of :class:`~drivers.cia402.emulator.Cia402Emulator`
(a drive on a virtual CAN bus) and :class:`~drivers.curtain.emulator.CurtainEmulator`
(curtain firmware on a pty): ``start()`` attaches to the medium (``_attach``) and runs
``_run`` on a daemon thread until ``close()``, which stops the thread and then
detaches (``_detach``). Both are context managers. They are blocking, thread-based
objects on purpose: they stand for hardware, not for code of the event loop.
"""

from __future__ import annotations

import abc
import threading
from types import TracebackType
from typing import Self

__all__ = ["Emulator"]


class Emulator(abc.ABC):
    """Start / close / context-manager template of a device emulator."""

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> None:
        """Attach to the medium and start the emulator's thread (idempotent)."""
        if self._thread is not None:
            return
        self._attach()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._thread_name(),
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread and detach from the medium (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        self._detach()

    @abc.abstractmethod
    def _thread_name(self) -> str:
        """Name of the emulator's thread."""

    @abc.abstractmethod
    def _attach(self) -> None:
        """Connect to the bus / create the port (before the thread starts)."""

    @abc.abstractmethod
    def _run(self) -> None:
        """The thread's loop; return once ``self._stop`` is set."""

    @abc.abstractmethod
    def _detach(self) -> None:
        """Leave the bus / remove the port (idempotent, after the thread stopped)."""
