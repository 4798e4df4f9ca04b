"""The cycle model of a station file: its inputs, and the estimates per part type.

:mod:`planning.orienting.cycle` takes the controller's execution modes and timing
(:class:`~planning.orienting.cycle.Controller`) and where parts arrive
(:class:`~planning.orienting.cycle.Arrival`) as plain values; this module reads them off
a :class:`~celld.config.StationFile`, once, for every command that reports cycle times
(``celld analyze``, the benchmarks):

* a curtain read takes one scan (``[curtain_device] scan_interval_ms``; on a simulated
  station run faster than real time, times the time scale);
* stop sensors and the eject mode: today's daemon (no stop sensors, ``eject = "stop"``),
  unless the caller says otherwise;
* arrivals: ``[sim] spawn_distance_mm`` and ``lateral_margin_mm`` on a simulated station
  (the simulator's supply), the same defaults otherwise.
"""

from __future__ import annotations

from celld.config import StationFile
from celld.devices import twin_station_for
from planning.orienting.cycle import Arrival, Controller, CycleEstimate, cycle_estimates
from planning.orienting.execution import ExecutablePlan

__all__ = ["arrival_for", "controller_for", "estimates_for"]


def controller_for(sf: StationFile, *, time_scale: float = 1.0, stop_sensors: bool = False,
                   eject: str = "stop") -> Controller:
    """The controller's timing on station ``sf`` (station seconds at ``time_scale``)."""
    return Controller(stop_sensors=stop_sensors, eject=eject,
                      read_s=sf.curtain_device.scan_interval_ms / 1000.0 * time_scale)


def arrival_for(sf: StationFile) -> Arrival:
    """Where the station's supply releases parts."""
    if sf.sim is None:
        return Arrival()
    return Arrival(distance_mm=sf.sim.spawn_distance_mm, margin_mm=sf.sim.lateral_margin_mm)


def estimates_for(sf: StationFile, ex: ExecutablePlan, *,
                  controller: Controller | None = None) -> dict[str, CycleEstimate]:
    """Expected, worst and bound cycle per part type of ``ex`` on ``sf``."""
    return cycle_estimates(ex, sf.sensor, sf.geometry,
                           controller=controller or controller_for(sf),
                           arrival=arrival_for(sf), supports=twin_station_for(sf).supports)
