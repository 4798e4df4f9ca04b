"""The ``sim`` backends: fence, curtain and belt wired straight to a plant.

No protocol in between: these talk to the :mod:`drivers.world` protocols directly,
for planner-level tests and fast station runs. They pass the same contract test
suites as the real backends (``canopen`` for the fence, ``serial`` for the curtain),
so code written against the interfaces cannot tell them apart except by speed.
"""

from __future__ import annotations

import asyncio
import itertools
import time
from dataclasses import dataclass

from drivers.belt import BeltConfig, BeltDrive, BeltStatus
from drivers.curtain import CurtainConfig, CurtainReading, LightCurtain
from drivers.errors import DeviceNotReady, IllegalState
from drivers.fence import AxisState, FenceAxis, FenceAxisConfig, FenceStatus
from drivers.world import BeltPlant, CurtainPlant, FencePlant, InputPlant, check_plant

__all__ = [
    "SimBelt",
    "SimBeltConfig",
    "SimCurtain",
    "SimCurtainConfig",
    "SimFenceAxis",
    "SimFenceConfig",
]


@dataclass(frozen=True, slots=True)
class SimFenceConfig(FenceAxisConfig):
    """The ``sim`` fence backend.

    Attributes
    ----------
    home_deg : float
        Joint angle the homing move goes to, degrees.
    poll_interval_s : float
        How often a move (and a stop-sensor wait) polls the plant, seconds (wall clock).
    """

    home_deg: float = 0.0
    poll_interval_s: float = 0.005

    def __post_init__(self) -> None:
        FenceAxisConfig.__post_init__(self)
        if not self.min_deg <= self.home_deg <= self.max_deg:
            raise ValueError(
                f"fence config 'home_deg': expected within [{self.min_deg}, {self.max_deg}], "
                f"got {self.home_deg}"
            )
        if not self.poll_interval_s > 0:
            raise ValueError(f"fence config 'poll_interval_s': expected > 0, got "
                             f"{self.poll_interval_s}")


class SimFenceAxis(FenceAxis):
    """Fence axis that commands a :class:`~drivers.world.FencePlant` directly.

    Parameters
    ----------
    config : SimFenceConfig
        Limits and timing.
    plant : FencePlant
        The simulated joint; with ``config.stop_sensors`` also an
        :class:`~drivers.world.InputPlant` (:class:`drivers.eyes.StopEyes`), whose
        digital inputs word the axis reads as a drive's 0x60FD.
    """

    backend = "sim"
    config_type = SimFenceConfig
    config: SimFenceConfig

    def __init__(self, config: SimFenceConfig, plant: FencePlant) -> None:
        check_plant(plant, FencePlant)
        if config.stop_sensors is not None:
            check_plant(plant, InputPlant)
        super().__init__(config)
        self._plant = plant
        self._state = AxisState.SWITCH_ON_DISABLED

    async def _open(self) -> None:
        self._state = AxisState.SWITCH_ON_DISABLED

    async def _close(self) -> None:
        return None

    async def _enable(self) -> None:
        self._state = AxisState.OPERATION_ENABLED

    async def _disable(self) -> None:
        self._plant.halt_fence()
        self._state = AxisState.SWITCH_ON_DISABLED

    def _require_enabled(self, operation: str) -> None:
        if self._state is not AxisState.OPERATION_ENABLED:
            raise DeviceNotReady(
                f"fence {self.config.name!r} {operation}: axis is {self._state.value}, "
                "expected OPERATION ENABLED (call enable())"
            )

    async def _wait_stopped(self, operation: str) -> None:
        while self._plant.fence_moving():
            await asyncio.sleep(self.config.poll_interval_s)
        if self._state is not AxisState.OPERATION_ENABLED:
            raise IllegalState(
                f"fence {self.config.name!r} {operation}: axis left OPERATION ENABLED "
                f"({self._state.value}) before the target"
            )

    async def _home(self) -> None:
        self._require_enabled("home()")
        self._plant.command_fence(self.config.home_deg, self.config.home_velocity_dps)
        await self._wait_stopped("home()")

    async def _move_to(self, angle_deg: float, velocity_dps: float) -> None:
        self._require_enabled("move_to()")
        self._plant.command_fence(angle_deg, velocity_dps)
        await self._wait_stopped("move_to()")

    async def _halt(self) -> None:
        self._plant.halt_fence()

    async def _quick_stop(self) -> None:
        self._plant.halt_fence()
        if self._state is AxisState.OPERATION_ENABLED:
            self._state = AxisState.QUICK_STOP_ACTIVE

    async def _fault_reset(self) -> None:
        if self._state is not AxisState.SWITCH_ON_DISABLED:
            self._plant.halt_fence()
        self._state = AxisState.SWITCH_ON_DISABLED

    async def _position_deg(self) -> float:
        return float(self._plant.fence_angle_deg())

    async def _status(self) -> FenceStatus:
        return FenceStatus(
            state=self._state,
            position_deg=float(self._plant.fence_angle_deg()),
            homed=self._homed,
            moving=bool(self._plant.fence_moving()),
            fault_code=None,
            timestamp_s=time.monotonic(),
        )

    def _stop_inputs(self) -> tuple[int, float]:
        plant = self._plant
        assert isinstance(plant, InputPlant)  # checked in __init__ with stop sensors
        return int(plant.digital_inputs()), time.monotonic()

    async def _next_stop_inputs(self) -> None:
        await asyncio.sleep(self.config.poll_interval_s)


@dataclass(frozen=True, slots=True)
class SimCurtainConfig(CurtainConfig):
    """The ``sim`` curtain backend.

    Attributes
    ----------
    frame_interval_s : float
        Time between readings, seconds (a real curtain scans at a fixed rate).
    """

    frame_interval_s: float = 0.005

    def __post_init__(self) -> None:
        CurtainConfig.__post_init__(self)
        if not self.frame_interval_s > 0:
            raise ValueError(
                f"curtain config 'frame_interval_s': expected > 0, got {self.frame_interval_s}"
            )


class SimCurtain(LightCurtain):
    """LED curtain that samples a :class:`~drivers.world.CurtainPlant` directly.

    Parameters
    ----------
    config : SimCurtainConfig
        Beam count and timing.
    plant : CurtainPlant
        The simulated optics.
    """

    backend = "sim"
    config_type = SimCurtainConfig
    config: SimCurtainConfig

    def __init__(self, config: SimCurtainConfig, plant: CurtainPlant) -> None:
        check_plant(plant, CurtainPlant)
        super().__init__(config)
        self._plant = plant
        self._seq = itertools.count()

    async def _open(self) -> None:
        if self._plant.beams != self.config.beams:
            raise DeviceNotReady(
                f"curtain {self.config.name!r}: plant has {self._plant.beams} beams, "
                f"config says {self.config.beams}"
            )

    async def _close(self) -> None:
        return None

    async def _read(self) -> CurtainReading:
        # The next scan, like a real curtain: never a reading older than the call.
        await asyncio.sleep(self.config.frame_interval_s)
        return CurtainReading(
            mask=int(self._plant.curtain_mask()),
            beams=self.config.beams,
            seq=next(self._seq) & 0xFFFF,
            timestamp_s=time.monotonic(),
        )


@dataclass(frozen=True, slots=True)
class SimBeltConfig(BeltConfig):
    """The ``sim`` belt backend (no extra settings)."""


class SimBelt(BeltDrive):
    """Belt that drives a :class:`~drivers.world.BeltPlant` directly.

    Parameters
    ----------
    config : SimBeltConfig
        Speed limits.
    plant : BeltPlant
        The simulated belt.
    """

    backend = "sim"
    config_type = SimBeltConfig
    config: SimBeltConfig

    def __init__(self, config: SimBeltConfig, plant: BeltPlant) -> None:
        check_plant(plant, BeltPlant)
        super().__init__(config)
        self._plant = plant
        self._running = False

    async def _open(self) -> None:
        return None

    async def _close(self) -> None:
        return None

    async def _start(self, speed_mm_s: float) -> None:
        self._plant.set_belt(True, speed_mm_s)
        self._running = True

    async def _stop(self) -> None:
        self._plant.set_belt(False)
        self._running = False

    async def _status(self) -> BeltStatus:
        return BeltStatus(
            running=self._running,
            set_speed_mm_s=self._set_speed_mm_s,
            actual_speed_mm_s=float(self._plant.belt_speed_mm_s()),
            timestamp_s=time.monotonic(),
        )
