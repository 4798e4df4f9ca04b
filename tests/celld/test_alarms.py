"""The alarm list (celld.station.alarms): raising, counting instead of a storm,
acknowledging, the bounded history, its file across a restart and a corrupt file; the
rules that raise alarms from machine steps; the [alarms] table."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from structlog.testing import capture_logs

from celld.config import AlarmsConfig, ConfigError, load_station
from celld.machine import (
    Event,
    EventType,
    PartResult,
    Phase,
    StationState,
    initial_state,
    step,
)
from celld.station.alarms import (
    KINDS,
    MESSAGE_CHARS,
    Alarm,
    AlarmError,
    AlarmList,
    AlarmWatch,
)
from tests.celld.conftest import write_station

E = EventType


class Clock:
    """Unix seconds that advance by one at each reading."""

    def __init__(self, t: float = 1_000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def alarm_list(path: Path, *, bound: int = 200, seen: list[Alarm] | None = None) -> AlarmList:
    return AlarmList(path, "s1", bound=bound, clock=Clock(),
                     on_change=seen.append if seen is not None else None)


def test_a_kind_raised_again_while_active_is_counted_not_raised(tmp_path: Path) -> None:
    """No alarm storm: the same kind while one is active and unacknowledged is counted
    on it (count, last_time, last_message) and not published again; another kind is a
    new alarm; once acknowledged, the kind raises a new alarm with the next id."""
    seen: list[Alarm] = []
    al = alarm_list(tmp_path / "a.json", seen=seen)
    first = al.raise_alarm("device_fault", "fault one")
    for k in range(4):
        al.raise_alarm("device_fault", f"fault {k + 2}")
    other = al.raise_alarm("reject_rate", "too many")
    assert [a.id for a in al.active] == [other.id, first.id] == [2, 1]
    (fault,) = [a for a in al.active if a.kind == "device_fault"]
    assert (fault.count, fault.message, fault.last_message) == (5, "fault one", "fault 5")
    assert fault.last_time is not None and fault.last_time > fault.time
    assert [a.id for a in seen] == [1, 2]  # raises only
    assert al.acknowledge(1) == [1]
    again = al.raise_alarm("device_fault", "fault six")
    assert (again.id, again.count, again.ack_time) == (3, 1, None)
    assert [a.id for a in seen] == [1, 2, 1, 3]  # and the acknowledgement


def test_a_long_message_is_clipped(tmp_path: Path) -> None:
    """A message (a device's error text) is kept to MESSAGE_CHARS plus the clip note."""
    al = alarm_list(tmp_path / "a.json")
    a = al.raise_alarm("device_fault", "x" * 5000)
    assert a.message.startswith("x" * MESSAGE_CHARS) and "(5000 characters)" in a.message
    assert len(a.message) < MESSAGE_CHARS + 40
    assert len(al.raise_alarm("device_fault", "y" * 5000).last_message or "") < 350


def test_the_largest_alarms_reply_fits_a_zenoh_message(tmp_path: Path) -> None:
    """The history at its largest bound, every alarm with the longest messages of
    characters JSON escapes (\\u....), six active: the alarms reply as the bus sends it
    stays under the message size a celld session receives."""
    from celld.bus import MAX_MESSAGE_BYTES, _dumps

    biggest = max(k.metadata["le"] for k in dataclasses.fields(AlarmsConfig)
                  if k.name == "history")
    al = alarm_list(tmp_path / "a.json", bound=biggest)
    for k in range(biggest + 10):
        a = al.raise_alarm(f"kind{k % 50}", "\u2603" * 5000)
        al.raise_alarm(a.kind, "\u00e9" * 5000)  # counted: last_message as long
        if k < biggest + 4:
            al.acknowledge(a.id)
    doc = al.document()
    assert len(doc["history"]) == biggest and len(doc["active"]) == 6
    size = len(_dumps({"ok": True, **doc}).encode())
    assert size < MAX_MESSAGE_BYTES, size


def test_categories_follow_the_kinds(tmp_path: Path) -> None:
    """Each kind has its PackML-style category; a kind may be given another."""
    al = alarm_list(tmp_path / "a.json")
    assert al.raise_alarm("device_fault", "x").category == "fault"
    assert al.raise_alarm("recovery", "x").category == "message"
    assert al.raise_alarm("reject_rate", "x").category == "warning"
    assert al.raise_alarm("custom", "x", category="message").category == "message"
    assert set(KINDS.values()) <= {"fault", "warning", "message"}


def test_acknowledge_one_all_and_refusals(tmp_path: Path) -> None:
    """ack by id sets its ack_time and removes it from active; ack all acknowledges the
    rest; an id not in the history or already acknowledged is refused, changing nothing."""
    al = alarm_list(tmp_path / "a.json")
    for kind in ("device_fault", "recovery", "plan_failed"):
        al.raise_alarm(kind, kind)
    assert al.acknowledge(2) == [2]
    assert [a.id for a in al.active] == [3, 1]
    with pytest.raises(AlarmError, match=r"no alarm with id 9 in the history \(ids 1..3\)"):
        al.acknowledge(9)
    with pytest.raises(AlarmError, match="alarm 2 was already acknowledged"):
        al.acknowledge(2)
    assert [a.id for a in al.active] == [3, 1]
    assert al.acknowledge(None) == [3, 1]
    assert al.active == [] and al.acknowledge(None) == []
    assert all(a.ack_time is not None and a.ack_time > a.time for a in al.history)
    assert alarm_list(tmp_path / "a.json").document() == al.document()  # on disk


def test_history_is_bounded_newest_first_and_keeps_active_alarms(tmp_path: Path) -> None:
    """Beyond the bound the oldest acknowledged alarms are dropped; an active one never
    is, however old; ids keep increasing."""
    al = alarm_list(tmp_path / "a.json", bound=3)
    al.raise_alarm("aborted", "the oldest, never acknowledged")
    for k in range(6):
        a = al.raise_alarm("device_fault", f"fault {k}")
        al.acknowledge(a.id)
    ids = [a.id for a in al.history]
    assert ids == [7, 6, 1], ids
    assert al.history[-1].active and al.history[-1].kind == "aborted"
    doc = al.document()
    assert doc["station"] == "s1"
    assert [a["id"] for a in doc["history"]] == [7, 6, 1]
    assert [a["id"] for a in doc["active"]] == [1]


def test_the_history_survives_a_restart_and_ids_are_never_reused(tmp_path: Path) -> None:
    """The file written after each change is read back by the next list: active alarms,
    their counts and ack times; the next id continues past the dropped ones."""
    path = tmp_path / "state" / "stations" / "s1.alarms.json"
    al = alarm_list(path, bound=2)
    for k in range(4):
        al.acknowledge(al.raise_alarm("device_fault", f"f{k}").id)
    al.raise_alarm("reject_rate", "r")
    al.raise_alarm("reject_rate", "r again")
    before = al.document()
    again = alarm_list(path, bound=2)
    assert again.document() == before
    (active,) = again.active
    assert (active.kind, active.count) == ("reject_rate", 2)
    assert again.raise_alarm("recovery", "next").id == 6
    on_disk = json.loads(path.read_text())
    assert on_disk["next_id"] == 7 and [a["id"] for a in on_disk["alarms"]] == [6, 5]


@pytest.mark.parametrize("text", [
    "{not json",
    json.dumps({"alarms": "nope", "next_id": 2}),
    json.dumps({"alarms": [{"id": 1, "kind": "x", "category": "panic", "message": "m",
                            "time": 1.0}], "next_id": 2}),
    json.dumps({"alarms": [{"id": 3, "kind": "x", "category": "fault", "message": "m",
                            "time": 1.0}], "next_id": 2}),
    json.dumps({"alarms": [{"id": True, "kind": "x", "category": "fault", "message": "m",
                            "time": 1.0}], "next_id": 2}),
    json.dumps([1, 2]),
])
def test_a_corrupt_file_is_a_warning_and_a_fresh_history(tmp_path: Path, text: str) -> None:
    """An unreadable or invalid alarm file never crashes the station: a warning naming
    the file, and a history that starts again from id 1 (and is written over it)."""
    path = tmp_path / "a.json"
    path.write_text(text)
    with capture_logs() as logs:
        al = alarm_list(path)
    warned = [e for e in logs if e["log_level"] == "warning"]
    assert len(warned) == 1 and warned[0]["path"] == str(path), logs
    assert "starting a fresh history" in warned[0]["event"]
    assert al.history == []
    assert al.raise_alarm("device_fault", "x").id == 1
    assert json.loads(path.read_text())["alarms"][0]["message"] == "x"


def test_the_alarm_document_round_trips() -> None:
    """to_dict / from_dict are inverse; the contract's keys are all there."""
    a = Alarm(id=4, kind="plan_failed", category="warning", message="m", time=12.5,
              ack_time=13.0, count=2, last_time=12.75, last_message="m2")
    d = a.to_dict()
    assert {"id", "kind", "category", "message", "time", "ack_time"} <= set(d)
    assert Alarm.from_dict(json.loads(json.dumps(d))) == a


# --------------------------------------------------------------------------- rules


def run(watch: AlarmWatch, state: StationState, *events: Event) -> StationState:
    """Apply events with the real machine, showing each step to the watch."""
    for ev in events:
        state = step(state, ev)
        watch.observe(ev.type, state)
    return state


def ready() -> StationState:
    s = initial_state(("triangle",))
    for e in (E.RESET, E.RESET_DONE, E.START):
        s = step(s, Event(e, 0.0))
    return s


def watch_of(tmp_path: Path, **cfg: Any) -> AlarmWatch:
    return AlarmWatch(alarm_list(tmp_path / "a.json"), AlarmsConfig(**cfg))


def kinds(w: AlarmWatch) -> list[tuple[str, int]]:
    return [(a.kind, a.count) for a in reversed(w.alarms.history)]


def test_a_device_fault_mid_cycle_and_its_recovery(tmp_path: Path) -> None:
    """fault (a device error's reason) raises device_fault naming the phase and the
    error; recovered raises recovery; a missed stop signal is its own kind."""
    w = watch_of(tmp_path)
    s = run(w, ready(), Event(E.PART_ARRIVED, 1.0), Event(E.CAUGHT, 2.0),
            Event(E.ACT, 3.0),
            Event(E.FAULT, 4.0, reason="DriverTimeout: fence move did not complete"),
            Event(E.RECOVERED, 5.0))
    assert s.phase is Phase.CATCHING
    assert kinds(w) == [("device_fault", 1), ("recovery", 1)]
    assert w.alarms.history[-1].message == (
        "device fault while acting: DriverTimeout: fence move did not complete")
    run(w, s, Event(E.CAUGHT, 6.0), Event(E.ACT, 7.0),
        Event(E.FAULT, 8.0, reason="StopSignalMissed: fence 'f': right stop eye silent"))
    assert kinds(w) == [("device_fault", 1), ("recovery", 1), ("stop_signal_missed", 1)]


def test_a_give_up_raises_aborted_and_sets_the_stop_reason(tmp_path: Path) -> None:
    """A fault that is not cleared: device_fault, then aborted with the give_up's
    reason, which is also the stop reason; a reset and start clear the stop reason
    (the alarms stay until acknowledged)."""
    w = watch_of(tmp_path)
    s = run(w, ready(), Event(E.PART_ARRIVED, 1.0), Event(E.CAUGHT, 2.0),
            Event(E.FAULT, 3.0, reason="HeartbeatLost: dead"),
            Event(E.GIVE_UP, 4.0, reason="could not clear the fault: HeartbeatLost: dead"))
    assert s.phase is Phase.FAULTED
    assert kinds(w) == [("device_fault", 1), ("aborted", 1)]
    assert w.stop_reason == "could not clear the fault: HeartbeatLost: dead"
    s = run(w, s, Event(E.RESET, 5.0), Event(E.RESET_DONE, 6.0))
    assert s.phase is Phase.IDLE
    assert w.stop_reason == "could not clear the fault: HeartbeatLost: dead"
    run(w, s, Event(E.START, 7.0))
    assert w.stop_reason is None and len(w.alarms.active) == 2


def test_an_abort_is_aborted_not_a_device_fault(tmp_path: Path) -> None:
    """A job that fails for good (abort: fault then give_up) raises one aborted alarm
    with its reason, even when the reason reads like a device error."""
    w = watch_of(tmp_path)
    run(w, ready(), Event(E.ABORT, 1.0, reason="DriverTimeout: during the stop"))
    assert kinds(w) == [("aborted", 1)]
    assert "DriverTimeout: during the stop" in w.alarms.history[0].message


def test_a_fault_that_is_no_device_error_raises_no_device_fault(tmp_path: Path) -> None:
    """fault while waiting for a plan that failed (no device error): only aborted."""
    w = watch_of(tmp_path)
    run(w, ready(), Event(E.FAULT, 1.0, reason="no plan for part type 'triangle': x"))
    assert kinds(w) == [("aborted", 1)]


def test_device_errors_while_waiting_are_counted_and_the_restart_is_a_recovery(
        tmp_path: Path) -> None:
    """device_error while waiting (retried: the phase does not change) raises
    device_fault once and counts the rest; the restart's reset_done is a recovery."""
    w = watch_of(tmp_path)
    err = Event(E.DEVICE_ERROR, 1.0, reason="PortLost: /dev/ttyUSB0 vanished")
    s = run(w, ready(), err, err, err, err)
    assert s.phase is Phase.RESETTING  # the fourth: restart
    run(w, s, Event(E.RESET_DONE, 2.0))
    assert kinds(w) == [("device_fault", 4), ("recovery", 1)]
    assert w.alarms.history[-1].message.startswith("device error while waiting: PortLost")


def test_stop_reason_of_commands(tmp_path: Path) -> None:
    """hold and stop without a reason are 'hold requested' / 'stop requested'; the
    station back in Execute has none; the daemon's own stop gives its reason."""
    w = watch_of(tmp_path)
    s = run(w, ready(), Event(E.HOLD, 1.0))
    assert w.stop_reason == "hold requested"
    s = run(w, s, Event(E.START, 2.0))
    assert w.stop_reason is None
    s = run(w, s, Event(E.HOLD, 3.0), Event(E.STOP, 4.0))
    assert w.stop_reason == "stop requested"
    run(w, s, Event(E.STOP_DONE, 5.0))
    assert w.stop_reason == "stop requested"
    w2 = watch_of(tmp_path / "b")
    run(w2, ready(), Event(E.STOP, 1.0, reason="daemon stopping"))
    assert w2.stop_reason == "daemon stopping"


def finished(state: StationState, seq: int, result: str) -> StationState:
    """A state whose step finished part ``seq`` with ``result`` (no transition)."""
    res = PartResult(seq=seq, part="triangle", result=result, actions=0, cycle_s=1.0,
                     final_edge=None, reason="unexpected" if result == "rejected" else None)
    return replace(state, last_result=res, transitions=())


def test_reject_rate_more_than_max_in_the_window(tmp_path: Path) -> None:
    """reject_rate is raised by the reject that makes more than reject_rate_max of the
    last reject_rate_window parts rejected (not at max itself, not by a fed part), and
    counted on while active; parts beyond the window no longer count."""
    w = watch_of(tmp_path, reject_rate_max=2, reject_rate_window=4)
    s = ready()
    seq = 0

    def part(result: str) -> None:
        nonlocal seq
        seq += 1
        w.observe(E.REJECTED if result == "rejected" else E.EJECTED,
                  finished(s, seq, result))

    for r in ("rejected", "oriented", "rejected", "oriented", "oriented"):
        part(r)
    assert kinds(w) == []
    part("rejected")  # window: o, o, o, r -> 1 of 4
    part("rejected")  # o, o, r, r -> 2: not more than 2
    assert kinds(w) == []
    part("oriented")  # o, r, r, o
    part("rejected")  # r, r, o, r -> 3 of 4
    (a,) = w.alarms.active
    assert (a.kind, a.category) == ("reject_rate", "warning")
    assert a.message.startswith("3 of the last 4 parts rejected (more than 2); the last, "
                                "part 9 (triangle): unexpected")
    part("rejected")  # r, o, r, r: still above, counted
    assert kinds(w) == [("reject_rate", 2)]


def test_a_reread_alarms_table_applies(tmp_path: Path) -> None:
    """configure (a reload): the new window keeps the latest results, the history is
    bounded to the new size at once."""
    w = watch_of(tmp_path, reject_rate_max=1, reject_rate_window=10)
    for k in range(5):
        w.alarms.acknowledge(w.alarms.raise_alarm("recovery", f"r{k}").id)
    for seq, result in enumerate(("rejected", "oriented", "oriented"), 1):
        w.observe(E.EJECTED, finished(ready(), seq, result))
    w.configure(AlarmsConfig(reject_rate_max=1, reject_rate_window=3, history=2))
    assert [a.id for a in w.alarms.history] == [5, 4]
    assert json.loads(w.alarms.path.read_text())["alarms"][-1]["id"] == 4
    w.observe(E.REJECTED, finished(ready(), 4, "rejected"))  # o, o, r: 1, not above
    assert w.alarms.active == []
    w.observe(E.REJECTED, finished(ready(), 5, "rejected"))  # o, r, r
    assert [a.kind for a in w.alarms.active] == ["reject_rate"]


def test_a_failing_alarm_sink_never_breaks_the_step(tmp_path: Path) -> None:
    """observe never raises: a publication that fails is logged, the alarm is kept."""
    def broken(alarm: Alarm) -> None:
        raise RuntimeError("sink down")

    w = AlarmWatch(AlarmList(tmp_path / "a.json", "s1", on_change=broken), AlarmsConfig())
    with capture_logs() as logs:
        run(w, ready(), Event(E.FAULT, 1.0, reason="DriveFault: over-current"))
    assert [a.kind for a in w.alarms.active] == ["aborted", "device_fault"]
    assert any(e["event"] == "alarm publication failed" for e in logs), logs


def test_a_plan_failure_is_a_warning(tmp_path: Path) -> None:
    """plan_failed names the part type and why; another failing type is counted."""
    w = watch_of(tmp_path)
    w.plan_failed("tab", "no plan exists")
    w.plan_failed("bracket", "planning took longer than 120 s")
    (a,) = w.alarms.active
    assert (a.kind, a.category, a.count) == ("plan_failed", "warning", 2)
    assert a.message == "no plan for part type 'tab': no plan exists"
    assert a.last_message == "no plan for part type 'bracket': planning took longer than 120 s"


# --------------------------------------------------------------------------- config


def test_the_alarms_table(tmp_path: Path) -> None:
    """[alarms] lands in StationFile.alarms; absent, the defaults; a bad value names the
    file, the key and what was expected."""
    assert load_station(write_station(tmp_path)).alarms == AlarmsConfig()
    sf = load_station(write_station(tmp_path, extra="""
        [alarms]
        reject_rate_max = 5
        reject_rate_window = 20
        history = 50
    """))
    assert sf.alarms == AlarmsConfig(reject_rate_max=5, reject_rate_window=20, history=50)
    for extra, words in [("reject_rate_window = 0", "[alarms].reject_rate_window"),
                         ('history = "many"', "[alarms].history"),
                         ("history = 201", "[alarms].history"),
                         ("storm = 1", "storm")]:
        path = write_station(tmp_path, extra=f"[alarms]\n{extra}\n")
        with pytest.raises(ConfigError) as err:
            load_station(path)
        assert words in str(err.value) and str(path) in str(err.value), str(err.value)
