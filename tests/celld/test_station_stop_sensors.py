"""[stop_sensors] in a station file: validated once, handed to the fence backend and
the simulated eyes; the dead-eye faults through the simulated-fault mechanism."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest

from celld.config import ConfigError, load_station
from celld.devices import FAULTS, open_devices
from drivers.errors import StopSignalMissed
from drivers.fence import StopSensors
from tests.celld.conftest import write_station
from tests.celld.scripted_station import Recorder

EYES = """
[stop_sensors]
left_input = 18
right_input = 19
"""


def test_without_the_table_the_station_has_no_stop_sensors(tmp_path: Path) -> None:
    """No [stop_sensors]: None, as before the table existed."""
    sf = load_station(write_station(tmp_path))
    assert sf.stop_sensors is None


def test_the_table_becomes_the_drivers_stop_sensors(tmp_path: Path) -> None:
    """The keys land in drivers.fence.StopSensors; [sim] stop_sensor_range_mm in SimParams."""
    sf = load_station(write_station(tmp_path, extra=EYES + "\n"))
    assert sf.stop_sensors == StopSensors(left_input=18, right_input=19)
    assert sf.sim is not None and sf.sim.stop_sensor_range_mm == 0.5
    path = write_station(tmp_path, name="s2", extra="[stop_sensors]\n")
    assert load_station(path).stop_sensors == StopSensors(left_input=16, right_input=17)


@pytest.mark.parametrize(("table", "key", "words"), [
    ("left_input = 3\nright_input = 17", "[stop_sensors].left_input",
     "expected an integer >= 16, got 3"),
    ("left_input = 16\nright_input = 32", "[stop_sensors].right_input",
     "expected an integer <= 31, got 32"),
    ('left_input = "16"', "[stop_sensors].left_input", "expected an integer, got a string"),
    ("left_input = 20\nright_input = 20", "[stop_sensors].right_input",
     "expected an input other than left_input (20)"),
    ("middle_input = 18", "[stop_sensors].middle_input", "unknown key"),
])
def test_stop_sensor_errors_name_file_key_and_expectation(
        tmp_path: Path, table: str, key: str, words: str) -> None:
    """Bad bits, a repeated bit, a wrong type or an unknown key: a ConfigError naming the
    file, the key path and what was expected."""
    path = write_station(tmp_path, extra=f"\n[stop_sensors]\n{table}\n")
    with pytest.raises(ConfigError) as err:
        load_station(path)
    text = str(err.value)
    assert str(path) in text and key in text and words in text, text


def test_detection_range_error(tmp_path: Path) -> None:
    """[sim] stop_sensor_range_mm must be a distance in [0, 20] mm."""
    path = write_station(tmp_path, extra="")
    path.write_text(path.read_text().replace("[sim]\n", "[sim]\nstop_sensor_range_mm = -1\n"))
    with pytest.raises(ConfigError, match=r"\[sim\]\.stop_sensor_range_mm: expected a number "
                                          r">= 0 mm, got -1"):
        load_station(path)


@pytest.mark.parametrize("backend", ["sim", "canopen"])
async def test_devices_hand_the_sensors_to_the_fence_and_dead_eye_is_a_typed_fault(
        tmp_path: Path, backend: str) -> None:
    """A simulated station with [stop_sensors]: the fence backend has them, its eyes see
    a part the simulator puts against the right stop, and after the ``dead_eye`` fault
    the same wait ends in StopSignalMissed at its deadline instead of hanging."""
    from planning.part import make_part

    sf = load_station(write_station(tmp_path, fence=backend, extra=EYES))
    dev = await open_devices(sf, time_scale=20.0)
    try:
        fence = dev.fence
        assert fence.has_stop_sensors and dev.stop_eyes is not None
        await fence.enable(timeout=5.0)
        await fence.home(timeout=10.0)
        dev.sim.place_on_fence(make_part("tri", [[0, 0], [50, 0], [0, 30]]), (0, 1),
                               s_mm=0.0)
        await fence.move_to(-40.0, 60.0, timeout=10.0)
        await fence.wait_stop("right", timeout=10.0)
        gap = dev.sim.stop_gap_mm("right")
        assert gap is not None and gap <= sf.sim.stop_sensor_range_mm
        assert "dead_eye" in FAULTS and "dead_eye_once" in FAULTS
        await dev.inject("dead_eye")
        await asyncio.sleep(0.05)  # canopen: the drive's next TPDO says the eye went dark
        t0 = time.monotonic()
        with pytest.raises(StopSignalMissed):
            await fence.wait_stop("right", timeout=0.5)
        assert 0.5 <= time.monotonic() - t0 < 1.0
    finally:
        await dev.aclose()


async def test_dead_eye_needs_stop_sensors(tmp_path: Path) -> None:
    """Without [stop_sensors] the fault is refused, saying what it needs; the fence has
    no stop sensors."""
    dev = await open_devices(load_station(write_station(tmp_path)), time_scale=20.0)
    try:
        assert not dev.fence.has_stop_sensors and dev.stop_eyes is None
        with pytest.raises(ValueError, match=r"needs a station with \[stop_sensors\]"):
            await dev.inject("dead_eye")
    finally:
        await dev.aclose()


class _Moves(Recorder):
    """Also keeps the target of every fence move the daemon made, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.targets: list[float] = []

    def motion(self, station: str, target_deg: float, t_s: float) -> None:
        self.targets.append(target_deg)


async def _runner(tmp_path: Path, **kw: Any) -> tuple[Any, Any]:
    from tests.celld.test_station import start

    return await start(tmp_path, rec=_Moves(), **kw)


async def _until(pred: Any, timeout: float) -> None:
    async with asyncio.timeout(timeout):
        while not pred():
            await asyncio.sleep(0.02)


def _acting_s(states: list[dict]) -> list[float]:
    """Station seconds of every ACTING phase (tilt, slide to the stop, push, back)."""
    out, since = [], None
    for doc in states:
        if doc["phase"] == "acting":
            since = doc["t_s"]
        elif since is not None:
            out.append(doc["t_s"] - since)
            since = None
    return out


@pytest.mark.parametrize("backend", ["sim", "canopen"])
async def test_with_stop_sensors_the_station_pushes_when_the_eye_sees_the_part(
        tmp_path: Path, backend: str) -> None:
    """The triangle needs a push: with stop sensors the station starts it once the eye
    at the stop sees the part instead of waiting out the longest slide over the whole
    fence after the tilt, so every push phase is shorter than that wait alone; and the
    parts are fed on the goal edge the simulator confirms."""
    from tests.celld.test_station import check_ground_truth

    runner, rec = await _runner(tmp_path, part="triangle", fence=backend, extra=EYES)
    try:
        await _until(lambda: sum(e["actions"] > 0 for e in rec.events) >= 2, 120.0)
    finally:
        await runner.shutdown()
    check_ground_truth(runner, rec)
    acted = [e for e in rec.events if e["actions"]]
    assert acted and all(e["result"] == "oriented" for e in acted), acted
    ex = runner.plan_for("triangle")
    f = runner.sf.fence
    # each push phase without the eyes: the tilt, the longest slide, the push, back to 0
    blind = {round(m.action_deg, 3): m.tilt_s + abs(m.action_deg - m.tilt_deg)
             / f.push_speed_dps + abs(m.action_deg) / f.drop_speed_dps
             for m in ex.motions.values() if m.action_deg is not None}
    acting = _acting_s(rec.states)
    pushed = [t for t in rec.targets if round(t, 3) in blind]  # the push of each phase
    assert acting and len(pushed) >= len(acting)
    for took, action in zip(acting, pushed, strict=False):
        assert took < blind[round(action, 3)] - 1.0, (took, action, blind)


async def test_a_dead_stop_sensor_is_a_typed_fault_and_the_part_is_rejected(
        tmp_path: Path) -> None:
    """A stop sensor that never fires: each push faults at its deadline with
    StopSignalMissed (never a hang), the station recovers the drive and re-orients the
    part, and when the part's recoveries are spent it is rejected with that reason; the
    station goes on (Execute, not Aborted) and every part is counted once."""
    runner, rec = await _runner(tmp_path, part="triangle", extra=EYES)
    try:
        await _until(lambda: runner.devices is not None, 10.0)
        await runner.devices.inject("dead_eye")
        await _until(lambda: any(e["result"] == "rejected"
                                 for e in rec.events), 120.0)
        assert runner.state.packml == "Execute"
    finally:
        await runner.shutdown()
    rejected = [e for e in rec.events if e["result"] == "rejected"
                and e["reason"] != "daemon stopping"]
    assert rejected and all("StopSignalMissed" in e["reason"] for e in rejected), rejected
    assert all(e["recoveries"] == 2 for e in rejected)
    c = runner.state.counters
    assert c.parts_in == c.finished + (1 if runner.state.in_cycle else 0)
    assert c.faults >= 3
