"""What a simulated device relies on from a plant, checked by behaviour (not by names).

``isinstance(x, StationPlant)`` only says the methods exist (``runtime_checkable``
protocols check names). :func:`check_station_plant` drives a plant through the
:mod:`drivers.world` plant protocols alone, the way the CiA 402 emulator, the curtain
emulator and the ``sim`` backends do, and checks what they count on: a commanded move
runs toward its target at the commanded speed and ends there, a halt holds the angle,
the belt runs at its set speed and stops, an empty curtain reads no beam.
"""

from __future__ import annotations

from collections.abc import Callable

from drivers.world import StationPlant


def check_station_plant(plant: StationPlant, advance: Callable[[float], None], *,
                        velocity_dps: float = 20.0, tol_deg: float = 1.0) -> None:
    """Assert the plant protocols' behaviour; ``advance(dt_s)`` lets ``dt_s`` of plant time pass.

    The fence must be at rest, the belt's set speed below 200 mm/s and the curtain
    clear when called; the plant is left with the fence back where it started.
    """
    assert isinstance(plant, StationPlant)
    start = plant.fence_angle_deg()
    assert not plant.fence_moving(), "the fence must be at rest to start"
    target = start + 10.0 if start < 0 else start - 10.0
    step = 1.0 if target > start else -1.0

    plant.command_fence(target, velocity_dps)
    assert plant.fence_moving(), "a commanded move must be under way at once"
    advance(0.25)
    halfway = start + step * velocity_dps * 0.25
    assert abs(plant.fence_angle_deg() - halfway) <= tol_deg, (
        f"after 0.25 s at {velocity_dps} deg/s the fence is at {plant.fence_angle_deg()}, "
        f"expected about {halfway}")
    assert plant.fence_moving()
    advance(0.5)
    assert not plant.fence_moving(), "the move must end once the target is reached"
    assert abs(plant.fence_angle_deg() - target) <= 1e-6, (plant.fence_angle_deg(), target)

    plant.command_fence(start, velocity_dps)
    advance(0.2)
    plant.halt_fence()
    assert not plant.fence_moving(), "a halt ends the move"
    held = plant.fence_angle_deg()
    assert min(start, target) < held < max(start, target), "the halt came mid-move"
    advance(0.3)
    assert plant.fence_angle_deg() == held, "a halted fence holds its angle"
    plant.command_fence(start, velocity_dps)
    advance(0.6)
    assert abs(plant.fence_angle_deg() - start) <= 1e-6

    plant.set_belt(True, 150.0)
    advance(0.05)
    assert abs(plant.belt_speed_mm_s() - 150.0) <= 1e-6, plant.belt_speed_mm_s()
    plant.set_belt(False)
    advance(0.05)
    assert plant.belt_speed_mm_s() == 0.0, "a stopped belt has speed 0"
    plant.set_belt(True)
    advance(0.05)
    assert abs(plant.belt_speed_mm_s() - 150.0) <= 1e-6, "the set speed is kept across a stop"

    assert plant.beams >= 1
    assert plant.curtain_mask() == 0, "no part: no beam blocked"
