"""Faults of the ``canopen`` fence backend, each injected through the virtual CAN bus.

The CiA 402 emulator produces the fault on the wire (FAULT statusword + EMCY frame,
missing heartbeats, an error frame, set-points acknowledged but never reached, a
silent drive); the backend must turn each into its typed error, never hang, and
recover after ``fault_reset()`` where recovery is possible.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from pathlib import Path

import canopen
import pytest
from conftest import canopen_pair, enabled_pair, unique_channel
from driver_fakes import KinematicFence

from drivers.cia402.belt import CanopenBeltConfig
from drivers.cia402.emulator import Cia402Emulator
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
from drivers.cia402.od import fence_drive_od
from drivers.errors import (
    BusError,
    DeviceNotReady,
    DeviceSoftwareFault,
    DriveFault,
    DriverTimeout,
    ExternalFault,
    FollowingErrorFault,
    HeartbeatLost,
    IllegalState,
    OverCurrentFault,
    OverTemperatureFault,
    TargetMissed,
    VoltageFault,
)
from drivers.fence import AxisState, FenceStatus

pytestmark = pytest.mark.timeout(10)


async def _status_when(axis: CanopenFenceAxis, state: AxisState) -> FenceStatus:
    """The first status in ``state``, polled for at most 0.5 s."""
    deadline = time.monotonic() + 0.5
    while (status := await axis.status()).state is not state:
        assert time.monotonic() < deadline, f"still {status.state} after 0.5 s"
        await asyncio.sleep(0.01)
    return status


@pytest.fixture
async def ready() -> AsyncIterator[tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence]]:
    """An enabled, homed canopen axis with its emulator."""
    plant = KinematicFence(angle_deg=3.0)
    async with enabled_pair(plant) as (axis, emulator):
        yield axis, emulator, plant


async def _recovers(axis: CanopenFenceAxis, target_deg: float = 10.0) -> None:
    """fault_reset() and enable() make the axis move to ``target_deg`` again."""
    await axis.fault_reset()
    await axis.enable()
    assert await axis.move_to(target_deg, 300.0) == pytest.approx(target_deg, abs=0.01)


@pytest.mark.parametrize(
    ("code", "error"),
    [(0x2310, OverCurrentFault), (0x3210, VoltageFault), (0x4210, OverTemperatureFault),
     (0x8611, FollowingErrorFault), (0x9000, ExternalFault), (0xFF01, DriveFault)],
)
async def test_drive_fault_during_move_raises_typed_fault(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
    code: int, error: type[DriveFault],
) -> None:
    """A FAULT + EMCY mid-move ends the move with the DriveFault subclass of the code."""
    axis, emulator, plant = ready
    move = asyncio.create_task(axis.move_to(60.0, 60.0, timeout=3.0))
    await asyncio.sleep(0.1)
    started = time.monotonic()
    emulator.inject_fault(code)
    with pytest.raises(error) as caught:
        await move
    assert time.monotonic() - started < 0.5
    assert caught.value.code == code
    assert f"0x{code:04X}" in str(caught.value)
    # The EMCY and the statusword are separate frames: the state follows within a TPDO.
    status = await _status_when(axis, AxisState.FAULT)
    assert status.fault_code == code
    assert not plant.fence_moving()


async def test_fault_reset_recovers(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """After a fault, fault_reset() + enable() make the axis move again."""
    axis, emulator, plant = ready
    emulator.inject_fault(0x2310)
    with pytest.raises(OverCurrentFault):
        await axis.move_to(10.0, 100.0)
    with pytest.raises(OverCurrentFault):
        await axis.enable()
    await axis.fault_reset()
    await _status_when(axis, AxisState.SWITCH_ON_DISABLED)
    assert emulator.state == "SWITCH ON DISABLED"
    await axis.enable()
    assert await axis.move_to(10.0, 300.0) == pytest.approx(10.0, abs=0.01)
    assert plant.fence_angle_deg() == pytest.approx(10.0, abs=0.01)


async def test_persistent_fault_refuses_the_reset(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """While the cause persists fault_reset() raises the typed fault; afterwards it works."""
    axis, emulator, _ = ready
    emulator.inject_fault(0x4310, persistent=True)
    await _status_when(axis, AxisState.FAULT)
    started = time.monotonic()
    with pytest.raises(OverTemperatureFault):
        await axis.fault_reset()
    assert time.monotonic() - started < 1.0
    assert emulator.state == "FAULT"
    emulator.clear_fault_cause()
    await _recovers(axis)


async def test_emcy_without_state_change_latches_a_fault(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """An EMCY alone (drive still enabled) refuses the next move until fault_reset()."""
    axis, emulator, plant = ready
    emulator.send_emcy(0x9000)
    await asyncio.sleep(0.05)
    sent = len(plant.commands)
    with pytest.raises(ExternalFault):
        await axis.move_to(10.0, 100.0)
    assert len(plant.commands) == sent
    await axis.fault_reset()
    assert emulator.state == "SWITCH ON DISABLED"  # a reset always disables the motor
    await axis.enable()
    assert await axis.move_to(10.0, 300.0) == pytest.approx(10.0, abs=0.01)


async def test_lost_heartbeat_raises_heartbeat_lost(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """No heartbeat for the consumer time ends a move with HeartbeatLost; recovery works."""
    axis, emulator, _ = ready
    move = asyncio.create_task(axis.move_to(60.0, 40.0, timeout=3.0))
    await asyncio.sleep(0.05)
    started = time.monotonic()
    emulator.stop_heartbeat()
    with pytest.raises(HeartbeatLost, match="heartbeat"):
        await move
    assert time.monotonic() - started < 0.8
    with pytest.raises(HeartbeatLost):
        await axis.position_deg()
    with pytest.raises(HeartbeatLost):
        await axis.fault_reset()  # still missing
    emulator.resume_heartbeat()
    await asyncio.sleep(0.1)
    await _recovers(axis, 5.0)


async def test_target_never_reached_times_out_and_halts(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """A drive that acknowledges but never arrives gives DriverTimeout, then a halt."""
    axis, emulator, _ = ready
    emulator.refuse_target()
    started = time.monotonic()
    with pytest.raises(DriverTimeout, match="move_to"):
        await axis.move_to(10.0, 300.0, timeout=0.3)
    assert 0.29 < time.monotonic() - started < 0.9
    await asyncio.sleep(0.05)
    assert emulator._controlword & 0x100  # halt bit sent over the bus
    emulator.refuse_target(False)
    assert await axis.move_to(10.0, 300.0) == pytest.approx(10.0, abs=0.01)


async def test_target_reached_short_of_the_target_raises_target_missed(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """A drive reporting "target reached" 0.5 deg short gives TargetMissed naming both."""
    axis, emulator, plant = ready
    emulator.miss_target(0.5)
    with pytest.raises(TargetMissed, match=r"move to 20\.000 deg ended at 19\.5"):
        await axis.move_to(20.0, 300.0)
    assert plant.fence_angle_deg() == pytest.approx(19.5, abs=0.01)


async def test_homing_error_is_reported_and_the_axis_stays_unhomed() -> None:
    """Statusword bit 13 during homing raises IllegalState; the axis refuses moves."""
    async with enabled_pair(KinematicFence(angle_deg=3.0), home=False) as (axis, emulator):
        emulator.fail_homing()
        with pytest.raises(IllegalState, match="homing error"):
            await axis.home()
        assert not axis.homed
        with pytest.raises(DeviceNotReady, match="not homed"):
            await axis.move_to(5.0, 100.0)
        emulator.fail_homing(False)
        await axis.home()
        assert await axis.move_to(5.0, 300.0) == pytest.approx(5.0, abs=0.01)


async def test_can_error_frame_raises_bus_error(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """An error frame on the bus latches BusError until fault_reset()."""
    axis, emulator, _ = ready
    emulator.send_error_frame()
    await asyncio.sleep(0.05)
    with pytest.raises(BusError, match="error frame"):
        await axis.move_to(10.0, 100.0)
    await _recovers(axis)


async def test_silent_drive_raises_heartbeat_lost_not_a_hang(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """A drive that goes silent (no TPDO, heartbeat, SDO) is reported within a deadline."""
    axis, emulator, _ = ready
    emulator.freeze()
    started = time.monotonic()
    with pytest.raises(HeartbeatLost):
        await axis.move_to(20.0, 100.0, timeout=2.0)
    assert time.monotonic() - started < 1.0


async def test_rebooted_drive_is_not_ready_until_reopened(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """A drive that power-cycles (boot-up, PRE-OPERATIONAL) raises DeviceNotReady; a new
    axis on the same bus configures it again and works."""
    axis, emulator, _ = ready
    emulator.reboot()
    await asyncio.sleep(0.1)
    with pytest.raises(DeviceNotReady, match="left OPERATIONAL"):
        await axis.move_to(10.0, 100.0)
    await axis.aclose()
    again = CanopenFenceAxis(axis.config)
    async with again:
        await again.enable()
        await again.home()
        assert await again.move_to(10.0, 300.0) == pytest.approx(10.0, abs=0.01)


async def test_reopen_on_a_running_drive(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """Closing the axis leaves the drive as it is; a new axis finds it enabled."""
    axis, _, plant = ready
    await axis.move_to(15.0, 300.0)
    await axis.aclose()
    again = CanopenFenceAxis(axis.config)
    async with again:
        status = await again.status()
        assert status.state is AxisState.OPERATION_ENABLED
        assert status.position_deg == pytest.approx(plant.fence_angle_deg(), abs=0.01)
        assert not status.homed  # homing is per session of the axis object
        await again.home()
        assert await again.move_to(-5.0, 300.0) == pytest.approx(-5.0, abs=0.01)


async def test_open_without_a_drive_times_out() -> None:
    """open() on a bus with no drive fails with DriverTimeout within its deadline."""
    config = CanopenFenceConfig(channel=unique_channel(), node_id=9, sdo_timeout_s=0.1)
    axis = CanopenFenceAxis(config)
    started = time.monotonic()
    with pytest.raises(DriverTimeout):
        await axis.open(timeout=0.8)
    assert time.monotonic() - started < 1.0
    with pytest.raises(DeviceNotReady):
        await axis.status()


def test_udp_multicast_is_refused() -> None:
    """The config refuses python-can's udp_multicast interface (it leaves loopback)."""
    with pytest.raises(ValueError, match="udp_multicast"):
        CanopenFenceConfig(interface="udp_multicast")


@pytest.mark.parametrize("value", [0, -4096, 4096.0, "4096"])
def test_counts_per_rev_must_be_a_positive_integer_on_both_backends(value: object) -> None:
    """Both CANopen backends refuse an encoder resolution that is not an integer > 0,
    naming the device and the key (one check, shared with the link settings)."""
    for kind, make in (("fence", CanopenFenceConfig), ("belt", CanopenBeltConfig)):
        with pytest.raises(ValueError, match=f"^{kind} config 'counts_per_rev': expected an "
                           "integer > 0"):
            make(counts_per_rev=value)


class _BrittleFence(KinematicFence):
    """A plant that refuses targets beyond 45 deg (a simulator raising mid-command)."""

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        if abs(target_deg) > 45.0:
            raise RuntimeError(f"simulator refuses {target_deg} deg")
        super().command_fence(target_deg, velocity_dps)


async def test_plant_error_trips_the_drive_instead_of_killing_it() -> None:
    """A plant exception inside the emulator becomes FAULT + EMCY 0x6100 on the bus."""
    async with enabled_pair(_BrittleFence(angle_deg=0.0)) as (axis, _):
        with pytest.raises(DeviceSoftwareFault) as caught:
            await axis.move_to(60.0, 300.0)
        assert caught.value.code == 0x6100
        await _recovers(axis, 30.0)


async def test_exported_eds_drives_the_emulator(tmp_path: Path) -> None:
    """The built-in dictionary exported as EDS works as the backend's eds_path."""
    eds = tmp_path / "fence_drive.eds"
    canopen.export_od(fence_drive_od(5), str(eds), doc_type="eds")
    plant = KinematicFence(angle_deg=0.0)
    async with enabled_pair(plant, eds_path=str(eds)) as (axis, _):
        assert await axis.move_to(-12.5, 300.0) == pytest.approx(-12.5, abs=0.01)
        assert plant.fence_angle_deg() == pytest.approx(-12.5, abs=0.01)


async def test_unreadable_eds_is_named(tmp_path: Path) -> None:
    """A missing EDS file fails open() with DeviceNotReady naming the path."""
    config = CanopenFenceConfig(channel=unique_channel(), eds_path=str(tmp_path / "no.eds"))
    with pytest.raises(DeviceNotReady, match=r"no\.eds"):
        await CanopenFenceAxis(config).open(timeout=0.5)


async def test_eds_without_the_needed_objects_is_named(tmp_path: Path) -> None:
    """An EDS lacking RPDO2 fails open() with DeviceNotReady listing what is needed."""
    od = fence_drive_od(5)
    del od[0x1401]
    del od[0x1601]
    eds = tmp_path / "thin.eds"
    canopen.export_od(od, str(eds), doc_type="eds")
    axis, emulator = canopen_pair(KinematicFence(), eds_path=str(eds))
    try:
        with pytest.raises(DeviceNotReady, match="missing from the object dictionary"):
            await axis.open(timeout=1.0)
    finally:
        emulator.close()


async def test_a_blocked_event_loop_is_not_a_lost_heartbeat(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """Heartbeats are stamped on the CAN thread: a loop stalled past the consumer time
    (here 0.5 s > 0.3 s) does not turn into HeartbeatLost."""
    axis, _, _ = ready
    time.sleep(0.5)  # stall the event loop, as a long computation would
    await asyncio.sleep(0.12)
    assert (await axis.status()).state is AxisState.OPERATION_ENABLED
    assert await axis.move_to(5.0, 300.0) == pytest.approx(5.0, abs=0.01)


async def test_frozen_drive_comes_back_after_the_fault_reset(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """A silent drive (no heartbeat, no TPDO, no SDO: a hung drive application) is
    restarted by fault_reset() with an NMT reset node, as a real master does: it boots
    (configuration and homing lost), the backend configures it again, and after
    enable() and home() the axis moves (issue 13, defect 4)."""
    axis, emulator, _ = ready
    emulator.freeze()
    with pytest.raises(HeartbeatLost):
        await axis.move_to(20.0, 100.0, timeout=2.0)
    await axis.fault_reset(timeout=5.0)
    assert emulator.nmt_state == "OPERATIONAL"
    assert not axis.homed  # the drive lost its reference with the restart
    await axis.enable()
    await axis.home()
    assert await axis.move_to(12.0, 300.0) == pytest.approx(12.0, abs=0.01)


async def test_rebooted_drive_is_configured_again_by_the_fault_reset(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """A drive that power-cycled by itself is configured again by fault_reset() (no
    new axis needed); it must be homed again."""
    axis, emulator, _ = ready
    emulator.reboot()
    await asyncio.sleep(0.1)
    with pytest.raises(DeviceNotReady, match="left OPERATIONAL"):
        await axis.move_to(10.0, 100.0)
    await axis.fault_reset(timeout=5.0)
    assert not axis.homed
    await axis.enable()
    await axis.home()
    assert await axis.move_to(-8.0, 300.0) == pytest.approx(-8.0, abs=0.01)


async def test_one_shot_refusal_misses_one_target_then_works(
    ready: tuple[CanopenFenceAxis, Cia402Emulator, KinematicFence],
) -> None:
    """refuse_target(once=True) stands for a drive that misses one target (a jam that
    clears): that move times out, the next one (after the usual fault reset) arrives,
    with nothing cleared by hand."""
    axis, emulator, _ = ready
    emulator.refuse_target(once=True)
    with pytest.raises(DriverTimeout, match="move_to"):
        await axis.move_to(10.0, 300.0, timeout=0.3)
    await _recovers(axis, 15.0)
    assert await axis.move_to(-5.0, 300.0) == pytest.approx(-5.0, abs=0.01)
