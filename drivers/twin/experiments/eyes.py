"""When the stop photo-eye fires in the twin, against MuJoCo's own contact.

The eye's rule (:func:`drivers.world.stop_eye_sees`) reads the twin's geometry
(``stop_gap_mm``, the hull where the stop reaches); the ground truth here is the
physics engine's contact list: the first MuJoCo contact (penetration distance <= 0)
between the part's hull geom and the stop's geom. :func:`measure_eye_latency` tilts the
fence the way the station does (the tilt angle and speed are the caller's, e.g. the
daemon's :func:`planning.mechanics.timing.choose_tilt`) and records both, at the
plant's bookkeeping resolution (``TwinPlant.tick_s``: 20 physics steps).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

from drivers import primitives
from drivers.sim.params import SimParams
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from drivers.twin.world import TwinWorld
from drivers.world import Stop, stop_eye_sees
from planning.part import Part

__all__ = ["EyeTiming", "measure_eye_latency", "touches_stop"]


@dataclass(frozen=True, slots=True)
class EyeTiming:
    """One tilt to a stop: when the part touched it and when its eye fired.

    Attributes
    ----------
    part : str
    edge : (int, int)
        The stable edge the part rested on.
    side : {"left", "right"}
    tilt_deg, tilt_speed_dps : float
        The tilt (unsigned) and its speed.
    touch_s : float or None
        Simulated seconds from the start of the tilt to the first MuJoCo contact between
        part and stop; None if there was none within the timeout.
    seen_s : float or None
        Simulated seconds from the start of the tilt to the first tick the eye saw the
        part; None if it never did.
    tick_s : float
        The resolution of both times, simulated seconds.
    """

    part: str
    edge: tuple[int, int]
    side: Stop
    tilt_deg: float
    tilt_speed_dps: float
    touch_s: float | None
    seen_s: float | None
    tick_s: float

    @property
    def latency_s(self) -> float | None:
        """``seen_s - touch_s`` (negative: the eye saw the part before it touched)."""
        if self.touch_s is None or self.seen_s is None:
            return None
        return self.seen_s - self.touch_s


def touches_stop(world: TwinWorld, side: Stop) -> bool:
    """Whether MuJoCo has a contact (distance <= 0) between the part and the stop."""
    m, d = world.model, world.data
    stop = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"stop_{side}")
    hull = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "hull")
    for k in range(int(d.ncon)):
        c = d.contact[k]
        if {int(c.geom1), int(c.geom2)} == {stop, hull} and float(c.dist) <= 0.0:
            return True
    return False


def measure_eye_latency(part: Part, edge: tuple[int, int], side: Stop,
                        station: TwinStation, *, tilt_deg: float,
                        tilt_speed_dps: float | None = None, range_mm: float | None = None,
                        s_mm: float = 0.0, timeout_s: float = 60.0) -> EyeTiming:
    """Rest ``part`` on ``edge`` at ``s_mm`` along the fence, let it settle, tilt the
    fence by ``tilt_deg`` toward ``side`` and tick until the part touches the stop and
    its eye (detection distance ``range_mm``, default ``[sim] stop_sensor_range_mm``'s)
    has fired, or ``timeout_s`` passes."""
    if range_mm is None:
        range_mm = SimParams().stop_sensor_range_mm
    plant = TwinPlant(station, None)
    plant.place_on_fence(part, edge, s_mm=s_mm)
    primitives.catch(plant)
    speed = station.fence.tilt_speed_dps if tilt_speed_dps is None else float(tilt_speed_dps)
    t0 = plant.time_s
    plant.command_fence(-tilt_deg if side == "right" else tilt_deg, speed)
    touch = seen = None
    while plant.time_s - t0 < timeout_s and (touch is None or seen is None):
        plant.tick()
        t = plant.time_s - t0
        if touch is None and touches_stop(plant.world, side):
            touch = t
        if seen is None and stop_eye_sees(plant, side, range_mm):
            seen = t
    return EyeTiming(part=part.name, edge=edge, side=side, tilt_deg=float(tilt_deg),
                     tilt_speed_dps=speed, touch_s=touch, seen_s=seen, tick_s=plant.tick_s)
