"""Run a 1JOC feeding plan (``celld.1joc-plan/1``, thesis ch. 3) on the station simulator.

(:func:`planning.transfer.onejoc.simulate.execute_onejoc_plan` checks a plan on the
planner's own exact model; :func:`run_onejoc_plan` acts it out on the time-stepped
simulator with the primitives of :mod:`drivers.primitives`.)

The plan's steps run as fence motions through the plant interface, and the simulated
part does whatever the simulator's mechanics make of them; the result is the part's
real final edge and contact radius, to compare with the plan's goal.

* ``jog`` with A > 0: raise the fence to A at the push speed (a stable push), drop it
  to 0 at the drop speed (releasing the part), wait until it rests again.
* ``jog`` with A < 0: lower the fence to A at the drop speed (releasing the part), wait
  until the part rests on the fence, raise it back to 0 at the push speed.
* ``turn``: raise to P (push speed), drop to Q (drop speed, releasing), wait until the
  part rests on the fence (edge k -> l), and raise back to 0 at once (push speed).

The station must be a 1JOC (``Fence.pivot_along_mm = 0``: the fence runs along +x
from the pivot, over the belt) with enough fence friction for the no-slip jogs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from drivers.primitives import PrimitiveTimeout, catch, move_fence
from drivers.sim.station import StationSimulator
from drivers.world import PartState
from planning.part import Part

__all__ = ["ONEJOC_FORMAT", "OneJocRun", "run_onejoc_plan"]

ONEJOC_FORMAT = "celld.1joc-plan/1"


@dataclass(frozen=True, slots=True)
class OneJocRun:
    """Result of executing a 1JOC plan in simulation.

    Attributes
    ----------
    start, final : PartState
        The part resting on the fence before the first and after the last step.
    after_step : tuple of PartState
        The part after each step.
    goal_edge : (int, int)
    goal_r_mm : float
    time_s : float
        Simulated execution time.
    """

    start: PartState
    final: PartState
    after_step: tuple[PartState, ...]
    goal_edge: tuple[int, int]
    goal_r_mm: float
    time_s: float

    @property
    def edge_ok(self) -> bool:
        return self.final.edge == self.goal_edge

    @property
    def r_error_mm(self) -> float:
        """Final contact radius minus the goal's (nan if not resting)."""
        return math.nan if self.final.r_mm is None else self.final.r_mm - self.goal_r_mm


def _edge(value: Any, where: str) -> tuple[int, int]:
    if not isinstance(value, Sequence) or len(value) != 2:
        raise ValueError(f"{where}: expected [i, j], got {value!r}")
    return int(value[0]), int(value[1])


def _num(step: Mapping[str, Any], key: str, where: str) -> float:
    v = step.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


def _rest(sim: StationSimulator, timeout_s: float) -> PartState:
    c = catch(sim, timeout_s=timeout_s)
    if not c.settled:
        raise PrimitiveTimeout(
            f"the part did not come to rest on the fence within {timeout_s} s")
    return c.state


def run_onejoc_plan(sim: StationSimulator, part: Part, plan: Mapping[str, Any], *,
                        timeout_s: float = 60.0) -> OneJocRun:
    """Place ``part`` at the plan's start configuration and execute its steps.

    Raises
    ------
    ValueError
        Not a ``celld.1joc-plan/1`` plan, a malformed step, or a plan for another part.
    drivers.primitives.PrimitiveFailed
        A motion did not finish (the part left the fence, or never came to rest).
    """
    if plan.get("format") != ONEJOC_FORMAT:
        raise ValueError(f"format: expected {ONEJOC_FORMAT!r}, got {plan.get('format')!r}")
    if plan.get("part") not in (None, part.name):
        raise ValueError(f"part: the plan is for {plan.get('part')!r}, not {part.name!r}")
    start, goal = plan.get("start"), plan.get("goal")
    if not isinstance(start, Mapping) or not isinstance(goal, Mapping):
        raise ValueError("start, goal: expected {\"edge\": [i, j], \"r_mm\": R}")
    steps = plan.get("steps")
    if not isinstance(steps, Sequence):
        raise ValueError("steps: expected a list of steps")
    f = sim.station.fence
    move_fence(sim, 0.0, f.drop_speed_dps, timeout_s=timeout_s)
    sim.place_on_fence(part, _edge(start.get("edge"), "start.edge"),
                       r_mm=_num(start, "r_mm", "start"))
    t0 = sim.time_s
    first = _rest(sim, timeout_s)
    after: list[PartState] = []
    for n, step in enumerate(steps):
        where = f"steps[{n}]"
        if not isinstance(step, Mapping):
            raise ValueError(f"{where}: expected an object, got {step!r}")
        kind = step.get("kind")
        if kind == "jog":
            a = _num(step, "angle_deg", where)
            if not -90.0 < a < 90.0:
                raise ValueError(f"{where}.angle_deg: expected a value in (-90, 90), got {a}")
            if a > 0:
                move_fence(sim, a, f.push_speed_dps, timeout_s=timeout_s)
                move_fence(sim, 0.0, f.drop_speed_dps, timeout_s=timeout_s)
                after.append(_rest(sim, timeout_s))
            elif a < 0:
                sim.command_fence(a, f.drop_speed_dps)
                _rest_on_fence_at(sim, a, timeout_s)
                move_fence(sim, 0.0, f.push_speed_dps, timeout_s=timeout_s)
                after.append(_rest(sim, timeout_s))
            else:
                after.append(_rest(sim, timeout_s))
        elif kind == "turn":
            p = _num(step, "raise_deg", where)
            q = _num(step, "drop_deg", where)
            if not (0.0 <= p < 90.0 and -90.0 < q <= 0.0):
                raise ValueError(
                    f"{where}: expected 0 <= raise_deg < 90 and -90 < drop_deg <= 0, got "
                    f"{p}, {q}"
                )
            move_fence(sim, p, f.push_speed_dps, timeout_s=timeout_s)
            sim.command_fence(q, f.drop_speed_dps)
            _rest_on_fence_at(sim, q, timeout_s)
            move_fence(sim, 0.0, f.push_speed_dps, timeout_s=timeout_s)
            after.append(_rest(sim, timeout_s))
        else:
            raise ValueError(f"{where}.kind: expected \"jog\" or \"turn\", got {kind!r}")
    final = after[-1] if after else first
    return OneJocRun(
        start=first, final=final, after_step=tuple(after),
        goal_edge=_edge(goal.get("edge"), "goal.edge"), goal_r_mm=_num(goal, "r_mm", "goal"),
        time_s=sim.time_s - t0,
    )


def _rest_on_fence_at(sim: StationSimulator, angle_deg: float, timeout_s: float) -> None:
    """Wait until the fence has reached ``angle_deg`` and the part rests on it again."""

    def landed(s: StationSimulator) -> bool:
        st = s.part_state()
        return (not s.fence_moving() and st is not None and st.mode == "resting")

    # The part leaves the fence when the drop starts; wait for that first.
    sim.run_until(lambda s: (st := s.part_state()) is None or st.mode != "resting"
                  or not s.fence_moving(), timeout_s=timeout_s)
    if not sim.run_until(landed, timeout_s=timeout_s):
        raise PrimitiveTimeout(
            f"the part did not come to rest on the fence at {angle_deg} deg within {timeout_s} s"
        )
