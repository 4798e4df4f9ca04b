"""How a station executes a plan: the motions and waits behind every plan step.

A plan (``celld.plan/1``) says what to do (read, branch, turn by alpha, stop at the
goal); :func:`prepare_plan` works out how, for one station, by walking the plan over
the orienting model so that every node knows the stable states the part may be in,
and annotating each step with its :class:`Motion` (the mechanics are those of
:mod:`planning.mechanics.timing`):

* **Catch** before each sensing node: the part drifts into the fence and turns until a
  stable edge is flush. The daemon moves on once the curtain reading has stayed
  unchanged since contact for :data:`~planning.mechanics.timing.SETTLE_S`, or, for a
  reading a catch can also show while the part is still turning, for as long as the
  physics can hold it (:func:`~planning.mechanics.timing.turning_holds`: at the root
  over every orientation, after an action over the orientations at first contact, each
  possible state's theta plus alpha, +-1 degree). The longest Peshkin catch over those
  orientations (:func:`~planning.mechanics.timing.catch_wait_s`; at the root over a
  grid, ``root_catch_cap_s``) is a deadline, never a wait.
* **Tilt** before each stable push: toward the stop the push needs (clockwise, to the
  right stop, for alpha >= 0; §4.2.2), within the moving-fence limit of every possible
  state (:func:`planning.mechanics.limits.max_tilt_moving_deg`: a part reaching the
  stop mid-tilt is carried by the turning fence, which tips it at angles well below
  the still-fence limit of Fig. 4.3; the twin shows it at 6 deg/s, §4.3), at the speed
  that gives the shortest tilt plus slide (:func:`~planning.mechanics.timing.choose_tilt`).
  The tilt must exceed the fence's friction angle or the part would not slide (then
  the plan cannot run here and :class:`NotExecutable` says why).
* **Eject** at the goal and **reject**, by the station's eject mode (``[station]
  eject``, :data:`~planning.orienting.plan.EJECT_MODES`; the plan must have been made
  for the same mode, ``Plan.eject``):

  - ``"stop"``: to the right stop (the tilt of the goal's states, the slide over the
    whole fence), then the fence swings to -90 degrees and the part leaves downstream;
    a reject to the left stop and +90 degrees (the reject lane).
  - ``"release"``: the same tilt and swing, but the fence swings away as soon as the
    part lies clear of the pivot on its stop's side, wherever it is then (the twin: a
    part nearer the pivot is spun by the upstream arm;
    :mod:`planning.mechanics.workspace`), and an eject's fence first comes back to 0
    at push speed (``Motion.return_dps``: swung from the tilt, a part at the stop is
    dragged round by it). Where the plan knows where the part lies
    along the fence (every state reaching the goal was re-caught after a push, at
    :meth:`~planning.mechanics.workspace.Workspace.landing_mm`) the slide is only as
    long as it needs (:meth:`~planning.mechanics.workspace.Workspace.release_shortfall_mm`;
    already clear: no tilt, the fence swings at once); elsewhere (a goal at the root,
    and every reject) it is the slide from anywhere on the fence
    (:meth:`~planning.mechanics.workspace.Workspace.release_slide_mm`), not the whole
    fence. The part leaves with the belt in its orientation on the fence.

All durations are station seconds. The annotations are computed once per plan, in the
daemon's planning worker thread, and cached in memory with the plan.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

from planning.errors import PlanningError
from planning.mechanics.limits import max_tilt_moving_deg
from planning.mechanics.station import StationGeometry
from planning.mechanics.timing import (
    MAX_TILT_DEG,
    TILT_SPEED_FRACTIONS,
    Tilt,
    catch_wait_s,
    choose_tilt,
    friction_angle_deg,
    root_catch_bound_s,
    safe_tilt_deg,
    slide_time_s,
    steepest_safe_tilt_deg,
    turning_holds,
)
from planning.mechanics.workspace import Limit, Workspace
from planning.orienting.build import build_model
from planning.orienting.model import OrientingModel
from planning.orienting.plan import Act, Branch, EjectMode, Goal, Node, Plan
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = ["ExecutablePlan", "GoalPath", "Motion", "NotExecutable", "WalkedPlan",
           "prepare_plan", "station_limits", "walk_plan"]


class NotExecutable(PlanningError):
    """A plan that this station's hardware cannot execute (e.g. friction too high)."""


@dataclass(frozen=True, slots=True)
class Motion(Tilt):
    """The motions of one stable push (or of the eject / reject): its :class:`Tilt`, then
    the push and the catch wait.

    Attributes
    ----------
    tilt_deg, tilt_speed_dps, slide_s : float
        The tilt before it (:class:`~planning.mechanics.timing.Tilt`).
    action_deg : float or None
        The stable push (fence angle), None for eject / reject.
    catch_s : float
        Longest catch after the push (Peshkin, before the next sensing), station
        seconds: the catch's deadline is built from it.
    exit_deg : float or None
        The eject / reject: the fence angle it swings to after the tilt and the slide
        (-90: the part leaves on the right arm's side, +90: the left); None for a
        stable push. A release at once has no tilt (``tilt_deg`` 0, ``slide_s`` 0).
    clear_s : float or None
        A ``"stop"`` eject: from the start of the swing, how long the part (at the
        stop, so its place is known) takes to drift out of the fence's reach, the
        longest over the states possible there
        (:meth:`~planning.mechanics.workspace.Workspace.leave_at_stop_s`): the fence
        may go home then. None: not known, the daemon waits until the curtain is clear
        and then :func:`~planning.mechanics.timing.drift_clear_s`, which holds for any
        part: a release (where it left along the fence is not known) and every reject
        (the part is not recognised: it may be none of the library's).
    return_dps : float or None
        A release's eject after a tilt: the fence first returns to 0 at this speed
        (push speed: a stable push back, the part held on its edge), then swings from
        0; None: it swings from the tilt (every ``"stop"`` eject and every reject).
    faster : tuple of Tilt
        The other safe tilts toward the same stop at faster speeds (each at most as
        steep as this one): slower to the stop over the whole fence, but possibly
        faster for a part that rests near it (the cycle model's physical bound,
        :mod:`planning.orienting.cycle`, takes the fastest).
    """

    action_deg: float | None
    catch_s: float
    exit_deg: float | None = None
    return_dps: float | None = None
    clear_s: float | None = None
    faster: tuple[Tilt, ...] = ()


@dataclass(frozen=True, slots=True, eq=False)
class ExecutablePlan:
    """A plan with the station's motions for each of its steps.

    ``motions`` maps ``id(step)`` of every Act and Goal of ``plan`` to its Motion;
    ``states`` maps ``id(node)`` to the model states possible there.
    ``root_catch_cap_s`` bounds the first catch (Peshkin, from every orientation of a
    2 degree grid: a deadline). ``holds`` maps ``id(node)`` of every node the plan senses
    at to :func:`~planning.mechanics.timing.turning_holds` of the catch before it:
    reading -> how long the catch can show it unchanged while the part still turns (a
    steady reading is trusted after that long, and at least ``SETTLE_S``).
    ``reject`` is the reject's Motion; ``eject`` the mode
    the eject and reject motions are made for (the plan's own, ``plan.eject``);
    ``releases`` maps ``id(branch)`` of a goal branch to a release with less slide than
    its goal's Motion (or none, no tilt: a release at once), where every path to it
    knows where the part lies (:meth:`eject_motion` gives the motion of a goal branch).
    """

    plan: Plan
    parts: tuple[Part, ...]
    model: OrientingModel
    root_catch_cap_s: float
    holds: dict[int, dict[int, float]]
    reject: Motion
    motions: dict[int, Motion]
    states: dict[int, frozenset[int]]
    eject: EjectMode = "stop"
    releases: dict[int, Motion] = field(default_factory=dict)

    def motion(self, step: Act | Goal) -> Motion:
        return self.motions[id(step)]

    def holds_at(self, node: Node) -> dict[int, float]:
        """Reading -> longest mid-catch hold (s) of the catch before ``node``'s sensing."""
        return self.holds.get(id(node), {})

    def eject_motion(self, branch: Branch) -> Motion:
        """The eject of the goal ``branch`` leads to: its own release (``releases``:
        a shorter slide, or none) when there is one, else its goal's Motion (the tilt,
        slide and swing of the eject mode)."""
        got = self.releases.get(id(branch))
        if got is not None:
            return got
        assert isinstance(branch.then, Goal), "eject_motion: not a goal branch"
        return self.motions[id(branch.then)]

    @property
    def label(self) -> str:
        return "+".join(p.name for p in self.parts)

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(name)


@functools.lru_cache(maxsize=4096)
def _moving_limit_deg(part: Part, theta_deg: float, side: str, station: StationGeometry,
                      supports: int) -> float:
    """:func:`max_tilt_moving_deg`, memoised: plans prepared again for the same station
    (the time objective prepares many variants of one plan) reuse it."""
    return max_tilt_moving_deg(part, theta_deg, side, station, supports=supports)


class _TiltLimits:
    """Moving-fence tilt limits per (state, direction, tilt speed), computed once per plan."""

    def __init__(self, model: OrientingModel, parts: dict[str, Part],
                 station: StationGeometry, supports: int) -> None:
        self._model = model
        self._parts = parts
        self._station = station
        self._supports = supports
        self._memo: dict[tuple[int, int, float], float] = {}

    def state_deg(self, s: int, direction: int, speed_dps: float) -> float:
        key = (s, direction, speed_dps)
        if key not in self._memo:
            st = self._model.states[s]
            side = "right" if direction < 0 else "left"  # clockwise tilt: right stop
            station = replace(self._station,
                              fence=replace(self._station.fence, tilt_speed_dps=speed_dps))
            self._memo[key] = _moving_limit_deg(self._parts[st.part], st.theta_deg, side,
                                                station, self._supports)
        return self._memo[key]

    def limit_deg(self, states: Iterable[int], direction: int, speed_dps: float) -> float:
        """The safe tilt (:func:`~planning.mechanics.timing.safe_tilt_deg`) of the states."""
        return safe_tilt_deg(self.state_deg(s, direction, speed_dps) for s in states)


def _outcome(model: OrientingModel, s: int, alpha: float) -> frozenset[int]:
    for r in model.action_ranges[s]:
        if r.lo_deg < alpha < r.hi_deg:
            return r.outcome
    # On a range boundary: both neighbours are possible.
    out: set[int] = set()
    for r in model.action_ranges[s]:
        if r.lo_deg <= alpha <= r.hi_deg:
            out |= r.outcome
    return frozenset(out)


@dataclass(frozen=True, slots=True)
class WalkedPlan:
    """A plan walked over its model: ``nodes`` maps ``id(node)`` to the states possible
    there, ``steps`` lists every Act and Goal with the states its motions are made for
    (those possible there; a step no state of the model reaches keeps its node's states,
    so that every step has a motion), ``reached`` maps ``id(step)`` to the states that
    really reach it (empty for a branch of a reading no state of the model gives, e.g.
    a class plan walked over the nominal part). ``goals`` lists every branch that ends
    on a goal, once per path to it, as :class:`GoalPath`."""

    nodes: dict[int, frozenset[int]]
    steps: list[tuple[Act | Goal, frozenset[int]]]
    reached: dict[int, frozenset[int]]
    goals: list[GoalPath] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class GoalPath:
    """One path to a goal: its ``branch``, the action just before it (``parent``, None
    at the root) with the states that really take that action (``before``), and the
    states that really reach the goal along it (``reached``)."""

    branch: Branch
    parent: Act | None
    before: frozenset[int]
    reached: frozenset[int]


def walk_plan(plan: Plan, model: OrientingModel) -> WalkedPlan:
    """The states possible at every node and step of ``plan`` (a branch's reading keeps
    the states whose reading range meets it; an action maps each state to its
    outcomes)."""
    nodes: dict[int, frozenset[int]] = {}
    steps: list[tuple[Act | Goal, frozenset[int]]] = []
    reached: dict[int, frozenset[int]] = {}
    goals: list[GoalPath] = []

    def walk(node: Node, states: frozenset[int], live: bool, parent: Act | None,
             before: frozenset[int]) -> None:
        nodes[id(node)] = states
        for b in node.branches:
            if b.reading is None:
                sub = states
            else:
                lo, hi = b.reading
                sub = frozenset(s for s in states
                                if not (model.states[s].reading[1] < lo
                                        or hi < model.states[s].reading[0]))
            step = b.then
            steps.append((step, sub or states))
            reached[id(step)] = sub if live else frozenset()
            if isinstance(step, Act):
                a = step.action_deg
                nxt = frozenset().union(*(_outcome(model, s, a) for s in sub)) if sub else states
                walk(step.next, nxt, live and bool(sub), step,
                     sub if live else frozenset())
            else:
                goals.append(GoalPath(b, parent, before, sub if live else frozenset()))

    walk(plan.root, model.all_states, True, None, frozenset())
    return WalkedPlan(nodes, steps, reached, goals)


def station_limits(walked: WalkedPlan, model: OrientingModel, station: StationGeometry, *,
                   supports: int = 50, tilts: Mapping[int, float] | None = None,
                   eject: EjectMode = "stop") -> list[Limit]:
    """Every station limit a walked plan meets (:mod:`planning.mechanics.workspace`): for
    each action and each state possible at it, the first limit of its tilt, push,
    release and re-catch; for each goal, the eject of each state (the states that reach
    it: ``walked.reached``) in the ``eject`` mode (``"release"``: the release after a
    tilt, :meth:`~planning.mechanics.workspace.Workspace.release_limit`, unless the tilt
    before it is 0, a release at once). ``tilts`` maps ``id(step)`` to the tilt before
    it (default: every tilt the planners allow)."""
    ws = Workspace(station, supports=supports)
    by_name = {p.name: p for p in model.parts}
    out: list[Limit] = []
    for step, _ in walked.steps:
        states = walked.reached[id(step)]
        tilt = MAX_TILT_DEG if tilts is None else tilts.get(id(step), MAX_TILT_DEG)
        for s in sorted(states):
            st = model.states[s]
            part = by_name[st.part]
            if not isinstance(step, Goal):
                got = ws.action_limit(part, st.theta_deg, step.action_deg, tilt_deg=tilt)
            elif eject == "stop":
                got = ws.exit_limit(part, st.theta_deg, "right", tilt_deg=tilt)
            else:
                got = (None if tilt == 0.0 else
                       ws.release_limit(part, st.theta_deg, "right", tilt_deg=tilt))
            if got is not None:
                out.append(got)
    return out


def prepare_plan(
    plan: Plan,
    parts: Sequence[Part],
    curtain: Curtain,
    station: StationGeometry,
    *,
    min_action_range_deg: float = 5.0,
    supports: int = 50,
    eject: EjectMode = "stop",
) -> ExecutablePlan:
    """Annotate ``plan`` with this station's motions and waits.

    Parameters
    ----------
    plan : Plan
    parts : sequence of Part
        The parts the plan orients (and recognises).
    curtain : Curtain
    station : StationGeometry
        Belt and fence (stop height and rolling pivot included) of the station.
    min_action_range_deg : float, keyword-only
        As the plan was made with (station ``[planner]``).
    supports : int, keyword-only
        Support points of the uniform pressure for the moving-fence tilt limit
        (``[twin].supports``).
    eject : {"stop", "release"}, keyword-only
        The station's eject mode (``[station] eject``); the plan must be made for it.

    Raises
    ------
    NotExecutable
        A plan made for another eject mode, a push larger than the fence executes, a
        tilt the part cannot survive that is still below the fence's friction angle, or
        a step the station's workspace forbids with the tilt chosen for it
        (:func:`station_limits`: off the belt, turned on the fence, hit by the returning
        fence, caught on a stop, a release that cannot clear the pivot).
    """
    if plan.eject != eject:
        raise NotExecutable(
            f"the plan was made for eject = {plan.eject!r} and this station ejects with "
            f"{eject!r} ([station] eject): its ejects were checked for the other mode; "
            "plan again for this station")
    fence, belt = station.fence, station.belt
    model = build_model(list(parts), curtain, min_action_range_deg=min_action_range_deg,
                        sensorless=plan.mode == "sensorless")
    by_name = {p.name: p for p in parts}
    tilts = _TiltLimits(model, by_name, station, supports)
    ws = Workspace(station, supports=supports)

    def motion(states: frozenset[int], direction: int, action: float | None,
               catch_s: float, what: str) -> Motion:
        def limit(speed: float) -> float:
            return tilts.limit_deg(states, direction, speed)

        best = choose_tilt(limit, station, direction=direction)
        if best is None:
            names = sorted({model.states[s].part for s in states})
            raise NotExecutable(
                f"{what} of {', '.join(names)}: the largest safe tilt "
                f"({steepest_safe_tilt_deg(limit, station):.1f} deg, "
                "the moving-fence limit at down to "
                f"{fence.tilt_speed_dps * min(TILT_SPEED_FRACTIONS):g} deg/s) does not "
                f"exceed the fence's friction angle ({friction_angle_deg(station):.1f} deg): "
                "the part would not slide to the stop; lower [fence].friction or "
                "[fence].tilt_speed_dps"
            )
        # The other safe tilts at faster speeds (shallower: within every workspace check
        # the chosen one passes), for the cycle model's bound.
        faster = tuple(
            Tilt(tilt_deg=math.copysign(lim, direction), tilt_speed_dps=speed,
                 slide_s=slide_time_s(fence.length_mm, belt.speed_mm_s, lim, fence.friction))
            for speed in (fence.tilt_speed_dps * f for f in TILT_SPEED_FRACTIONS)
            if speed > best.tilt_speed_dps
            and (lim := min(limit(speed), abs(best.tilt_deg))) > friction_angle_deg(station) + 1.0)
        return Motion(tilt_deg=best.tilt_deg, tilt_speed_dps=best.tilt_speed_dps,
                      slide_s=best.slide_s, action_deg=action, catch_s=catch_s,
                      faster=faster)

    def leave(states: frozenset[int], direction: int, what: str) -> Motion:
        """The eject (direction -1, to the right) or reject (+1) after a tilt.

        A reject is the same in both eject modes and assumes nothing of the part (it
        may be none of the library's): the whole slide to the left stop, the swing from
        the tilt, and the drift past the curtain that holds for any part (``clear_s``
        None)."""
        m = motion(states, direction, None, 0.0, what)
        if direction > 0:
            return replace(m, exit_deg=90.0)
        if eject == "stop":
            size = max(p.size_mm for p in parts)
            clear = max((ws.leave_at_stop_s(by_name[model.states[s].part],
                                            model.states[s].theta_deg, "right", m.tilt_deg,
                                            size) for s in states), default=None)
            return replace(m, exit_deg=-90.0, clear_s=clear)
        slide_s = slide_time_s(ws.release_slide_mm("right"), belt.speed_mm_s, m.tilt_deg,
                               fence.friction)
        # A part swung away from a tilted fence while it lies at the stop is dragged
        # round by the stop (the twin: 4-7 deg for the packaged parts at their tilts):
        # the eject's fence first comes back to 0.
        return replace(m, slide_s=min(slide_s, m.slide_s), exit_deg=-90.0,
                       return_dps=fence.push_speed_dps)

    walked = walk_plan(plan, model)
    motions: dict[int, Motion] = {}
    holds: dict[int, dict[int, float]] = {
        id(plan.root): turning_holds(parts, curtain, belt.speed_mm_s)}
    for step, states in walked.steps:
        if isinstance(step, Goal):
            if id(step) not in motions:  # one Goal may end several paths
                goal_states = (frozenset().union(*(g.reached for g in walked.goals
                                                   if g.branch.then is step))
                               or frozenset().union(*(st for g, st in walked.steps
                                                      if g is step)))
                motions[id(step)] = leave(goal_states, -1, "eject")
            continue
        a = step.action_deg
        if abs(a) > fence.max_action_deg:
            names = sorted({model.states[s].part for s in states})
            raise NotExecutable(
                f"{', '.join(names)}: the plan needs a stable push of {a:+.1f} deg; "
                f"this station executes at most {fence.max_action_deg:g} deg "
                "([fence].max_action_deg): larger pushes release the part before "
                "the re-catch")
        direction = -1 if a >= 0 else 1  # clockwise tilt for alpha >= 0 (§4.2.2)
        contacts = [(by_name[model.states[s].part], model.states[s].theta_deg + a)
                    for s in states]
        catch_s = catch_wait_s(contacts, belt.speed_mm_s)
        holds[id(step.next)] = turning_holds(parts, curtain, belt.speed_mm_s,
                                             contacts=contacts)
        motions[id(step)] = motion(states, direction, a, catch_s, "stable push")
    limits = station_limits(walked, model, station, supports=supports, eject=eject,
                            tilts={id(step): m.tilt_deg for step, m in
                                   ((s, motions[id(s)]) for s, _ in walked.steps)})
    if limits:
        raise NotExecutable(f"{limits[0].message} (the plan was not made for this station)")
    releases = _releases(walked, model, ws, motions) if eject == "release" else {}
    reject = leave(model.all_states, +1, "reject")
    for st in model.states:
        part = by_name[st.part]
        got = (ws.exit_limit(part, st.theta_deg, "left", tilt_deg=reject.tilt_deg)
               if eject == "stop" else
               ws.release_limit(part, st.theta_deg, "left", tilt_deg=reject.tilt_deg))
        if got is not None:
            raise NotExecutable(got.message)
    return ExecutablePlan(plan=plan, parts=tuple(parts), model=model,
                          root_catch_cap_s=root_catch_bound_s(parts, belt.speed_mm_s),
                          holds=holds,
                          reject=reject,
                          motions=motions, states=walked.nodes, eject=eject,
                          releases=releases)


def _releases(walked: WalkedPlan, model: OrientingModel, ws: Workspace,
              motions: Mapping[int, Motion]) -> dict[int, Motion]:
    """The goal branches whose release needs less slide than from anywhere on the
    fence: ``id(branch)`` to the goal's Motion with the slide that carries every part
    reaching it along every path clear of the pivot (no tilt at all when none is
    needed), where the plan knows where the part lies (:func:`_release_shortfall_mm`)."""
    need: dict[int, float | None] = {}
    branches: dict[int, Branch] = {}
    for g in walked.goals:
        d = _release_shortfall_mm(model, ws, g)
        key = id(g.branch)
        branches[key] = g.branch
        have = need.get(key, 0.0)
        need[key] = None if d is None or have is None else max(have, d)
    station = ws.station
    anywhere = ws.release_slide_mm("right")
    out: dict[int, Motion] = {}
    for key, d in need.items():
        if d is None or d >= anywhere:
            continue
        goal = branches[key].then
        m = motions[id(goal)]
        if d == 0.0:
            out[key] = replace(m, tilt_deg=0.0, slide_s=0.0, return_dps=None)
        else:
            out[key] = replace(m, slide_s=slide_time_s(
                d, station.belt.speed_mm_s, m.tilt_deg, station.fence.friction))
    return out


def _release_shortfall_mm(model: OrientingModel, ws: Workspace, g: GoalPath) -> float | None:
    """How far the parts reaching a goal along ``g`` must slide right before the release
    (:meth:`Workspace.release_shortfall_mm`), when the plan knows where they are
    (re-caught after ``g.parent``, at :meth:`Workspace.landing_mm`); None: at the root
    (place unknown) or no state reaches it."""
    if g.parent is None or not g.reached or not g.before:
        return None
    a = g.parent.action_deg
    by_name = {p.name: p for p in model.parts}
    need: float | None = None
    for p in g.before:
        src = model.states[p]
        landed = _outcome(model, p, a) & g.reached
        part = by_name[src.part]
        if landed:
            s_mm = ws.landing_mm(part, src.theta_deg, a)
            d = max(ws.release_shortfall_mm(part, model.states[o].theta_deg, s_mm)
                    for o in landed)
            need = d if need is None else max(need, d)
    return need
