"""Every entry of the machine's table, through the runner on scripted devices.

One test per ``TRANSITIONS[phase][event]`` (a new entry without a scenario here fails):
the runner is brought into ``phase`` on scripted devices with an instant station
clock, the event happens the way it does on a cell (a command, a reading, a device
call that fails, a re-read station file), and the table entries the runner then fires
are checked, in a row, against the phases written down here (not read from the table).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace

import pytest

from celld.machine import TRANSITIONS, Event, EventType, Phase, Then, initial_state, step
from drivers.errors import DriverTimeout, HeartbeatLost
from tests.celld.scripted_station import TURNING, Rig, Step

E = EventType
P = Phase

Act = Callable[[Rig], Awaitable[None]]


@dataclass(frozen=True)
class Case:
    """Bring the runner to ``phase`` (with ``part``), ``trigger``, expect ``fired``."""

    phase: Phase
    trigger: Act
    fired: tuple[Step, ...]
    part: tuple[int | None, ...] | None = None
    check: Callable[[Rig], None] = field(default=lambda rig: None)


# -- triggers ------------------------------------------------------------------------


def command(name: str, **args: str) -> Act:
    async def act(rig: Rig) -> None:
        await rig.runner.command(name, args)

    return act


async def nothing(rig: Rig) -> None:
    """The runner goes on by itself (the held call completes)."""


async def start_loop(rig: Rig) -> None:
    rig.runner.start_loop()


async def reload(rig: Rig) -> None:
    rig.reload()


def fail(call: str, exc: BaseException) -> Act:
    async def act(rig: Rig) -> None:
        rig.world.fail(call, exc)

    return act


def break_(*calls: str) -> Act:
    async def act(rig: Rig) -> None:
        for call in calls:
            rig.world.break_(call, HeartbeatLost(f"scripted: {call} has no drive"))

    return act


def both(*acts: Act) -> Act:
    async def act(rig: Rig) -> None:
        for a in acts:
            await a(rig)

    return act


async def vanish(rig: Rig) -> None:
    """The part in hand is no longer seen by the curtain (it left the station)."""
    rig.world.part = [None]


async def keeps_turning(rig: Rig) -> None:
    """The part in hand never comes to rest (its reading changes at every scan)."""
    rig.world.part = [TURNING]


async def arrive(rig: Rig) -> None:
    rig.world.queue(13, 15)


async def plan_fails(rig: Rig) -> None:
    """The selected part type's plan turns out not executable, then a part arrives."""
    rig.not_executable.add("triangle")
    await rig.runner.prepare_plans(replan=True)
    rig.world.queue(15)


async def restarted_with_a_part_in_hand(rig: Rig) -> None:
    """The daemon died with part 4 in hand (its entry on disk); a new runner starts."""
    s = initial_state(rig.runner.state.library, "triangle")
    for etype in (E.RESET, E.RESET_DONE, E.START, E.PART_ARRIVED):
        s = step(s, Event(etype, 0.0))
    rig.runner.store.persist(replace(s, seq=4, counters=replace(s.counters, parts_in=4)))
    await rig.restart()
    rig.runner.start_loop()


def lost_part(rig: Rig) -> None:
    ev = rig.recorder.events[-1]
    assert (ev["seq"], ev["result"], ev["reason"]) == (4, "rejected", "lost: daemon restarted")
    c = rig.runner.state.counters
    assert c.parts_in == 4 and c.rejected == 1


async def shutdown_on_dead_drive(rig: Rig) -> None:
    """SIGTERM while the fence's drive is gone: the safe stop fails."""
    for call in ("fence.status", "fence.fault_reset"):
        rig.world.break_(call, HeartbeatLost("scripted: no drive"))
    rig.world.release()
    await rig.runner.shutdown()


DRIVE = DriverTimeout("scripted call", 1.0)
BUG = RuntimeError("scripted bug")


# -- checks ----------------------------------------------------------------------------


def rejected(reason: str) -> Callable[[Rig], None]:
    def check(rig: Rig) -> None:
        ev = rig.recorder.events[-1]
        assert ev["result"] == "rejected" and reason in ev["reason"], ev
        c = rig.runner.state.counters
        assert c.parts_in == c.finished

    return check


def library_now(rig: Rig) -> None:
    assert rig.runner.state.library == ("triangle",) and rig.runner.library == ("triangle",)
    assert rig.runner.status()["parts"] == ["triangle"]


def pending_bracket(rig: Rig) -> None:
    st = rig.runner.state
    assert (st.part, st.pending_part) == ("triangle", "bracket")


def selected_bracket(rig: Rig) -> None:
    assert rig.runner.state.part == "bracket" and rig.runner.state.pending_part is None


def holding(rig: Rig) -> None:
    assert rig.runner.state.hold_requested and rig.runner.state.packml == "Holding"


def backoff(rig: Rig) -> None:
    assert rig.wall_waits == [0.5, 1.0, 1.5]  # wall seconds, through wall_sleep only


def one_backoff(rig: Rig) -> None:
    assert rig.wall_waits == [0.5]  # one retry, after the first backoff
    assert rig.runner.state.retries == 0  # the budget starts again once the job works


def fails(call: str, times: int, exc: BaseException) -> Act:
    async def act(rig: Rig) -> None:
        for _ in range(times):
            rig.world.fail(call, exc)

    return act


def faults_again(times: int) -> Act:
    """The fence's moves in ACTING time out ``times`` more times (a part whose every push
    faults: e.g. a stop sensor that never sees it)."""

    async def act(rig: Rig) -> None:
        for _ in range(times):
            rig.world.fail("fence.move_to", DriverTimeout("fence 'fence' move_to()", 1.0),
                           phase=P.ACTING)

    return act


def one_backoff_then_part(rig: Rig) -> None:
    assert rig.wall_waits == [0.5]
    assert rig.runner.state.phase is P.WAITING and rig.runner.state.counters.faults == 1


def restarted(rig: Rig) -> None:
    assert rig.wall_waits == [0.5, 1.0, 1.5]
    st = rig.runner.state
    assert st.counters.faults == 4 and st.retries == 0 and not st.resume
    # the devices were reset twice: at start, and by the restart
    assert rig.world.calls.count(("fence.fault_reset", P.RESETTING)) == 2


# -- the scenarios, by table entry -------------------------------------------------------

CYCLE = (P.CATCHING, P.SENSING, P.ACTING, P.EJECTING, P.REJECTING)


def _everywhere() -> dict[tuple[Phase, EventType], Case]:
    cases: dict[tuple[Phase, EventType], Case] = {}
    for p in P:
        check = selected_bracket if p in (P.STOPPED, P.RESETTING, P.IDLE, P.WAITING, P.HELD,
                                          P.STOPPING, P.FAULTED) else pending_bracket
        cases[p, E.SELECT_PART] = Case(p, command("part", part="bracket"),
                                       ((p, E.SELECT_PART, p),), check=check)
        cases[p, E.LIBRARY_CHANGED] = Case(p, reload, ((p, E.LIBRARY_CHANGED, p),),
                                           check=library_now)
    for p in (P.RESETTING, P.IDLE, P.WAITING, P.HELD):
        cases[p, E.STOP] = Case(p, command("stop"), ((p, E.STOP, P.STOPPING),))
    for p in (*CYCLE, P.RECOVERING):
        cases[p, E.STOP] = Case(p, command("stop"), ((p, E.STOP, P.STOPPING),),
                                check=rejected("stopped"))
        cases[p, E.HOLD] = Case(p, command("hold"), ((p, E.HOLD, p),), check=holding)
    for p in CYCLE:
        cases[p, E.FAULT] = Case(p, fail(_call(p), DRIVE), ((p, E.FAULT, P.RECOVERING),))
        cases[p, E.ABORT] = Case(p, fail(_call(p), BUG), (
            (p, E.FAULT, P.RECOVERING), (P.RECOVERING, E.GIVE_UP, P.FAULTED),
        ), check=rejected("scripted bug"))
    return cases


def _call(phase: Phase) -> str:
    """The device call a runner held in a cycle phase makes first."""
    return "curtain.read" if phase in (P.CATCHING, P.SENSING) else "fence.position_deg"


CASES: dict[tuple[Phase, EventType], Case] = {
    **_everywhere(),
    (P.STOPPED, E.RESET): Case(P.STOPPED, start_loop, ((P.STOPPED, E.RESET, P.RESETTING),)),
    (P.STOPPED, E.LOST): Case(P.STOPPED, restarted_with_a_part_in_hand, (
        (P.STOPPED, E.LOST, P.STOPPED), (P.STOPPED, E.RESET, P.RESETTING),
    ), check=lost_part),
    (P.RESETTING, E.RESET_DONE): Case(P.RESETTING, nothing,
                                      ((P.RESETTING, E.RESET_DONE, P.IDLE),)),
    (P.RESETTING, E.FAULT): Case(P.RESETTING, fail("fence.fault_reset", BUG),
                                 ((P.RESETTING, E.FAULT, P.FAULTED),)),
    (P.RESETTING, E.DEVICE_ERROR): Case(P.RESETTING, fail("fence.fault_reset", DRIVE), (
        (P.RESETTING, E.DEVICE_ERROR, P.RESETTING), (P.RESETTING, E.RETRY, P.RESETTING),
        (P.RESETTING, E.RESET_DONE, P.IDLE),
    ), check=one_backoff),
    (P.RESETTING, E.RETRY): Case(P.RESETTING, fails("fence.fault_reset", 3, DRIVE), (
        (P.RESETTING, E.DEVICE_ERROR, P.RESETTING), (P.RESETTING, E.RETRY, P.RESETTING),
        (P.RESETTING, E.DEVICE_ERROR, P.RESETTING), (P.RESETTING, E.RETRY, P.RESETTING),
        (P.RESETTING, E.DEVICE_ERROR, P.RESETTING), (P.RESETTING, E.RETRY, P.RESETTING),
        (P.RESETTING, E.RESET_DONE, P.IDLE),
    ), check=backoff),
    (P.RESETTING, E.GIVE_UP): Case(P.RESETTING, break_("fence.fault_reset"), (
        (P.RESETTING, E.DEVICE_ERROR, P.RESETTING), (P.RESETTING, E.GIVE_UP, P.FAULTED),
    ), check=backoff),
    (P.RESETTING, E.ABORT): Case(P.RESETTING, fail("fence.fault_reset", BUG),
                                 ((P.RESETTING, E.FAULT, P.FAULTED),)),
    (P.IDLE, E.START): Case(P.IDLE, command("start"), ((P.IDLE, E.START, P.WAITING),)),
    (P.WAITING, E.PART_ARRIVED): Case(P.WAITING, arrive,
                                      ((P.WAITING, E.PART_ARRIVED, P.CATCHING),)),
    (P.WAITING, E.HOLD): Case(P.WAITING, command("hold"), ((P.WAITING, E.HOLD, P.HELD),)),
    (P.WAITING, E.FAULT): Case(P.WAITING, plan_fails, ((P.WAITING, E.FAULT, P.FAULTED),)),
    (P.WAITING, E.ABORT): Case(P.WAITING, fail("curtain.read", BUG),
                               ((P.WAITING, E.FAULT, P.FAULTED),)),
    (P.WAITING, E.DEVICE_ERROR): Case(P.WAITING, fail("curtain.read", DRIVE), (
        (P.WAITING, E.DEVICE_ERROR, P.WAITING), (P.WAITING, E.RETRY, P.WAITING),
    ), check=one_backoff_then_part),
    (P.WAITING, E.RETRY): Case(P.WAITING, fails("curtain.read", 3, DRIVE), (
        (P.WAITING, E.DEVICE_ERROR, P.WAITING), (P.WAITING, E.RETRY, P.WAITING),
        (P.WAITING, E.DEVICE_ERROR, P.WAITING), (P.WAITING, E.RETRY, P.WAITING),
        (P.WAITING, E.DEVICE_ERROR, P.WAITING), (P.WAITING, E.RETRY, P.WAITING),
    ), check=backoff),
    (P.WAITING, E.RESTART): Case(P.WAITING, fails("curtain.read", 4, DRIVE), (
        (P.WAITING, E.DEVICE_ERROR, P.WAITING), (P.WAITING, E.RESTART, P.RESETTING),
        (P.RESETTING, E.RESET_DONE, P.WAITING),
    ), check=restarted),
    (P.CATCHING, E.CAUGHT): Case(P.CATCHING, nothing, ((P.CATCHING, E.CAUGHT, P.SENSING),)),
    (P.CATCHING, E.UNEXPECTED): Case(P.CATCHING, keeps_turning, (
        (P.CATCHING, E.CAUGHT, P.SENSING), (P.SENSING, E.UNEXPECTED, P.SENSING),
        (P.SENSING, E.RE_ORIENT, P.SENSING),
    )),
    (P.CATCHING, E.LOST): Case(P.CATCHING, vanish, ((P.CATCHING, E.LOST, P.WAITING),),
                               check=rejected("lost: the curtain saw nothing")),
    (P.SENSING, E.LOST): Case(P.SENSING, vanish, (
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.RE_ORIENT, P.SENSING),
        (P.SENSING, E.LOST, P.WAITING),
    ), check=rejected("lost: the curtain saw nothing")),
    (P.SENSING, E.ACT): Case(P.SENSING, nothing, ((P.SENSING, E.ACT, P.ACTING),)),
    (P.SENSING, E.GOAL): Case(P.SENSING, nothing, ((P.SENSING, E.GOAL, P.EJECTING),),
                              part=(15,)),
    (P.SENSING, E.UNEXPECTED): Case(P.SENSING, nothing, (
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.RE_ORIENT, P.SENSING),
    ), part=(40,)),
    (P.SENSING, E.RE_ORIENT): Case(P.SENSING, nothing, (
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.RE_ORIENT, P.SENSING),
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.RE_ORIENT, P.SENSING),
    ), part=(40,)),
    (P.SENSING, E.REJECT): Case(P.SENSING, nothing, (
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.RE_ORIENT, P.SENSING),
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.RE_ORIENT, P.SENSING),
        (P.SENSING, E.UNEXPECTED, P.SENSING), (P.SENSING, E.REJECT, P.REJECTING),
        (P.REJECTING, E.REJECTED, P.WAITING),
    ), part=(40,), check=rejected("not expected")),
    (P.ACTING, E.ACTION_DONE): Case(P.ACTING, nothing,
                                    ((P.ACTING, E.ACTION_DONE, P.CATCHING),)),
    (P.EJECTING, E.EJECTED): Case(P.EJECTING, nothing, ((P.EJECTING, E.EJECTED, P.WAITING),)),
    (P.REJECTING, E.REJECTED): Case(P.REJECTING, nothing,
                                    ((P.REJECTING, E.REJECTED, P.WAITING),)),
    (P.RECOVERING, E.RECOVERED): Case(P.RECOVERING, nothing, (
        (P.RECOVERING, E.RECOVERED, P.RECOVERING), (P.RECOVERING, E.RE_ORIENT, P.CATCHING),
    )),
    (P.RECOVERING, E.RE_ORIENT): Case(P.RECOVERING, nothing, (
        (P.RECOVERING, E.RECOVERED, P.RECOVERING), (P.RECOVERING, E.RE_ORIENT, P.CATCHING),
        (P.CATCHING, E.CAUGHT, P.SENSING),
    )),
    (P.RECOVERING, E.REJECT): Case(P.RECOVERING, faults_again(2), (
        (P.RECOVERING, E.RECOVERED, P.RECOVERING), (P.RECOVERING, E.RE_ORIENT, P.CATCHING),
        (P.CATCHING, E.CAUGHT, P.SENSING), (P.SENSING, E.ACT, P.ACTING),
        (P.ACTING, E.FAULT, P.RECOVERING),
        (P.RECOVERING, E.RECOVERED, P.RECOVERING), (P.RECOVERING, E.RE_ORIENT, P.CATCHING),
        (P.CATCHING, E.CAUGHT, P.SENSING), (P.SENSING, E.ACT, P.ACTING),
        (P.ACTING, E.FAULT, P.RECOVERING),
        (P.RECOVERING, E.RECOVERED, P.RECOVERING), (P.RECOVERING, E.REJECT, P.REJECTING),
        (P.REJECTING, E.REJECTED, P.WAITING),
    ), part=(13, 13, 13, 13), check=rejected("DriverTimeout")),
    (P.RECOVERING, E.GIVE_UP): Case(P.RECOVERING, break_("fence.fault_reset"),
                                    ((P.RECOVERING, E.GIVE_UP, P.FAULTED),),
                                    check=backoff),
    (P.RECOVERING, E.ABORT): Case(P.RECOVERING, fail("fence.fault_reset", BUG),
                                  ((P.RECOVERING, E.GIVE_UP, P.FAULTED),),
                                  check=rejected("scripted bug")),
    (P.HELD, E.START): Case(P.HELD, command("start"), ((P.HELD, E.START, P.WAITING),)),
    (P.STOPPING, E.STOP_DONE): Case(P.STOPPING, nothing,
                                    ((P.STOPPING, E.STOP_DONE, P.STOPPED),)),
    (P.STOPPING, E.FAULT): Case(P.WAITING, shutdown_on_dead_drive, (
        (P.WAITING, E.STOP, P.STOPPING), (P.STOPPING, E.FAULT, P.FAULTED),
    )),
    # A device error while stopping is retried from the station's budget, as in
    # RESETTING and WAITING (it aborted at once before: a drive that answers again
    # 0.5 s later left the station Aborted); the fence's status fails throughout, so
    # each attempt resets the drive's fault.
    (P.STOPPING, E.DEVICE_ERROR): Case(P.STOPPING, both(
        break_("fence.status"), fail("fence.fault_reset", DRIVE)), (
        (P.STOPPING, E.DEVICE_ERROR, P.STOPPING), (P.STOPPING, E.RETRY, P.STOPPING),
        (P.STOPPING, E.STOP_DONE, P.STOPPED),
    ), check=one_backoff),
    (P.STOPPING, E.RETRY): Case(P.STOPPING, both(
        break_("fence.status"), fails("fence.fault_reset", 3, DRIVE)), (
        (P.STOPPING, E.DEVICE_ERROR, P.STOPPING), (P.STOPPING, E.RETRY, P.STOPPING),
        (P.STOPPING, E.DEVICE_ERROR, P.STOPPING), (P.STOPPING, E.RETRY, P.STOPPING),
        (P.STOPPING, E.DEVICE_ERROR, P.STOPPING), (P.STOPPING, E.RETRY, P.STOPPING),
        (P.STOPPING, E.STOP_DONE, P.STOPPED),
    ), check=backoff),
    (P.STOPPING, E.GIVE_UP): Case(P.STOPPING, break_("fence.status", "fence.fault_reset"), (
        (P.STOPPING, E.DEVICE_ERROR, P.STOPPING), (P.STOPPING, E.GIVE_UP, P.FAULTED),
    ), check=backoff),
    (P.STOPPING, E.ABORT): Case(P.STOPPING, both(break_("fence.status"),
                                                 fail("fence.fault_reset", BUG)),
                                ((P.STOPPING, E.FAULT, P.FAULTED),)),
    (P.FAULTED, E.RESET): Case(P.FAULTED, command("reset"),
                               ((P.FAULTED, E.RESET, P.RESETTING),)),
    (P.FAULTED, E.STOP): Case(P.FAULTED, command("stop"), ((P.FAULTED, E.STOP, P.FAULTED),)),
}

ENTRIES = [(phase, event) for phase, row in TRANSITIONS.items() for event in row]


def test_every_scenario_is_an_entry_of_the_table() -> None:
    """No scenario is left for an entry the table no longer has."""
    assert set(CASES) <= set(ENTRIES), set(CASES) - set(ENTRIES)


@pytest.mark.parametrize(("phase", "event"), ENTRIES,
                         ids=[f"{p.value}-{e.value}" for p, e in ENTRIES])
async def test_table_entry_through_the_runner(rig: Rig, phase: Phase, event: EventType) -> None:
    """The runner, brought into the phase, fires the entry when its event happens and
    reaches the phase written down in the scenario."""
    case = CASES.get((phase, event))
    assert case is not None, f"no runner scenario for {phase.value} --{event.value}-->"
    target = TRANSITIONS[phase][event]
    first = target.events[0] if isinstance(target, Then) else event  # a rule fires others
    assert (phase, first) in [(a, b) for a, b, _ in case.fired]
    await rig.reach(case.phase, case.part)
    rig.mark()
    await case.trigger(rig)
    rig.world.release()
    await rig.saw(case.fired)
    await _eventually(case.check, rig)


async def _eventually(check: Callable[[Rig], None], rig: Rig, within_s: float = 5.0) -> None:
    """``check(rig)`` once what the transitions started has settled: the runner may
    record its last wall wait just after the transition the scenario waits for (seen
    on loaded machines); the final attempt's AssertionError is the test's."""
    import asyncio

    loop = asyncio.get_running_loop()
    end = loop.time() + within_s
    while True:
        try:
            check(rig)
            return
        except AssertionError:
            if loop.time() >= end:
                raise
            await asyncio.sleep(0.02)


async def test_a_part_pushed_off_the_belt_is_a_reject_with_its_reason(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A simulated station whose real belt (150 mm) is narrower than its station file
    says (260 mm, under a 200 mm fence): the plans are made for the file, so pushes
    carry the bracket's centre of mass past a belt edge: the simulator drops it, the
    curtain sees nothing, and the daemon counts it rejected, saying which edge and which
    push, then goes on with the next part (never counted oriented)."""
    import asyncio
    from dataclasses import replace

    from celld.cache import PlanCache
    from celld.config import load_station
    from celld.station import StationRunner
    from tests.celld.conftest import write_station
    from tests.celld.scripted_station import Recorder

    path = write_station(tmp_path, part="bracket")
    sf = load_station(path)
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", time_scale=40.0, telemetry=[rec])
    await runner.prepare_plans()
    await runner.open()
    sim = runner.devices.sim
    sim.station = replace(sim.station, belt=replace(sim.station.belt, width_mm=150.0))
    runner.start_loop()

    def lost() -> list[dict]:  # type: ignore[type-arg]
        return [e for e in rec.events if e["reason"] and e["reason"].startswith("lost: ")]

    try:
        async with asyncio.timeout(60.0):
            while len(lost()) < 2:
                await asyncio.sleep(0.02)
    finally:
        await runner.shutdown()
    assert all(e["result"] == "rejected" and e["actions"] > 0 for e in lost()), lost()
    assert all(e["reason"].startswith("lost: off the belt's ")
               and " edge during the " in e["reason"] and " deg push" in e["reason"]
               for e in lost()), lost()
    # Every lost count is a part the simulator really dropped at the fence. A part that
    # falls off at the eject's own tilt is not noticed (README, Known limits: the curtain
    # cannot tell it from a part below the beams at a tilted stop), so there may be more
    # drops than lost counts, never fewer.
    dropped = [x for x in runner.devices.sim.exits() if x.reason == "off_belt" and x.at_fence]
    assert len(dropped) >= len(lost()), (dropped, rec.events)
    c = runner.state.counters
    assert c.parts_in == c.finished + (1 if runner.state.in_cycle else 0)
    assert c.oriented + c.recovered == sum(e["result"] in ("oriented", "recovered")
                                           for e in rec.events)
