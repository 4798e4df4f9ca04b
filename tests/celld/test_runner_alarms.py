"""A station runner's alarms: raised from what it reports (scripted devices and the
simulated station), published, counted in status, acknowledged through cmd/ack and
persisted across a restart."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
from pathlib import Path
from typing import Any

import pytest

from celld.bus import CommandError
from celld.cache import PlanCache
from celld.config import load_station
from celld.machine import Phase
from celld.station import StationRunner
from celld.station.alarms import AlarmList
from drivers.errors import DriverTimeout
from tests.celld.conftest import write_station
from tests.celld.scripted_station import Recorder, Rig
from tests.celld.test_station_stop_sensors import EYES

P = Phase


async def started(rig: Rig) -> None:
    rig.runner.start_loop()
    await rig.until(lambda: rig.runner.state.phase is P.IDLE)
    await rig.runner.command("start", {})


def active(runner: StationRunner) -> list[tuple[str, int]]:
    return [(a.kind, a.count) for a in reversed(runner.alarms.active)]


async def test_a_recovered_fault_raises_device_fault_and_recovery(rig: Rig) -> None:
    """A drive timeout mid-push: device_fault with the error and the phase, recovery
    when it is cleared; both published on the station's alarm sinks with the station's
    name, and counted in status."""
    rig.world.queue(13, 15)
    rig.world.fail("fence.move_to", DriverTimeout("fence move", 1.0), phase=P.ACTING)
    await started(rig)
    await rig.until(lambda: bool(rig.recorder.events))
    r = rig.runner
    assert active(r) == [("device_fault", 1), ("recovery", 1)]
    fault = r.alarms.active[-1]
    assert fault.message == ("device fault while acting: DriverTimeout: fence move did not "
                             "complete within 1.000 s")
    assert [(d["station"], d["kind"]) for d in rig.recorder.alarms] == [
        ("s1", "device_fault"), ("s1", "recovery")]
    assert rig.recorder.alarms[0]["id"] == fault.id
    st = r.status()
    assert st["alarms_active"] == 2 and st["stop_reason"] is None


async def test_an_abort_raises_aborted_and_is_the_stop_reason(rig: Rig) -> None:
    """A job that fails for good: one aborted alarm (no device_fault), status
    stop_reason the failure; after ack all, none active and the ack is published."""
    rig.world.queue(13, 15)
    rig.world.fail("fence.position_deg", RuntimeError("bug"), phase=P.ACTING)
    await started(rig)
    await rig.until(lambda: rig.runner.state.phase is P.FAULTED)
    r = rig.runner
    assert active(r) == [("aborted", 1)]
    assert r.status()["stop_reason"] == "RuntimeError: bug"
    reply = await r.command("ack", {"all": True})
    assert reply == {"acknowledged": [r.alarms.history[0].id], "alarms_active": 0}
    assert r.status()["alarms_active"] == 0
    assert rig.recorder.alarms[-1]["ack_time"] is not None


async def test_hold_and_stop_commands_are_the_stop_reason(rig: Rig) -> None:
    """status stop_reason: 'hold requested' when held, null running again, 'stop
    requested' when stopped; no alarm for a command."""
    r = rig.runner
    await rig.reach(P.HELD)
    assert r.status()["stop_reason"] == "hold requested"
    await r.command("start", {})
    assert r.status()["stop_reason"] is None
    await r.command("stop", {})
    await rig.until(lambda: r.state.phase is P.STOPPED)
    assert r.status()["stop_reason"] == "stop requested"
    assert r.alarms.history == []


async def test_a_part_type_without_a_plan_raises_plan_failed(rig: Rig) -> None:
    """prepare_plans: a part type whose plan is not executable raises plan_failed with
    the reason its plans status gives."""
    rig.not_executable.add("bracket")
    await rig.runner.prepare_plans(replan=True)
    (a,) = rig.runner.alarms.active
    assert (a.kind, a.category) == ("plan_failed", "warning")
    error = rig.runner.plan_status()["bracket"]["error"]
    assert "scripted: bracket cannot be executed here" in error
    assert a.message == f"no plan for part type 'bracket': {error}"


async def test_rejects_above_the_rate_raise_reject_rate(rig: Rig) -> None:
    """The default rule (more than 3 of the last 10 parts rejected): parts whose
    readings no plan state allows are rejected; the fourth reject raises reject_rate,
    the fifth is counted on it."""
    for _ in range(5):
        rig.world.queue(40)
    await started(rig)
    await rig.until(lambda: len(rig.recorder.events) == 3)
    assert rig.runner.alarms.history == []
    await rig.until(lambda: len(rig.recorder.events) == 5)
    assert all(e["result"] == "rejected" for e in rig.recorder.events)
    assert active(rig.runner) == [("reject_rate", 2)]
    assert rig.runner.alarms.active[0].message.startswith(
        "4 of the last 4 parts rejected (more than 3); the last, part 4 (triangle): ")


async def test_ack_is_persisted_and_the_history_survives_a_restart(rig: Rig) -> None:
    """cmd/ack by id: refused for an id not in the history and for one already
    acknowledged; the ack time is on disk when the reply comes; the next runner on the
    same state directory restores the history and goes on with the next id."""
    rig.world.queue(13, 15)
    rig.world.fail("fence.move_to", DriverTimeout("fence move", 1.0), phase=P.ACTING)
    await started(rig)
    await rig.until(lambda: bool(rig.recorder.events))
    r = rig.runner
    fault = next(a for a in r.alarms.active if a.kind == "device_fault")
    with pytest.raises(CommandError, match=r"ack: no alarm with id 99 in the history"):
        await r.command("ack", {"id": 99})
    reply = await r.command("ack", {"id": fault.id})
    assert reply == {"acknowledged": [fault.id], "alarms_active": 1}
    on_disk = json.loads(r.alarms.path.read_text())
    (doc,) = [a for a in on_disk["alarms"] if a["id"] == fault.id]
    assert doc["ack_time"] is not None and doc["ack_time"] >= doc["time"]
    with pytest.raises(CommandError, match=f"alarm {fault.id} was already acknowledged"):
        await r.command("ack", {"id": fault.id})
    before = r.alarms.document()
    await rig.restart()
    again = rig.runner
    assert again.alarms.document() == before
    assert again.status()["alarms_active"] == 1
    assert again.alarms.raise_alarm("device_fault", "x").id == max(
        a["id"] for a in before["history"]) + 1


# --------------------------------------------------------------------------- simulated


async def _simulated(tmp_path: Path, **kw: Any) -> tuple[StationRunner, Recorder]:
    sf = load_station(write_station(tmp_path, part="triangle", **kw))
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", time_scale=40.0, telemetry=[rec])
    await runner.prepare_plans()
    await runner.open()
    runner.start_loop()
    return runner, rec


async def _until(pred: Any, timeout: float) -> None:
    async with asyncio.timeout(timeout):
        while not pred():
            await asyncio.sleep(0.02)


async def test_a_drive_fault_in_the_simulated_station_raises_device_fault(
        tmp_path: Path) -> None:
    """sim/fault drive_fault (the emulated CiA 402 drive enters FAULT, EMCY) on the
    canopen backend: the station's next fence call fails, device_fault is raised with
    that error, and the recovery once the drive is back."""
    runner, rec = await _simulated(tmp_path, fence="canopen")
    try:
        await _until(lambda: runner.state.phase is P.WAITING, 60.0)
        await runner.command("fault", {"fault": "drive_fault"})
        await _until(lambda: any(a["kind"] == "recovery" for a in rec.alarms), 90.0)
    finally:
        with contextlib.suppress(Exception):
            await runner.shutdown()
    kinds = [a["kind"] for a in rec.alarms]
    assert kinds[:2] == ["device_fault", "recovery"], rec.alarms
    faults = [s for s in rec.states if s["event"] == "fault"]
    assert faults and rec.alarms[0]["message"].endswith(faults[0]["reason"])
    assert rec.alarms[0]["category"] == "fault"


async def test_a_dead_eye_raises_stop_signal_missed_and_its_ack_persists(
        tmp_path: Path) -> None:
    """sim/fault dead_eye on a station with stop sensors: the push's deadline fault
    raises stop_signal_missed (one alarm, counted on at each further miss); cmd/ack
    removes it from active and the ack time is read back from the file."""
    runner, rec = await _simulated(tmp_path, extra=EYES)
    try:
        await runner.command("fault", {"fault": "dead_eye"})
        await _until(lambda: any(a["kind"] == "stop_signal_missed" for a in rec.alarms),
                     90.0)
        (missed,) = [a for a in runner.alarms.active if a.kind == "stop_signal_missed"]
        assert re.match(r"device fault while (acting|ejecting): StopSignalMissed: fence "
                        r"'s1/fence': the (left|right) stop sensor did not see the part",
                        missed.message), missed.message
        assert not any(a.kind == "device_fault" for a in runner.alarms.history)
        reply = await runner.command("ack", {"id": missed.id})
        assert reply["acknowledged"] == [missed.id]
        assert all(a.id != missed.id for a in runner.alarms.active)
    finally:
        await runner.shutdown()
    read_back = AlarmList(runner.alarms.path, "s1")
    (doc,) = [a for a in read_back.history if a.id == missed.id]
    assert doc.ack_time is not None and doc.kind == "stop_signal_missed"
    acks = [a for a in rec.alarms if a["id"] == missed.id and a["ack_time"] is not None]
    assert [a["ack_time"] for a in acks] == [doc.ack_time]  # the ack, published once
