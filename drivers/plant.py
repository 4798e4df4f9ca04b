"""What a simulated device needs from the simulated world: the plant protocols.

The station simulator (``drivers.sim``) and the MuJoCo twin implement these; the
simulated devices (the CiA 402 drive emulator on the virtual CAN bus, the curtain
firmware emulator on a pty, and the direct ``sim`` backends) only ever talk to a
plant through them. Every method is thread-safe: the CAN emulator calls them from
python-can's notifier thread while the simulator steps on the event loop.

Units: fence angles in degrees (counter-clockwise positive, 0 = fence along +x,
perpendicular to the belt motion), angular velocities in degrees per second,
lengths in mm, times in simulated seconds.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = ["BeltPlant", "CurtainPlant", "FencePlant", "StationPlant", "check_plant"]


@runtime_checkable
class FencePlant(Protocol):
    """The fence's revolute joint as a position-controlled axis."""

    def fence_angle_deg(self) -> float:
        """Actual joint angle."""
        ...

    def fence_moving(self) -> bool:
        """True while the joint has not reached its last commanded target."""
        ...

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        """Start a profile move to ``target_deg`` at ``velocity_dps`` (> 0)."""
        ...

    def halt_fence(self) -> None:
        """Quick stop: decelerate and hold the current angle."""
        ...


@runtime_checkable
class CurtainPlant(Protocol):
    """The LED curtain's optics: which beams the part blocks right now."""

    @property
    def beams(self) -> int:
        """Number of beams in the curtain."""
        ...

    def curtain_mask(self) -> int:
        """Blocked-beam bit mask (bit k = beam k), including simulated noise."""
        ...


@runtime_checkable
class BeltPlant(Protocol):
    """The belt drive."""

    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        """Start or stop the belt; ``speed_mm_s`` changes the set speed when given."""
        ...

    def belt_speed_mm_s(self) -> float:
        """Actual belt speed (0 when stopped)."""
        ...


class StationPlant(FencePlant, CurtainPlant, BeltPlant, Protocol):
    """A whole simulated station."""


def check_plant(plant: Any, protocol: type) -> None:
    """Raise ``TypeError`` unless ``plant`` implements ``protocol`` (one of the above)."""
    if not isinstance(plant, protocol):
        raise TypeError(f"plant must implement drivers.plant.{protocol.__name__}, got {plant!r}")
