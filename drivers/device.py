"""The lifecycle every device interface shares: open with a deadline, idempotent close.

:class:`Device` is the template (python-can's ``BusABC`` style): the public
``open()`` / ``aclose()`` and the async context manager live here once; an interface
(``FenceAxis``, ``Curtain``, ``BeltDrive``) names its ``kind`` for messages and a backend
implements ``_open()`` / ``_close()``.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import math
from types import TracebackType
from typing import ClassVar, Protocol, Self

from drivers.errors import DriverError, DriverTimeout, IllegalState

__all__ = ["Device"]



class _Named(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def default_timeout_s(self) -> float: ...


class Device(abc.ABC):
    """Open / close / context-manager template of a device interface."""

    #: What the device is, for messages ("fence", "curtain", "belt").
    kind: ClassVar[str]
    #: Registry name of the backend.
    backend: ClassVar[str]

    config: _Named

    def __init__(self) -> None:
        self._is_open = False
        self._closed = False

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    async def open(self, *, timeout: float | None = None) -> None:
        """Connect to the device; a failed or timed-out open releases what it took."""
        if self._is_open:
            return
        if self._closed:
            raise IllegalState(f"{self.kind} {self.config.name!r} was closed; make a new one")
        limit = self._deadline(timeout)
        self._log.info("%s %s: opening (%s backend)", self.kind, self.config.name, self.backend)
        try:
            async with asyncio.timeout(limit):
                await self._open()
        except TimeoutError as exc:
            await self._close()
            if isinstance(exc, DriverError):
                raise
            raise DriverTimeout(f"{self.kind} {self.config.name!r} open", limit) from exc
        except BaseException:
            await self._close()
            raise
        self._is_open = True

    async def aclose(self) -> None:
        """Release the device (idempotent). Never moves anything."""
        if self._closed:
            return
        self._closed = True
        self._is_open = False
        self._closing()
        self._log.info("%s %s: closing", self.kind, self.config.name)
        await self._close()

    @property
    def _log(self) -> logging.Logger:
        # The interface's own logger (drivers.fence, drivers.curtain, ...), as before.
        return logging.getLogger(f"drivers.{self.kind}")

    def _closing(self) -> None:  # noqa: B027 - an optional hook, empty by default
        """Hook run once when ``aclose()`` starts, before ``_close()`` (e.g. wake waiters)."""

    def _deadline(self, timeout: float | None) -> float:
        limit = self.config.default_timeout_s if timeout is None else timeout
        if not math.isfinite(limit) or limit <= 0:
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
        return limit

    @abc.abstractmethod
    async def _open(self) -> None:
        """Backend: connect and bring the device to a known state."""

    @abc.abstractmethod
    async def _close(self) -> None:
        """Backend: release everything (idempotent, never raises)."""
