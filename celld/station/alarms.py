"""A station's alarms (PackML admin data): raising, acknowledging, bounding, persisting.

An alarm is an :class:`Alarm` (the ``ALARM`` document of the Zenoh contract)::

    {"id": 7, "kind": "device_fault", "category": "fault",
     "message": "device fault while acting: DriverTimeout: ...", "time": 1766534400.12,
     "ack_time": null, "count": 3, "last_time": 1766534410.5,
     "last_message": "device fault while catching: ..."}

``id`` is unique per station and increasing (the next one is persisted, so a restart
never hands one out again); ``time`` / ``ack_time`` / ``last_time`` are Unix seconds;
an alarm is *active* until it is acknowledged (``ack_time`` set). No alarm storm: a
kind raised again while an alarm of that kind is active is counted on it (``count``,
``last_time``, ``last_message``: the latest occurrence) instead of raised again, and
only a raise and an acknowledgement are published.

Kinds (:data:`KINDS`) and their PackML-style category:

======================  ========  ==========================================================
kind                    category  raised by (what the runner already reports)
======================  ========  ==========================================================
``device_fault``        fault     a ``fault`` or ``device_error`` transition whose reason
                                  is a device error (``<DriverError subclass>: ...``),
                                  other than a missed stop signal
``stop_signal_missed``  fault     the same, for ``StopSignalMissed`` (a stop's photo-eye
                                  did not see the part by its deadline)
``aborted``             fault     any transition into ``faulted`` (PackML Aborted): a
                                  ``give_up``, a job's ``abort``, a fault while waiting
``recovery``            message   ``recovered`` (a mid-cycle device fault cleared) and the
                                  ``reset_done`` of a ``restart`` (devices reset after
                                  repeated device errors, back to waiting)
``reject_rate``         warning   a finished part, rejected, when more than
                                  ``[alarms] reject_rate_max`` of the last
                                  ``reject_rate_window`` finished parts were rejected
``plan_failed``         warning   a part type whose planning failed, or whose plan is not
                                  executable or not qualified (the ``plans`` status)
======================  ========  ==========================================================

:class:`AlarmWatch` derives them from each machine step the runner takes (the event it
fed and the transitions fired, finished part included) and from the plan status; it
adds no rule to the cycle and none to the machine's table. It also keeps the station's
``stop_reason``: why it last stopped, held or aborted (the transition's reason, else
``"stop requested"`` / ``"hold requested"``), null once it is back in Execute.

Persisted in ``state_dir/stations/<name>.alarms.json`` (beside the counters), atomically
from a worker thread, coalesced, newest document last (the counters' writer,
:class:`celld.station.persistence.OrderedWriter`); an acknowledgement is on disk
before it is answered. A missing file starts an empty history; an unreadable or invalid
one is a warning and a fresh history (ids from 1 again), never a crash. The history
keeps :attr:`AlarmsConfig.history` alarms, newest first; beyond that the oldest
acknowledged ones are dropped (an active alarm never is: there is at most one per kind).

Errors::

    ValueError
     └── AlarmError          an acknowledgement of an id not in the history, or already
                             acknowledged (celld.station.commands refuses the command)
"""

from __future__ import annotations

import asyncio
import functools
import json
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import structlog

from celld.bus import clip
from celld.config import AlarmsConfig
from celld.machine import EventType, Phase, StationState, Transition
from celld.station.persistence import OrderedWriter
from drivers.errors import DriverError, StopSignalMissed

__all__ = [
    "CATEGORIES",
    "KINDS",
    "MESSAGE_CHARS",
    "Alarm",
    "AlarmError",
    "AlarmList",
    "AlarmWatch",
    "Category",
]

log = structlog.get_logger("celld.station")

Category = Literal["fault", "warning", "message"]

#: PackML-style alarm categories, most severe first.
CATEGORIES: tuple[Category, ...] = ("fault", "warning", "message")

#: Every kind an :class:`AlarmWatch` raises, and its category.
KINDS: Mapping[str, Category] = {
    "device_fault": "fault",
    "stop_signal_missed": "fault",
    "aborted": "fault",
    "recovery": "message",
    "reject_rate": "warning",
    "plan_failed": "warning",
}

E = EventType

#: The longest message an alarm keeps (characters; longer ones are clipped, see
#: :func:`celld.bus.clip`): a reply of 200 alarms stays under a session's 1 MiB message
#: cap (:data:`celld.bus.MAX_MESSAGE_BYTES`) even when every character is JSON-escaped.
MESSAGE_CHARS = 300

#: PackML states in which a station is not producing because something stopped it.
_STOPPED_STATES = frozenset({"Holding", "Held", "Stopping", "Stopped", "Aborted"})


class AlarmError(ValueError):
    """An acknowledgement the alarm list cannot apply (nothing changed)."""


@dataclass(frozen=True, slots=True)
class Alarm:
    """One alarm (see the module docstring for the fields)."""

    id: int
    kind: str
    category: Category
    message: str
    time: float
    ack_time: float | None = None
    count: int = 1
    last_time: float | None = None
    last_message: str | None = None

    @property
    def active(self) -> bool:
        return self.ack_time is None

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "category": self.category,
                "message": self.message, "time": self.time, "ack_time": self.ack_time,
                "count": self.count,
                "last_time": self.last_time if self.last_time is not None else self.time,
                "last_message": (self.last_message if self.last_message is not None
                                 else self.message)}

    @classmethod
    def from_dict(cls, d: object) -> Alarm:
        """Inverse of :meth:`to_dict` (a persisted alarm); ``ValueError`` naming the key."""
        if not isinstance(d, dict):
            raise ValueError(f"alarm: expected an object, got {d!r}")

        def number(key: str, *, null: bool = False) -> float | None:
            v = d.get(key)
            if v is None and null:
                return None
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"alarm.{key}: expected a number, got {v!r}")
            return float(v)

        def text(key: str) -> str:
            v = d.get(key)
            if not isinstance(v, str):
                raise ValueError(f"alarm.{key}: expected a string, got {v!r}")
            return v

        ident, count = d.get("id"), d.get("count", 1)
        for key, v in (("id", ident), ("count", count)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"alarm.{key}: expected an integer >= 1, got {v!r}")
        category = d.get("category")
        if category not in CATEGORIES:
            raise ValueError(f"alarm.category: expected one of {', '.join(CATEGORIES)}, "
                             f"got {category!r}")
        t = number("time")
        assert t is not None and isinstance(ident, int) and isinstance(count, int)
        return cls(id=ident, kind=text("kind"), category=category, message=text("message"),
                   time=t, ack_time=number("ack_time", null=True), count=count,
                   last_time=number("last_time", null=True),
                   last_message=text("last_message") if "last_message" in d else None)


class AlarmList:
    """A station's active alarms and their bounded, persisted history.

    Parameters
    ----------
    path : Path
        The station's alarm file (``state_dir/stations/<name>.alarms.json``).
    station : str
        Station name (logged, and written in the file).
    bound : int, keyword-only
        Alarms kept in the history (:attr:`AlarmsConfig.history`).
    clock : callable, keyword-only
        Unix seconds (default :func:`time.time`).
    on_change : callable, keyword-only
        Called with each alarm raised and each acknowledged (the ``alarm`` publication);
        never with a count on an active alarm.
    """

    def __init__(self, path: Path, station: str, *, bound: int = 100,
                 clock: Callable[[], float] = time.time,
                 on_change: Callable[[Alarm], None] | None = None) -> None:
        if bound < 1:
            raise ValueError(f"bound: expected >= 1, got {bound}")
        self.path = path
        self.station = station
        self.bound = bound
        self.clock = clock
        self.on_change = on_change
        self.log = log.bind(station=station)
        self._alarms: list[Alarm] = []  # newest first
        self._next_id = 1
        self._writer = OrderedWriter(path, self.log, "cannot persist alarms")
        self._restore()

    # ------------------------------------------------------------------ reading

    @property
    def history(self) -> list[Alarm]:
        """Every alarm kept, newest first (active ones included)."""
        return list(self._alarms)

    @property
    def active(self) -> list[Alarm]:
        """The alarms not acknowledged, newest first."""
        return [a for a in self._alarms if a.active]

    def document(self) -> dict[str, Any]:
        """The ``alarms`` query's reply (without ``ok``)."""
        return {"station": self.station, "active": [a.to_dict() for a in self.active],
                "history": [a.to_dict() for a in self._alarms]}

    # ------------------------------------------------------------------ changing

    def raise_alarm(self, kind: str, message: str, *,
                    category: Category | None = None) -> Alarm:
        """Raise an alarm of ``kind``, or count it on the active one of that kind.

        ``category`` defaults to the kind's in :data:`KINDS`; ``message`` is clipped to
        :data:`MESSAGE_CHARS`.
        """
        now = self.clock()
        message = clip(message, MESSAGE_CHARS)
        for i, a in enumerate(self._alarms):
            if a.kind == kind and a.active:
                self._alarms[i] = replace(a, count=a.count + 1, last_time=now,
                                          last_message=message)
                self.persist_soon()
                return self._alarms[i]
        cat = category if category is not None else KINDS.get(kind, "warning")
        alarm = Alarm(id=self._next_id, kind=kind, category=cat, message=message, time=now)
        self._next_id += 1
        self._alarms.insert(0, alarm)
        self._bound()
        level = self.log.info if cat == "message" else self.log.warning
        level("alarm", alarm_id=alarm.id, kind=kind, category=cat, message=message)
        self._changed(alarm)
        self.persist_soon()
        return alarm

    def acknowledge(self, ident: int | None = None) -> list[int]:
        """Acknowledge alarm ``ident`` (None: every active one); the ids acknowledged.

        Raises
        ------
        AlarmError
            ``ident`` is not in the history, or was acknowledged already.
        """
        now = self.clock()
        if ident is None:
            idx = [i for i, a in enumerate(self._alarms) if a.active]
        else:
            idx = [i for i, a in enumerate(self._alarms) if a.id == ident]
            if not idx:
                ids = [a.id for a in self._alarms]
                known = (f"ids {ids[-1]}..{ids[0]}" if len(ids) > 1 else
                         f"id {ids[0]}" if ids else "none")
                raise AlarmError(f"no alarm with id {ident} in the history ({known})")
            if not self._alarms[idx[0]].active:
                raise AlarmError(f"alarm {ident} was already acknowledged "
                                 f"(ack_time {self._alarms[idx[0]].ack_time})")
        acked = []
        for i in idx:
            self._alarms[i] = replace(self._alarms[i], ack_time=now)
            acked.append(self._alarms[i].id)
            self._changed(self._alarms[i])
        if acked:
            self.log.info("alarms acknowledged", ids=acked)
            self._bound()
            self.persist_soon()
        return acked

    def rebound(self, bound: int) -> None:
        """Keep ``bound`` alarms from now on (dropping acknowledged ones beyond it)."""
        if bound < 1:
            raise ValueError(f"bound: expected >= 1, got {bound}")
        self.bound = bound
        if len(self._alarms) > bound:
            self._bound()
            self.persist_soon()

    def _bound(self) -> None:
        """Drop the oldest acknowledged alarms beyond the bound."""
        excess = len(self._alarms) - self.bound
        i = len(self._alarms) - 1
        while excess > 0 and i >= 0:
            if not self._alarms[i].active:
                del self._alarms[i]
                excess -= 1
            i -= 1

    def _changed(self, alarm: Alarm) -> None:
        if self.on_change is not None:
            try:
                self.on_change(alarm)
            except Exception:  # telemetry must not break the station
                self.log.exception("alarm publication failed", alarm_id=alarm.id)

    # ------------------------------------------------------------------ persistence

    def _restore(self) -> None:
        try:
            doc = json.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return
        except (OSError, ValueError) as exc:
            self.log.warning("persisted alarms unreadable; starting a fresh history",
                             path=str(self.path), error=str(exc))
            return
        try:
            if not isinstance(doc, dict) or not isinstance(doc.get("alarms"), list):
                raise ValueError("expected an object with an 'alarms' array")
            alarms = [Alarm.from_dict(a) for a in doc["alarms"]]
            next_id = doc.get("next_id")
            top = max((a.id for a in alarms), default=0)
            if isinstance(next_id, bool) or not isinstance(next_id, int) or next_id <= top:
                raise ValueError(f"next_id: expected an integer above every id ({top}), "
                                 f"got {next_id!r}")
            if len({a.id for a in alarms}) < len(alarms):
                raise ValueError("alarm ids repeat")
        except ValueError as exc:
            self.log.warning("persisted alarms invalid; starting a fresh history",
                             path=str(self.path), error=str(exc))
            return
        self._alarms = sorted(alarms, key=lambda a: a.id, reverse=True)
        self._next_id = next_id
        self._bound()

    def _text(self) -> tuple[int, str]:
        text = json.dumps({"station": self.station, "next_id": self._next_id,
                           "alarms": [a.to_dict() for a in self._alarms]}, indent=1)
        return self._writer.number(), text

    def persist(self) -> None:
        """Write the history atomically, now (never raises)."""
        self._writer.write(*self._text())

    def persist_soon(self) -> None:
        """Persist from a worker thread (an fsync must not stall the event loop),
        coalesced; without a running loop, now."""
        self._writer.write_soon(lambda: functools.partial(self._writer.write, *self._text()))

    async def persisted(self) -> None:
        """Until the current history is on disk (never raises)."""
        await self.flush()
        await asyncio.to_thread(self._writer.write, *self._text())

    async def flush(self) -> None:
        """Wait for a write in progress (never raises)."""
        await self._writer.flush()


def _driver_errors() -> frozenset[str]:
    """Names of every :class:`~drivers.errors.DriverError` class (the runner reports a
    device error as ``"<class name>: <message>"``)."""
    seen, todo = set(), [DriverError]
    while todo:
        cls = todo.pop()
        seen.add(cls.__name__)
        todo.extend(cls.__subclasses__())
    return frozenset(seen)


class AlarmWatch:
    """What raises a station's alarms, from the runner's reports; and its stop reason.

    Parameters
    ----------
    alarms : AlarmList
    config : AlarmsConfig
        The reject-rate rule.
    """

    def __init__(self, alarms: AlarmList, config: AlarmsConfig) -> None:
        self.alarms = alarms
        self.config = config
        self._results: deque[bool] = deque(maxlen=config.reject_rate_window)
        self._device_errors = _driver_errors()
        #: Why the station last stopped, held or aborted; None while it runs normally.
        self.stop_reason: str | None = None

    def configure(self, config: AlarmsConfig) -> None:
        """Adopt a re-read ``[alarms]`` table (the latest results are kept, up to the
        new window; the history is bounded again)."""
        self.config = config
        self._results = deque(self._results, maxlen=config.reject_rate_window)
        self.alarms.rebound(config.history)

    def observe(self, fed: EventType, after: StationState) -> None:
        """One machine step: the event the runner fed and the state it led to (its
        transitions, changed or not, and the part it finished). Never raises: the
        station goes on whatever happens to its alarms (a failure is logged)."""
        try:
            self._observe(fed, after)
        except Exception:
            self.alarms.log.exception("alarm rules failed", event=fed.value)

    def _observe(self, fed: EventType, after: StationState) -> None:
        for tr in after.transitions:
            self._transition(fed, tr)
        res = after.last_result
        if res is not None:
            self._results.append(res.result == "rejected")
            rejected, window = sum(self._results), len(self._results)
            if res.result == "rejected" and rejected > self.config.reject_rate_max:
                self.alarms.raise_alarm(
                    "reject_rate", f"{rejected} of the last {window} parts rejected "
                    f"(more than {self.config.reject_rate_max}); the last, part {res.seq} "
                    f"({res.part}): {res.reason}")

    def plan_failed(self, label: str, reason: str) -> None:
        """A part type has no plan (planning failed, not executable, not qualified)."""
        self.alarms.raise_alarm("plan_failed", f"no plan for part type {label!r}: {reason}")

    def _device_kind(self, reason: str | None) -> str | None:
        name = (reason or "").split(":", 1)[0]
        if name == StopSignalMissed.__name__:
            return "stop_signal_missed"
        return "device_fault" if name in self._device_errors else None

    def _transition(self, fed: EventType, tr: Transition) -> None:
        ev, reason = tr.event, tr.reason
        if ev in (E.FAULT, E.DEVICE_ERROR) and fed is not E.ABORT:
            kind = self._device_kind(reason)
            if kind is not None:
                self.alarms.raise_alarm(
                    kind, f"{'device error' if ev is E.DEVICE_ERROR else 'device fault'} "
                    f"while {tr.previous_phase.value}: {reason}")
        elif ev is E.RECOVERED:
            self.alarms.raise_alarm("recovery", f"device fault cleared (part {tr.seq}); "
                                    "the part is handled again from the plan's root")
        elif (ev is E.RESET_DONE and tr.previous_phase is Phase.RESETTING
              and tr.phase is Phase.WAITING):
            self.alarms.raise_alarm("recovery", "devices reset after repeated device "
                                    "errors; waiting for parts again")
        if tr.phase is Phase.FAULTED and tr.previous_phase is not Phase.FAULTED:
            self.alarms.raise_alarm("aborted", f"station aborted ({ev.value}): "
                                    f"{reason or 'no reason given'}")
        if not tr.changed:
            return
        if tr.state == "Execute":
            self.stop_reason = None
        elif tr.state in _STOPPED_STATES:
            if reason:
                self.stop_reason = reason
            elif ev in (E.STOP, E.HOLD):  # a command (the daemon's own stop has a reason)
                self.stop_reason = f"{ev.value} requested"
            elif tr.previous not in _STOPPED_STATES:
                self.stop_reason = ev.value
