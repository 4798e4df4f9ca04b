"""Fixtures for the driver contract suites: every backend with its far side.

``fence_rig`` yields a fence axis for each backend: ``canopen`` talks CANopen over a
python-can ``virtual`` bus (a unique channel per test) to the CiA 402 emulator, which
moves a :class:`KinematicFence`; ``sim`` drives the same kind of plant directly.
``curtain_rig`` does the same for the curtain: ``serial`` reads the firmware emulator
over a pty pair, ``sim`` samples the plant.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from driver_fakes import KinematicBelt, KinematicFence, ScriptedCurtain

from drivers.cia402.belt import CanopenBelt, CanopenBeltConfig
from drivers.cia402.emulator import (
    Cia402BeltEmulator,
    Cia402BeltEmulatorConfig,
    Cia402Emulator,
    Cia402EmulatorConfig,
)
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
from drivers.curtain import LightCurtain
from drivers.curtain.emulator import CurtainEmulator, CurtainEmulatorConfig
from drivers.curtain.serial_link import SerialCurtain, SerialCurtainConfig
from drivers.fence import FenceAxis
from drivers.simdev import SimCurtain, SimCurtainConfig, SimFenceAxis, SimFenceConfig


def unique_channel(prefix: str = "celld-test") -> str:
    """A virtual CAN channel name no other test uses."""
    return f"{prefix}-{uuid.uuid4().hex[:12]}"


@dataclass
class FenceRig:
    """An open fence axis, its plant, and (canopen only) the drive emulator."""

    axis: FenceAxis
    plant: KinematicFence
    emulator: Cia402Emulator | None


COMMON = {
    "name": "fence-under-test",
    "min_deg": -90.0,
    "max_deg": 90.0,
    "max_velocity_dps": 400.0,
    "home_velocity_dps": 200.0,
    "position_tolerance_deg": 0.05,
    "default_timeout_s": 1.0,
}


def canopen_pair(
    plant: KinematicFence, *, encoder_offset_counts: int = 123_457, **overrides: object
) -> tuple[CanopenFenceAxis, Cia402Emulator]:
    """A canopen axis and a started emulator on a fresh virtual channel."""
    channel = unique_channel()
    emulator = Cia402Emulator(
        Cia402EmulatorConfig(channel=channel, node_id=5, counts_per_rev=4096, gear_ratio=10.0,
                             encoder_offset_counts=encoder_offset_counts, home_switch_deg=0.0),
        plant,
    )
    settings: dict[str, object] = {
        **COMMON, "channel": channel, "node_id": 5, "counts_per_rev": 4096, "gear_ratio": 10.0,
        "homing_method": 19, "heartbeat_period_s": 0.05, "heartbeat_timeout_s": 0.3,
        "tpdo_period_s": 0.01,
    }
    settings.update(overrides)
    axis = CanopenFenceAxis(CanopenFenceConfig(**settings))  # type: ignore[arg-type]
    emulator.start()
    return axis, emulator


@contextlib.asynccontextmanager
async def enabled_pair(
    plant: KinematicFence, *, home: bool = True, **overrides: object
) -> AsyncIterator[tuple[CanopenFenceAxis, Cia402Emulator]]:
    """A canopen axis, open and enabled (and ``home``: homed), and its emulator; closes both."""
    axis, emulator = canopen_pair(plant, **overrides)
    try:
        async with axis:
            await axis.enable()
            if home:
                await axis.home()
            yield axis, emulator
    finally:
        emulator.close()


def belt_pair(plant: KinematicBelt, channel: str | None = None
              ) -> tuple[CanopenBelt, Cia402BeltEmulator]:
    """A canopen belt and a started belt-drive emulator, on ``channel`` or a fresh one."""
    channel = channel or unique_channel()
    emulator = Cia402BeltEmulator(Cia402BeltEmulatorConfig(channel=channel), plant)
    belt = CanopenBelt(CanopenBeltConfig(channel=channel, heartbeat_period_s=0.05,
                                         heartbeat_timeout_s=0.3))
    emulator.start()
    return belt, emulator


@pytest.fixture(params=["canopen", "sim"])
async def fence_rig(request: pytest.FixtureRequest) -> AsyncIterator[FenceRig]:
    plant = KinematicFence(angle_deg=12.0)
    emulator: Cia402Emulator | None = None
    axis: FenceAxis
    if request.param == "canopen":
        axis, emulator = canopen_pair(plant)
    else:
        axis = SimFenceAxis(SimFenceConfig(**COMMON), plant)  # type: ignore[arg-type]
    try:
        async with axis:
            yield FenceRig(axis, plant, emulator)
    finally:
        if emulator is not None:
            emulator.close()


# -- curtain -----------------------------------------------------------------------------


@dataclass
class CurtainRig:
    """An open curtain, its plant, and (serial only) the firmware emulator."""

    curtain: LightCurtain
    plant: ScriptedCurtain
    emulator: CurtainEmulator | None


def serial_pair(
    plant: ScriptedCurtain, link: Path, **overrides: object
) -> tuple[SerialCurtain, CurtainEmulator]:
    """A serial curtain and a started firmware emulator behind the symlink ``link``."""
    emulator = CurtainEmulator(CurtainEmulatorConfig(link_path=str(link),
                                                     frame_interval_s=0.004), plant)
    settings: dict[str, object] = {"name": "curtain-under-test", "beams": plant.beams,
                                   "port": str(link), "reconnect_interval_s": 0.05}
    settings.update(overrides)
    emulator.start()
    return SerialCurtain(SerialCurtainConfig(**settings)), emulator  # type: ignore[arg-type]


@pytest.fixture(params=["serial", "sim"])
async def curtain_rig(request: pytest.FixtureRequest, tmp_path: Path) -> AsyncIterator[CurtainRig]:
    plant = ScriptedCurtain(beams=24, mask=0)
    emulator: CurtainEmulator | None = None
    curtain: LightCurtain
    if request.param == "serial":
        curtain, emulator = serial_pair(plant, tmp_path / "curtain0")
    else:
        curtain = SimCurtain(SimCurtainConfig(name="curtain-under-test", beams=24,
                                              frame_interval_s=0.004), plant)
    try:
        async with curtain:
            yield CurtainRig(curtain, plant, emulator)
    finally:
        if emulator is not None:
            emulator.close()
