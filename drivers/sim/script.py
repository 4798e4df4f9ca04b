"""A reference controller for a simulator on a manual clock: the thesis's primitives.

These blocking routines drive a :class:`StationSimulator` through its plant interface
(``command_fence``, ``fence_moving``) and advance its manual clock; they use ground truth
only to know when a motion has finished. Tests, benchmarks and plan checks use them to
execute plans in simulation; the daemon has its own state machine.

* :func:`catch`: hold the fence and wait until the part rests on a stable edge.
* :func:`tilt`: tilt clockwise (to the right stop) or counter-clockwise (left stop) and
  wait until the part lies at the stop.
* :func:`stable_push`: tilt toward the stop that the push direction needs (§4.2.2), turn
  the fence to ``alpha``, drop it back to 0 (releasing the part) and catch it again.
* :func:`eject`: swing the fence away from a part held at a stop and let it drift off.
* :func:`execute_plan`: run a ``celld.plan/1`` orienting plan on the part at the fence:
  read the curtain at each node, take the branch, push, catch, and end at the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.sim.station import PartState, StationSimulator
from planning.orienting.plan import Act, Goal, Plan

__all__ = [
    "PlanRun",
    "SimTimeout",
    "catch",
    "eject",
    "execute_plan",
    "move_fence",
    "reading_of",
    "stable_push",
    "tilt",
]


class SimTimeout(TimeoutError):
    """A simulated motion did not finish within its simulated deadline."""


def _state(sim: StationSimulator) -> PartState:
    st = sim.part_state()
    if st is None:
        raise SimTimeout("no part in the station")
    return st


def move_fence(sim: StationSimulator, target_deg: float, velocity_dps: float, *,
               timeout_s: float = 60.0) -> None:
    """Move the fence and wait until it has stopped."""
    sim.command_fence(target_deg, velocity_dps)
    if not sim.run_until(lambda s: not s.fence_moving(), timeout_s=timeout_s):
        raise SimTimeout(f"fence did not reach {target_deg} deg within {timeout_s} s")


def catch(sim: StationSimulator, *, timeout_s: float = 60.0) -> PartState:
    """Wait (fence held) until the part rests on a stable edge; return its state."""
    ok = sim.run_until(
        lambda s: (st := s.part_state()) is not None and st.mode == "resting",
        timeout_s=timeout_s,
    )
    if not ok:
        raise SimTimeout(f"the part did not come to rest within {timeout_s} s")
    return _state(sim)


def tilt(sim: StationSimulator, direction: int, *, angle_deg: float | None = None,
         timeout_s: float = 60.0) -> PartState:
    """Tilt the fence (-1: clockwise, right stop; +1: counter-clockwise, left stop).

    ``angle_deg`` (> 0) defaults to 45 degrees or 90 % of the part's maximum tilt angle
    (Fig. 4.3), whichever is smaller. Waits until the part rests against the stop.
    """
    st = _state(sim)
    if st.edge is None:
        raise SimTimeout("tilt needs a part resting on a stable edge")
    if angle_deg is None:
        angle_deg = min(45.0, 0.9 * sim.max_tilt_deg(st.part, st.edge, direction))
    stop = "right" if direction < 0 else "left"
    sim.command_fence(math.copysign(angle_deg, direction), sim.station.fence.tilt_speed_dps)
    ok = sim.run_until(
        lambda s: not s.fence_moving() and (p := s.part_state()) is not None
        and p.mode == "resting" and p.stop == stop,
        timeout_s=timeout_s,
    )
    if not ok:
        raise SimTimeout(f"the part did not reach the {stop} stop within {timeout_s} s")
    return _state(sim)


def stable_push(sim: StationSimulator, alpha_deg: float, *, timeout_s: float = 60.0,
                tilt_deg: float | None = None) -> PartState:
    """One stage of a sensorless plan: tilt, stable push by ``alpha_deg``, drop, catch."""
    if not -180.0 < alpha_deg < 180.0:
        raise ValueError(f"alpha_deg: expected a value in (-180, 180), got {alpha_deg}")
    f = sim.station.fence
    tilt(sim, -1 if alpha_deg >= 0 else 1, angle_deg=tilt_deg, timeout_s=timeout_s)
    move_fence(sim, alpha_deg, f.push_speed_dps, timeout_s=timeout_s)
    move_fence(sim, 0.0, f.drop_speed_dps, timeout_s=timeout_s)
    return catch(sim, timeout_s=timeout_s)


def eject(sim: StationSimulator, *, timeout_s: float = 60.0) -> None:
    """Swing the fence away (to -90 or +90 degrees) from the part at a stop, let it go.

    The fence swings back once the part is out of its reach (or has left), so the
    return sweep cannot catch it again; the next part may already be on its way.
    """
    st = _state(sim)
    uid = st.uid
    side = -1.0 if st.s_mm >= 0 else 1.0
    f = sim.station.fence
    reach = max(-f.left_mm, f.right_mm) + st.part.size_mm
    px, py = f.pivot_mm

    def clear(s: StationSimulator) -> bool:
        for p in s.parts():
            if p.uid == uid:
                return p.leaving and math.hypot(p.com_mm[0] - px, p.com_mm[1] - py) > reach
        return True

    sim.command_fence(90.0 * side, f.drop_speed_dps)
    if not sim.run_until(clear, timeout_s=timeout_s):
        raise SimTimeout(f"the part did not clear the fence within {timeout_s} s")
    move_fence(sim, 0.0, f.drop_speed_dps, timeout_s=timeout_s)


def reading_of(mask: int) -> int:
    """The curtain reading of a mask: the number of blocked beams."""
    return bin(mask).count("1")


@dataclass(frozen=True, slots=True)
class PlanRun:
    """One execution of an orienting plan in simulation.

    Attributes
    ----------
    goal : Goal
        The goal the plan reached.
    final : PartState
        The part at the end (after the final catch).
    readings : tuple of int
        The curtain readings taken, one per node.
    actions_deg : tuple of float
        The stable pushes executed.
    """

    goal: Goal
    final: PartState
    readings: tuple[int, ...]
    actions_deg: tuple[float, ...]


def execute_plan(sim: StationSimulator, plan: Plan, *, timeout_s: float = 120.0) -> PlanRun:
    """Execute an orienting plan on the part now in the station (catch first).

    Raises
    ------
    planning.orienting.plan.UnexpectedReading
        A reading no branch holds (the plan's model does not match the world).
    SimTimeout
        The part never came to rest (for example it was lost past the fence).
    """
    node = plan.root
    readings: list[int] = []
    actions: list[float] = []
    st = catch(sim, timeout_s=timeout_s)
    while True:
        r = reading_of(sim.curtain_mask())
        readings.append(r)
        step = node.branch_for(r).then
        if isinstance(step, Goal):
            return PlanRun(step, st, tuple(readings), tuple(actions))
        assert isinstance(step, Act)
        actions.append(step.action_deg)
        st = stable_push(sim, step.action_deg, timeout_s=timeout_s)
        node = step.next
