"""Stop sensors: a photo-eye at each fence stop on the fence drive's digital inputs.

Every backend (``canopen`` over a virtual CAN bus to the CiA 402 emulator, ``sim``
straight to the plant) reads the same :class:`drivers.eyes.StopEyes` on the kinematic
station simulator, stepping on its own thread on a scaled clock as in the daemon. The
ground truth is the simulator's own: where its contact law puts the part
(``stop_gap_mm``) and its ``at_stop`` event, never the eyes.
"""

from __future__ import annotations

import asyncio
import contextlib
import struct
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass

import can
import pytest
from conftest import unique_channel

from drivers.cia402.emulator import Cia402Emulator, Cia402EmulatorConfig
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
from drivers.errors import DeviceNotReady, StopSignalMissed
from drivers.eyes import StopEyes
from drivers.fence import FenceAxis, StopSensors
from drivers.sim import ScaledClock, SimParams, StationSimulator
from drivers.simdev import SimFenceAxis, SimFenceConfig
from drivers.stepper import start_stepper
from planning.mechanics.station import StationGeometry
from planning.part import make_part

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])
SCALE = 10.0  # station seconds per wall second
SENSORS = StopSensors(left_input=20, right_input=23)
RANGE_MM = 1.0
NODE = 6
TILT_DEG = 40.0
TILT_DPS = 60.0


@dataclass
class EyeRig:
    axis: FenceAxis
    sim: StationSimulator
    eyes: StopEyes
    channel: str | None


def _common(**extra: object) -> dict[str, object]:
    return {"name": "eyes-under-test", "min_deg": -90.0, "max_deg": 90.0,
            "max_velocity_dps": 200.0, "home_velocity_dps": 100.0, "default_timeout_s": 5.0,
            "stop_sensors": SENSORS, **extra}


@contextlib.asynccontextmanager
async def _rig(backend: str) -> AsyncIterator[EyeRig]:
    sim = StationSimulator(StationGeometry(), SimParams(), clock=ScaledClock(SCALE))
    stop = start_stepper(sim, tick_wall_s=sim.params.tick_wall_s)
    eyes = StopEyes(sim, SENSORS, range_mm=RANGE_MM)
    emulator = None
    channel = None
    axis: FenceAxis
    if backend == "canopen":
        channel = unique_channel("celld-eyes")
        emulator = Cia402Emulator(Cia402EmulatorConfig(channel=channel, node_id=NODE), eyes)
        axis = CanopenFenceAxis(CanopenFenceConfig(**_common(  # type: ignore[arg-type]
            channel=channel, node_id=NODE, homing_method=35, heartbeat_period_s=0.05,
            heartbeat_timeout_s=0.3)))
        emulator.start()
    else:
        axis = SimFenceAxis(SimFenceConfig(**_common()), eyes)  # type: ignore[arg-type]
    try:
        async with axis:
            await axis.enable()
            await axis.home()
            yield EyeRig(axis, sim, eyes, channel)
    finally:
        if emulator is not None:
            emulator.close()
        stop()


@pytest.fixture(params=["canopen", "sim"])
async def rig(request: pytest.FixtureRequest) -> AsyncIterator[EyeRig]:
    async with _rig(request.param) as r:
        yield r


async def test_wait_stop_returns_when_the_part_reaches_the_stop_and_not_before(
        rig: EyeRig) -> None:
    """The eye of the right stop fires once the simulated part is against that stop
    (ground truth: the simulator's gap and its at_stop event), within a few simulator
    ticks of it, and not while the part is still mid-fence; the left eye stays dark."""
    sim, axis = rig.sim, rig.axis
    assert axis.has_stop_sensors
    sim.place_on_fence(TRIANGLE, (0, 1), s_mm=0.0)
    # Mid-fence, 100 mm from either stop: neither eye sees it.
    with pytest.raises(StopSignalMissed):
        await axis.wait_stop("right", timeout=0.1)
    assert axis.stop_sense().left is False and axis.stop_sense().right is False
    sim.clear_events()
    move = asyncio.create_task(axis.move_to(-TILT_DEG, TILT_DPS, timeout=5.0))
    await axis.wait_stop("right", timeout=10.0)
    seen_at = sim.time_s
    gap = sim.stop_gap_mm("right")
    assert gap is not None and gap <= RANGE_MM  # the part is there: not before
    sense = axis.stop_sense()
    assert sense.right and not sense.left
    assert sense.changed_s <= time.monotonic()
    assert axis.stop_sensed("right") and not axis.stop_sensed("left")
    await move
    for _ in range(100):  # the eye may fire just before the contact law's clamp
        if sim.events("at_stop"):
            break
        await asyncio.sleep(0.01)
    touched = [ev.time_s for ev in sim.events("at_stop")]
    assert touched, "the simulator never put the part against the stop"
    # As soon as: the stepper advances the world in ticks of tick_wall_s * SCALE
    # simulated seconds, and an eye with a 1 mm range may see the part up to 1 mm
    # (a tick at this slide speed) before it touches: within two ticks either way.
    tick_s = sim.params.tick_wall_s * SCALE
    assert abs(seen_at - touched[0]) <= 2 * tick_s + 1e-9, (seen_at, touched[0])
    await axis.wait_stop("right", timeout=0.05)  # already seen: returns at once


async def test_a_dead_eye_raises_stop_signal_missed_at_its_deadline(rig: EyeRig) -> None:
    """With the right eye killed, wait_stop raises StopSignalMissed (naming the side
    and the deadline) at its deadline although the part physically lies at the stop."""
    sim, axis = rig.sim, rig.axis
    sim.place_on_fence(TRIANGLE, (0, 1), s_mm=0.0)
    rig.eyes.kill("right")
    await axis.move_to(-TILT_DEG, TILT_DPS, timeout=5.0)
    t0 = time.monotonic()
    with pytest.raises(StopSignalMissed, match=r"right stop sensor .* within 1\.500 s") as err:
        await axis.wait_stop("right", timeout=1.5)
    elapsed = time.monotonic() - t0
    assert err.value.side == "right" and err.value.timeout_s == 1.5
    assert 1.5 <= elapsed < 2.0
    gap = sim.stop_gap_mm("right")
    assert gap is not None and gap <= RANGE_MM  # the part was there all along
    rig.eyes.revive()
    await axis.wait_stop("right", timeout=1.0)


async def test_an_eye_that_misses_one_part_works_again_once_it_has_left() -> None:
    """``miss_next``: the eye stays dark for the part at the stop; after that part has
    slid to the other stop it fires again for the next arrival at its stop."""
    async with _rig("sim") as r:
        r.sim.place_on_fence(TRIANGLE, (0, 1), s_mm=0.0)
        r.eyes.miss_next()
        await r.axis.move_to(-TILT_DEG, TILT_DPS, timeout=5.0)
        with pytest.raises(StopSignalMissed):
            await r.axis.wait_stop("right", timeout=1.0)
        await r.axis.move_to(TILT_DEG, TILT_DPS, timeout=5.0)  # slide to the left stop
        with pytest.raises(StopSignalMissed):  # the left eye was told to miss it too
            await r.axis.wait_stop("left", timeout=3.0)
        await r.axis.move_to(-TILT_DEG, TILT_DPS, timeout=5.0)
        await r.axis.wait_stop("right", timeout=5.0)


async def test_wait_stop_can_be_cancelled() -> None:
    """A cancelled wait ends at once, raising CancelledError, not StopSignalMissed."""
    async with _rig("sim") as r:
        task = asyncio.create_task(r.axis.wait_stop("left", timeout=30.0))
        await asyncio.sleep(0.05)
        task.cancel()
        t0 = time.monotonic()
        with pytest.raises(asyncio.CancelledError):
            await task
        assert time.monotonic() - t0 < 0.5


@pytest.mark.parametrize("backend", ["canopen", "sim"])
async def test_closing_the_axis_ends_a_wait(backend: str) -> None:
    """aclose() while wait_stop waits: the wait ends at once with DeviceNotReady."""
    async with _rig(backend) as r:
        task = asyncio.create_task(r.axis.wait_stop("right", timeout=30.0))
        await asyncio.sleep(0.05)
        t0 = time.monotonic()
        await r.axis.aclose()
        with pytest.raises(DeviceNotReady, match="not open"):
            await task
        assert time.monotonic() - t0 < 0.5


async def test_the_canopen_master_receives_the_inputs_by_tpdo_not_sdo() -> None:
    """0x60FD reaches the master in TPDO2 beside the statusword; while wait_stop runs
    no SDO crosses the bus (no polling), and the TPDO that ended the wait carries the
    right eye's bit."""
    async with _rig("canopen") as r:
        assert r.channel is not None
        spy = can.Bus(interface="virtual", channel=r.channel)
        try:
            r.sim.place_on_fence(TRIANGLE, (0, 1), s_mm=0.0)
            # The tilt's own commands go by RPDO; start it, then watch the bus.
            move = asyncio.create_task(r.axis.move_to(-TILT_DEG, TILT_DPS, timeout=5.0))
            await asyncio.sleep(0.05)
            while spy.recv(timeout=0) is not None:  # drop what came before the wait
                pass
            await r.axis.wait_stop("right", timeout=10.0)
            frames = []
            while (msg := spy.recv(timeout=0)) is not None:
                frames.append(msg)
            await move
        finally:
            spy.shutdown()
        ids = {m.arbitration_id for m in frames}
        assert not ids & {0x600 + NODE, 0x580 + NODE}, "SDO traffic during wait_stop"
        tpdo2 = [m for m in frames if m.arbitration_id == 0x280 + NODE]
        assert tpdo2, "no TPDO2 on the bus"
        words = [struct.unpack_from("<HI", bytes(m.data))[1] for m in tpdo2]
        assert any(w & (1 << SENSORS.right_input) for w in words)
        assert not any(w & (1 << SENSORS.left_input) for w in words)
        assert all(len(m.data) == 6 for m in tpdo2)  # statusword (2) + 0x60FD (4)


async def test_without_stop_sensors_the_axis_refuses_and_maps_no_tpdo2() -> None:
    """No stop sensors configured: has_stop_sensors is False, wait_stop and stop_sense
    refuse, and the drive is not asked for TPDO2."""
    channel = unique_channel("celld-eyes")
    sim = StationSimulator(StationGeometry(), SimParams(), clock=ScaledClock(SCALE))
    emulator = Cia402Emulator(Cia402EmulatorConfig(channel=channel, node_id=NODE), sim)
    axis = CanopenFenceAxis(CanopenFenceConfig(
        **{**_common(channel=channel, node_id=NODE, homing_method=35), "stop_sensors": None}))
    emulator.start()
    spy = can.Bus(interface="virtual", channel=channel)
    try:
        async with axis:
            assert not axis.has_stop_sensors
            with pytest.raises(DeviceNotReady, match="no stop sensors"):
                await axis.wait_stop("left", timeout=0.1)
            with pytest.raises(DeviceNotReady, match="no stop sensors"):
                axis.stop_sense()
            await asyncio.sleep(0.05)
        ids = set()
        while (msg := spy.recv(timeout=0)) is not None:
            ids.add(msg.arbitration_id)
        assert 0x180 + NODE in ids and 0x280 + NODE not in ids
    finally:
        spy.shutdown()
        emulator.close()


def test_stop_sensor_bits_are_checked() -> None:
    """Inputs outside 16..31 or the same bit twice are refused, naming the key."""
    with pytest.raises(ValueError, match=r"'left_input'.*16\.\.31"):
        StopSensors(left_input=3, right_input=17)
    with pytest.raises(ValueError, match=r"'right_input'.*16\.\.31"):
        StopSensors(left_input=16, right_input=32)
    with pytest.raises(ValueError, match=r"'right_input'.*other than left_input"):
        StopSensors(left_input=18, right_input=18)
    assert SENSORS.word(left=True, right=True) == (1 << 20) | (1 << 23)
