"""The station state machine: everything that affects a station's state lives here.

A pure core in the manner of h11's ``_state.py``: :data:`TRANSITIONS` is a table
``{Phase: {EventType: target}}`` and :func:`step` applies one :class:`Event` to an
immutable :class:`StationState`, returning the next state. An event the table does
not allow in the current phase raises :class:`IllegalTransition` and the state is
unchanged (it is immutable: the caller keeps the old one). The async runner
(:mod:`celld.station`) does all the I/O and feeds events in, so this module is
tested without an event loop or hardware.

Phases (the table below is the whole truth)::

    STOPPED --reset--> RESETTING --reset_done--> IDLE --start--> WAITING
    WAITING --part_arrived--> CATCHING --caught--> SENSING
    SENSING --act--> ACTING --action_done--> CATCHING        (next plan node)
    SENSING --goal--> EJECTING --ejected--> WAITING          (or HELD, hold pending)
    SENSING --unexpected--> SENSING, then by the part's recovery budget:
                            --re_orient--> SENSING           (plan restarts at the root)
                            --reject--> REJECTING --rejected--> WAITING
    CATCHING --unexpected--> (caught, then unexpected)       (the part did not settle)
    cycle phase --fault--> RECOVERING --recovered--> CATCHING (re-oriented from the root)
                                      --give_up--> FAULTED
    WAITING --device_error--> by the station's retry budget:
                            --retry--> WAITING              (the job again, after a backoff)
                            --restart--> RESETTING --reset_done--> WAITING
    RESETTING --device_error--> --retry--> RESETTING, or --give_up--> FAULTED
    STOPPING --device_error--> --retry--> STOPPING, or --give_up--> FAULTED
    job phase --abort--> FAULTED   (by fault, or fault then give_up with a part in hand)
    any --stop--> STOPPING --stop_done--> STOPPED;   FAULTED --reset--> RESETTING
    STOPPED --lost--> STOPPED   (the part in hand at an unclean stop, counted rejected)
    CATCHING, SENSING --lost--> WAITING   (the part left the station mid-plan:
                                counted rejected with the reason; HELD, hold pending)
    any --select_part--> (same phase), any --library_changed--> (same phase)

    PackML: Stopped, Resetting, Idle, Execute (WAITING..RECOVERING), Holding (Execute
    with a hold pending), Held, Stopping, Aborted (FAULTED).

A target in the table is a :class:`Phase`, ``None`` (the phase does not change), or a
rule naming other entries of the same table: :class:`Then` (fire these entries in
order) or :class:`ByBudget` (fire one of two entries by the part's recovery budget).
Every entry a rule fires is itself in the table, and :attr:`StationState.transitions`
lists the entries one :func:`step` fired, in order (the ``.../state`` publications).

Rules in :func:`step`, besides each event's own effect on the state:

* Leaving a cycle phase for STOPPING or FAULTED (``stop``, ``give_up``, ``fault`` of a
  job with a part in hand) counts the part in hand rejected, with the reason.
* At the end of a cycle (``ejected``, ``rejected``, ``lost``) a pending part-type change is
  applied, and a pending hold sends the station to HELD instead of WAITING.
* ``reset_done`` of a ``restart`` (a reset that cleared device errors while waiting)
  goes on to WAITING instead of IDLE.
* ``library_changed`` keeps the selected part type if it is still in the library,
  else selects the first; a pending change to a type that left is dropped.
* ``lost`` in a cycle phase: the station lost the part in hand (the curtain sees it no
  more: it left the belt or passed the fence mid-plan); it is counted rejected with the
  reason (never oriented), and the station waits for the next part.
* ``lost`` (STOPPED, at start, before the first reset): the part that was in hand
  when the daemon stopped uncleanly, whose entry was persisted when it arrived, is
  counted rejected (``counters.parts_in`` counts it, it is part number
  ``parts_in``; an entry not counted yet is counted in), so the next part gets the
  next number.

Device errors between parts (WAITING: the curtain's port lost, a read that failed;
RESETTING: a drive that does not come up; STOPPING: a drive that does not take the
fence home) are ``device_error``: a device the station
can get back is first retried (``retry``: the job runs again after a backoff, which
is the time a device's own reconnect needs, e.g. the serial curtain after
``PortLost``), ``max_retries`` times; then WAITING resets the devices (``restart``:
RESETTING, whose ``reset_done`` goes on to WAITING, no start needed), RESETTING and
STOPPING give up (FAULTED). The retry budget starts again when a part arrives, a reset
or a stop completes, or a restart, reset or stop begins. A job that fails otherwise (a bug, no plan)
is ``abort`` as before.

Error detection and recovery (thesis §6.11, in the spirit of Donald's EDR plans): a
reading that no state of the current plan node allows, or a part that does not settle
(``unexpected``), restarts the plan from its root, i.e. from the full state set, since
the caught part rests on some stable edge whatever happened (``re_orient``), at most
``max_recoveries`` times per part; then the part is rejected (``reject``): the table's
:class:`ByBudget` rule makes that choice. A device fault during a cycle (``fault``)
goes to RECOVERING; if the device comes back (``recovered``) the part is re-caught and
re-oriented from the root (``re_orient``, from the same budget of ``max_recoveries``
per part: a part whose handling faults again and again, e.g. a stop sensor that never
sees it, is rejected, ``reject``, instead of looping), otherwise (``give_up``) the
station is FAULTED and the part counted as rejected. A station job that fails for
good (``abort``) ends in FAULTED the same way. Every part that entered is counted
exactly once as oriented, recognized, recovered or rejected.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Literal

__all__ = [
    "CYCLE_PHASES",
    "PACKML",
    "REASONED",
    "TRANSITIONS",
    "ByBudget",
    "Counters",
    "Event",
    "EventType",
    "IllegalTransition",
    "MachineError",
    "PartResult",
    "Phase",
    "StationState",
    "Target",
    "Then",
    "Transition",
    "UnknownPart",
    "initial_state",
    "packml_state",
    "step",
]


class Phase(enum.Enum):
    """Where a station is."""

    STOPPED = "stopped"
    RESETTING = "resetting"
    IDLE = "idle"
    WAITING = "waiting"  # for the next part to arrive
    CATCHING = "catching"  # the part drifts into the fence and settles on a stable edge
    SENSING = "sensing"  # reading the curtain, branching on the plan node
    ACTING = "acting"  # tilt, stable push, release
    EJECTING = "ejecting"  # the part is at its goal and leaves the station
    REJECTING = "rejecting"  # the part is purged without being fed
    RECOVERING = "recovering"  # a device fault is being cleared mid-cycle
    HELD = "held"
    STOPPING = "stopping"
    FAULTED = "faulted"


class EventType(enum.Enum):
    """What can happen to a station."""

    # commands
    START = "start"
    STOP = "stop"
    HOLD = "hold"
    RESET = "reset"
    SELECT_PART = "select_part"
    LIBRARY_CHANGED = "library_changed"  # the station file was re-read
    # completions reported by the runner
    RESET_DONE = "reset_done"
    STOP_DONE = "stop_done"
    PART_ARRIVED = "part_arrived"
    CAUGHT = "caught"
    ACT = "act"  # the reading chose an action branch
    GOAL = "goal"  # the reading chose a goal branch
    UNEXPECTED = "unexpected"  # no state of the node allows the reading, or no settling
    RE_ORIENT = "re_orient"  # fired by UNEXPECTED while the recovery budget lasts
    REJECT = "reject"  # fired by UNEXPECTED once the budget is spent
    ACTION_DONE = "action_done"
    EJECTED = "ejected"
    REJECTED = "rejected"
    FAULT = "fault"
    RECOVERED = "recovered"
    GIVE_UP = "give_up"
    ABORT = "abort"  # a station job failed for good (fires fault, give_up)
    DEVICE_ERROR = "device_error"  # WAITING, RESETTING: a device call failed
    RETRY = "retry"  # fired by DEVICE_ERROR while the retry budget lasts: the job again
    RESTART = "restart"  # fired by DEVICE_ERROR in WAITING once it is spent: reset devices
    LOST = "lost"  # the part in hand left mid-plan; at start: in hand when the daemon died


#: Phases in which a part is in hand.
CYCLE_PHASES = frozenset({
    Phase.CATCHING, Phase.SENSING, Phase.ACTING, Phase.EJECTING, Phase.REJECTING,
    Phase.RECOVERING,
})



@dataclass(frozen=True, slots=True)
class Then:
    """A table target: the event fires these entries in order, each from the phase the
    one before reached (the event itself has no effect of its own)."""

    events: tuple[EventType, ...]


@dataclass(frozen=True, slots=True)
class ByBudget:
    """A table target: after the event's own effect (phase unchanged), fire ``within``
    while the budget lasts, else ``spent``. ``budget`` ``"recoveries"``: the part in hand
    has recoveries left (``recoveries < max_recoveries``); ``"retries"``: the station's
    device-error retries are not used up (``retries <= max_retries``, the error that
    fired the rule counted)."""

    within: EventType
    spent: EventType
    budget: Literal["recoveries", "retries"] = "recoveries"

    def lasts(self, state: StationState) -> bool:
        if self.budget == "retries":
            return state.retries <= state.max_retries
        return state.recoveries < state.max_recoveries


#: What an entry of :data:`TRANSITIONS` leads to (None: the phase does not change).
Target = Phase | None | Then | ByBudget

_E = EventType
_P = Phase

_STOP = {_E.STOP: _P.STOPPING}
_ANY = {_E.SELECT_PART: None, _E.LIBRARY_CHANGED: None}  # accepted in every phase
_ABORT = {_E.ABORT: Then((_E.FAULT,))}
_CYCLE: dict[EventType, Target] = {
    _E.STOP: _P.STOPPING, _E.HOLD: None, _E.FAULT: _P.RECOVERING,
    _E.ABORT: Then((_E.FAULT, _E.GIVE_UP)), **_ANY,
}

#: The whole machine: ``TRANSITIONS[phase][event] -> target``.
TRANSITIONS: Mapping[Phase, Mapping[EventType, Target]] = MappingProxyType({
    _P.STOPPED: {_E.RESET: _P.RESETTING, _E.LOST: None, **_ANY},
    _P.RESETTING: {
        _E.RESET_DONE: _P.IDLE, _E.DEVICE_ERROR: ByBudget(_E.RETRY, _E.GIVE_UP, "retries"),
        _E.RETRY: None, _E.GIVE_UP: _P.FAULTED, _E.FAULT: _P.FAULTED, **_ABORT, **_STOP,
        **_ANY,
    },
    _P.IDLE: {_E.START: _P.WAITING, **_STOP, **_ANY},
    _P.WAITING: {
        _E.PART_ARRIVED: _P.CATCHING, _E.HOLD: _P.HELD,
        _E.DEVICE_ERROR: ByBudget(_E.RETRY, _E.RESTART, "retries"), _E.RETRY: None,
        _E.RESTART: _P.RESETTING, _E.FAULT: _P.FAULTED, **_ABORT, **_STOP, **_ANY,
    },
    _P.CATCHING: {_E.CAUGHT: _P.SENSING, _E.UNEXPECTED: Then((_E.CAUGHT, _E.UNEXPECTED)),
                  _E.LOST: _P.WAITING, **_CYCLE},
    _P.SENSING: {
        _E.ACT: _P.ACTING, _E.GOAL: _P.EJECTING,
        _E.UNEXPECTED: ByBudget(_E.RE_ORIENT, _E.REJECT), _E.RE_ORIENT: _P.SENSING,
        _E.REJECT: _P.REJECTING, _E.LOST: _P.WAITING, **_CYCLE,
    },
    _P.ACTING: {_E.ACTION_DONE: _P.CATCHING, **_CYCLE},
    _P.EJECTING: {_E.EJECTED: _P.WAITING, **_CYCLE},
    _P.REJECTING: {_E.REJECTED: _P.WAITING, **_CYCLE},
    _P.RECOVERING: {
        _E.RECOVERED: ByBudget(_E.RE_ORIENT, _E.REJECT), _E.RE_ORIENT: _P.CATCHING,
        _E.REJECT: _P.REJECTING, _E.GIVE_UP: _P.FAULTED, _E.ABORT: Then((_E.GIVE_UP,)),
        _E.HOLD: None, **_STOP, **_ANY,
    },
    _P.HELD: {_E.START: _P.WAITING, **_STOP, **_ANY},
    _P.STOPPING: {
        _E.STOP_DONE: _P.STOPPED, _E.DEVICE_ERROR: ByBudget(_E.RETRY, _E.GIVE_UP, "retries"),
        _E.RETRY: None, _E.GIVE_UP: _P.FAULTED, _E.FAULT: _P.FAULTED, **_ABORT, **_ANY,
    },
    _P.FAULTED: {_E.RESET: _P.RESETTING, _E.STOP: _P.FAULTED, **_ANY},
})

#: Events that carry a reason (a rule passes the reason on to these only).
REASONED = frozenset({_E.STOP, _E.UNEXPECTED, _E.RE_ORIENT, _E.REJECT, _E.REJECTED,
                      _E.FAULT, _E.GIVE_UP, _E.ABORT, _E.LOST, _E.DEVICE_ERROR, _E.RETRY,
                      _E.RESTART})

#: PackML state of each phase (Execute with a hold pending reports "Holding").
PACKML: Mapping[Phase, str] = MappingProxyType({
    _P.STOPPED: "Stopped", _P.RESETTING: "Resetting", _P.IDLE: "Idle",
    **{p: "Execute" for p in CYCLE_PHASES}, _P.WAITING: "Execute", _P.HELD: "Held",
    _P.STOPPING: "Stopping", _P.FAULTED: "Aborted",
})


class MachineError(ValueError):
    """Base of the state machine's errors; the state is unchanged when raised."""


class IllegalTransition(MachineError):
    """An event the current phase does not allow."""

    def __init__(self, phase: Phase, event: EventType) -> None:
        allowed = ", ".join(e.value for e in TRANSITIONS[phase])
        super().__init__(
            f"{event.value!r} is not allowed while {phase.value} (allowed: {allowed})"
        )
        self.phase = phase
        self.event = event


class UnknownPart(MachineError):
    """A part type that is not in the station's library."""


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened to a station, at station time ``t_s`` (seconds).

    Attributes
    ----------
    type : EventType
    t_s : float
        Time on the station's clock (simulated seconds on a simulated station).
    part : str or None
        ``SELECT_PART``: the part type to switch to. ``EJECTED``: the part type the
        plan recognised (multi-part plans).
    edge : (int, int) or None
        ``EJECTED``: the edge the part ends on.
    reason : str or None
        The events of :data:`REASONED`: what went wrong (or why the station stops).
    library : tuple of str or None
        ``LIBRARY_CHANGED``: the station's part types now.
    """

    type: EventType
    t_s: float
    part: str | None = None
    edge: tuple[int, int] | None = None
    reason: str | None = None
    library: tuple[str, ...] | None = None


@dataclass(frozen=True, slots=True)
class Transition:
    """One table entry fired by :func:`step` (a ``.../state`` publication when
    :attr:`changed`).

    Attributes
    ----------
    event : EventType
    phase, previous_phase : Phase
        After and before the entry.
    state, previous : str
        PackML state after and before.
    part : str or None
        Selected part type after the entry.
    seq : int
    t_s : float
        When the phase now in force was entered, station seconds.
    reason : str or None
    """

    event: EventType
    phase: Phase
    previous_phase: Phase
    state: str
    previous: str
    part: str | None
    seq: int
    t_s: float
    reason: str | None = None

    @property
    def changed(self) -> bool:
        """Whether the phase or the PackML state changed."""
        return self.phase is not self.previous_phase or self.state != self.previous

    def to_dict(self) -> dict[str, object]:
        """The ``.../state`` document (without ``station``)."""
        doc: dict[str, object] = {
            "state": self.state, "phase": self.phase.value, "previous": self.previous,
            "previous_phase": self.previous_phase.value, "event": self.event.value,
            "part": self.part, "seq": self.seq, "t_s": round(self.t_s, 4),
        }
        if self.reason:
            doc["reason"] = self.reason
        return doc


@dataclass(frozen=True, slots=True)
class PartResult:
    """One finished part (the ``.../event`` publication).

    ``result`` is ``oriented`` (single-part plan reached its goal), ``recognized``
    (a multi-part plan reached the goal of the part type it recognised), ``recovered``
    (reached the goal after at least one recovery) or ``rejected``.
    """

    seq: int
    part: str | None
    result: str
    actions: int
    cycle_s: float
    final_edge: tuple[int, int] | None
    recoveries: int = 0
    reason: str | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "seq": self.seq,
            "part": self.part,
            "result": self.result,
            "actions": self.actions,
            "cycle_s": round(self.cycle_s, 6),
            "final_edge": list(self.final_edge) if self.final_edge else None,
            "recoveries": self.recoveries,
            "reason": self.reason,
        }


@dataclass(frozen=True, slots=True)
class Counters:
    """PackML-style production counters; every part is counted exactly once.

    ``parts_in == oriented + sum(recognized) + recovered + rejected + (1 if a part is
    in hand)``.
    """

    parts_in: int = 0
    oriented: int = 0
    recognized: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    recovered: int = 0
    rejected: int = 0
    actions: int = 0
    unexpected_readings: int = 0
    faults: int = 0
    last_cycle_s: float | None = None
    total_cycle_s: float = 0.0
    time_in_state_s: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def finished(self) -> int:
        return self.oriented + sum(self.recognized.values()) + self.recovered + self.rejected

    @property
    def fed(self) -> int:
        """Parts that left the station oriented."""
        return self.finished - self.rejected

    @property
    def mean_cycle_s(self) -> float | None:
        return self.total_cycle_s / self.fed if self.fed else None

    def to_dict(self) -> dict[str, object]:
        return {
            "parts_in": self.parts_in,
            "oriented": self.oriented,
            "recognized": dict(self.recognized),
            "recovered": self.recovered,
            "rejected": self.rejected,
            "actions": self.actions,
            "unexpected_readings": self.unexpected_readings,
            "faults": self.faults,
            "last_cycle_s": self.last_cycle_s,
            "mean_cycle_s": self.mean_cycle_s,
            "time_in_state_s": {k: round(v, 6) for k, v in self.time_in_state_s.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> Counters:
        """Inverse of :meth:`to_dict` (persisted counters); ignores derived keys."""

        def i(key: str) -> int:
            v = d.get(key, 0)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"counter {key!r}: expected an integer >= 0, got {v!r}")
            return v

        rec = d.get("recognized", {})
        tis = d.get("time_in_state_s", {})
        if not isinstance(rec, dict) or not isinstance(tis, dict):
            raise ValueError("counters: 'recognized' and 'time_in_state_s' must be objects")
        last = d.get("last_cycle_s")
        mean = d.get("mean_cycle_s")
        c = cls(
            parts_in=i("parts_in"), oriented=i("oriented"),
            recognized=MappingProxyType({str(k): int(v) for k, v in rec.items()}),
            recovered=i("recovered"), rejected=i("rejected"), actions=i("actions"),
            unexpected_readings=i("unexpected_readings"), faults=i("faults"),
            last_cycle_s=float(last) if isinstance(last, int | float) else None,
            time_in_state_s=MappingProxyType({str(k): float(v) for k, v in tis.items()}),
        )
        total = float(mean) * c.fed if isinstance(mean, int | float) else 0.0
        # A part in hand when the daemon stopped was counted rejected on the way out.
        return replace(c, total_cycle_s=total, parts_in=max(c.parts_in, c.finished))


@dataclass(frozen=True, slots=True)
class StationState:
    """A station's whole state (immutable; :func:`step` makes the next one).

    Attributes
    ----------
    phase : Phase
    library : tuple of str
        Part types the station can feed.
    part : str or None
        Selected part type.
    pending_part : str or None
        Part type to switch to when the part in hand is finished.
    mixed : bool
        The station runs one multi-part plan (results are ``recognized``).
    hold_requested : bool
        A hold is pending until the part in hand is finished.
    seq : int
        Sequence number of the part in hand (or of the last one).
    actions, recoveries : int
        Of the part in hand.
    cycle_start_s, entered_s : float
        When the part in hand arrived; when the phase was entered.
    counters : Counters
    last_result : PartResult or None
        Set by the step that finished a part, None after any other step.
    last_reason : str or None
        Reason of the last fault or rejection.
    retries : int
        Device errors since the budget last started again (WAITING, RESETTING).
    resume : bool
        A restart is in progress: ``reset_done`` goes on to WAITING.
    transitions : tuple of Transition
        The table entries the last step fired, in order.
    """

    phase: Phase
    library: tuple[str, ...]
    part: str | None = None
    pending_part: str | None = None
    mixed: bool = False
    hold_requested: bool = False
    seq: int = 0
    actions: int = 0
    recoveries: int = 0
    cycle_start_s: float = 0.0
    entered_s: float = 0.0
    counters: Counters = field(default_factory=Counters)
    last_result: PartResult | None = None
    last_reason: str | None = None
    max_recoveries: int = 2
    retries: int = 0
    max_retries: int = 3
    resume: bool = False
    transitions: tuple[Transition, ...] = ()

    @property
    def packml(self) -> str:
        return packml_state(self)

    @property
    def in_cycle(self) -> bool:
        return self.phase in CYCLE_PHASES


def initial_state(
    library: tuple[str, ...],
    part: str | None = None,
    *,
    mixed: bool = False,
    counters: Counters | None = None,
    t_s: float = 0.0,
    max_recoveries: int = 2,
) -> StationState:
    """A STOPPED station with its library and selected part (default: the first)."""
    if not library:
        raise UnknownPart("a station needs at least one part type")
    if part is None:
        part = library[0]
    if part not in library:
        raise UnknownPart(f"unknown part type {part!r}; the library has {', '.join(library)}")
    if max_recoveries < 0:
        raise ValueError(f"max_recoveries: expected >= 0, got {max_recoveries}")
    c = counters or Counters()
    return StationState(phase=Phase.STOPPED, library=tuple(library), part=part, mixed=mixed,
                        counters=c, seq=c.parts_in, entered_s=t_s, cycle_start_s=t_s,
                        max_recoveries=max_recoveries)


def packml_state(state: StationState) -> str:
    """The PackML state name of a station."""
    if state.hold_requested and state.phase in CYCLE_PHASES:
        return "Holding"
    return PACKML[state.phase]


def _finish(state: StationState, t_s: float, result: str, *, part: str | None,
            edge: tuple[int, int] | None, reason: str | None) -> StationState:
    c = state.counters
    cycle = max(0.0, t_s - state.cycle_start_s)
    if result == "rejected":
        c = replace(c, rejected=c.rejected + 1)
    else:
        c = replace(c, last_cycle_s=cycle, total_cycle_s=c.total_cycle_s + cycle)
        if result == "oriented":
            c = replace(c, oriented=c.oriented + 1)
        elif result == "recovered":
            c = replace(c, recovered=c.recovered + 1)
        else:
            name = part or "?"
            rec = dict(c.recognized)
            rec[name] = rec.get(name, 0) + 1
            c = replace(c, recognized=MappingProxyType(rec))
    res = PartResult(seq=state.seq, part=part, result=result, actions=state.actions,
                     cycle_s=cycle, final_edge=edge, recoveries=state.recoveries, reason=reason)
    new_part = state.pending_part or state.part
    return replace(state, counters=c, last_result=res, part=new_part, pending_part=None,
                   last_reason=reason if result == "rejected" else state.last_reason)


def step(state: StationState, event: Event) -> StationState:
    """Apply one event; return the next state.

    The returned state's :attr:`~StationState.transitions` are the table entries the
    event fired, in order (one, or those a :class:`Then` or :class:`ByBudget` rule
    names); its :attr:`~StationState.last_result` is the part the step finished, if any.

    Raises
    ------
    IllegalTransition
        The event is not allowed in ``state.phase`` (the state is unchanged).
    UnknownPart
        ``SELECT_PART`` of a part type not in the library, or ``LIBRARY_CHANGED`` to
        an empty library (the state is unchanged).
    """
    fired: list[Transition] = []
    s = _fire(replace(state, last_result=None, transitions=()), event, fired)
    return replace(s, transitions=tuple(fired))


def _fire(state: StationState, event: Event, fired: list[Transition]) -> StationState:
    table = TRANSITIONS[state.phase]
    if event.type not in table:
        raise IllegalTransition(state.phase, event.type)
    target = table[event.type]
    if isinstance(target, Then):
        for e in target.events:
            state = _fire(state, _passed_on(event, e), fired)
        return state
    after = _apply(state, event, None if isinstance(target, ByBudget) else target)
    fired.append(Transition(
        event=event.type, phase=after.phase, previous_phase=state.phase,
        state=packml_state(after), previous=packml_state(state), part=after.part,
        seq=after.seq, t_s=after.entered_s, reason=event.reason))
    if isinstance(target, ByBudget):
        left = target.lasts(after)
        after = _fire(after, _passed_on(event, target.within if left else target.spent), fired)
    return after


def _passed_on(event: Event, etype: EventType) -> Event:
    """The event a rule fires: same time, and the reason where the event takes one."""
    return Event(etype, event.t_s, reason=event.reason if etype in REASONED else None)


def _apply(state: StationState, event: Event, target: Phase | None) -> StationState:
    """One table entry's effect: the event's own changes, then the phase entered."""
    e, t = event.type, event.t_s
    s = state

    if e is EventType.SELECT_PART:
        if event.part not in state.library:
            raise UnknownPart(
                f"unknown part type {event.part!r}; the library has {', '.join(state.library)}"
            )
        if state.in_cycle:
            pending = None if event.part == state.part else event.part
            return replace(s, pending_part=pending)
        return replace(s, part=event.part, pending_part=None)

    if e is EventType.LIBRARY_CHANGED:
        library = tuple(event.library or ())
        if not library:
            raise UnknownPart("a station needs at least one part type")
        part = s.part if s.part in library else library[0]
        pending = s.pending_part if s.pending_part in library else None
        return replace(s, library=library, part=part, pending_part=pending)

    if e is EventType.HOLD and target is None:  # a cycle phase: hold after this part
        return replace(s, hold_requested=True)
    if e is EventType.START:
        s = replace(s, hold_requested=False)
    if e in (EventType.RESET, EventType.RESTART, EventType.RESET_DONE, EventType.PART_ARRIVED,
             EventType.STOP, EventType.STOP_DONE):
        s = replace(s, retries=0)  # the retry budget starts again
    c = s.counters
    if e is EventType.PART_ARRIVED:
        s = replace(s, seq=c.parts_in + 1, actions=0, recoveries=0, cycle_start_s=t,
                    counters=replace(c, parts_in=c.parts_in + 1))
    elif e is EventType.ACT:
        s = replace(s, actions=s.actions + 1, counters=replace(c, actions=c.actions + 1))
    elif e is EventType.UNEXPECTED:
        s = replace(s, counters=replace(c, unexpected_readings=c.unexpected_readings + 1),
                    last_reason=event.reason)
    elif e is EventType.RE_ORIENT:
        s = replace(s, recoveries=s.recoveries + 1)
    elif e is EventType.REJECT:
        s = replace(s, last_reason=event.reason)
    elif e is EventType.FAULT:
        s = replace(s, counters=replace(c, faults=c.faults + 1), last_reason=event.reason)
    elif e is EventType.DEVICE_ERROR:
        s = replace(s, counters=replace(c, faults=c.faults + 1), last_reason=event.reason,
                    retries=s.retries + 1)
    elif e is EventType.RESTART:
        s = replace(s, resume=True)
    elif e is EventType.EJECTED:
        if s.recoveries:
            result = "recovered"
        elif s.mixed:
            result = "recognized"
        else:
            result = "oriented"
        s = _finish(s, t, result, part=event.part or s.part, edge=event.edge, reason=None)
    elif e is EventType.REJECTED:
        s = _finish(s, t, "rejected", part=s.part, edge=None,
                    reason=event.reason or s.last_reason or "rejected")
    elif e is EventType.LOST and state.in_cycle:  # the part in hand left mid-plan
        s = _finish(s, t, "rejected", part=s.part, edge=None,
                    reason=event.reason or "lost")
    elif e is EventType.LOST:
        # Its entry was persisted on arrival (parts_in counts it, state.seq is its number);
        # an entry that never reached the disk is counted in here, never reused.
        n = max(c.parts_in, c.finished + 1)
        s = replace(s, seq=n, actions=0, recoveries=0, cycle_start_s=t,
                    counters=replace(c, parts_in=n))
        s = _finish(s, t, "rejected",
                    part=event.part or s.part, edge=None,
                    reason=event.reason or "lost: daemon restarted")
        s = replace(s, part=state.part)  # the selection in force is kept

    if target is None:
        return s
    # Leaving a cycle phase for STOPPING or FAULTED: the part in hand is rejected
    # (counted and reported, never silently lost).
    if state.in_cycle and target in (Phase.STOPPING, Phase.FAULTED):
        why = event.reason or ("stopped" if target is Phase.STOPPING else "fault")
        s = _finish(s, t, "rejected", part=s.part, edge=None, reason=why)
    if (e in (EventType.EJECTED, EventType.REJECTED)
            or (e is EventType.LOST and state.in_cycle)) and s.hold_requested:
        target = Phase.HELD
    if e is EventType.RESET_DONE and s.resume:  # a restart: the station goes on waiting
        target = Phase.WAITING
    if target is not Phase.RESETTING:
        s = replace(s, resume=False)
    if target in (Phase.STOPPING, Phase.STOPPED, Phase.FAULTED, Phase.IDLE):
        s = replace(s, hold_requested=False)
    return _enter(s, target, t)


def _enter(s: StationState, target: Phase, t_s: float) -> StationState:
    name = packml_state(s)
    spent = max(0.0, t_s - s.entered_s)
    tis = dict(s.counters.time_in_state_s)
    tis[name] = tis.get(name, 0.0) + spent
    counters = replace(s.counters, time_in_state_s=MappingProxyType(tis))
    return replace(s, phase=target, entered_s=t_s, counters=counters)
