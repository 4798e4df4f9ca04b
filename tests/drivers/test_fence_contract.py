"""Contract suite for :class:`drivers.fence.FenceAxis`, run against every backend.

``canopen`` runs over a python-can virtual bus against the CiA 402 emulator (real
SDO / NMT / PDO / heartbeat traffic); ``sim`` drives the plant directly. Expected
values come from the kinematic plant, never from the driver.
"""

from __future__ import annotations

import asyncio
import random
import time

import pytest
from conftest import FenceRig

from drivers.errors import DeviceNotReady, DriverTimeout, IllegalState, OutOfLimits
from drivers.fence import AxisState

pytestmark = pytest.mark.timeout(10)


async def test_opens_disabled_and_not_homed(fence_rig: FenceRig) -> None:
    """A freshly opened axis is SWITCH ON DISABLED, not homed, and does not move."""
    status = await fence_rig.axis.status()
    assert status.state is AxisState.SWITCH_ON_DISABLED
    assert not status.enabled
    assert not status.homed
    assert fence_rig.plant.commands == []


async def test_enable_disable_round_trip(fence_rig: FenceRig) -> None:
    """enable() reaches OPERATION ENABLED and disable() SWITCH ON DISABLED."""
    await fence_rig.axis.enable()
    assert (await fence_rig.axis.status()).state is AxisState.OPERATION_ENABLED
    await fence_rig.axis.disable()
    assert (await fence_rig.axis.status()).state is AxisState.SWITCH_ON_DISABLED


async def test_move_refused_before_enable_and_before_homing(fence_rig: FenceRig) -> None:
    """move_to needs homing first and home() needs an enabled axis."""
    with pytest.raises(DeviceNotReady, match="not homed"):
        await fence_rig.axis.move_to(10.0, 50.0)
    with pytest.raises(DeviceNotReady, match="OPERATION ENABLED"):
        await fence_rig.axis.home()
    assert fence_rig.plant.commands == []


async def test_home_defines_zero_at_the_reference(fence_rig: FenceRig) -> None:
    """After home() the plant sits at the reference and the axis reads 0 deg there."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    assert axis.homed
    assert plant.fence_angle_deg() == pytest.approx(0.0, abs=0.02)
    assert await axis.position_deg() == pytest.approx(0.0, abs=0.02)


@pytest.mark.parametrize(("target_deg", "velocity_dps"), [(25.0, 300.0), (-40.0, 400.0),
                                                          (0.5, 30.0)])
async def test_move_reaches_target_at_commanded_speed(
    fence_rig: FenceRig, target_deg: float, velocity_dps: float
) -> None:
    """move_to ends at the target (plant agrees) after commanding the given speed."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    start = time.monotonic()
    actual = await axis.move_to(target_deg, velocity_dps)
    elapsed = time.monotonic() - start
    assert actual == pytest.approx(target_deg, abs=0.01)
    assert plant.fence_angle_deg() == pytest.approx(target_deg, abs=0.01)
    assert not plant.fence_moving()
    commanded_target, commanded_velocity = plant.commands[-1]
    assert commanded_target == pytest.approx(target_deg, abs=0.01)
    assert commanded_velocity == pytest.approx(velocity_dps, rel=0.01)
    # It cannot arrive before the physics allows.
    assert elapsed >= abs(target_deg) / velocity_dps * 0.95


async def test_random_move_sequences_end_where_the_plant_is(fence_rig: FenceRig) -> None:
    """Seeded random moves (both directions, all speeds) each end at their target."""
    axis, plant = fence_rig.axis, fence_rig.plant
    rng = random.Random(20261213)
    await axis.enable()
    await axis.home()
    for _ in range(6):
        target = round(rng.uniform(-60.0, 60.0), 3)
        speed = rng.uniform(250.0, 400.0)
        actual = await axis.move_to(target, speed)
        assert actual == pytest.approx(target, abs=0.01)
        assert plant.fence_angle_deg() == pytest.approx(target, abs=0.01)
        assert await axis.position_deg() == pytest.approx(plant.fence_angle_deg(), abs=0.01)


async def test_out_of_limits_is_refused_before_anything_is_sent(fence_rig: FenceRig) -> None:
    """Targets or speeds outside the configured limits raise OutOfLimits (a ValueError)."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    sent = len(plant.commands)
    for angle, speed in [(91.0, 10.0), (-90.5, 10.0), (10.0, 0.0), (10.0, 401.0),
                         (float("nan"), 10.0)]:
        with pytest.raises(OutOfLimits):
            await axis.move_to(angle, speed)
    with pytest.raises(ValueError):
        await axis.move_to(100.0, 10.0)
    assert len(plant.commands) == sent


async def test_missed_deadline_raises_and_halts(fence_rig: FenceRig) -> None:
    """A move that cannot finish in time raises DriverTimeout and the axis stops."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    with pytest.raises(DriverTimeout, match="move_to"):
        await axis.move_to(80.0, 20.0, timeout=0.2)
    await asyncio.sleep(0.1)
    stopped_at = plant.fence_angle_deg()
    await asyncio.sleep(0.1)
    assert plant.fence_angle_deg() == pytest.approx(stopped_at, abs=1e-6)
    assert 0.0 < stopped_at < 10.0
    # The axis is still usable.
    assert await axis.move_to(5.0, 300.0) == pytest.approx(5.0, abs=0.01)


async def test_cancelled_move_halts_the_axis(fence_rig: FenceRig) -> None:
    """Cancelling the task running move_to stops the joint instead of leaving it moving."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    move = asyncio.create_task(axis.move_to(60.0, 60.0, timeout=3.0))
    await asyncio.sleep(0.1)
    move.cancel()
    with pytest.raises(asyncio.CancelledError):
        await move
    await asyncio.sleep(0.05)
    stopped_at = plant.fence_angle_deg()
    assert not plant.fence_moving()
    assert 1.0 < stopped_at < 20.0
    assert await axis.move_to(0.0, 300.0) == pytest.approx(0.0, abs=0.01)


async def test_quick_stop_interrupts_a_move(fence_rig: FenceRig) -> None:
    """quick_stop() stops a running move, which raises IllegalState; enable() resumes."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    move = asyncio.create_task(axis.move_to(60.0, 60.0, timeout=3.0))
    await asyncio.sleep(0.15)
    await axis.quick_stop()
    with pytest.raises(IllegalState):
        await move
    stopped_at = plant.fence_angle_deg()
    assert 2.0 < stopped_at < 20.0
    assert not plant.fence_moving()
    assert (await axis.status()).state is AxisState.QUICK_STOP_ACTIVE
    await axis.enable()
    assert await axis.move_to(-10.0, 300.0) == pytest.approx(-10.0, abs=0.01)


async def test_status_is_live_during_a_move(fence_rig: FenceRig) -> None:
    """status() runs alongside a move and reports it moving between start and target."""
    axis = fence_rig.axis
    await axis.enable()
    await axis.home()
    move = asyncio.create_task(axis.move_to(30.0, 100.0))
    await asyncio.sleep(0.12)
    mid = await axis.status(timeout=0.5)
    assert mid.moving
    assert 2.0 < mid.position_deg < 28.0
    await move
    end = await axis.status()
    assert not end.moving
    assert end.position_deg == pytest.approx(30.0, abs=0.01)


async def test_fault_reset_always_ends_disabled(fence_rig: FenceRig) -> None:
    """fault_reset() on a healthy enabled axis leaves it SWITCH ON DISABLED, stopped."""
    axis, plant = fence_rig.axis, fence_rig.plant
    await axis.enable()
    await axis.home()
    await axis.fault_reset()
    status = await axis.status()
    assert status.state is AxisState.SWITCH_ON_DISABLED
    assert status.fault_code is None
    with pytest.raises(DeviceNotReady):
        await axis.move_to(5.0, 100.0)
    assert not plant.fence_moving()
    await axis.enable()
    assert await axis.move_to(5.0, 300.0) == pytest.approx(5.0, abs=0.01)


async def test_closed_axis_refuses_calls(fence_rig: FenceRig) -> None:
    """After aclose() (idempotent) every call raises DeviceNotReady."""
    await fence_rig.axis.aclose()
    await fence_rig.axis.aclose()
    with pytest.raises(DeviceNotReady):
        await fence_rig.axis.status()
    with pytest.raises(IllegalState):
        await fence_rig.axis.open()
