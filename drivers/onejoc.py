"""The one 1JOC executor: a feeding plan (``celld.1joc-plan/1``, thesis ch. 3) on a World.

(:func:`planning.transfer.onejoc.simulate.execute_onejoc_plan` checks a plan on the
planner's own exact model; :func:`run_onejoc_plan` acts it out on any
:class:`drivers.world.World` -- the kinematic station simulator or the MuJoCo twin --
with the primitives of :mod:`drivers.primitives`.)

The plan's steps run as fence motions, and the simulated part does whatever the world's
mechanics make of them; the result is the part's real final edge and contact radius, to
compare with the plan's goal.

* ``jog`` with A > 0: raise the fence to A at the push speed (a stable push), drop it
  to 0 at the drop speed (releasing the part), catch.
* ``jog`` with A < 0: lower the fence to A at the drop speed (releasing the part), land
  (the part lies flush on the lowered fence), raise it back to 0 at the push speed, catch.
* ``turn``: raise to P (push speed), drop to Q (drop speed, releasing), land (edge
  k -> l flush on the fence at Q), raise back to 0 at once (push speed), catch.

"Catch" is the world's own settle rule at fence 0 (:meth:`drivers.world.World.watch_rest`:
at once in the kinematic simulator, 1 s of steady contact in the twin); "land" raises
the fence as soon as an edge lies flush and still (:data:`FLUSH_TOL_DEG`,
:data:`LAND_TOL_DEG` over :data:`LAND_WINDOW_S`) on the stopped fence, as the plan's
model does: a part left on a fence lowered beyond the friction angle slides down it.
A part that leaves the fence
(off the belt, or carried away downstream) ends the run with ``failure="lost"``; a catch
that does not settle with ``"no-settle"``.

The station must be a 1JOC (``[fence].pivot_along_mm = 0``: the fence runs along +x
from the pivot, over the belt).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.primitives import PrimitiveFailed, move_fence
from drivers.world import PartState, World
from planning.mechanics.push import stable_orientations
from planning.part import Part

__all__ = ["ONEJOC_FORMAT", "OneJocRun", "run_onejoc_plan"]

ONEJOC_FORMAT = "celld.1joc-plan/1"
#: A part touching the lowered fence within this of a stable orientation (deg), ...
FLUSH_TOL_DEG = 0.5
#: ... and turning less than this (deg) over this long (s) has landed (the twin's contact
#: chatters by about 0.05 deg; a part still pivoting turns by degrees per second).
LAND_TOL_DEG = 0.1
LAND_WINDOW_S = 0.04
#: Extra time (simulated s) a landing may take beyond the world's catch deadline.
LAND_DRIFT_S = 60.0


@dataclass(frozen=True, slots=True)
class OneJocRun:
    """Result of executing a 1JOC plan in a simulated world.

    Attributes
    ----------
    start : PartState
        The part resting on the fence before the first step.
    final : PartState
        The part after the last step that completed (the start if none did).
    after_step : tuple of PartState
        The part after each completed step.
    goal_edge : (int, int)
    goal_r_mm : float
    time_s : float
        Simulated execution time.
    failure : str or None
        ``"lost"`` (the part left the fence) or ``"no-settle"`` (a catch did not settle);
        None when every step ran.
    """

    start: PartState
    final: PartState
    after_step: tuple[PartState, ...]
    goal_edge: tuple[int, int]
    goal_r_mm: float
    time_s: float
    failure: str | None = None

    @property
    def edge_ok(self) -> bool:
        return self.failure is None and self.final.edge == self.goal_edge

    @property
    def r_error_mm(self) -> float:
        """Final contact radius minus the goal's (nan if not resting or failed)."""
        if self.failure is not None or self.final.r_mm is None:
            return math.nan
        return self.final.r_mm - self.goal_r_mm


def _edge(value: Any, where: str) -> tuple[int, int]:
    if not isinstance(value, Sequence) or len(value) != 2:
        raise ValueError(f"{where}: expected [i, j], got {value!r}")
    return int(value[0]), int(value[1])


def _num(step: Mapping[str, Any], key: str, where: str) -> float:
    v = step.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


class _NoSettle(PrimitiveFailed):
    pass


def _checked(plan: Mapping[str, Any], part: Part) -> list[tuple[str, float, float]]:
    """The plan's steps as ``(kind, a, b)`` (a jog's angle; a turn's raise and drop),
    every field checked before the world moves."""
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
    out: list[tuple[str, float, float]] = []
    for n, step in enumerate(steps):
        where = f"steps[{n}]"
        if not isinstance(step, Mapping):
            raise ValueError(f"{where}: expected an object, got {step!r}")
        kind = step.get("kind")
        if kind == "jog":
            a = _num(step, "angle_deg", where)
            if not -90.0 < a < 90.0:
                raise ValueError(f"{where}.angle_deg: expected a value in (-90, 90), got {a}")
            out.append(("jog", a, 0.0))
        elif kind == "turn":
            p = _num(step, "raise_deg", where)
            q = _num(step, "drop_deg", where)
            if not (0.0 <= p < 90.0 and -90.0 < q <= 0.0):
                raise ValueError(
                    f"{where}: expected 0 <= raise_deg < 90 and -90 < drop_deg <= 0, got "
                    f"{p}, {q}"
                )
            out.append(("turn", p, q))
        else:
            raise ValueError(f"{where}.kind: expected \"jog\" or \"turn\", got {kind!r}")
    return out


def run_onejoc_plan(world: World, part: Part, plan: Mapping[str, Any], *,
                    timeout_s: float | None = None) -> OneJocRun:
    """Place ``part`` at the plan's start configuration in ``world`` and execute its steps.

    Parameters
    ----------
    world : drivers.world.World
        A 1JOC station (pivot at the fence's left end).
    part : Part
    plan : mapping
        A ``celld.1joc-plan/1`` document.
    timeout_s : float, optional
        Deadline of every primitive; default the world's.

    Raises
    ------
    ValueError
        Not a ``celld.1joc-plan/1`` plan, a malformed step, or a plan for another part.
    drivers.primitives.PrimitiveTimeout
        A fence motion did not finish.
    drivers.primitives.PrimitiveFailed
        The part put at the start did not come to rest there (a failure later on is the
        run's ``failure``).
    """
    steps = _checked(plan, part)
    start, goal = plan["start"], plan["goal"]
    start_edge, r0 = _edge(start.get("edge"), "start.edge"), _num(start, "r_mm", "start")
    goal_edge, goal_r = _edge(goal.get("edge"), "goal.edge"), _num(goal, "r_mm", "goal")
    push, drop = world.push_speed_dps, world.drop_speed_dps

    def present() -> int | None:
        """The uid at the fence; raises when the part left the station or another part
        is at the fence."""
        now = world.part_uid()
        if (now is not None and now != uid) or any(e.uid == uid for e in world.exits()):
            raise PrimitiveFailed("the part left the fence (it was lost)")
        return now

    def rest() -> PartState:
        # A released part may pass out of the world's view of "the part at the fence"
        # (free below the fence's zero line: the kinematic simulator's "leaving") before
        # it lands on a lowered fence, so this waits by the world's settle rule itself
        # rather than by drivers.primitives.catch, which takes that for a loss. The part
        # is lost when it left the station, or when another part is at the fence.
        limit = world.primitive_timeout_s("catch") if timeout_s is None else timeout_s
        watch = world.watch_rest()
        end = world.time_s + limit
        while True:
            now = present()
            if now == uid and watch():
                st = world.part_state()
                if st is not None and st.edge is not None:
                    return st
            if world.time_s >= end - 1e-12:
                raise _NoSettle(f"the part did not come to rest on the fence within {limit} s")
            world.tick()

    flush = stable_orientations(part)

    def land() -> None:
        # The part lands on the lowered fence: raise it back as soon as an edge lies flush
        # and still (the plan's model, and the kinematic simulator's), not after the
        # world's settle window: on a fence lowered past the friction angle the part
        # would slide down it all that time (the twin: 1 s, ~10 mm at -55 deg).
        # The drift onto a steeply lowered fence is long (the plan's drift, up to its
        # length over the belt speed divided by the cosine of the drop): allow a minute.
        limit = (world.primitive_timeout_s("catch") + LAND_DRIFT_S if timeout_s is None
                 else timeout_s)
        end = world.time_s + limit
        seen: deque[tuple[float, float]] = deque()
        while True:
            now = present()
            st = world.part_state() if now == uid else None
            if st is not None and not world.fence_moving():
                if st.mode == "resting":
                    return
                off = (st.theta_deg - flush + 180.0) % 360.0 - 180.0
                if st.mode == "catching" and float(np.min(np.abs(off))) < FLUSH_TOL_DEG:
                    seen.append((world.time_s, st.theta_deg))
                    while seen[0][0] < world.time_s - LAND_WINDOW_S - 1e-9:
                        seen.popleft()
                    ths = [th for _, th in seen]
                    if (world.time_s - seen[0][0] >= LAND_WINDOW_S - 1e-9
                            and max(ths) - min(ths) < LAND_TOL_DEG):
                        return
                else:
                    seen.clear()
            if world.time_s >= end - 1e-12:
                raise _NoSettle(f"the part did not land on the fence within {limit} s")
            world.tick()

    move_fence(world, 0.0, drop, timeout_s=timeout_s)
    uid = world.place_on_fence(part, start_edge, r_mm=r0)
    t0 = world.time_s
    first = rest()
    after: list[PartState] = []
    failure: str | None = None
    try:
        for kind, a, b in steps:
            if kind == "jog" and a > 0:
                move_fence(world, a, push, timeout_s=timeout_s)
                move_fence(world, 0.0, drop, timeout_s=timeout_s)
            elif kind == "jog" and a < 0:
                move_fence(world, a, drop, timeout_s=timeout_s)
                land()
                move_fence(world, 0.0, push, timeout_s=timeout_s)
            elif kind == "turn":
                move_fence(world, a, push, timeout_s=timeout_s)
                move_fence(world, b, drop, timeout_s=timeout_s)
                land()
                move_fence(world, 0.0, push, timeout_s=timeout_s)
            after.append(rest())
    except PrimitiveFailed as exc:
        if isinstance(exc, TimeoutError):
            raise
        failure = "no-settle" if isinstance(exc, _NoSettle) else "lost"
    return OneJocRun(
        start=first, final=after[-1] if after else first, after_step=tuple(after),
        goal_edge=goal_edge, goal_r_mm=goal_r, time_s=world.time_s - t0, failure=failure,
    )
