"""The station simulator: the embedded default station and the simulated devices' world.

``StationSimulator`` implements :class:`drivers.world.World`; the simulated devices
(CiA 402 drive emulator, curtain firmware emulator, ``sim`` backends) talk to it only
through its plant protocols. Everything else here is for the daemon (switching the
supply, telemetry), for the primitives (:mod:`drivers.primitives`) and for tests
(ground truth, deterministic time). A real or scaled clock is followed by the threaded
stepper, :func:`drivers.stepper.start_stepper`.

Public API::

    StationSimulator(station=StationGeometry(), params=SimParams(), *, curtain=DEFAULT_CURTAIN,
                     clock=ManualClock(), supply=None, belt_running=True)
      plant:     fence_angle_deg() command_fence(target_deg, velocity_dps) fence_moving()
                 halt_fence() beams curtain_mask() set_belt(running, speed_mm_s=None)
                 belt_speed_mm_s()
      time:      advance(dt_s) tick() [manual clock]  tick_s  step_to(t_s)
                 run_until(pred, *, timeout_s)  time_s  steps
      supply:    set_supply(Supply | Part | None)  supply  feed(part, *, theta_deg, x_mm,
                 y_mm)  place_on_fence(part, edge, *, r_mm | s_mm)  remove_part()
      truth:     part_state() -> PartState | None  parts()  resting_edge()  exits()
                 events(kind=None)  clear_events()  add_listener(fn)  remove_listener(fn)
                 true_fence_angle_deg()  true_curtain_mask()  fence_segment_mm()
                 parts_in_station  kinematics(part)  max_tilt_deg(part, edge, side)
      primitives: part_uid()  part_theta_deg()  stop_gap_mm(side)  watch_rest(at_stop)
                 clear_of_fence(uid)  curtain_reading()  primitive_timeout_s(name)
    planning.mechanics.station.StationGeometry(belt=Belt(speed_mm_s, width_mm),
                  fence=Fence(length_mm, pivot_mm, push_speed_dps, ...))
    SimParams(world, supply_interval_s, supply, seed, time_scale, step_s, spawn_distance_mm,
              lateral_margin_mm, nearly_unstable_deg, short_catch_slowdown,
              belt_ripple_period_s, tick_wall_s, fence_limit_deg, imperfections=Imperfections(
              fence_angle_error_deg, belt_ripple, curtain_flicker_rate, turn_away_rate,
              short_catch_rate, curtain_jitter_mm))
    ManualClock(start_s=0).advance(dt_s)   ScaledClock(scale)   Clock protocol
    Supply(parts, weights=None)  Supply.single(part)
    run_onejoc_plan(world, part, plan_json) -> OneJocRun       (drivers.onejoc)
    catch / tilt / stable_push / apply_action / eject        (drivers.primitives)
    run_plan(world, plan) -> PlanRun                          (drivers.executor)
"""

from drivers.sim.clock import Clock, ManualClock, ScaledClock
from drivers.sim.kinematics import PartKinematics
from drivers.sim.params import Imperfections, SimParams
from drivers.sim.station import DEFAULT_CURTAIN, StationSimulator
from drivers.sim.supply import Supply
from drivers.world import Exit, PartState, SimEvent

__all__ = [
    "DEFAULT_CURTAIN",
    "Clock",
    "Exit",
    "Imperfections",
    "ManualClock",
    "PartKinematics",
    "PartState",
    "ScaledClock",
    "SimEvent",
    "SimParams",
    "StationSimulator",
    "Supply",
]
