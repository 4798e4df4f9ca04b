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

It also holds the one harness that checks the model against a simulated station run by
the daemon's runner (the cycle-model test and ``benchmarks/bench_cycle_model.py``):
:func:`sim_controller_for` (the controller's timing there) and :class:`ArrivalLog` (the
simulator's ground truth of each arrival, and that arrival's measured and predicted
cycle).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from celld.config import StationFile
from celld.devices import scan_wall_s, twin_station_for
from drivers.simdev import SimFenceConfig
from drivers.world import SimEvent, World
from planning.orienting.cycle import (
    Arrival,
    Controller,
    CycleEstimate,
    cycle_estimates,
    cycle_of_arrival,
)
from planning.orienting.execution import ExecutablePlan

__all__ = ["UNPLANNED", "ArrivalLog", "arrival_for", "controller_for", "estimates_for",
           "sim_controller_for"]

#: Simulator events of a part that did not do what the plan's model says (it tipped at
#: a stop, turned at the stop mid-push, turned away or was caught short): the model
#: predicts plans that run as planned, so those cycles are not compared.
UNPLANNED = ("tipped_at_stop", "turned_at_stop", "turned_away", "short_catch")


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


def sim_controller_for(sf: StationFile, *, time_scale: float) -> Controller:
    """:func:`controller_for` a simulated station run at ``time_scale``: each fence move
    is seen done half a poll interval of the ``sim`` fence backend plus half a
    simulator tick (``[sim] tick_wall_s``) late, in station seconds."""
    if sf.sim is None:
        raise ValueError(f"{sf.path}: not a simulated station (no [sim] table)")
    late_wall_s = 0.5 * (SimFenceConfig().poll_interval_s + sf.sim.tick_wall_s)
    return controller_for(sf, time_scale=time_scale, move_s=late_wall_s * time_scale)


class ArrivalLog:
    """A simulated world's ground truth of each arrival, for the cycle model to predict.

    Listens to ``world`` from the moment it is made: for each part the supply releases
    (by its ``uid``, 1, 2, 3 ... in arrival order), when it was released, its orientation
    and its centre of mass across the belt, and the kinds of every event of it. The
    station numbers its parts in the same order (its k-th part, ``seq`` k, is the
    world's k-th arrival), so an event of the station names its arrival.
    """

    def __init__(self, world: World) -> None:
        self._world = world
        #: uid -> (release time s, orientation deg, centre of mass x mm, station frame)
        self.spawns: dict[int, tuple[float, float, float]] = {}
        #: uid -> kinds of its events, in order
        self.kinds: dict[int, list[str]] = {}
        world.add_listener(self._on)

    def _on(self, ev: SimEvent) -> None:  # (under the world's lock: short)
        self.kinds.setdefault(ev.uid, []).append(ev.kind)
        if ev.kind == "arrived":
            st = self._world.part_state()
            x = st.com_mm[0] if st is not None else float("nan")
            self.spawns[ev.uid] = (ev.time_s, float(ev.theta_deg or 0.0), x)

    def disturbed(self, uid: int) -> bool:
        """Part ``uid`` did something the plan's model does not (:data:`UNPLANNED`)."""
        return any(k in UNPLANNED for k in self.kinds.get(uid, ()))

    def cycles(self, sf: StationFile, ex: ExecutablePlan, event: Mapping[str, Any],
               seen_s: float, controller: Controller) -> tuple[float, float]:
        """The measured and the predicted cycle, station seconds, of the part of the
        station's ``event`` (its ``part``, ``seq``, ``cycle_s``), which the station saw
        arrive at ``seen_s`` (its ``part_arrived`` transition): release to done."""
        t_release, theta, x = self.spawns[int(event["seq"])]
        measured = float(event["cycle_s"]) + seen_s - t_release
        pred = cycle_of_arrival(ex, sf.sensor, sf.geometry, part=str(event["part"]),
                                theta_deg=theta, x_mm=x - sf.geometry.fence.pivot_mm[0],
                                controller=controller, arrival=arrival_for(sf))
        return measured, pred.total_s
