"""The station simulator: the embedded default station and the simulated devices' world.

``StationSimulator`` implements ``drivers.plant.StationPlant``; the simulated devices
talk to it only through that protocol.
"""

from drivers.sim.clock import Clock, ManualClock, ScaledClock
from drivers.sim.kinematics import PartKinematics
from drivers.sim.onejoc import OneJocRun, execute_onejoc_plan
from drivers.sim.params import BeltParams, FenceParams, Imperfections, SimParams, StationParams
from drivers.sim.station import Exit, PartState, SimEvent, StationSimulator
from drivers.sim.supply import Supply

__all__ = [
    "BeltParams",
    "Clock",
    "Exit",
    "FenceParams",
    "Imperfections",
    "ManualClock",
    "OneJocRun",
    "PartKinematics",
    "PartState",
    "ScaledClock",
    "SimEvent",
    "SimParams",
    "StationParams",
    "StationSimulator",
    "Supply",
    "execute_onejoc_plan",
]
