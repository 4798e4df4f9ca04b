"""A catch slower than the contact law says, seen through an unexpected reading.

The settle rule (a reading unchanged for SETTLE_S, or for its hold) trusts the catch to
turn at the contact law's rate. A slow catch (the simulator's ``short_catch``: 4 times
slower) can pause at a reading longer than that: the imperfect station test caught the
daemon sensing such a pause after an unexpected reading, taking the goal's reading and
ejecting a part that then came to rest on another edge (a mis-feed: 4 of 77 runs, and 1
of 14 on the code before this session).
"""

from __future__ import annotations

from celld.machine import Phase as P
from planning.mechanics.timing import SETTLE_S, SLOW_CATCH_FACTOR
from tests.celld.scripted_station import Rig, Timed


async def test_after_an_unexpected_reading_a_pause_at_the_goals_reading_is_not_rest(
        rig: Rig) -> None:
    """The triangle shows 23 (no state's reading) for 4 s, then pauses at 15 (the
    goal's) for twice the time the settle rule would trust it, then rests at 25 (the
    edge a push must turn). The station must not eject on the pause: it senses 25, acts
    once and feeds the part on its goal edge."""
    rig.runner.start_loop()
    await rig.until(lambda: rig.runner.state.phase is P.IDLE)
    ex = rig.runner.plan_for("triangle")
    assert ex is not None
    trusted = max(SETTLE_S, ex.holds_at(ex.plan.root).get(15, 0.0))
    pause = 2.0 * trusted
    assert pause < SLOW_CATCH_FACTOR * trusted
    rig.world.queue(Timed(((0.0, 23), (4.0, 15), (4.0 + pause, 25))), 15)
    await rig.runner.command("start", {})
    await rig.until(lambda: bool(rig.recorder.events))
    ev = rig.recorder.events[0]
    readings = [s["reading"] for s in rig.recorder.sensors]
    assert readings[:2] == [23, 25], readings
    assert ev["result"] == "recovered" and ev["actions"] == 1, ev
    assert ev["final_edge"] == [0, 1]
