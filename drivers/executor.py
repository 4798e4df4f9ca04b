"""The one plan executor: an orienting plan (``celld.plan/1``) acted out on a World.

:func:`run_plan` follows the plan contract (``planning.orienting.plan``): catch, then at
each node read the curtain (sensor-based plans) and take the branch that holds the
reading (``Node.branch_for``), then either stop at the goal or apply the action with
:func:`drivers.primitives.apply_action` (tilt to the stop the push starts from, stable
push, release, catch) and go on. At the goal the part may be tilted to the right stop
(the plan's final tilt, §4.2) and ejected; with the station's motions
(:class:`~planning.orienting.execution.ExecutablePlan`) the eject is the plan's eject
mode's (``"stop"``: the final tilt to the right stop, then the swing; ``"release"``: the
goal's :class:`~planning.orienting.execution.Motion`, a swing at once or after a short
tilt, with no final tilt to a stop).

It decides nothing about whether a step did what the plan wanted: a ``judge`` called
after every step may stop the run with a failure kind (the twin's trials judge against
the push function). Without a judge the run fails only when a catch does not settle or
a reading matches no branch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from drivers.primitives import (
    ActionResult,
    CatchResult,
    EjectResult,
    PrimitiveFailed,
    TiltResult,
    apply_action,
    catch,
    eject,
    side_for_action,
    tilt,
)
from drivers.world import PartState, Stop, World
from planning.orienting.execution import ExecutablePlan
from planning.orienting.plan import Act, Goal, Node, Plan, UnexpectedReading

__all__ = ["PlanRun", "PlanStep", "run_plan"]


@dataclass(frozen=True, slots=True)
class PlanStep:
    """One step of a run: the first catch (``depth`` 0, ``action`` None) or an action.

    Attributes
    ----------
    depth : int
    reading : int or None
        The curtain reading that chose this step's action (None: sensorless, or the
        first catch).
    from_theta_deg : float or None
        The part's resting orientation relative to the fence before the action.
    action : ActionResult or None
        The tilt, push, release and catch of the action.
    catch : CatchResult
        The catch that ended the step.
    """

    depth: int
    reading: int | None
    from_theta_deg: float | None
    action: ActionResult | None
    catch: CatchResult

    @property
    def action_deg(self) -> float | None:
        return None if self.action is None else self.action.alpha_deg


@dataclass(frozen=True, slots=True)
class PlanRun:
    """One execution of an orienting plan.

    Attributes
    ----------
    steps : tuple of PlanStep
    readings : tuple of int
        The curtain readings taken at the nodes (sensor-based plans).
    goal : Goal or None
        The goal the plan reached (None when it failed before).
    final_tilt : TiltResult or None
        The final tilt to the right stop, when asked for (never in ``"release"`` mode).
    failure : str or None
        ``"no-settle"``, ``"unexpected-reading"``, ``"lost"`` or the judge's kind.
    ejected : EjectResult or None
        The eject at the goal, when asked for and made.
    """

    steps: tuple[PlanStep, ...]
    readings: tuple[int, ...]
    goal: Goal | None
    final_tilt: TiltResult | None
    failure: str | None
    ejected: EjectResult | None = None

    @property
    def final(self) -> PartState:
        """The part after the last catch."""
        return self.steps[-1].catch.state

    @property
    def actions_deg(self) -> tuple[float, ...]:
        return tuple(s.action_deg for s in self.steps if s.action_deg is not None)

    @property
    def ok(self) -> bool:
        return self.failure is None


def run_plan(
    world: World,
    plan: Plan,
    *,
    judge: Callable[[PlanStep], str | None] | None = None,
    judge_goal: Callable[[Goal, PartState, TiltResult | None], str | None] | None = None,
    tilt_deg: Mapping[str, float] | None = None,
    final_tilt: bool = False,
    eject_at_goal: bool = False,
    timeout_s: float | None = None,
    motions: ExecutablePlan | None = None,
) -> PlanRun:
    """Execute ``plan`` on the part at (or arriving at) the fence of ``world``.

    Parameters
    ----------
    judge : callable, optional
        Called with every step (the first catch included); a string it returns ends the
        run with that failure. Default: a catch that did not settle is ``"no-settle"``.
    judge_goal : callable, optional
        Called at the goal with the goal, the part and the final tilt; a string it returns
        is the run's failure (and no eject follows).
    tilt_deg : mapping, optional
        Tilt angle per stop (``{"right": .., "left": ..}``); default the world's.
    motions : planning.orienting.execution.ExecutablePlan, optional
        The station's motions for ``plan`` (what the daemon executes): each tilt's angle
        and speed from its step's :class:`~planning.orienting.execution.Motion`
        (``tilt_deg`` is then not used).
    final_tilt : bool
        Tilt to the right stop at the goal (the plan's final tilt, §4.2); not done when
        ``motions`` are for ``"release"`` (the part is let go where it lies).
    eject_at_goal : bool
        Eject the part at the goal (after the final tilt) when the run succeeded: with
        ``motions``, by the goal's Motion (its swing, and a release's tilt and slide).
    timeout_s : float, optional
        Deadline of every primitive; default the world's.

    Raises
    ------
    drivers.primitives.PrimitiveTimeout
        A fence motion did not finish. A part that leaves the fence ends the run with
        failure ``"lost"``.
    """
    steps: list[PlanStep] = []
    readings: list[int] = []

    def angle(side: Stop) -> float | None:
        return None if tilt_deg is None else tilt_deg[side]

    def tilt_of(step: Act | Goal, side: Stop) -> tuple[float | None, float | None]:
        if motions is None:
            return angle(side), None
        m = motions.motion(step)  # its tilt_deg is the fence angle: < 0 to the right
        return abs(m.tilt_deg), m.tilt_speed_dps

    def done(failure: str | None, goal: Goal | None = None,
             t: TiltResult | None = None, ejected: EjectResult | None = None) -> PlanRun:
        return PlanRun(tuple(steps), tuple(readings), goal, t, failure, ejected)

    release = motions is not None and motions.eject == "release"

    def judged(step: PlanStep) -> str | None:
        steps.append(step)
        if judge is not None:
            return judge(step)
        return None if step.catch.settled else "no-settle"

    try:
        c = catch(world, timeout_s=timeout_s)
        fail = judged(PlanStep(0, None, None, None, c))
        if fail is not None:
            return done(fail)
        node: Node = plan.root
        theta = c.theta_deg
        depth = 0
        while True:
            reading = None
            if plan.mode == "sensor":
                reading = world.curtain_reading()
                readings.append(reading)
            try:
                branch = node.branch_for(reading)
            except UnexpectedReading:
                return done("unexpected-reading")
            then = branch.then
            if isinstance(then, Goal):
                t = None
                if final_tilt and not release:
                    try:
                        deg, dps = tilt_of(then, "right")
                        t = tilt(world, "right", angle_deg=deg, speed_dps=dps,
                                 timeout_s=timeout_s)
                    except PrimitiveFailed as exc:
                        if isinstance(exc, TimeoutError):
                            raise
                        return done("lost", then)
                fail = None if judge_goal is None else judge_goal(then, steps[-1].catch.state, t)
                ejected = None
                if fail is None and eject_at_goal:
                    if motions is None:
                        ejected = eject(world, timeout_s=timeout_s)
                    else:
                        m = motions.eject_motion(branch)
                        ejected = eject(world, swing_deg=m.exit_deg,
                                        tilt_deg=m.tilt_deg if release else 0.0,
                                        tilt_speed_dps=m.tilt_speed_dps,
                                        slide_s=m.slide_s if release else 0.0,
                                        return_dps=m.return_dps if release else None,
                                        timeout_s=timeout_s)
                return done(fail, then, t, ejected)
            assert isinstance(then, Act)
            depth += 1
            alpha = then.action_deg
            deg, dps = tilt_of(then, side_for_action(alpha))
            a = apply_action(world, alpha, tilt_deg=deg, tilt_speed_dps=dps,
                             timeout_s=timeout_s)
            fail = judged(PlanStep(depth, reading, theta, a, a.catch))
            if fail is not None:
                return done(fail)
            theta = a.catch.theta_deg
            node = then.next
    except PrimitiveFailed as exc:
        if isinstance(exc, TimeoutError):
            raise
        return done("lost")
