"""One part through a station: arrival, settle, sense, push, leave, recover.

:class:`Cycle` is the WAITING job of a :class:`~celld.station.runner.StationRunner`:
it waits for a part, executes the plan in force when the part arrived with the
motions of :mod:`planning.orienting.execution` (every device call has a deadline), and reports
what happened to the machine (``caught``, ``act``, ``unexpected``, ``fault``, ...).
Where a report has several outcomes (an unexpected reading: re-orient or reject) the
machine decides, and the cycle does what the phase it reached asks.

* A part the station loses mid-plan (it left the belt, or passed the fence) is noticed
  the way a real station notices it, by the curtain: nothing in view for
  ``LOST_EMPTY_S`` after the part was seen, or for the whole catch deadline. (A part
  lost in the final tilt before the eject is not: at a tilted fence's stop the part
  may lie below the beams.) It is reported ``lost`` with a reason
  naming what happened and during which motion (on a simulated station the simulated
  world says how it left: ``lost: off the belt's right edge during the +127.9 deg
  push``), counted rejected, and the station waits for the next part.
* Error detection and recovery (thesis §6.11): an unexpected reading, or a part that
  never settles, is reported ``unexpected``; in SENSING the plan restarts from the
  root (the full state set), in REJECTING the part is rejected to the reject side. A
  device fault mid-cycle is reported ``fault``; the cycle clears it (fault reset,
  enable, home) and reports ``recovered`` (the part is re-oriented from the root) or
  ``give_up``.

Station time: every wait is in station seconds on the devices' clock; only the
backoff between recovery attempts is in wall seconds (the runner's ``wall_sleep``).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import statistics
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

from structlog.contextvars import bound_contextvars

from celld.devices import StationDevices
from celld.machine import EventType, Phase
from drivers.curtain import CurtainReading
from drivers.errors import DriverError, ImplausibleMask, StopSignalMissed
from drivers.world import Stop
from planning.mechanics.timing import (
    ARRIVAL_READS,
    LOST_EMPTY_S,
    POLL_S,
    SENSE_GAP_S,
    SENSE_READS,
    SETTLE_S,
    SLOW_CATCH_FACTOR,
    drift_clear_s,
)
from planning.orienting.execution import ExecutablePlan, Motion
from planning.orienting.plan import Act, Goal, Node, UnexpectedReading

if TYPE_CHECKING:
    from celld.station.runner import StationRunner

__all__ = [
    "RECOVERY_ATTEMPTS",
    "RECOVERY_BACKOFF_S",
    "STOP_DEADLINE_FACTOR",
    "Cycle",
]

E = EventType

#: A stop sensor that has not seen the part this many times the longest tilt and slide
#: (plus a wall second) after the tilt began is a fault (StopSignalMissed).
STOP_DEADLINE_FACTOR = 1.5
#: Attempts at clearing a device fault before the station gives up.
RECOVERY_ATTEMPTS = 4
#: Wall seconds between recovery attempts grow by this much each time (0.5, 1, 1.5 s).
RECOVERY_BACKOFF_S = 0.5


class _NoPlan(Exception):
    """The selected part type has no executable plan (the class name is in the reason
    a station publishes when planning failed while a part arrived: keep it)."""

    def __init__(self, label: str, reason: str) -> None:
        super().__init__(f"no plan for part type {label!r}: {reason}")


class _Unsettled(Exception):
    """The part did not come to rest within the catch deadline."""


class _Lost(Exception):
    """The curtain sees the part no more: it left the station mid-plan."""


class Cycle:
    """The station's parts, one at a time (the runner's WAITING job).

    Parameters
    ----------
    runner : StationRunner
        Whose devices, station file, telemetry and machine the cycle uses.
    """

    def __init__(self, runner: StationRunner) -> None:
        self.r = runner
        #: The motion under way, for a lost part's reason ("the +127.9 deg push").
        self.doing = "the catch"

    @property
    def dev(self) -> StationDevices:
        assert self.r.devices is not None, "open() first"
        return self.r.devices

    # ------------------------------------------------------------------ motions

    async def sleep(self, station_s: float) -> None:
        await self.dev.clock.sleep(station_s)

    async def move(self, target_deg: float, velocity_dps: float) -> None:
        """Fence to ``target_deg``, with a deadline of twice the move plus 3 s."""
        dev = self.dev
        fence = dev.fence
        here = await fence.position_deg()
        duration = abs(target_deg - here) / velocity_dps
        timeout = dev.wall_s(duration) * 2.0 + 3.0
        await fence.move_to(target_deg, velocity_dps, timeout=timeout)
        for t in self.r.telemetry:
            t.motion(self.r.name, target_deg, dev.now())

    async def home(self) -> None:
        """Clear a fault, enable, home once per open, fence to its home angle."""
        dev = self.dev
        fence = dev.fence
        f = self.r.sf.fence
        # Always: clears a drive FAULT and the backend's latched errors (EMCY, lost
        # heartbeat, bus errors); harmless on a healthy drive. The axis ends disabled.
        await fence.fault_reset()
        await fence.enable()
        if not fence.homed:  # the reference survives fault resets; home once per open
            await fence.home(timeout=dev.wall_s(180.0 / f.drop_speed_dps) + 5.0)
        await self.move(f.home_deg, f.drop_speed_dps)

    async def read(self) -> CurtainReading | None:
        """One plausible curtain reading or None (implausible: a flicker or an approach)."""
        try:
            return await self.dev.curtain.read()
        except ImplausibleMask:
            return None

    # ------------------------------------------------------------------ one part

    async def run(self) -> None:
        """Wait for the plan and a part, then orient it (the WAITING job)."""
        r = self.r
        try:
            ex = await self.wait_plan()
        except _NoPlan as exc:
            r.feed(E.FAULT, reason=str(exc))
            return
        # The escapement (on a simulated station: the simulator's supply) releases one
        # part per cycle: the next part cannot arrive while this one is handled.
        self.dev.release_supply()
        await self.wait_arrival()
        self.dev.hold_supply()
        ex = await self.wait_plan()  # the selection in force when the part arrived
        r.feed(E.PART_ARRIVED)
        with bound_contextvars(cycle=r.state.seq, part=ex.label):
            await self.orient(ex)

    async def wait_plan(self) -> ExecutablePlan:
        """The selected part type's executable plan, once there is one (planning
        failed: :class:`_NoPlan`)."""
        r = self.r
        while True:
            label = r.state.part
            assert label is not None
            ex = r.plan_for(label)
            if ex is not None:
                return ex
            error = r.plan_error(label)
            if error is not None:
                raise _NoPlan(label, error)
            r.log.info("waiting for plan", part=label)
            await r.changed()

    async def wait_arrival(self) -> None:
        """Until something blocks the curtain on ARRIVAL_READS scans in a row: a part
        drifts through the beams for seconds, a flickering beam does not last."""
        run = 0
        while True:
            r = await self.read()
            run = run + 1 if r is None or r.mask else 0
            if run >= ARRIVAL_READS:
                return
            await self.sleep(POLL_S)

    async def settle(self, *, cap_s: float, holds: Mapping[int, float],
                     expected: Callable[[int], bool] | None = None,
                     slow: float = 1.0) -> None:
        """Wait until the part rests: contact (beam 0), then a reading unchanged *since
        contact* for ``SETTLE_S``, or for a reading in ``holds`` (one the catch can also
        show while the part is still turning: near a radius maximum, or where the height
        passes an extremum; :func:`planning.mechanics.timing.turning_holds`) for as long
        as the catch can hold it (thesis §5.2.1: a time bound within which the part
        aligns). The catch's worst case is only the deadline ``cap_s``.

        A part drifting toward the fence shows its arrival height on the curtain for
        seconds before it touches, so a reading only counts as steady from contact on.
        A steady reading that the node does not expect (``expected`` False) may be a
        part still turning slowly: it must stay unchanged for three times ``SETTLE_S``
        (and its hold) before sensing goes on (and the plan's error detection
        decides). ``slow`` (>= 1) stretches every such wait: after an unexpected reading
        the part may be a catch slower than the contact law's
        (:data:`~planning.mechanics.timing.SLOW_CATCH_FACTOR`)."""
        dev = self.dev
        t0 = dev.now()
        contact: float | None = None
        last: int | None = None
        stable_since: float | None = None
        empty_since: float | None = None
        seen = False
        while True:
            r = await self.read()
            t = dev.now()
            if r is not None:
                if r.mask & 1 and contact is None:
                    contact = stable_since = t
                if r.count != last:
                    last, stable_since = r.count, t
            else:
                last, stable_since = None, None
            if contact is not None and stable_since is not None and last:
                steady = t - stable_since
                need = max(SETTLE_S, holds.get(last, 0.0)) * slow
                if steady >= need and (expected is None or expected(last)):
                    return
                if steady >= max(3 * SETTLE_S * slow, need):
                    return
            if r is not None and r.mask:
                seen, empty_since = True, None
            elif r is not None and empty_since is None:
                empty_since = t
            if seen and empty_since is not None and t - empty_since >= LOST_EMPTY_S:
                raise _Lost(f"the curtain has seen nothing for {t - empty_since:.1f} s")
            if t - t0 > cap_s:
                if not seen:
                    raise _Lost(f"the curtain saw nothing for {cap_s:.1f} s")
                raise _Unsettled(
                    f"the part did not settle within {cap_s:.1f} s (last reading {last})")
            await self.sleep(POLL_S)

    async def sense(self) -> int:
        """The median of SENSE_READS plausible readings (published on ``.../sensor``)."""
        dev = self.dev
        counts: list[int] = []
        masks: list[int] = []
        implausible = 0
        for _ in range(SENSE_READS * 2):
            r = await self.read()
            if r is None:
                implausible += 1
            else:
                counts.append(r.count)
                masks.append(r.mask)
            if len(counts) >= SENSE_READS:
                break
            await self.sleep(SENSE_GAP_S)
        if len(counts) < (SENSE_READS + 1) // 2:
            raise _Unsettled(f"{implausible} of {implausible + len(counts)} curtain scans "
                             "were implausible")
        reading = int(statistics.median_low(counts))
        doc = {"seq": self.r.state.seq, "reading": reading,
               "mask": masks[counts.index(reading)], "beams": self.r.sf.sensor.beams,
               "samples": counts, "implausible": implausible, "t_s": round(dev.now(), 4)}
        for t in self.r.telemetry:
            t.sensor(self.r.name, doc)
        return reading

    async def push(self, m: Motion) -> None:
        """Tilt to the stop (:meth:`to_stop`), push to the action angle, back to 0."""
        f = self.r.sf.fence
        assert m.action_deg is not None
        self.doing = f"the {m.action_deg:+.1f} deg push"
        await self.to_stop(m)
        await self.move(m.action_deg, f.push_speed_dps)
        await self.move(0.0, f.drop_speed_dps)

    async def to_stop(self, m: Motion, *, clear_only: bool = False,
                      blind: bool = False) -> None:
        """Tilt toward the stop of ``m`` until the part rests against it.

        With stop sensors (``[stop_sensors]``) the station goes on as soon as the eye
        at that stop sees the part (it may already, or while the fence still tilts:
        then the fence halts where it is and the push starts from there);
        the tilt plus the longest slide is only the deadline, past which the eye's
        silence is the typed fault :class:`~drivers.errors.StopSignalMissed`. Without
        them it waits out the longest slide after the tilt (``m.slide_s``: the whole
        fence at the slowest speed). ``clear_only``: a release's slide, which need
        not reach the stop: ``m.slide_s`` carries the part clear of the pivot from
        anywhere, and the eye, when it sees the part sooner, ends the wait. ``blind``:
        wait as without stop sensors (a reject)."""
        dev = self.dev
        fence = dev.fence
        if blind or not fence.has_stop_sensors:
            await self.move(m.tilt_deg, m.tilt_speed_dps)
            await self.sleep(m.slide_s)
            return
        side: Stop = "right" if m.tilt_deg < 0 else "left"
        if clear_only:
            await self.move(m.tilt_deg, m.tilt_speed_dps)
            with contextlib.suppress(StopSignalMissed):
                await fence.wait_stop(side, timeout=max(dev.wall_s(m.slide_s), 1e-3))
            return
        worst = abs(m.tilt_deg) / m.tilt_speed_dps + m.slide_s
        deadline = dev.wall_s(worst) * STOP_DEADLINE_FACTOR + 1.0
        eye = asyncio.ensure_future(fence.wait_stop(side, timeout=deadline))
        tilt = asyncio.ensure_future(self.move(m.tilt_deg, m.tilt_speed_dps))
        try:
            await asyncio.wait({eye, tilt}, return_when=asyncio.FIRST_COMPLETED)
            if eye.done() and eye.exception() is None and not tilt.done():
                # The part is at the stop before the tilt ends: the fence halts (a
                # cancelled move halts the axis) and the push starts from there, as the
                # simulated worlds' primitives push once the part rests at the stop.
                tilt.cancel()
                await asyncio.wait({tilt})  # (a cancel of this task still propagates)
                failed = None if tilt.cancelled() else tilt.exception()
                if failed is not None:  # the halt itself failed
                    raise failed
                return
            await tilt
            await eye
        finally:
            for task in (tilt, eye):
                if not task.done():
                    task.cancel()
                    await asyncio.wait({task})

    async def leave(self, m: Motion, ex: ExecutablePlan) -> None:
        """Eject or reject by the plan's eject mode (``ex.eject``, the Motion's swing:
        ``exit_deg`` -90 leaves on the right arm's side, +90 on the left): ``stop``
        tilts to the stop and waits out the slide; ``release`` swings at once (no tilt:
        the plan knows the part lies clear of the pivot) or after a tilt, the slide that
        carries the part clear of the pivot and (an eject) the fence's return to 0 at
        ``return_dps``. Then the part leaves with the belt:
        wait until the curtain sees nothing, and until it drifts clear of the sweep home."""
        f = self.r.sf.fence
        dev = self.dev
        if m.tilt_deg:
            # stop: to the stop (the eye, when there is one, says when it is there);
            # release: until the part is clear of the pivot (at the stop at the latest)
            # (a reject does not trust the eyes: it may follow a stop sensor's fault)
            await self.to_stop(m, clear_only=ex.eject == "release", blind=m is ex.reject)
            if m.return_dps is not None:  # a release: back to 0, the part on its edge
                await self.move(0.0, m.return_dps)
        swing = m.exit_deg if m.exit_deg is not None else math.copysign(90.0, m.tilt_deg)
        t_swing = dev.now()
        await self.move(swing, f.drop_speed_dps)
        size = max(p.size_mm for p in ex.parts)
        v = self.r.sf.belt.speed_mm_s
        t0 = dev.now()
        cap = (f.length_mm + 4 * size) / v + 10.0
        while True:
            r = await self.read()
            if r is not None and r.mask == 0:
                break
            if dev.now() - t0 > cap:
                raise _Unsettled(f"the part did not leave within {cap:.0f} s")
            await self.sleep(POLL_S)
        # Below the curtain; let it drift clear of the fence's sweep back to home: from
        # the stop, known (m.clear_s since the swing began), else as any part would.
        if m.clear_s is not None:
            await self.sleep(max(0.0, m.clear_s - (dev.now() - t_swing)))
        else:
            await self.sleep(drift_clear_s(self.r.sf.geometry, self.r.sf.sensor))
        await self.move(f.home_deg, f.drop_speed_dps)

    def lost_reason(self, seen: str) -> str:
        """Why the part in hand is counted lost: how it left where the simulated world
        can tell (a simulated station), else what the curtain saw; and during what."""
        what = seen
        sim = self.dev.sim
        if sim is not None:
            since = self.r.state.cycle_start_s - 1.0
            for ex in reversed(sim.exits()):
                if ex.time_s < since:
                    break
                if ex.at_fence or ex.reason == "off_belt":
                    what = ex.what
                    break
        return f"lost: {what} during {self.doing}"

    async def recover(self) -> bool:
        """Clear a device fault: fault reset, enable, home; then check the curtain."""
        r = self.r
        for attempt in range(1, RECOVERY_ATTEMPTS + 1):
            if attempt > 1:
                await r.wall_sleep(RECOVERY_BACKOFF_S * (attempt - 1))  # wall seconds
            try:
                await self.home()
                await self.dev.curtain.read()
            except ImplausibleMask:
                pass
            except DriverError as exc:
                r.log.warning("recovery attempt failed", attempt=attempt, error=str(exc))
                continue
            r.log.info("device recovered", attempt=attempt)
            return True
        return False

    async def orient(self, ex: ExecutablePlan) -> None:
        """Execute the plan on the part in hand until it leaves or the station faults."""
        r = self.r
        root = ex.plan.root
        node = root
        catch_s: float | None = None
        first_action = True
        # 1, or SLOW_CATCH_FACTOR once this part has shown a reading the plan does not
        # expect: it may be a catch slower than the contact law's (it pauses on its way
        # to rest), so every reading must stay steady that much longer before it counts.
        slow = 1.0
        self.doing = "the catch"
        while True:
            try:
                # At the root the part first drifts down through the beams to the fence.
                holds = ex.holds_at(node)
                longest = max(holds.values(), default=0.0)
                hold = max(3 * SETTLE_S, longest) * slow
                cap = (3 * catch_s * slow + hold + 5.0 if catch_s is not None else
                       r.sf.sensor.top_mm / r.sf.belt.speed_mm_s
                       + ex.root_catch_cap_s * slow + hold + 5.0)
                try:
                    await self.settle(cap_s=cap, holds=holds, expected=_expects(node),
                                      slow=slow)
                    if r.state.phase is Phase.CATCHING:
                        r.feed(E.CAUGHT)
                    for t in r.telemetry:
                        t.plan(r.name, ex, node)
                    reading = await self.sense()
                    branch = node.branch_for(reading)
                except _Lost as exc:
                    r.feed(E.LOST, reason=self.lost_reason(str(exc)))
                    return
                except (UnexpectedReading, _Unsettled) as exc:
                    if r.feed(E.UNEXPECTED, reason=str(exc)).phase is Phase.REJECTING:
                        await self.leave(ex.reject, ex)
                        r.feed(E.REJECTED, reason=str(exc))
                        return
                    r.log.warning("re-orienting from the full state set", reason=str(exc))
                    node, catch_s, slow = root, None, SLOW_CATCH_FACTOR
                    continue
                step = branch.then
                if isinstance(step, Goal):
                    r.feed(E.GOAL)
                    await self.leave(ex.eject_motion(branch), ex)
                    r.feed(E.EJECTED, part=step.part, edge=step.edge)
                    return
                assert isinstance(step, Act)
                r.feed(E.ACT)
                if first_action:
                    r.first_action_at = time.monotonic()
                    first_action = False
                m = ex.motion(step)
                await self.push(m)
                r.feed(E.ACTION_DONE)
                node, catch_s = step.next, m.catch_s
            except DriverError as exc:
                reason = f"{type(exc).__name__}: {exc}"
                r.log.error("device fault during cycle", error=reason)
                r.feed(E.FAULT, reason=reason)
                if await self.recover():
                    # re-oriented from the root while the part's budget lasts, else
                    # rejected (the machine decides)
                    if r.feed(E.RECOVERED).phase is Phase.REJECTING:
                        await self.leave(ex.reject, ex)
                        r.feed(E.REJECTED, reason=reason)
                        return
                    node, catch_s = root, None
                    continue
                r.feed(E.GIVE_UP, reason=f"could not clear the fault: {reason}")
                return


def _expects(node: Node) -> Callable[[int], bool]:
    """Whether a reading falls in one of the node's branches."""

    def ok(reading: int) -> bool:
        try:
            node.branch_for(reading)
        except UnexpectedReading:
            return False
        return True

    return ok


