"""The cycle model of a station file: its inputs, and the estimates per part type.

:mod:`planning.orienting.cycle` takes the controller's execution modes and timing
(:class:`~planning.orienting.cycle.Controller`) and where parts arrive
(:class:`~planning.orienting.cycle.Arrival`) as plain values; this module reads them off
a :class:`~celld.config.StationFile`, once, for every command that reports cycle times
(``celld analyze``, the benchmarks):

* a curtain read takes one scan (``[curtain_device] scan_interval_ms`` of station time;
  a simulated station run fast streams at most one scan per 2 wall ms);
* stop sensors as the station file has them (``[stop_sensors]``) unless the caller
  says otherwise (the eject mode is the plan's);
* arrivals: ``[sim] spawn_distance_mm`` and ``lateral_margin_mm`` on a simulated station
  (the simulator's supply), the same defaults otherwise.
"""

from __future__ import annotations

from celld.config import StationFile
from celld.devices import scan_wall_s, twin_station_for
from planning.orienting.cycle import Arrival, Controller, CycleEstimate, cycle_estimates
from planning.orienting.execution import ExecutablePlan

__all__ = ["arrival_for", "controller_for", "estimates_for"]


def controller_for(sf: StationFile, *, time_scale: float = 1.0,
                   stop_sensors: bool | None = None, move_s: float = 0.0) -> Controller:
    """The controller's timing on station ``sf`` (station seconds at ``time_scale``):
    stop sensors as the station file has them (``[stop_sensors]``) unless given; each
    fence move seen done ``move_s`` late (default none)."""
    scan_s = sf.curtain_device.scan_interval_ms / 1000.0
    if sf.sim is not None:  # the emulated curtain streams at most every 2 wall ms
        scan_s = scan_wall_s(sf, time_scale) * time_scale
    return Controller(
        stop_sensors=sf.stop_sensors is not None if stop_sensors is None else stop_sensors,
        read_s=scan_s, move_s=move_s)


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
