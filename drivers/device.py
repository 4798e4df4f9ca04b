"""What every device interface shares: open with a deadline, bounded calls, idempotent close.

:class:`Device` is the template (python-can's ``BusABC`` style): the public
``open()`` / ``aclose()``, the async context manager and the bounded call every public
method goes through (:meth:`Device._call`: default deadline, "is it open", the
translation of a missed deadline into :class:`~drivers.errors.DriverTimeout`) live
here once; an interface (``FenceAxis``, ``LightCurtain``, ``BeltDrive``) names its
``kind`` for messages and a backend implements ``_open()`` / ``_close()``.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import math
from collections.abc import Awaitable, Callable
from types import TracebackType
from typing import ClassVar, Protocol, Self, TypeVar

from drivers.errors import DeviceNotReady, DriverError, DriverTimeout, IllegalState

__all__ = ["Device"]

_T = TypeVar("_T")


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

    #: The frozen config dataclass the backend is built from.
    config_type: ClassVar[type]
    config: _Named

    def __init__(self, config: _Named) -> None:
        self.config = config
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
            await self._within("open", self._open, limit)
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

    def _ready(self, operation: str, timeout: float | None) -> float:
        """The deadline of a call, seconds, once the device is known to be open."""
        limit = self._deadline(timeout)
        if not self._is_open:
            raise DeviceNotReady(
                f"{self.kind} {self.config.name!r} {operation}: not open "
                "(use 'async with' or await open())"
            )
        return limit

    async def _within(
        self,
        operation: str,
        fn: Callable[[], Awaitable[_T]],
        limit: float,
        *,
        on_timeout: Callable[[], Awaitable[None]] | None = None,
    ) -> _T:
        """``fn()`` bounded by ``limit`` seconds; a missed deadline is a DriverTimeout.

        ``on_timeout`` runs first when the deadline (not a timeout from inside, which is
        already a :class:`~drivers.errors.DriverError`) fired, e.g. to halt the motion.
        """
        try:
            async with asyncio.timeout(limit):
                return await fn()
        except TimeoutError as exc:
            if isinstance(exc, DriverError):
                raise
            if on_timeout is not None:
                await on_timeout()
            raise DriverTimeout(f"{self.kind} {self.config.name!r} {operation}", limit) from exc

    async def _call(
        self, operation: str, fn: Callable[[], Awaitable[_T]], timeout: float | None
    ) -> _T:
        """The bounded call of a public method: deadline, open check, ``fn()``."""
        return await self._within(operation, fn, self._ready(operation, timeout))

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
