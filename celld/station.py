"""The station runner: the async I/O shell around the pure state machine.

One :class:`StationRunner` per station. It owns the station's devices, feeds every
completion into :func:`celld.machine.step`, and publishes each transition, finished
part and sensing on the station's telemetry sinks (Zenoh, Rerun, the log). The machine
decides what is legal; the runner only does what the current phase asks:

* RESETTING: clear a drive fault, enable, home, fence to its home angle, belt on.
* WAITING: wait for the selected part type's plan (from the cache: never for planning
  when it is cached), then for a part on the curtain. The plan in force for a part is
  the one selected when it arrived.
* CATCHING -> SENSING -> ACTING ... -> EJECTING: execute the plan with the motions
  of :mod:`celld.execution`; every device call has a deadline.
* Error detection and recovery (thesis §6.11): an unexpected reading, or a part that
  never settles, restarts the plan from the root (the full state set) up to the
  machine's budget, then the part is rejected to the reject side; a device fault
  mid-cycle clears the fault (fault reset, enable, home) and re-orients the part from
  the root, or gives up (FAULTED, part counted rejected).
* STOPPING: quick stop, fence home, belt off.

Counters and the selected part are persisted (atomically) after every finished part
and on exit, and restored at start.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

import structlog
from structlog.contextvars import bound_contextvars

from celld.bus import CommandError
from celld.cache import PlanCache, PlanRequest, atomic_write_text
from celld.config import StationFile, TwinConfig
from celld.devices import StationDevices, open_devices
from celld.machine import (
    Counters,
    Event,
    EventType,
    IllegalTransition,
    MachineError,
    Phase,
    StationState,
    initial_state,
    packml_state,
    recovery_event,
)
from celld.machine import step as machine_step
from drivers.errors import DriverError, ImplausibleMask
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.mechanics.timing import SETTLE_S
from planning.orienting.execution import ExecutablePlan, Motion, NotExecutable, prepare_plan
from planning.orienting.plan import Act, Goal, UnexpectedReading

__all__ = ["StationRunner", "Telemetry"]

log = structlog.get_logger("celld.station")

E = EventType

#: Curtain polling period while waiting and settling, station seconds.
POLL_S = 0.1
#: Consecutive non-empty curtain scans that make an arrival (a flicker is one scan).
ARRIVAL_READS = 3
#: Curtain reads per sensing (majority of the plausible ones).
SENSE_READS = 5
SENSE_GAP_S = 0.05
#: Attempts at clearing a device fault before the station gives up.
RECOVERY_ATTEMPTS = 4
#: Wall seconds between recovery attempts grow by this much each time (0.5, 1, 1.5 s).
RECOVERY_BACKOFF_S = 0.5


class Telemetry(Protocol):
    """Where a station's transitions, finished parts and readings go."""

    def state(self, station: str, doc: Mapping[str, Any]) -> None: ...
    def event(self, station: str, doc: Mapping[str, Any]) -> None: ...
    def sensor(self, station: str, doc: Mapping[str, Any]) -> None: ...
    def motion(self, station: str, fence_deg: float, t_s: float) -> None: ...
    # Optional: ``belt(station, speed_mm_s, t_s)`` when the belt starts or stops.
    def plan(self, station: str, ex: ExecutablePlan, node: Any) -> None: ...


class _Unsettled(Exception):
    """The part did not come to rest (or vanished) within the catch deadline."""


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
    ) -> None:
        self.sf = sf
        self.name = sf.station.name
        self.cell = cell
        self.cache = cache
        self.time_scale = time_scale
        self.telemetry: list[Telemetry] = list(telemetry or [])
        self._open_devices = device_opener
        self._state_path = state_dir / "stations" / f"{self.name}.json"
        self.library = sf.station.part_names
        supply = sf.sim.supply if sf.sim is not None else None
        self.mixed = supply is not None and len(supply) > 1
        self.supply: tuple[str, ...] | None = supply
        labels = ("+".join(supply),) if self.mixed and supply else self.library
        counters, part = self._restore(labels)
        if part is None:
            part = labels[0] if self.mixed else (sf.station.part or labels[0])
        self.state: StationState = initial_state(labels, part, mixed=self.mixed,
                                                 counters=counters)
        self.devices: StationDevices | None = None
        self.log = log.bind(station=self.name)
        self._changed = asyncio.Event()
        self._work: asyncio.Task[None] | None = None
        self._loop_task: asyncio.Task[None] | None = None
        self._exec: dict[str, ExecutablePlan] = {}
        self._errors: dict[str, str] = {}
        self._planning: asyncio.Task[None] | None = None
        self._autostart = sf.station.autostart
        self._done_since_changeover = 0
        self._t0 = time.monotonic()
        self._persist_dirty = False
        self._persist_task: asyncio.Task[None] | None = None
        self.first_action_at: float | None = None  # monotonic time of the last first action

    # ------------------------------------------------------------------ persistence

    def _restore(self, labels: tuple[str, ...]) -> tuple[Counters | None, str | None]:
        try:
            doc = json.loads(self._state_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None, None
        except (OSError, ValueError) as exc:
            log.warning("persisted station state unreadable; starting from zero",
                        station=self.sf.station.name, path=str(self._state_path), error=str(exc))
            return None, None
        try:
            counters = Counters.from_dict(doc["counters"])
        except (KeyError, TypeError, ValueError) as exc:
            log.warning("persisted counters invalid; starting from zero",
                        station=self.sf.station.name, error=str(exc))
            return None, None
        part = doc.get("part")
        return counters, part if part in labels else None

    def _persist_doc(self) -> str:
        return json.dumps({"station": self.name, "part": self.state.part,
                           "counters": self.state.counters.to_dict()}, indent=1)

    def _write(self, text: str) -> None:
        try:
            atomic_write_text(self._state_path, text)
        except OSError as exc:
            self.log.error("cannot persist counters", path=str(self._state_path),
                           error=str(exc))

    def persist(self) -> None:
        """Write counters and the selected part atomically, now (never raises)."""
        self._write(self._persist_doc())

    def persist_soon(self) -> None:
        """Persist from a worker thread (an fsync must not stall the event loop);
        writes are serialised and coalesced, the latest state always wins."""
        self._persist_dirty = True
        if self._persist_task is None or self._persist_task.done():
            self._persist_task = asyncio.ensure_future(self._persist_worker())

    async def _persist_worker(self) -> None:
        while self._persist_dirty:
            self._persist_dirty = False
            await asyncio.to_thread(self._write, self._persist_doc())

    # ------------------------------------------------------------------ plans

    def requests(self) -> list[PlanRequest]:
        """The plan requests of this station (one per part type, or one mixed)."""
        sf = self.sf
        limit = sf.fence.max_action_deg
        if self.mixed and self.supply:
            files = [sf.part_file(n) for n in self.supply]
            return [PlanRequest(tuple(f.part for f in files), sf.sensor, sf.planner,
                                max_action_deg=limit,
                                tolerances=tuple(f.tolerance for f in files))]
        return [PlanRequest((pf.part,), sf.sensor, sf.planner, max_action_deg=limit,
                            tolerances=(pf.tolerance,))
                for pf in sf.station.parts]

    async def prepare_plans(self, *, replan: bool = False) -> dict[str, Any]:
        """Make sure every part type has a plan (cache first) and its motions."""
        sf = self.sf
        reqs = self.requests()
        entries = await self.cache.warm(reqs, logger=self.log)
        ready, failed = [], []
        for req, entry in zip(reqs, entries, strict=True):
            label = req.label
            if entry.plan is None:
                self._errors[label] = entry.error or "no plan"
                self._exec.pop(label, None)
                failed.append(label)
                continue
            current = self._exec.get(label)
            if current is not None and current.plan == entry.plan and not replan:
                ready.append(label)
                continue
            try:
                twin = sf.twin or TwinConfig()
                geometry = StationGeometry(Belt(**asdict(sf.belt)), Fence(
                    **asdict(sf.fence), stop_height_mm=twin.stop_height_mm,
                    pivot_radius_mm=twin.pivot_radius_mm))
                ex = await asyncio.to_thread(
                    prepare_plan, entry.plan, req.parts, sf.sensor, geometry,
                    min_action_range_deg=sf.planner.min_action_range_deg,
                    supports=twin.supports)
            except NotExecutable as exc:
                self._errors[label] = str(exc)
                self._exec.pop(label, None)
                failed.append(label)
                self.log.warning("plan not executable on this station", part=label,
                                 reason=str(exc))
                continue
            self._exec[label] = ex
            self._errors.pop(label, None)
            ready.append(label)
        self._changed.set()
        return {"ready": ready, "failed": {k: self._errors[k] for k in failed}}

    def replace_station_file(self, sf: StationFile) -> None:
        """Adopt a re-read station file (same station name; library may have changed)."""
        self.sf = sf
        self.library = sf.station.part_names
        if not self.mixed:
            st = self.state
            if st.part not in self.library:
                self.log.warning("selected part left the library; switching",
                                 old=st.part, new=self.library[0])
            self.state = _with_library(st, self.library)
        self._exec = {k: v for k, v in self._exec.items() if k in self.state.library}

    def plan_status(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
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
                out[label] = {"ok": None, "error": "planning"}
        return out

    # ------------------------------------------------------------------ state & telemetry

    def _now(self) -> float:
        return self.devices.now() if self.devices is not None else time.monotonic() - self._t0

    def feed(self, etype: EventType, **kw: Any) -> StationState:
        """Apply one event to the machine and publish what changed."""
        before = self.state
        after = machine_step(before, Event(etype, self._now(), **kw))
        self.state = after
        if after.phase is not before.phase or packml_state(after) != packml_state(before):
            doc = {"station": self.name, "state": packml_state(after),
                   "phase": after.phase.value, "previous": packml_state(before),
                   "previous_phase": before.phase.value, "event": etype.value,
                   "part": after.part, "seq": after.seq, "t_s": round(after.entered_s, 4)}
            if kw.get("reason"):
                doc["reason"] = kw["reason"]
            fields = {k: v for k, v in doc.items() if k not in ("station", "event")}
            self.log.info("transition", trigger=etype.value, **fields)
            for t in self.telemetry:
                t.state(self.name, doc)
        if after.last_result is not None:
            ev = after.last_result.to_dict()
            self.log.info("part finished", **ev)
            for t in self.telemetry:
                t.event(self.name, ev)
            self.persist_soon()
        self._changed.set()
        return after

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
            "last_reason": st.last_reason,
            "plans": self.plan_status(),
            "simulated": self.sf.simulated,
            "time_scale": self.devices.scale if self.devices is not None else None,
            "t_s": round(self._now(), 3),
        }

    # ------------------------------------------------------------------ commands

    async def command(self, cmd: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """Run a command from Zenoh (on the loop); :class:`CommandError` refuses it."""
        try:
            if cmd == "part":
                return self._cmd_part(str(args["part"]))
            if cmd == "fault":
                return await self._cmd_fault(str(args["fault"]))
            if cmd == "start":
                self._check_plan(self.state.part)
                self.feed(E.START)
            elif cmd == "stop":
                self.feed(E.STOP)
                self._cancel_work()
            elif cmd == "hold":
                waiting = self.state.phase is Phase.WAITING
                self.feed(E.HOLD)
                if waiting:
                    self._cancel_work()
            elif cmd == "reset":
                self.feed(E.RESET)
            else:
                raise CommandError(f"unknown command {cmd!r}")
        except IllegalTransition as exc:
            raise CommandError(f"{cmd}: {exc}") from None
        return {"state": packml_state(self.state), "phase": self.state.phase.value,
                "part": self.state.part}

    def _check_plan(self, label: str | None) -> None:
        if label in self._errors:
            raise CommandError(f"no plan for part type {label!r}: {self._errors[label]}")

    def _cmd_part(self, name: str) -> dict[str, Any]:
        if self.mixed:
            raise CommandError(
                f"station {self.name!r} has a mixed supply ({', '.join(self.supply or ())}) "
                "oriented with one multi-part plan; there is no part type to select")
        if name not in self.library:
            raise CommandError(f"unknown part type {name!r}; the library has "
                               f"{', '.join(self.library)}")
        self._check_plan(name)
        try:
            self.feed(E.SELECT_PART, part=name)
        except MachineError as exc:
            raise CommandError(str(exc)) from None
        self._apply_supply(name)
        st = self.state
        return {"part": st.part, "pending_part": st.pending_part,
                "state": packml_state(st), "planned": name in self._exec}

    async def _cmd_fault(self, kind: str) -> dict[str, Any]:
        if self.devices is None:
            raise CommandError("devices are not open yet")
        try:
            what = await self.devices.inject(kind)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        self.log.warning("fault injected", fault=kind, what=what)
        return {"fault": kind, "injected": what}

    def _apply_supply(self, name: str) -> None:
        """A simulated supply follows the selection: the next arrival is of this type."""
        if self.devices is not None and self.devices.simulated and not self.mixed:
            self.devices.set_supply((self.sf.part_file(name).part,))

    def _cancel_work(self) -> None:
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
                self._apply_supply(self.state.part)

    async def run(self) -> None:
        """The station's loop (until cancelled): reset, then do what each phase asks."""
        assert self.devices is not None, "open() first"
        with bound_contextvars(station=self.name):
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
                job = {Phase.RESETTING: self._reset_sequence, Phase.WAITING: self._cycle,
                       Phase.STOPPING: self._stop_sequence}.get(ph)
                if job is None:
                    self._changed.clear()
                    await self._changed.wait()
                    continue
                await self._run_job(job)

    async def _run_job(self, job: Callable[[], Any]) -> None:
        phase = self.state.phase
        self._work = asyncio.ensure_future(job())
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
        if not isinstance(exc, DriverError):
            self.log.error("station job failed", phase=phase.value, error=reason,
                           exc_info=exc)
        else:
            self.log.error("device fault", phase=phase.value, error=reason)
        st = self.state
        with contextlib.suppress(MachineError):
            if st.phase is Phase.RECOVERING:
                self.feed(E.GIVE_UP, reason=reason)
            elif st.in_cycle:
                self.feed(E.FAULT, reason=reason)
                self.feed(E.GIVE_UP, reason=reason)
            elif st.phase is not Phase.FAULTED:
                self.feed(E.FAULT, reason=reason)

    async def shutdown(self) -> None:
        """SIGTERM: stop the current motion safely, fence home, persist, close devices."""
        with bound_contextvars(station=self.name):
            if self._persist_task is not None:
                with contextlib.suppress(BaseException):
                    await self._persist_task
            if self._loop_task is not None:
                self._loop_task.cancel()
                with contextlib.suppress(BaseException):
                    await self._loop_task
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
                self.persist()
                await self.devices.aclose()
            else:
                self.persist()

    def start_loop(self) -> asyncio.Task[None]:
        self._loop_task = asyncio.ensure_future(self.run())
        return self._loop_task

    # ------------------------------------------------------------------ motions

    @property
    def _dev(self) -> StationDevices:
        assert self.devices is not None
        return self.devices

    async def _sleep(self, station_s: float) -> None:
        await self._dev.clock.sleep(station_s)

    async def _move(self, target_deg: float, velocity_dps: float) -> None:
        dev = self._dev
        fence = dev.fence
        here = await fence.position_deg()
        duration = abs(target_deg - here) / velocity_dps
        timeout = dev.wall_s(duration) * 2.0 + 3.0
        await fence.move_to(target_deg, velocity_dps, timeout=timeout)
        for t in self.telemetry:
            t.motion(self.name, target_deg, dev.now())

    def _belt_telemetry(self, speed_mm_s: float) -> None:
        for t in self.telemetry:
            fn = getattr(t, "belt", None)  # optional: sinks written before it existed
            if fn is not None:
                fn(self.name, speed_mm_s, self._dev.now())

    async def _reset_sequence(self) -> None:
        dev = self._dev
        fence = dev.fence
        # Always: clears a drive FAULT and the backend's latched errors (EMCY, lost
        # heartbeat, bus errors); harmless on a healthy drive. The axis ends disabled.
        await fence.fault_reset()
        await fence.enable()
        if not fence.homed:  # the reference survives fault resets; home once per open
            await fence.home(timeout=dev.wall_s(180.0 / self.sf.fence.drop_speed_dps) + 5.0)
        await self._move(self.sf.fence.home_deg, self.sf.fence.drop_speed_dps)
        if dev.belt is not None:
            await dev.belt.start()
            speed = await dev.belt.speed_mm_s()
            self._belt_telemetry(speed)
        dev.after_reset()
        self.feed(E.RESET_DONE)

    async def _stop_sequence(self, *, disable: bool = False) -> None:
        dev = self._dev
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
            await self._move(self.sf.fence.home_deg, self.sf.fence.drop_speed_dps)
        if dev.belt is not None:
            with contextlib.suppress(DriverError):
                await dev.belt.stop()
                self._belt_telemetry(0.0)
        if disable:
            with contextlib.suppress(DriverError):
                await fence.disable()
        if self.state.phase is Phase.STOPPING:
            self.feed(E.STOP_DONE)

    async def _read(self) -> Any:
        """One plausible curtain reading or None (implausible: a flicker or an approach)."""
        try:
            return await self._dev.curtain.read()
        except ImplausibleMask:
            return None

    async def _wait_plan(self) -> ExecutablePlan:
        while True:
            label = self.state.part
            assert label is not None
            ex = self._exec.get(label)
            if ex is not None:
                return ex
            if label in self._errors:
                raise _NoPlan(label, self._errors[label])
            self.log.info("waiting for plan", part=label)
            self._changed.clear()
            await self._changed.wait()

    async def _wait_arrival(self) -> None:
        """Until something blocks the curtain on ARRIVAL_READS scans in a row: a part
        drifts through the beams for seconds, a flickering beam does not last."""
        run = 0
        while True:
            r = await self._read_lenient()
            run = run + 1 if r is None or r.mask else 0
            if run >= ARRIVAL_READS:
                return
            await self._sleep(POLL_S)

    async def _read_lenient(self) -> Any:
        """A reading, None for implausible; device errors other than a mask propagate."""
        return await self._read()

    async def _settle(self, *, catch_s: float | None, cap_s: float,
                      expected: Callable[[int], bool] | None = None,
                      slow: frozenset[int] = frozenset(),
                      slow_hold_s: float = 0.0) -> None:
        """Wait until the part rests: contact (beam 0), a reading unchanged for
        ``SETTLE_S`` *since contact*, and at least ``catch_s`` since contact.

        A part drifting toward the fence shows its arrival height on the curtain for
        seconds before it touches, so a reading only counts as steady from contact on.
        A steady reading that the node does not expect (``expected`` False) may be a
        part still turning slowly: it must stay unchanged three times as long before
        sensing goes on (and the plan's error detection decides). A reading in ``slow``
        (one a catch can hold that long while still turning: near a radius maximum, or
        where the height passes an extremum; see
        :func:`celld.execution.slow_readings`) is not trusted before ``slow_hold_s``
        since contact: at the root the orientation is unknown and such a part may still
        be on its way to another edge (thesis §5.2.1: a time bound within which the
        part aligns with high probability)."""
        dev = self._dev
        t0 = dev.now()
        contact: float | None = None
        last: int | None = None
        stable_since: float | None = None
        seen = False
        while True:
            r = await self._read()
            t = dev.now()
            if r is not None:
                if r.mask & 1 and contact is None:
                    contact = stable_since = t
                if r.count != last:
                    last, stable_since = r.count, t
            else:
                last, stable_since = None, None
            if (contact is not None and stable_since is not None and last
                    and (catch_s is None or t - contact >= catch_s)
                    and (last not in slow or t - contact >= slow_hold_s)):
                steady = t - stable_since
                if steady >= SETTLE_S and (expected is None or expected(last)):
                    return
                if steady >= 3 * SETTLE_S:
                    return
            if r is not None and r.mask:
                seen = True
            if t - t0 > cap_s:
                if not seen:
                    raise _Unsettled(f"part lost: the curtain saw nothing for {cap_s:.1f} s "
                                     "(it may have left the station unoriented)")
                raise _Unsettled(
                    f"the part did not settle within {cap_s:.1f} s (last reading {last})")
            await self._sleep(POLL_S)

    async def _sense(self) -> int:
        dev = self._dev
        counts: list[int] = []
        masks: list[int] = []
        implausible = 0
        for _ in range(SENSE_READS * 2):
            r = await self._read()
            if r is None:
                implausible += 1
            else:
                counts.append(r.count)
                masks.append(r.mask)
            if len(counts) >= SENSE_READS:
                break
            await self._sleep(SENSE_GAP_S)
        if len(counts) < (SENSE_READS + 1) // 2:
            raise _Unsettled(f"{implausible} of {implausible + len(counts)} curtain scans "
                             "were implausible")
        reading = int(statistics.median_low(counts))
        doc = {"seq": self.state.seq, "reading": reading, "mask": masks[counts.index(reading)],
               "beams": self.sf.sensor.beams, "samples": counts, "implausible": implausible,
               "t_s": round(dev.now(), 4)}
        for t in self.telemetry:
            t.sensor(self.name, doc)
        return reading

    async def _push(self, m: Motion) -> None:
        f = self.sf.fence
        assert m.action_deg is not None
        await self._move(m.tilt_deg, m.tilt_speed_dps)
        await self._sleep(m.slide_s)
        await self._move(m.action_deg, f.push_speed_dps)
        await self._move(0.0, f.drop_speed_dps)

    async def _leave(self, m: Motion, ex: ExecutablePlan) -> None:
        """Eject (tilt < 0: right side) or reject (tilt > 0: left side)."""
        f = self.sf.fence
        dev = self._dev
        await self._move(m.tilt_deg, m.tilt_speed_dps)
        await self._sleep(m.slide_s)
        await self._move(math.copysign(90.0, m.tilt_deg), f.drop_speed_dps)
        size = max(p.size_mm for p in ex.parts)
        v = self.sf.belt.speed_mm_s
        t0 = dev.now()
        cap = (f.length_mm + 4 * size) / v + 10.0
        while True:
            r = await self._read()
            if r is not None and r.mask == 0:
                break
            if dev.now() - t0 > cap:
                raise _Unsettled(f"the part did not leave within {cap:.0f} s")
            await self._sleep(POLL_S)
        # Below the curtain; let it drift clear of the fence's sweep back to home.
        await self._sleep((0.5 * f.length_mm + 2 * size) / v)
        await self._move(f.home_deg, f.drop_speed_dps)

    async def _recover(self) -> bool:
        """Clear a device fault: fault reset, enable, home; then check the curtain."""
        dev = self._dev
        fence = dev.fence
        for attempt in range(1, RECOVERY_ATTEMPTS + 1):
            if attempt > 1:
                await asyncio.sleep(RECOVERY_BACKOFF_S * (attempt - 1))  # wall seconds
            try:
                await fence.fault_reset()
                await fence.enable()
                if not fence.homed:
                    await fence.home(
                        timeout=dev.wall_s(180.0 / self.sf.fence.drop_speed_dps) + 5.0)
                await self._move(self.sf.fence.home_deg, self.sf.fence.drop_speed_dps)
                await dev.curtain.read()
            except ImplausibleMask:
                pass
            except DriverError as exc:
                self.log.warning("recovery attempt failed", attempt=attempt, error=str(exc))
                continue
            dev.after_reset()
            self.log.info("device recovered", attempt=attempt)
            return True
        return False

    # ------------------------------------------------------------------ one part

    async def _cycle(self) -> None:
        try:
            ex = await self._wait_plan()
        except _NoPlan as exc:
            self.feed(E.FAULT, reason=str(exc))
            return
        # The escapement (on a simulated station: the simulator's supply) releases one
        # part per cycle: the next part cannot arrive while this one is handled.
        self._dev.release_supply()
        await self._wait_arrival()
        self._dev.hold_supply()
        ex = await self._wait_plan()  # the selection in force when the part arrived
        self.feed(E.PART_ARRIVED)
        with bound_contextvars(cycle=self.state.seq, part=ex.label):
            await self._orient(ex)
        self._changeover()

    def _changeover(self) -> None:
        every = self.sf.station.changeover_every
        if not every or self.mixed or self.state.phase is not Phase.WAITING:
            return
        self._done_since_changeover += 1
        if self._done_since_changeover >= every:
            self._done_since_changeover = 0
            i = self.library.index(self.state.part) if self.state.part in self.library else -1
            for k in range(1, len(self.library) + 1):
                nxt = self.library[(i + k) % len(self.library)]
                if nxt in self._exec and nxt != self.state.part:
                    self.log.info("demonstration changeover", part=nxt)
                    self.feed(E.SELECT_PART, part=nxt)
                    self._apply_supply(nxt)
                    return

    async def _orient(self, ex: ExecutablePlan) -> None:
        root = ex.plan.root
        node = root
        catch_s: float | None = None
        need_catch = True
        first_action = True
        while True:
            try:
                # At the root the part first drifts down through the beams to the fence.
                cap = (3 * catch_s + 3 * SETTLE_S + 5.0) if catch_s is not None else (
                    self.sf.sensor.top_mm / self.sf.belt.speed_mm_s + ex.root_catch_cap_s
                    + 3 * SETTLE_S + 5.0)
                try:
                    # At the root (catch_s None) the orientation at contact is unknown.
                    await self._settle(
                        catch_s=catch_s, cap_s=cap, expected=_expects(node),
                        slow=ex.slow_readings if catch_s is None else frozenset(),
                        slow_hold_s=ex.root_catch_cap_s)
                    if need_catch:
                        self.feed(E.CAUGHT)
                        need_catch = False
                    for t in self.telemetry:
                        t.plan(self.name, ex, node)
                    reading = await self._sense()
                    branch = node.branch_for(reading)
                except (UnexpectedReading, _Unsettled) as exc:
                    if need_catch:
                        self.feed(E.CAUGHT)
                        need_catch = False
                    self.feed(E.UNEXPECTED, reason=str(exc))
                    ev = recovery_event(self.state)
                    if ev is E.RE_ORIENT:
                        self.feed(E.RE_ORIENT, reason=str(exc))
                        self.log.warning("re-orienting from the full state set", reason=str(exc))
                        node, catch_s = root, None
                        continue
                    self.feed(E.REJECT, reason=str(exc))
                    await self._leave(ex.reject, ex)
                    self.feed(E.REJECTED, reason=str(exc))
                    return
                step = branch.then
                if isinstance(step, Goal):
                    self.feed(E.GOAL)
                    await self._leave(ex.motion(step), ex)
                    self.feed(E.EJECTED, part=step.part, edge=step.edge)
                    return
                assert isinstance(step, Act)
                self.feed(E.ACT)
                if first_action:
                    self.first_action_at = time.monotonic()
                    first_action = False
                m = ex.motion(step)
                await self._push(m)
                self.feed(E.ACTION_DONE)
                need_catch = True
                node, catch_s = step.next, m.catch_s
            except DriverError as exc:
                reason = f"{type(exc).__name__}: {exc}"
                self.log.error("device fault during cycle", error=reason)
                self.feed(E.FAULT, reason=reason)
                if await self._recover():
                    self.feed(E.RECOVERED)
                    node, catch_s, need_catch = root, None, True
                    continue
                self.feed(E.GIVE_UP, reason=f"could not clear the fault: {reason}")
                return


def _expects(node: Any) -> Callable[[int], bool]:
    """Whether a reading falls in one of the node's branches."""

    def ok(reading: int) -> bool:
        try:
            node.branch_for(reading)
        except UnexpectedReading:
            return False
        return True

    return ok


class _NoPlan(Exception):
    def __init__(self, label: str, reason: str) -> None:
        super().__init__(f"no plan for part type {label!r}: {reason}")


def _with_library(st: StationState, library: tuple[str, ...]) -> StationState:
    from dataclasses import replace

    part = st.part if st.part in library else library[0]
    pending = st.pending_part if st.pending_part in library else None
    return replace(st, library=library, part=part, pending_part=pending)
