"""The daemon's eject modes: a release station feeds parts, and a plan made for the
other mode is refused, never executed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from celld.cache import PlanCache, PlanRequest, default_planner
from celld.config import load_station
from celld.station import StationRunner
from planning.orienting.plan import Plan
from tests.celld.conftest import write_station
from tests.celld.scripted_station import Recorder
from tests.celld.test_station import check_ground_truth, wait_for


def _release_station(tmp_path: Path, **kw: object) -> Path:
    path = write_station(tmp_path, **kw)  # type: ignore[arg-type]
    text = path.read_text()
    path.write_text(text.replace("[station]\n", '[station]\neject = "release"\n', 1))
    return path


async def test_release_station_feeds_parts(tmp_path: Path) -> None:
    """On a release station the runner's plans are release plans, and the parts it
    reports fed leave the simulated station downstream on the goal edge."""
    sf = load_station(_release_station(tmp_path, part="triangle"))
    assert sf.station.eject == "release"
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", time_scale=40.0, telemetry=[rec])
    await runner.prepare_plans()
    ex = runner.plan_for("triangle")
    assert ex is not None and ex.eject == "release" and ex.plan.eject == "release"
    await runner.open()
    runner.start_loop()
    try:
        await wait_for(lambda: len(rec.events) >= 3, 60.0)
    finally:
        await runner.shutdown()
    check_ground_truth(runner, rec)
    assert all(e["final_edge"] == [0, 1] for e in rec.events if e["result"] != "rejected")


async def test_a_stop_plan_is_refused_on_a_release_station(tmp_path: Path) -> None:
    """A planner that hands a release station a plan made for stop (a stale or foreign
    cache entry) leaves the part type without a plan, the reason naming the mode."""
    sf = load_station(_release_station(tmp_path, part="triangle"))

    def stale(request: PlanRequest) -> Plan:
        return default_planner(dataclasses.replace(request, eject="stop"))

    runner = StationRunner(sf, PlanCache(tmp_path / "plans", planner=stale),
                           state_dir=tmp_path / "state", cell="c1", telemetry=[Recorder()])
    result = await runner.prepare_plans()
    assert "triangle" in result["failed"]
    assert runner.plan_for("triangle") is None
    reason = runner.plan_error("triangle") or ""
    assert "made for eject = 'stop'" in reason and "'release'" in reason, reason


def test_eject_key_errors_name_the_file_key_and_modes(tmp_path: Path) -> None:
    """An unknown [station].eject names the file, the key and the allowed values; the
    default is stop."""
    from celld.config import ConfigError

    assert load_station(write_station(tmp_path)).station.eject == "stop"
    path = write_station(tmp_path, name="bad")
    path.write_text(path.read_text().replace("[station]\n", '[station]\neject = "drop"\n', 1))
    try:
        load_station(path)
    except ConfigError as exc:
        msg = str(exc)
    else:
        raise AssertionError("eject = 'drop' was accepted")
    assert str(path) in msg and "[station].eject" in msg
    assert "'stop', 'release'" in msg and "'drop'" in msg


def test_the_plan_cache_keys_the_modes_apart(tmp_path: Path) -> None:
    """A release station's request has another key than the same station's in stop (a
    stop plan is never found for it); stop keeps the key it had without the mode."""
    from celld.cache import plan_request

    stop = load_station(write_station(tmp_path))
    release = load_station(_release_station(tmp_path, name="r"))
    pf = stop.part_file("triangle")
    a, b = plan_request(stop, [pf]), plan_request(release, [release.part_file("triangle")])
    assert a.eject == "stop" and b.eject == "release"
    assert a.key("v") != b.key("v")
    assert "eject" not in a.document("v") and b.document("v")["eject"] == "release"
    assert a.key("v") == dataclasses.replace(b, eject="stop").key("v")


def test_celld_plan_writes_the_release_key(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """celld plan on a release station prints a plan carrying "eject": "release"."""
    import json

    from celld.cli import main

    path = _release_station(tmp_path)
    rc = main(["plan", str(tmp_path / "parts" / "triangle.toml"), "--station", str(path),
               "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["eject"] == "release" and Plan.from_dict(doc).eject == "release"


async def test_a_reloaded_station_file_with_the_other_mode_drops_the_motions(
        tmp_path: Path) -> None:
    """Re-reading the station file with another [station].eject leaves no part type with
    the old mode's motions in force until they are prepared again (for the new mode)."""
    stop = load_station(write_station(tmp_path, part="triangle"))
    runner = StationRunner(stop, PlanCache(tmp_path / "plans"), state_dir=tmp_path / "state",
                           cell="c1", telemetry=[Recorder()])
    await runner.prepare_plans()
    assert runner.plan_for("triangle") is not None
    release = dataclasses.replace(stop, station=dataclasses.replace(stop.station,
                                                                    eject="release"))
    runner.replace_station_file(release)
    assert all(runner.plan_for(n) is None for n in stop.station.part_names)
    await runner.prepare_plans()
    ex = runner.plan_for("triangle")
    assert ex is not None and ex.eject == "release"
