"""What a station publishes when the machine's rules decide (recovery, unsettled catch,
abort, stop and hold during a cycle, no plan): the ``.../state`` and ``.../event``
documents of the runner on scripted devices, as configs/README.md documents them and
as the runner published them before the rules moved into the machine."""

from __future__ import annotations

from typing import Any

from celld.machine import Phase
from drivers.errors import DriverTimeout, HeartbeatLost
from tests.celld.scripted_station import Rig

P = Phase
KEYS = {"station", "state", "phase", "previous", "previous_phase", "event", "part", "seq",
        "t_s"}
START = [("stopped", "reset", "resetting", "Stopped", "Resetting", None),
         ("resetting", "reset_done", "idle", "Resetting", "Idle", None),
         ("idle", "start", "waiting", "Idle", "Execute", None)]
# the triangle plan's push on the test station (issue 14's workspace moved it from +112.9)
LOST = "lost: the curtain saw nothing for 13.0 s during the +112.6 deg push"


def states(rig: Rig) -> list[tuple[Any, ...]]:
    out = []
    for d in rig.recorder.states:
        assert set(d) - {"reason"} == KEYS and d["station"] == "s1", d
        out.append((d["previous_phase"], d["event"], d["phase"], d["previous"], d["state"],
                    d.get("reason")))
    return out


def event(rig: Rig) -> dict[str, Any]:
    (ev,) = rig.recorder.events
    assert set(ev) == {"seq", "part", "result", "actions", "cycle_s", "final_edge",
                       "recoveries", "reason"}
    return {k: v for k, v in ev.items() if k != "cycle_s"}


async def started(rig: Rig) -> None:
    rig.runner.start_loop()
    await rig.until(lambda: rig.runner.state.phase is P.IDLE)
    await rig.runner.command("start", {})


async def test_a_part_not_seen_after_a_push_is_lost_and_rejected(rig: Rig) -> None:
    """After a push the part is not seen: the station has lost it; 'lost' is published
    with the reason (what the curtain saw, during which motion) and the part rejected."""
    rig.world.queue(13, None)
    await started(rig)
    await rig.until(lambda: bool(rig.recorder.events))
    assert states(rig) == [*START,
                           ("waiting", "part_arrived", "catching", "Execute", "Execute", None),
                           ("catching", "caught", "sensing", "Execute", "Execute", None),
                           ("sensing", "act", "acting", "Execute", "Execute", None),
                           ("acting", "action_done", "catching", "Execute", "Execute", None),
                           ("catching", "lost", "waiting", "Execute", "Execute", LOST)]
    assert event(rig) == {"seq": 1, "part": "triangle", "result": "rejected", "actions": 1,
                          "final_edge": None, "recoveries": 0, "reason": LOST}
    c = rig.runner.state.counters
    assert (c.unexpected_readings, c.rejected, c.parts_in) == (0, 1, 1)


async def test_a_job_that_fails_mid_cycle_publishes_fault_then_give_up(rig: Rig) -> None:
    """abort with a part in hand: 'fault' (Execute) then 'give_up' (Aborted), both with
    the reason, and the part rejected with it."""
    rig.world.queue(13, 15)
    rig.world.fail("fence.position_deg", RuntimeError("bug"), phase=P.ACTING)
    await started(rig)
    await rig.until(lambda: rig.runner.state.phase is P.FAULTED)
    assert states(rig)[-2:] == [
        ("acting", "fault", "recovering", "Execute", "Execute", "RuntimeError: bug"),
        ("recovering", "give_up", "faulted", "Execute", "Aborted", "RuntimeError: bug")]
    assert event(rig)["reason"] == "RuntimeError: bug"
    assert rig.runner.status()["last_reason"] == "RuntimeError: bug"


async def test_a_fault_that_cannot_be_cleared_gives_up_after_the_backoff(rig: Rig) -> None:
    """Four failed recovery attempts, 0.5, 1 and 1.5 wall seconds apart (none waited for
    here), then 'give_up' with the fault, and the part rejected."""
    rig.world.queue(13, 15)
    rig.world.fail("fence.move_to", DriverTimeout("fence move", 1.0), phase=P.ACTING)
    rig.world.hold_in(P.RECOVERING)
    await started(rig)
    await rig.world.held()
    rig.world.break_("fence.fault_reset", HeartbeatLost("dead"))
    rig.world.release()
    await rig.until(lambda: rig.runner.state.phase is P.FAULTED)
    why = "DriverTimeout: fence move did not complete within 1.000 s"
    assert states(rig)[-2:] == [
        ("acting", "fault", "recovering", "Execute", "Execute", why),
        ("recovering", "give_up", "faulted", "Execute", "Aborted",
         f"could not clear the fault: {why}")]
    assert rig.wall_waits == [0.5, 1.0, 1.5]
    assert event(rig)["reason"] == f"could not clear the fault: {why}"


async def test_stop_and_hold_during_a_cycle(rig: Rig) -> None:
    """hold mid-cycle publishes Holding; a part switch waits; stop rejects the part in
    hand with 'stopped'."""
    rig.world.queue(13, 15)
    rig.world.hold_in(P.SENSING)
    await started(rig)
    await rig.world.held()
    await rig.runner.command("hold", {})
    await rig.runner.command("part", {"part": "bracket"})
    await rig.runner.command("stop", {})
    rig.world.release()
    await rig.until(lambda: rig.runner.state.phase is P.STOPPED)
    assert states(rig)[-3:] == [
        ("sensing", "hold", "sensing", "Execute", "Holding", None),
        ("sensing", "stop", "stopping", "Holding", "Stopping", None),
        ("stopping", "stop_done", "stopped", "Stopping", "Stopped", None)]
    assert rig.recorder.states[-1]["part"] == "bracket"
    assert event(rig) == {"seq": 1, "part": "triangle", "result": "rejected", "actions": 0,
                          "final_edge": None, "recoveries": 0, "reason": "stopped"}


async def test_a_plan_that_fails_while_a_part_arrives_faults_the_station(rig: Rig) -> None:
    """Planning fails while the station waits: the arriving part finds no plan and the
    station goes to Aborted with the reason it always published."""
    rig.world.hold_in(P.WAITING)
    await started(rig)
    await rig.world.held()
    rig.not_executable.add("triangle")
    await rig.runner.prepare_plans(replan=True)
    rig.world.queue(15)
    rig.world.release()
    await rig.until(lambda: rig.runner.state.phase is P.FAULTED)
    assert states(rig) == [*START, (
        "waiting", "fault", "faulted", "Execute", "Aborted",
        "_NoPlan: no plan for part type 'triangle': scripted: triangle cannot be executed here")]
    assert rig.recorder.events == []
