"""A station's counters and selected part on disk (``state_dir/stations/<name>.json``).

Written atomically after every finished part and on exit, restored at start. A
missing file starts from zero; an unreadable or invalid one is logged and ignored.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Callable
from pathlib import Path

import structlog

from celld.cache import atomic_write_text
from celld.machine import Counters, StationState

__all__ = ["CounterStore"]

log = structlog.get_logger("celld.station")


class CounterStore:
    """Persisted counters of one station.

    Parameters
    ----------
    path : Path
        The station's JSON file.
    station : str
        Station name (logged, and written in the file).
    """

    def __init__(self, path: Path, station: str) -> None:
        self.path = path
        self.station = station
        self.log = log.bind(station=station)
        self._dirty = False
        self._task: asyncio.Task[None] | None = None

    def restore(self, labels: tuple[str, ...]) -> tuple[Counters | None, str | None]:
        """Counters and selected part (None where there is nothing valid to restore;
        a part no longer among ``labels`` is not restored)."""
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None, None
        except (OSError, ValueError) as exc:
            log.warning("persisted station state unreadable; starting from zero",
                        station=self.station, path=str(self.path), error=str(exc))
            return None, None
        try:
            counters = Counters.from_dict(doc["counters"])
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("persisted counters invalid; starting from zero",
                        station=self.station, error=str(exc))
            return None, None
        part = doc.get("part")
        return counters, part if part in labels else None

    def document(self, state: StationState) -> str:
        return json.dumps({"station": self.station, "part": state.part,
                           "counters": state.counters.to_dict()}, indent=1)

    def write(self, text: str) -> None:
        """Write ``text`` atomically (never raises: a failure is logged)."""
        try:
            atomic_write_text(self.path, text)
        except OSError as exc:
            self.log.error("cannot persist counters", path=str(self.path), error=str(exc))

    def persist(self, state: StationState) -> None:
        """Write counters and the selected part atomically, now (never raises)."""
        self.write(self.document(state))

    def persist_soon(self, current: Callable[[], StationState]) -> None:
        """Persist from a worker thread (an fsync must not stall the event loop);
        writes are serialised and coalesced, the latest state always wins."""
        self._dirty = True
        if self._task is None or self._task.done():
            self._task = asyncio.ensure_future(self._worker(current))

    async def flush(self) -> None:
        """Wait for a write in progress (never raises)."""
        if self._task is not None:
            with contextlib.suppress(BaseException):  # a failed write was logged
                await self._task

    async def _worker(self, current: Callable[[], StationState]) -> None:
        while self._dirty:
            self._dirty = False
            await asyncio.to_thread(self.write, self.document(current()))
