"""The station runner: the loop, its jobs and the lifecycle of one station.

One :class:`StationRunner` per station. It owns the station's devices, feeds every
completion into :func:`celld.machine.step`, and publishes each transition, finished
part and sensing on the station's telemetry sinks (Zenoh, Rerun, the log). The machine
decides what is legal and what follows; the runner only does what the current phase
asks:

* RESETTING: clear a drive fault, enable, home, fence to its home angle, belt on.
* WAITING: wait for the selected part type's plan (from the cache: never for planning
  when it is cached), then for a part on the curtain, and orient it
  (:class:`celld.station.cycle.Cycle`). The plan in force for a part is the one
  selected when it arrived.
* STOPPING: quick stop, fence home, belt off.
* A device error in WAITING or RESETTING is reported ``device_error``: the machine
  retries (the job runs again after a wall-clock backoff of 0.5, 1, 1.5 s, time for
  the device's own reconnect), then resets the devices (WAITING) or gives up
  (RESETTING). Any other job failure is reported ``abort`` (FAULTED).

Counters, the measured throughput per part type (:mod:`celld.station.throughput`) and
the selected part are persisted (atomically) after every finished part and on exit,
and restored at start (:mod:`celld.station.persistence`); a part's entry is written
synchronously when it arrives, before it is in hand. A part that was in
hand when the daemon died is counted rejected (``lost: daemon restarted``, machine
event ``lost``) when the loop starts, once the station's telemetry is up.

Alarms (:mod:`celld.station.alarms`): every machine step and every part type left
without a plan is handed to the station's :class:`~celld.station.alarms.AlarmWatch`,
which raises them on the station's :class:`~celld.station.alarms.AlarmList`
(persisted in ``state_dir/stations/<name>.alarms.json``); each raise and
acknowledgement goes to the telemetry sinks that have an ``alarm`` method.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Awaitable, Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

import structlog
from structlog.contextvars import bound_contextvars

from celld.bus import CommandError
from celld.cache import CachedPlan, PlanCache, PlanRequest, plan_request
from celld.config import StationFile
from celld.devices import StationDevices, open_devices, twin_station_for
from celld.machine import (
    Event,
    EventType,
    IllegalTransition,
    MachineError,
    Phase,
    StationState,
    initial_state,
    packml_state,
)
from celld.machine import step as machine_step
from celld.qualify import Qualification, qualification_status, qualify_spec, refusal
from celld.station.alarms import Alarm, AlarmList, AlarmWatch
from celld.station.commands import Commands
from celld.station.cycle import RECOVERY_BACKOFF_S, Cycle
from celld.station.persistence import CounterStore
from drivers.errors import DriverError
from planning.orienting.execution import ExecutablePlan, NotExecutable, prepare_plan

__all__ = ["LOST_REASON", "StationRunner", "Telemetry"]

log = structlog.get_logger("celld.station")

E = EventType

#: Why a part in hand at an unclean stop is counted rejected after the restart.
LOST_REASON = "lost: daemon restarted"


class Telemetry(Protocol):
    """Where a station's transitions, finished parts and readings go."""

    def state(self, station: str, doc: Mapping[str, Any]) -> None: ...
    def event(self, station: str, doc: Mapping[str, Any]) -> None: ...
    def sensor(self, station: str, doc: Mapping[str, Any]) -> None: ...
    def motion(self, station: str, fence_deg: float, t_s: float) -> None: ...
    # Optional: ``belt(station, speed_mm_s, t_s)`` when the belt starts or stops;
    # ``alarm(station, doc)`` for each alarm raised or acknowledged.
    def plan(self, station: str, ex: ExecutablePlan, node: Any) -> None: ...


class StationRunner:
    """Runs one station.

    Parameters
    ----------
    sf : StationFile
    cache : PlanCache
    state_dir : Path
        Counters are persisted in ``state_dir/stations/<name>.json``.
    cell : str
    time_scale : float, optional
        Simulated stations only (``celld run --time-scale``).
    telemetry : sequence of Telemetry
    device_opener : callable, optional
        Tests may inject their own (default :func:`celld.devices.open_devices`).
    wall_sleep : callable, optional
        Sleeps wall seconds (default :func:`asyncio.sleep`): the backoff between
        recovery attempts. Every other wait is on the devices' clock.
    """

    def __init__(
        self,
        sf: StationFile,
        cache: PlanCache,
        *,
        state_dir: Path,
        cell: str = "cell",
        time_scale: float | None = None,
        telemetry: list[Telemetry] | None = None,
        device_opener: Callable[..., Any] = open_devices,
        wall_sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
    ) -> None:
        self.sf = sf
        self.name = sf.station.name
        self.cell = cell
        self.cache = cache
        self.time_scale = time_scale
        self.telemetry: list[Telemetry] = list(telemetry or [])
        self.wall_sleep = wall_sleep
        self._open_devices = device_opener
        self.store = CounterStore(state_dir / "stations" / f"{self.name}.json", self.name)
        self.alarms = AlarmList(state_dir / "stations" / f"{self.name}.alarms.json",
                                self.name, bound=sf.alarms.history,
                                on_change=self._alarm_telemetry)
        self.alarm_watch = AlarmWatch(self.alarms, sf.alarms)
        supply = sf.sim.supply if sf.sim is not None else None
        self.mixed = supply is not None and len(supply) > 1
        self.supply: tuple[str, ...] | None = supply
        labels = ("+".join(supply),) if self.mixed and supply else sf.station.part_names
        restored = self.store.restore(labels)
        self.store.track(lambda: self.state)  # pub_seq reservations carry the state too
        counters, part = restored.counters, restored.part
        self._lost = restored.in_hand  # in hand at an unclean stop: counted when run() starts
        if part is None:
            part = labels[0] if self.mixed else (sf.station.part or labels[0])
        self.state: StationState = initial_state(labels, part, mixed=self.mixed,
                                                 counters=counters)
        self.devices: StationDevices | None = None
        self.log = log.bind(station=self.name)
        self.cycle = Cycle(self)
        self.commands = Commands(self)
        self._changed = asyncio.Event()
        self._work: asyncio.Task[None] | None = None
        self._backoff: tuple[Phase, float] | None = None  # a retry: wait before its job
        self._loop_task: asyncio.Task[None] | None = None
        self._exec: dict[str, ExecutablePlan] = {}
        self._errors: dict[str, str] = {}
        self._held: dict[str, ExecutablePlan] = {}  # refused by qualification
        self._qualification: dict[str, Qualification | None] = {}
        self._overrides: set[str] = set()  # cmd/part ... "override": true
        self._autostart = sf.station.autostart
        self._done_since_changeover = 0
        self._t0 = time.monotonic()
        self.first_action_at: float | None = None  # monotonic time of the last first action

    @property
    def library(self) -> tuple[str, ...]:
        """The station's part types (a mixed supply: the types of its one plan)."""
        return self.sf.station.part_names if self.mixed else self.state.library

    # ------------------------------------------------------------------ persistence

    def persist(self, *, final: bool = False) -> None:
        """Write counters and the selected part atomically, now (never raises);
        ``final``: the last write, after the station's last publication (its exact
        ``pub_seq`` numbers, :mod:`celld.station.persistence`)."""
        self.store.persist(self.state, final=final)

    def persist_soon(self) -> None:
        """Persist from a worker thread, coalesced; the latest state always wins."""
        self.store.persist_soon(lambda: self.state)

    # ------------------------------------------------------------------ plans

    def requests(self) -> list[PlanRequest]:
        """The plan requests of this station (one per part type, or one mixed)."""
        sf = self.sf
        if self.mixed and self.supply:
            return [plan_request(sf, [sf.part_file(n) for n in self.supply])]
        return [plan_request(sf, [pf]) for pf in sf.station.parts]

    async def prepare_plans(self, *, replan: bool = False) -> dict[str, Any]:
        """Make sure every part type has a plan (cache first) and its motions.

        Each part type is ready as soon as its own plan is (cached ones first, then the
        selected part type): one that takes long to plan, or fails, holds up no other.
        """
        reqs = sorted(self.requests(), key=lambda r: r.label != self.state.part)
        ready, failed = [], []
        async for req, entry in self.cache.entries(reqs, logger=self.log,
                                                   qualify=qualify_spec(self.sf)):
            if await self._adopt_plan(req, entry, replan=replan):
                ready.append(req.label)
            else:
                failed.append(req.label)
                self.alarm_watch.plan_failed(req.label, self._errors[req.label])
        return {"ready": ready, "failed": {k: self._errors[k] for k in failed}}

    async def _adopt_plan(self, req: PlanRequest, entry: CachedPlan, *, replan: bool) -> bool:
        """Put a part type's plan (or why it has none) in force; True when it has one."""
        sf, label = self.sf, req.label
        try:
            if entry.plan is None:
                self._errors[label] = entry.error or "no plan"
                self._exec.pop(label, None)
                return False
            self._qualification[label] = entry.qualification
            ex = self._exec.get(label) or self._held.get(label)
            if ex is None or ex.plan != entry.plan or replan:
                try:
                    ex = await asyncio.to_thread(
                        prepare_plan, entry.plan, req.parts, sf.sensor, sf.geometry,
                        min_action_range_deg=sf.planner.min_action_range_deg,
                        supports=twin_station_for(sf).supports, eject=sf.station.eject)
                except NotExecutable as exc:
                    self._errors[label] = str(exc)
                    self._exec.pop(label, None)
                    self.log.warning("plan not executable on this station", part=label,
                                     reason=str(exc))
                    return False
            refused = refusal(label, entry.qualification, sf.qualify,
                              override=label in self._overrides)
            if refused is not None:  # held until overridden (cmd/part ... "override")
                self._held[label] = ex
                self._errors[label] = refused
                self._exec.pop(label, None)
                self.log.warning("part type not qualified", part=label, reason=refused)
                return False
            self._held.pop(label, None)
            self._exec[label] = ex
            self._errors.pop(label, None)
            return True
        finally:
            self._changed.set()

    def replace_station_file(self, sf: StationFile) -> None:
        """Adopt a re-read station file (same station name; library may have changed)."""
        self.sf = sf
        self.alarm_watch.configure(sf.alarms)
        if not self.mixed:
            library = sf.station.part_names
            if self.state.part not in library:
                self.log.warning("selected part left the library; switching",
                                 old=self.state.part, new=library[0])
            self.feed(E.LIBRARY_CHANGED, library=library)
        # A plan's motions are for one eject mode: a changed [station] eject drops them
        # (prepare_plans makes the new mode's), never executes them with the other.
        self._exec = {k: v for k, v in self._exec.items()
                      if k in self.state.library and v.eject == sf.station.eject}

    def has_plan(self, label: str) -> bool:
        return label in self._exec

    def override_qualification(self, label: str) -> None:
        """Run part type ``label`` whatever its qualification says (until restart)."""
        self._overrides.add(label)
        held = self._held.pop(label, None)
        if held is not None:
            self._exec[label] = held
            self._errors.pop(label, None)
            self.log.warning("qualification overridden", part=label)
            self._changed.set()

    def check_plan(self, label: str | None) -> None:
        """Refuse (:class:`~celld.bus.CommandError`) a part type whose planning failed."""
        if label in self._errors:
            raise CommandError(f"no plan for part type {label!r}: {self._errors[label]}")

    def plan_for(self, label: str) -> ExecutablePlan | None:
        """The executable plan of a part type, if it is ready."""
        return self._exec.get(label)

    def plan_error(self, label: str) -> str | None:
        """Why a part type has no plan, if its planning failed."""
        return self._errors.get(label)

    async def changed(self) -> None:
        """Until the state or the plans change next."""
        self._changed.clear()
        await self._changed.wait()

    def plan_status(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        qualifying = {r.label for r in self.requests() if self.cache.qualifying(r)}
        for label in self.state.library:
            ex = self._exec.get(label)
            if ex is not None:
                p = ex.plan
                out[label] = {"ok": True, "worst_case_actions": p.worst_case_actions,
                              "expected_actions": p.expected_actions, "mode": p.mode,
                              "algorithm": p.algorithm}
            elif label in self._errors:
                out[label] = {"ok": False, "error": self._errors[label]}
            else:
                out[label] = {"ok": None,
                              "error": "qualifying" if label in qualifying else "planning"}
            q = qualification_status(label, self._qualification.get(label), self.sf.qualify,
                                     qualifying=label in qualifying,
                                     override=label in self._overrides)
            if q is not None:
                out[label]["qualification"] = q
        return out

    # ------------------------------------------------------------------ state & telemetry

    def _now(self) -> float:
        return self.devices.now() if self.devices is not None else time.monotonic() - self._t0

    def feed(self, etype: EventType, **kw: Any) -> StationState:
        """Apply one event to the machine and publish what changed: one ``.../state``
        document per table entry fired that changed the phase or the PackML state, then
        the finished part, if any."""
        t_s = self._now()
        after = machine_step(self.state, Event(etype, t_s, **kw))
        self.state = after
        self.store.throughput.observe(after, t_s)
        if etype is E.PART_ARRIVED:
            # The part's entry is on disk (fsync) before it is in hand, and before anyone
            # hears of it: a kill right after the publication finds it counted.
            self.persist()
        for tr in after.transitions:
            if not tr.changed:
                continue
            doc = {"station": self.name, **tr.to_dict()}
            fields = {k: v for k, v in doc.items() if k not in ("station", "event")}
            self.log.info("transition", trigger=tr.event.value, **fields)
            for t in self.telemetry:
                t.state(self.name, doc)
        if after.last_result is not None:
            ev = after.last_result.to_dict()
            self.log.info("part finished", **ev)
            for t in self.telemetry:
                t.event(self.name, ev)
            self.persist_soon()
        self.alarm_watch.observe(etype, after)
        self._changed.set()
        return after

    def _alarm_telemetry(self, alarm: Alarm) -> None:
        doc = {"station": self.name, **alarm.to_dict()}
        for t in self.telemetry:
            fn = getattr(t, "alarm", None)  # optional: sinks written before it existed
            if fn is not None:
                fn(self.name, doc)

    def status(self) -> dict[str, Any]:
        st = self.state
        return {
            "station": self.name,
            "cell": self.cell,
            "state": packml_state(st),
            "phase": st.phase.value,
            "part": st.part,
            "pending_part": st.pending_part,
            "parts": list(self.library),
            "mixed": self.mixed,
            "supply": list(self.supply) if self.supply else None,
            "hold_requested": st.hold_requested,
            "seq": st.seq,
            "counters": st.counters.to_dict(),
            "throughput": self.store.throughput.to_dict(),
            "last_reason": st.last_reason,
            "stop_reason": self.alarm_watch.stop_reason,
            "alarms_active": len(self.alarms.active),
            "plans": self.plan_status(),
            "simulated": self.sf.simulated,
            "time_scale": self.devices.scale if self.devices is not None else None,
            "t_s": round(self._now(), 3),
        }

    # ------------------------------------------------------------------ commands

    async def command(self, cmd: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """Run a command from Zenoh (on the loop); :class:`CommandError` refuses it."""
        return await self.commands.handle(cmd, args)

    def apply_supply(self, name: str) -> None:
        """A simulated supply follows the selection: the next arrival is of this type."""
        if self.devices is not None and self.devices.simulated and not self.mixed:
            self.devices.set_supply((self.sf.part_file(name).part,))

    def cancel_work(self) -> None:
        """Cancel the job in progress (the loop then does what the new phase asks)."""
        if self._work is not None and not self._work.done():
            self._work.cancel()

    # ------------------------------------------------------------------ lifecycle

    async def open(self) -> None:
        """Open the devices and set up the simulated supply."""
        self.devices = await self._open_devices(self.sf, time_scale=self.time_scale)
        if self.devices.simulated:
            if self.mixed and self.supply:
                self.devices.set_supply(tuple(self.sf.part_file(n).part for n in self.supply))
            else:
                assert self.state.part is not None
                self.apply_supply(self.state.part)

    async def run(self) -> None:
        """The station's loop (until cancelled): reset, then do what each phase asks."""
        assert self.devices is not None, "open() first"
        with bound_contextvars(station=self.name):
            self._count_lost()
            self.feed(E.RESET)
            while True:
                ph = self.state.phase
                if ph is Phase.IDLE and self._autostart:
                    label = self.state.part
                    if label in self._exec:
                        self._autostart = False
                        self.feed(E.START)
                        continue
                    if label in self._errors:
                        self._autostart = False
                        self.log.error("cannot start: no plan", part=label,
                                       reason=self._errors[label])
                job = {Phase.RESETTING: self._reset_sequence, Phase.WAITING: self._part,
                       Phase.STOPPING: self._stop_sequence}.get(ph)
                if job is None:
                    self._changed.clear()
                    await self._changed.wait()
                    continue
                await self._run_job(job)

    def _count_lost(self) -> None:
        """Count the part in hand at the last unclean stop rejected (once), and write
        the file without its marker."""
        if self._lost is None:
            return
        lost, self._lost = self._lost, None
        self.log.warning("the part in hand when the daemon stopped was lost",
                         seq=lost.seq, part=lost.part)
        self.feed(E.LOST, part=lost.part, reason=LOST_REASON)
        self.persist()

    async def _run_job(self, job: Callable[[], Awaitable[None]]) -> None:
        phase = self.state.phase
        retry, self._backoff = self._backoff, None
        backoff = retry[1] if retry is not None and retry[0] is phase else 0.0

        async def run() -> None:
            if backoff:  # inside the job: a stop or hold cancels the wait too
                await self.wall_sleep(backoff)
            await job()

        self._work = asyncio.ensure_future(run())
        try:
            await asyncio.wait({self._work})
        except asyncio.CancelledError:
            self._work.cancel()
            with contextlib.suppress(BaseException):
                await self._work
            raise
        work, self._work = self._work, None
        if work.cancelled():
            return
        exc = work.exception()
        if exc is None:
            if self.state.phase is phase and phase in (Phase.RESETTING, Phase.STOPPING):
                await asyncio.sleep(0)  # the job should have moved on; avoid spinning
            return
        reason = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, DriverError) and self.state.phase in (
                Phase.WAITING, Phase.RESETTING, Phase.STOPPING):
            self.log.warning("device error", phase=self.state.phase.value, error=reason)
            after = self.feed(E.DEVICE_ERROR, reason=reason)
            if any(t.event is E.RETRY for t in after.transitions):
                self._backoff = (after.phase, RECOVERY_BACKOFF_S * after.retries)
            return
        if not isinstance(exc, DriverError):
            self.log.error("station job failed", phase=phase.value, error=reason,
                           exc_info=exc)
        else:
            self.log.error("device fault", phase=phase.value, error=reason)
        try:
            self.feed(E.ABORT, reason=reason)
        except IllegalTransition as refused:  # no job runs in this phase: nothing to abort
            self.log.error("job failure not applied", error=str(refused))

    async def _part(self) -> None:
        await self.cycle.run()
        self._changeover()

    def _changeover(self) -> None:
        every = self.sf.station.changeover_every
        if not every or self.mixed or self.state.phase is not Phase.WAITING:
            return
        self._done_since_changeover += 1
        if self._done_since_changeover >= every:
            self._done_since_changeover = 0
            library = self.state.library
            i = library.index(self.state.part) if self.state.part in library else -1
            for k in range(1, len(library) + 1):
                nxt = library[(i + k) % len(library)]
                if nxt in self._exec and nxt != self.state.part:
                    self.log.info("demonstration changeover", part=nxt)
                    self.feed(E.SELECT_PART, part=nxt)
                    self.apply_supply(nxt)
                    return

    async def shutdown(self) -> None:
        """SIGTERM: stop the current motion safely, fence home, persist, close devices."""
        with bound_contextvars(station=self.name):
            await self.store.flush()
            if self._loop_task is not None:
                self._loop_task.cancel()
                with contextlib.suppress(BaseException):
                    await self._loop_task
            self._count_lost()  # stopped before the loop ran: count it now
            with contextlib.suppress(MachineError):
                if self.state.phase not in (Phase.STOPPED, Phase.STOPPING):
                    self.feed(E.STOP, reason="daemon stopping")
            if self.devices is not None:
                if self.state.phase is Phase.STOPPING:
                    try:
                        await self._stop_sequence(disable=True)
                    except Exception as exc:
                        self.log.error("safe stop failed", error=str(exc))
                        with contextlib.suppress(MachineError):
                            self.feed(E.FAULT, reason=f"safe stop failed: {exc}")
                self.persist(final=True)
                await self.devices.aclose()
            else:
                self.persist(final=True)
            await self.alarms.persisted()

    def start_loop(self) -> asyncio.Task[None]:
        self._loop_task = asyncio.ensure_future(self.run())
        return self._loop_task

    # ------------------------------------------------------------------ sequences

    def _belt_telemetry(self, speed_mm_s: float) -> None:
        assert self.devices is not None
        for t in self.telemetry:
            fn = getattr(t, "belt", None)  # optional: sinks written before it existed
            if fn is not None:
                fn(self.name, speed_mm_s, self.devices.now())

    async def _reset_sequence(self) -> None:
        dev = self.cycle.dev
        await self.cycle.home()
        if dev.belt is not None:
            await dev.belt.start()
            speed = await dev.belt.speed_mm_s()
            self._belt_telemetry(speed)
        await self.cycle.read()  # the curtain answers (a part in view is no error)
        self.feed(E.RESET_DONE)

    async def _stop_sequence(self, *, disable: bool = False) -> None:
        dev = self.cycle.dev
        fence = dev.fence
        with contextlib.suppress(DriverError):
            await fence.quick_stop()
        st = None
        with contextlib.suppress(DriverError):
            st = await fence.status()
        if st is None or not st.enabled:  # faulted, latched error or quick-stopped
            await fence.fault_reset()
            await fence.enable()
        if fence.homed:
            await self.cycle.move(self.sf.fence.home_deg, self.sf.fence.drop_speed_dps)
        if dev.belt is not None:
            with contextlib.suppress(DriverError):
                await dev.belt.stop()
                self._belt_telemetry(0.0)
        if disable:
            with contextlib.suppress(DriverError):
                await fence.disable()
        if self.state.phase is Phase.STOPPING:
            self.feed(E.STOP_DONE)
