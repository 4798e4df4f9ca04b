"""The station runner on a simulated station: plans executed, counted, never mis-fed.

Every finished part the daemon reports is checked against the simulator's ground
truth (the edge the part last rested on when it left the station).
"""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path
from typing import Any

import pytest

from celld.bus import CommandError
from celld.cache import PlanCache
from celld.config import load_station
from celld.machine import Phase
from celld.station import StationRunner
from tests.celld.conftest import write_station
from tests.celld.scripted_station import Recorder


async def start(tmp_path: Path, *, scale: float = 40.0, rec: Recorder | None = None,
                **kw: Any) -> tuple[StationRunner, Recorder]:
    sf = load_station(write_station(tmp_path, **kw))
    rec = Recorder() if rec is None else rec
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", time_scale=scale, telemetry=[rec])
    await runner.prepare_plans()
    await runner.open()
    runner.start_loop()
    return runner, rec


async def wait_for(pred: Any, timeout: float) -> None:
    async with asyncio.timeout(timeout):
        while not pred():
            await asyncio.sleep(0.02)


def check_ground_truth(runner: StationRunner, rec: Recorder) -> None:
    """Each fed part left the station on the edge the daemon reported."""
    sim = runner.devices.sim
    exits = [e for e in sim.exits() if e.last_edge is not None or e.reason == "downstream"]
    fed = [e for e in rec.events if e["result"] in ("oriented", "recovered", "recognized")]
    assert len(exits) >= len(rec.events) - 1  # the part in hand may not have left yet
    for ev, ex in zip(rec.events, exits, strict=False):
        assert ex.part == ev["part"] or ev["result"] == "rejected", (ev, ex)
        if ev["result"] != "rejected":
            assert list(ex.last_edge) == ev["final_edge"], (ev, ex)
    assert fed, "at least one part was fed"


async def test_perfect_station_orients_every_part(tmp_path: Path) -> None:
    """Imperfections off: every part is oriented, on the goal edge the simulator confirms."""
    runner, rec = await start(tmp_path)
    try:
        await wait_for(lambda: len(rec.events) >= 4, 60.0)
    finally:
        await runner.shutdown()
    c = runner.state.counters
    assert c.parts_in == c.finished
    done = rec.events[:4]
    # A perfect station feeds every part on its goal edge; a re-catch during a fast drop
    # after a large action (a race the simulator models) may cost a recovery, not a part.
    assert all(e["result"] in ("oriented", "recovered") for e in done), done
    assert sum(e["result"] == "oriented" for e in done) >= 3, done
    assert all(e["final_edge"] == [0, 1] for e in done)
    check_ground_truth(runner, rec)
    assert rec.sensors and all(s["beams"] == 48 for s in rec.sensors)
    assert rec.states[0]["state"] == "Resetting"
    assert rec.states[-1]["state"] == "Stopped"


async def test_imperfect_station_never_misfeeds(tmp_path: Path) -> None:
    """With flicker, turn-away and short catches on, parts are recovered or rejected,
    counted once each, and no part reported fed leaves on a wrong edge."""
    runner, rec = await start(tmp_path, imperfect=True, seed=7, part="triangle")
    try:
        await wait_for(lambda: len(rec.events) >= 6, 90.0)
    finally:
        await runner.shutdown()
    c = runner.state.counters
    assert c.parts_in == c.finished
    assert c.oriented + c.recovered + c.rejected == c.finished
    check_ground_truth(runner, rec)


async def test_slow_catches_near_balance_are_sensed_at_rest(tmp_path: Path) -> None:
    """Bracket arrivals within 3 deg of a radius maximum turn slowly (Peshkin's rate
    vanishes at balance) and show steady readings, also before they touch the fence;
    the station still senses each one only once it rests: the first reading of every
    cycle is the reading of the edge the simulator says the part first rested on."""
    from drivers.sim import Supply
    from planning.mechanics.push import push_align
    from planning.orienting.build import build_model

    runner, rec = await start(tmp_path, part="bracket")
    bracket = runner.sf.part_file("bracket").part
    maxima = push_align(bracket).maxima_deg.tolist()
    runner.devices.set_supply(Supply([bracket],
                                     orientations_deg=[(m - 3.0, m + 3.0) for m in maxima]))
    sim = runner.devices.sim
    rested: list[tuple[int, tuple[int, int]]] = []
    sim.add_listener(lambda ev: rested.append((ev.uid, ev.edge))
                     if ev.kind == "rested" else None)
    try:
        await wait_for(lambda: len(rec.events) >= 7, 120.0)
    finally:
        await runner.shutdown()
    c = runner.state.counters
    assert c.unexpected_readings == 0 and c.recovered == 0, c
    check_ground_truth(runner, rec)
    first_rest: dict[int, tuple[int, int]] = {}
    for uid, edge in rested:
        first_rest.setdefault(uid, edge)
    readings = {st.edge: st.reading for st in build_model([bracket], runner.sf.sensor).states}
    for ev in rec.events[1:7]:  # the first arrival was drawn before the supply changed
        first = next(s for s in rec.sensors if s["seq"] == ev["seq"])
        edge = first_rest[ev["seq"]]  # the simulator numbers arrivals 1, 2, ... too
        lo, hi = readings[edge]
        assert lo <= first["reading"] <= hi, (ev, first, edge)


async def test_a_flickering_beam_is_not_a_part(tmp_path: Path) -> None:
    """After one part, with no further arrivals, a beam flickering on 1 % of scans of
    the empty curtain never starts a cycle: no phantom part is counted or rejected."""
    path = write_station(tmp_path, extra="curtain_flicker_rate = 0.01\n")
    rec = Recorder()
    runner = StationRunner(load_station(path), PlanCache(tmp_path / "plans"),
                           state_dir=tmp_path / "state", cell="c1", time_scale=40.0,
                           telemetry=[rec])
    await runner.prepare_plans()
    await runner.open()
    runner.start_loop()
    sim = runner.devices.sim
    try:
        await wait_for(lambda: runner.state.phase is Phase.CATCHING, 30.0)
        runner.devices.stop_supply()  # the part in hand is the last one
        await wait_for(lambda: len(rec.events) >= 1, 60.0)
        t_first = sim.time_s
        await wait_for(lambda: sim.time_s > t_first + 60.0, 30.0)  # about 600 scans
        assert runner.state.phase is Phase.WAITING
    finally:
        await runner.shutdown()
    c = runner.state.counters
    assert c.parts_in == 1 and c.rejected == 0, (c, rec.events)


async def test_part_switch_and_bad_commands(tmp_path: Path) -> None:
    """A switch applies after the part in hand; unknown parts and illegal commands are
    refused and change nothing."""
    runner, rec = await start(tmp_path)
    try:
        await wait_for(lambda: runner.state.phase is Phase.CATCHING, 30.0)
        reply = await runner.command("part", {"part": "triangle"})
        assert reply["part"] == "bracket" and reply["pending_part"] == "triangle"
        with pytest.raises(CommandError, match="unknown part type 'widget'"):
            await runner.command("part", {"part": "widget"})
        with pytest.raises(CommandError, match="'reset' is not allowed"):
            await runner.command("reset", {})
        with pytest.raises(CommandError, match="'start' is not allowed"):
            await runner.command("start", {})
        assert runner.state.pending_part == "triangle"
        await wait_for(lambda: any(e["part"] == "triangle" for e in rec.events), 60.0)
    finally:
        await runner.shutdown()
    parts = [e["part"] for e in rec.events]
    first_tri = parts.index("triangle")
    assert parts[0] == "bracket" and all(p == "triangle" for p in parts[first_tri:])
    check_ground_truth(runner, rec)


async def test_hold_stop_reset_start(tmp_path: Path) -> None:
    """hold finishes the part then Held; stop homes the fence; reset + start resume."""
    runner, rec = await start(tmp_path)
    try:
        await wait_for(lambda: runner.state.phase is Phase.SENSING, 30.0)
        await runner.command("hold", {})
        assert runner.state.packml in ("Holding", "Held")
        await wait_for(lambda: runner.state.phase is Phase.HELD, 30.0)
        n = runner.state.counters.finished
        assert n >= 1
        await runner.command("stop", {})
        await wait_for(lambda: runner.state.phase is Phase.STOPPED, 10.0)
        assert abs(runner.devices.sim.fence_angle_deg()) < 0.5
        await runner.command("reset", {})
        await wait_for(lambda: runner.state.phase is Phase.IDLE, 10.0)
        await runner.command("start", {})
        await wait_for(lambda: runner.state.counters.finished > n, 60.0)
    finally:
        await runner.shutdown()
    c = runner.state.counters
    assert c.parts_in == c.finished
    assert {"Held", "Stopped", "Idle"} <= {s["state"] for s in rec.states}


async def test_foreign_part_is_rejected_not_fed(tmp_path: Path) -> None:
    """Parts that are not in the library give unexpected readings and are rejected; each
    leaves the station before the fence sweeps home, never caught by it again.

    The reject cannot know the part (it is a reject because the station does not
    recognise it), so its wait past the curtain must hold for any part: a CI run showed
    the 70 mm foreign part still in reach when the daemon said "rejected" (its wait was
    worked out for the library's parts), and runs here had the fence's sweep home catch
    it again. Several rejects, since where the part lies varies from one to the next."""
    runner, rec = await start(tmp_path, part="triangle")
    rejects = 6
    try:
        for n in range(1, rejects + 1):
            await wait_for(lambda: runner.state.phase is Phase.WAITING
                           and runner.state.counters.finished >= 1, 60.0)
            await runner.command("fault", {"fault": "foreign_part"})
            await wait_for(lambda n=n: sum(e["result"] == "rejected"
                                           for e in rec.events) >= n, 120.0)
            # When the daemon has said "rejected", the part is gone from the station.
            sim = runner.devices.sim
            gone = {e.uid for e in sim.exits() if e.part == "foreign"}
            uids = {e.uid for e in sim.events() if e.part == "foreign"}
            assert uids <= gone, (f"reject {n}: the foreign part is still in the station",
                                  [e for e in sim.events() if e.part == "foreign"][-8:])
    finally:
        await runner.shutdown()
    rejected = [e for e in rec.events if e["result"] == "rejected"]
    assert len(rejected) >= rejects
    for e in rejected:
        assert "not expected" in (e["reason"] or "") or "settle" in (e["reason"] or ""), e
    sim = runner.devices.sim
    foreign = [e for e in sim.events() if e.part == "foreign"]
    for uid in {e.uid for e in foreign}:
        kinds = [e.kind for e in foreign if e.uid == uid]
        last = len(kinds) - 1 - kinds[::-1].index("released")  # the reject's swing
        assert "contact" not in kinds[last:], (uid, kinds)
    # one reject per foreign part: none caught again and counted twice
    assert len({e.uid for e in foreign}) == rejects
    c = runner.state.counters
    assert c.parts_in in (c.finished, c.finished + 1)
    assert c.unexpected_readings >= 3 * rejects


async def test_counters_persist_across_restart(tmp_path: Path) -> None:
    """Counters and the selected part survive a restart of the runner."""
    runner, rec = await start(tmp_path)
    try:
        await wait_for(lambda: len(rec.events) >= 1, 60.0)
        await runner.command("part", {"part": "tab"})
    finally:
        await runner.shutdown()
    before = runner.state.counters
    sf = load_station(tmp_path / "s1.toml")
    again = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state")
    assert again.state.counters.parts_in == before.parts_in
    assert again.state.counters.oriented == before.oriented
    assert again.state.part == "tab"


async def test_full_protocol_stack_with_drive_fault(tmp_path: Path) -> None:
    """canopen over the virtual bus and the pty curtain: a drive fault mid-cycle is
    recovered (fault reset, home, re-orient from the root) and the part still fed."""
    runner, rec = await start(tmp_path, fence="canopen", curtain="serial", scale=30.0)
    try:
        await wait_for(lambda: runner.state.phase is Phase.ACTING
                       or (runner.state.phase is Phase.EJECTING), 60.0)
        await runner.command("fault", {"fault": "drive_fault"})
        await wait_for(lambda: runner.state.counters.faults >= 1, 10.0)
        await wait_for(lambda: len(rec.events) >= 2, 90.0)
    finally:
        with contextlib.suppress(Exception):
            await runner.shutdown()
    c = runner.state.counters
    assert c.faults >= 1 and c.parts_in == c.finished
    assert any(s["phase"] == "recovering" for s in rec.states)
    check_ground_truth(runner, rec)


async def test_rerun_recording_to_file(tmp_path: Path) -> None:
    """With [rerun].file set, a station's telemetry is recorded to an .rrd file."""
    from celld.config import RerunConfig
    from celld.telemetry import RerunTelemetry

    rrd = tmp_path / "cell.rrd"
    tele = RerunTelemetry(RerunConfig(file=str(rrd)), "c1")
    sf = load_station(write_station(tmp_path))
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           time_scale=60.0, telemetry=[rec, tele])
    await runner.prepare_plans()
    await runner.open()
    runner.start_loop()
    try:
        await wait_for(lambda: len(rec.events) >= 1, 60.0)
    finally:
        await runner.shutdown()
        tele.close()
    data = rrd.read_bytes()
    assert data.startswith(b"RRF")
    for entity in (b"s1/curtain/beams", b"s1/fence/angle_deg", b"s1/plan", b"s1/events",
                   b"s1/belt/speed_mm_s",
                   b"s1/part/candidates"):
        assert entity in data, entity
    assert b"oriented" in data or b"recovered" in data


async def test_mixed_supply_recognizes_each_type(tmp_path: Path) -> None:
    """A mixed supply is oriented and recognised with one multi-part plan; each part is
    counted as the type the plan recognised, which the simulator confirms."""
    runner, rec = await start(tmp_path, extra="supply = [\"bracket\", \"triangle\"]\n",
                              seed=5)
    try:
        assert runner.mixed and runner.state.part == "bracket+triangle"
        with pytest.raises(CommandError, match="mixed supply"):
            await runner.command("part", {"part": "triangle"})
        await wait_for(lambda: len(rec.events) >= 5, 90.0)
    finally:
        await runner.shutdown()
    assert all(e["result"] in ("recognized", "recovered") for e in rec.events[:5]), rec.events
    assert sum(runner.state.counters.recognized.values()) >= 3
    check_ground_truth(runner, rec)
    assert len({e["part"] for e in rec.events}) >= 2


async def test_lost_heartbeat_recovered_dead_drive_aborts(tmp_path: Path) -> None:
    """A heartbeat lost for 1.5 s is recovered mid-cycle; a drive that is gone from the
    bus for good sends the station to Aborted, the part counted rejected, and reset
    cannot clear it while the drive is gone; once the drive is back (powered up: it
    boots), cmd/reset clears it and the station feeds again."""
    runner, rec = await start(tmp_path, fence="canopen", curtain="serial", scale=30.0)
    try:
        await wait_for(lambda: runner.state.phase is Phase.ACTING, 60.0)
        await runner.command("fault", {"fault": "heartbeat"})
        await wait_for(lambda: runner.state.counters.faults >= 1, 10.0)
        n = runner.state.counters.finished
        await wait_for(lambda: runner.state.counters.finished > n, 60.0)
        assert runner.state.phase is not Phase.FAULTED
        await wait_for(lambda: runner.state.phase is Phase.ACTING, 60.0)
        assert runner.devices is not None
        drive = runner.devices.drive_emulator
        drive.close()  # the drive is gone (power off, cable pulled)
        await wait_for(lambda: runner.state.phase is Phase.FAULTED, 60.0)
        assert "HeartbeatLost" in (runner.state.last_reason or "")
        await runner.command("reset", {})
        await wait_for(lambda: runner.state.phase in (Phase.FAULTED, Phase.IDLE), 60.0)
        assert runner.state.phase is Phase.FAULTED
        finished = runner.state.counters.finished
        drive.start()  # power back: the drive boots
        await runner.command("reset", {})
        await wait_for(lambda: runner.state.phase is Phase.IDLE, 60.0)
        await runner.command("start", {})
        await wait_for(lambda: runner.state.counters.finished > finished, 60.0)
    finally:
        with contextlib.suppress(Exception):
            await runner.shutdown()
    c = runner.state.counters
    assert c.faults >= 2 and c.parts_in == c.finished
    assert any(e["result"] == "rejected" for e in rec.events)
    assert any(s["state"] == "Aborted" for s in rec.states)


@pytest.mark.parametrize("fault", ["freeze", "refuse_target"])
async def test_drive_faults_the_drive_recovers_from_do_not_abort(tmp_path: Path,
                                                                 fault: str) -> None:
    """A frozen drive (restarted by the fault reset's NMT reset node) and a drive that
    misses one target are recovered mid-cycle, as on a cell: the station never goes to
    Aborted and goes on feeding (issue 13, defect 4)."""
    runner, rec = await start(tmp_path, fence="canopen", curtain="serial", scale=30.0)
    try:
        await wait_for(lambda: runner.state.phase is Phase.ACTING, 60.0)
        await runner.command("fault", {"fault": fault})
        await wait_for(lambda: runner.state.counters.faults >= 1, 30.0)
        n = runner.state.counters.finished
        await wait_for(lambda: runner.state.counters.finished >= n + 2, 90.0)
        assert runner.state.phase is not Phase.FAULTED
    finally:
        await runner.shutdown()
    assert not any(s["state"] == "Aborted" for s in rec.states), rec.states
    c = runner.state.counters
    assert c.parts_in == c.finished
    check_ground_truth(runner, rec)


async def test_curtain_vanish_while_waiting_is_retried(tmp_path: Path) -> None:
    """The curtain's port vanishes while the station waits for a part and is back 1 s
    (simulated) later: the station retries (the serial link reconnects by itself) and
    goes on feeding; it does not abort (issue 13, defect 4)."""
    runner, rec = await start(tmp_path, fence="canopen", curtain="serial", scale=10.0)
    try:
        await wait_for(lambda: len(rec.events) >= 1, 60.0)
        await wait_for(lambda: runner.state.phase is Phase.WAITING, 60.0)
        await runner.command("fault", {"fault": "curtain_vanish"})
        await wait_for(lambda: runner.state.counters.faults >= 1, 10.0)
        n = runner.state.counters.finished
        await wait_for(lambda: runner.state.counters.finished > n, 60.0)
    finally:
        await runner.shutdown()
    assert not any(s["state"] == "Aborted" for s in rec.states), rec.states
    check_ground_truth(runner, rec)


async def test_part_needing_long_pushes_planned_within_fence_limit(tmp_path: Path) -> None:
    """The trapezoid (unconstrained best plan: 173 deg pushes) is planned within the
    station's [fence].max_action_deg and its parts are oriented on the simulator."""
    import shutil

    path = write_station(tmp_path, part="trapezoid")
    shutil.copy(Path(__file__).resolve().parents[2] / "configs" / "parts" / "trapezoid.toml",
                tmp_path / "parts" / "trapezoid.toml")
    path.write_text(path.read_text().replace(
        '"parts/tab.toml"]', '"parts/tab.toml", "parts/trapezoid.toml"]').replace(
        "friction = 0.1\n", "friction = 0.1\nmax_action_deg = 150.0\n"))
    sf = load_station(path)
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", time_scale=40.0, telemetry=[rec])
    report = await runner.prepare_plans()
    assert report["failed"] == {}, report
    await runner.open()
    runner.start_loop()
    try:
        await wait_for(lambda: len(rec.events) >= 3, 60.0)
    finally:
        await runner.shutdown()
    assert all(e["part"] == "trapezoid" for e in rec.events)
    check_ground_truth(runner, rec)
