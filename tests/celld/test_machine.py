"""The pure station state machine: table, step(), counters, recovery, PackML states."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from celld.machine import (
    CYCLE_PHASES,
    PACKML,
    TRANSITIONS,
    ByBudget,
    Counters,
    Event,
    EventType,
    IllegalTransition,
    Phase,
    StationState,
    Then,
    UnknownPart,
    initial_state,
    step,
)

E = EventType
LIB = ("bracket", "triangle", "trapezoid")


def run(state: StationState, *events: EventType | Event, t0: float = 0.0) -> StationState:
    t = t0
    for ev in events:
        t += 1.0
        state = step(state, ev if isinstance(ev, Event) else Event(ev, t))
    return state


def started() -> StationState:
    return run(initial_state(LIB), E.RESET, E.RESET_DONE, E.START)


def test_table_is_total_over_phases() -> None:
    """Every phase has a row, a PackML name, and STOP is accepted everywhere but STOPPED."""
    assert set(TRANSITIONS) == set(Phase)
    assert set(PACKML) == set(Phase)
    for phase, row in TRANSITIONS.items():
        if phase not in (Phase.STOPPED, Phase.STOPPING):
            assert E.STOP in row, phase


def test_start_up_sequence() -> None:
    """Stopped -> Resetting -> Idle -> Execute, with PackML names."""
    s = initial_state(LIB)
    assert s.phase is Phase.STOPPED and s.packml == "Stopped" and s.part == "bracket"
    s = run(s, E.RESET)
    assert s.packml == "Resetting"
    s = run(s, E.RESET_DONE)
    assert s.packml == "Idle"
    s = run(s, E.START)
    assert s.phase is Phase.WAITING and s.packml == "Execute"


def test_illegal_transition_leaves_state_unchanged() -> None:
    """An event the phase does not allow raises and the old state is intact."""
    s = initial_state(LIB)
    with pytest.raises(IllegalTransition, match="'start' is not allowed while stopped"):
        step(s, Event(E.START, 1.0))
    assert s.phase is Phase.STOPPED and s.counters == Counters()
    s2 = started()
    with pytest.raises(IllegalTransition):
        step(s2, Event(E.CAUGHT, 5.0))
    assert s2.phase is Phase.WAITING


def test_oriented_cycle_counts_and_result() -> None:
    """A part through catch, sense, act, catch, sense, goal, eject is counted oriented."""
    s = started()
    s = run(s, E.PART_ARRIVED, E.CAUGHT, E.ACT, E.ACTION_DONE, E.CAUGHT, t0=10.0)
    assert s.phase is Phase.SENSING and s.actions == 1
    s = step(s, Event(E.GOAL, 16.0))
    s = step(s, Event(E.EJECTED, 17.5, edge=(0, 1)))
    assert s.phase is Phase.WAITING
    r = s.last_result
    assert r is not None and r.result == "oriented" and r.seq == 1 and r.actions == 1
    assert r.final_edge == (0, 1) and r.cycle_s == pytest.approx(17.5 - 11.0)
    c = s.counters
    assert (c.parts_in, c.oriented, c.rejected, c.actions) == (1, 1, 0, 1)
    assert c.last_cycle_s == pytest.approx(6.5)
    # last_result only lives for one step
    assert step(s, Event(E.PART_ARRIVED, 20.0)).last_result is None


def test_mixed_supply_counts_recognized_per_type() -> None:
    """With a multi-part plan a finished part is 'recognized' as the type the plan found."""
    s = run(initial_state(LIB, mixed=True), E.RESET, E.RESET_DONE, E.START)
    s = run(s, E.PART_ARRIVED, E.CAUGHT, E.GOAL,
            Event(E.EJECTED, 10.0, part="triangle", edge=(1, 2)))
    assert s.last_result is not None and s.last_result.result == "recognized"
    assert s.last_result.part == "triangle"
    assert dict(s.counters.recognized) == {"triangle": 1}


def fired(s: StationState) -> list[tuple[Phase, EventType, Phase]]:
    return [(t.previous_phase, t.event, t.phase) for t in s.transitions]


def test_unexpected_reading_re_orients_then_rejects() -> None:
    """An unexpected reading restarts from the root up to max_recoveries, then rejects:
    step() makes the choice by the part's recovery budget."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT)
    for k in range(2):
        s = step(s, Event(E.UNEXPECTED, 10.0 + k, reason="reading 7"))
        assert s.phase is Phase.SENSING and s.recoveries == k + 1
        assert fired(s) == [(Phase.SENSING, E.UNEXPECTED, Phase.SENSING),
                            (Phase.SENSING, E.RE_ORIENT, Phase.SENSING)]
    s = step(s, Event(E.UNEXPECTED, 13.0, reason="reading 7 unexpected"))
    assert s.phase is Phase.REJECTING and s.recoveries == 2
    assert fired(s) == [(Phase.SENSING, E.UNEXPECTED, Phase.SENSING),
                        (Phase.SENSING, E.REJECT, Phase.REJECTING)]
    assert s.transitions[-1].reason == "reading 7 unexpected"
    s = run(s, E.REJECTED, t0=13.1)
    r = s.last_result
    assert r is not None and r.result == "rejected" and "reading 7" in (r.reason or "")
    assert s.counters.rejected == 1 and s.counters.unexpected_readings == 3


def test_unsettled_catch_is_caught_then_unexpected() -> None:
    """A part that does not settle in CATCHING fires caught, then unexpected (one count)."""
    s = run(started(), E.PART_ARRIVED)
    s = step(s, Event(E.UNEXPECTED, 5.0, reason="part lost"))
    assert fired(s) == [(Phase.CATCHING, E.CAUGHT, Phase.SENSING),
                        (Phase.SENSING, E.UNEXPECTED, Phase.SENSING),
                        (Phase.SENSING, E.RE_ORIENT, Phase.SENSING)]
    assert s.transitions[0].reason is None and s.transitions[1].reason == "part lost"
    assert s.counters.unexpected_readings == 1 and s.recoveries == 1


def test_abort_faults_and_gives_up_with_a_part_in_hand() -> None:
    """abort: fault then give_up in a cycle, give_up while recovering, fault elsewhere;
    the part in hand is counted rejected with the reason."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT, E.ACT)
    s = step(s, Event(E.ABORT, 9.0, reason="RuntimeError: boom"))
    assert fired(s) == [(Phase.ACTING, E.FAULT, Phase.RECOVERING),
                        (Phase.RECOVERING, E.GIVE_UP, Phase.FAULTED)]
    assert s.counters.faults == 1 and s.counters.rejected == 1
    assert s.last_result is not None and s.last_result.reason == "RuntimeError: boom"
    s = run(started(), E.PART_ARRIVED, Event(E.FAULT, 3.0, reason="EMCY"))
    s = step(s, Event(E.ABORT, 4.0, reason="x"))
    assert fired(s) == [(Phase.RECOVERING, E.GIVE_UP, Phase.FAULTED)]
    assert s.counters.faults == 1 and s.counters.rejected == 1
    s = step(run(initial_state(LIB), E.RESET), Event(E.ABORT, 2.0, reason="enable failed"))
    assert fired(s) == [(Phase.RESETTING, E.FAULT, Phase.FAULTED)]
    assert s.last_reason == "enable failed" and s.counters.rejected == 0
    with pytest.raises(IllegalTransition):
        step(s, Event(E.ABORT, 3.0))


def test_library_change_keeps_or_replaces_the_selection() -> None:
    """library_changed keeps the selected type if it stayed, else selects the first;
    a pending change to a type that left is dropped; the phase does not change."""
    s = run(started(), E.PART_ARRIVED, Event(E.SELECT_PART, 2.0, part="trapezoid"))
    s = step(s, Event(E.LIBRARY_CHANGED, 3.0, library=("bracket", "triangle")))
    assert s.library == ("bracket", "triangle") and s.part == "bracket"
    assert s.pending_part is None and s.phase is Phase.CATCHING
    assert fired(s) == [(Phase.CATCHING, E.LIBRARY_CHANGED, Phase.CATCHING)]
    s = step(s, Event(E.LIBRARY_CHANGED, 4.0, library=("triangle",)))
    assert s.part == "triangle"
    with pytest.raises(UnknownPart):
        step(s, Event(E.LIBRARY_CHANGED, 5.0, library=()))
    with pytest.raises(UnknownPart, match="'bracket'"):
        step(s, Event(E.SELECT_PART, 5.0, part="bracket"))


def test_rules_name_entries_of_the_table() -> None:
    """Every entry a Then or ByBudget rule fires exists where it is fired."""
    for phase, row in TRANSITIONS.items():
        for event, target in row.items():
            if isinstance(target, ByBudget):
                assert event in TRANSITIONS[phase] and target.within in row
                assert target.spent in row
            elif isinstance(target, Then):
                here = phase
                for e in target.events:
                    assert e in TRANSITIONS[here], (phase, event, e)
                    nxt = TRANSITIONS[here][e]
                    assert not isinstance(nxt, Then | ByBudget) or e is E.UNEXPECTED
                    here = nxt if isinstance(nxt, Phase) else here


def test_recovered_part_is_counted_recovered() -> None:
    """A part that reaches its goal after a re-orientation is 'recovered', not 'oriented'."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT, E.UNEXPECTED, E.GOAL, E.EJECTED)
    assert s.last_result is not None and s.last_result.result == "recovered"
    assert s.counters.recovered == 1 and s.counters.oriented == 0


def test_drive_fault_recovery_and_give_up() -> None:
    """A fault mid-cycle recovers and re-catches; giving up faults and rejects the part."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT, E.ACT)
    s = step(s, Event(E.FAULT, 9.0, reason="EMCY 0x7500"))
    assert s.phase is Phase.RECOVERING and s.counters.faults == 1
    s = run(s, E.RECOVERED, t0=9.0)
    assert s.phase is Phase.CATCHING and s.recoveries == 1
    s = run(s, E.CAUGHT, E.ACT, Event(E.FAULT, 20.0, reason="heartbeat lost"),
            Event(E.GIVE_UP, 21.0, reason="fault reset failed"))
    assert s.phase is Phase.FAULTED and s.packml == "Aborted"
    assert s.counters.rejected == 1 and s.last_result is not None
    assert s.last_result.reason == "fault reset failed"
    with pytest.raises(IllegalTransition):
        step(s, Event(E.START, 22.0))
    s = run(s, E.RESET, E.RESET_DONE, t0=22.0)
    assert s.phase is Phase.IDLE


def test_stop_mid_cycle_rejects_part_in_hand() -> None:
    """Stopping with a part in hand counts it rejected with reason 'stopped'."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT, E.STOP)
    assert s.phase is Phase.STOPPING and s.counters.rejected == 1
    assert s.last_result is not None and s.last_result.reason == "stopped"
    s = run(s, E.STOP_DONE)
    assert s.phase is Phase.STOPPED


def test_hold_finishes_part_then_holds() -> None:
    """hold mid-cycle reports Holding, finishes the part, then Held; start resumes."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT, E.HOLD)
    assert s.phase is Phase.SENSING and s.packml == "Holding"
    s = run(s, E.GOAL, E.EJECTED)
    assert s.phase is Phase.HELD and s.counters.oriented == 1
    s = run(s, E.START)
    assert s.phase is Phase.WAITING and not s.hold_requested
    s = run(s, E.HOLD)
    assert s.phase is Phase.HELD


def test_part_switch_waits_for_part_in_hand() -> None:
    """A changeover mid-cycle applies when the part in hand is finished; idle: at once."""
    s = run(started(), E.PART_ARRIVED)
    s = step(s, Event(E.SELECT_PART, 3.0, part="triangle"))
    assert s.part == "bracket" and s.pending_part == "triangle"
    s = run(s, E.CAUGHT, E.GOAL, E.EJECTED, t0=3.0)
    assert s.part == "triangle" and s.pending_part is None
    assert s.last_result is not None and s.last_result.part == "bracket"
    s = step(s, Event(E.SELECT_PART, 9.0, part="trapezoid"))
    assert s.part == "trapezoid"
    with pytest.raises(UnknownPart, match="'widget'"):
        step(s, Event(E.SELECT_PART, 10.0, part="widget"))


def test_time_in_state_accumulates() -> None:
    """Time spent in each PackML state is summed on every phase change."""
    s = initial_state(LIB)
    s = step(s, Event(E.RESET, 2.0))
    s = step(s, Event(E.RESET_DONE, 2.5))
    s = step(s, Event(E.START, 10.0))
    tis = s.counters.time_in_state_s
    assert tis["Stopped"] == pytest.approx(2.0)
    assert tis["Resetting"] == pytest.approx(0.5)
    assert tis["Idle"] == pytest.approx(7.5)


def test_counters_round_trip() -> None:
    """Counters survive to_dict/from_dict (persisted across restarts)."""
    s = run(started(), E.PART_ARRIVED, E.CAUGHT, E.GOAL, E.EJECTED, E.PART_ARRIVED, E.CAUGHT,
            E.UNEXPECTED, E.UNEXPECTED, E.UNEXPECTED, E.REJECTED)
    c = s.counters
    back = Counters.from_dict(c.to_dict())
    assert back.to_dict() == c.to_dict()
    with pytest.raises(ValueError, match="parts_in"):
        Counters.from_dict({"parts_in": -1})


ALL_EVENTS = list(EventType)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(ALL_EVENTS), st.sampled_from((*LIB, "nope"))),
                max_size=80))
def test_random_event_sequences_keep_invariants(seq: list[tuple[EventType, str]]) -> None:
    """Any sequence: illegal events change nothing, every part is counted once."""
    s = initial_state(LIB)
    t = 0.0
    for ev, part in seq:
        t += 0.5
        before = s
        try:
            s = step(s, Event(ev, t, part=part, edge=(0, 1), reason="x", library=LIB))
        except (IllegalTransition, UnknownPart):
            assert s is before
            continue
        c = s.counters
        in_hand = 1 if s.phase in CYCLE_PHASES else 0
        assert c.parts_in == c.finished + in_hand, (ev, s.phase, c)
        assert s.part in LIB
        assert all(v >= 0 for v in c.time_in_state_s.values())
