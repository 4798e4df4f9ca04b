"""Orienting plans as immutable data: the ``celld.plan/1`` tree, its JSON and its text.

A plan mirrors the JSON contract of the README exactly::

    Plan   {"format": "celld.plan/1", "part", "mode", "algorithm", "worst_case_actions",
            "expected_actions", "planning_ms", "symmetry_period_deg" (symmetric parts only),
            "eject" ("release" only), "root": Node}
    Node   {"branches": [Branch, ...]}
    Branch {"reading": [LO, HI] or null, "then": Goal | Act}
    Goal   {"goal": {"part", "edge": [i, j], "theta_deg"}}
    Act    {"action_deg": FLOAT, "next": Node}

Execution: catch, then at each :class:`Node` read the curtain and take the one branch
whose inclusive interval ``[LO, HI]`` holds the reading (``None`` = any reading), then
either stop at the :class:`Goal` or turn the part by ``action_deg`` and catch again.

Eject mode (``[station] eject``, :data:`EJECT_MODES`): how the part leaves at the goal
(and a rejected part): ``"stop"``, slid to a stop before the fence swings away (its
place along the fence known), or ``"release"``, let go with the belt (orientation
known, place not). The plan records the mode it was made for and checked against
(``Plan.eject``); the key is written only for ``"release"``, so a ``"stop"`` plan is
the same document as before the key existed (readable by old readers), and an old
reader refuses a ``"release"`` plan (unknown key) rather than executing it as ``"stop"``.

Readings. The branches of a node are disjoint inclusive intervals that together cover
every reading any state still possible at that node can produce. A reading that no
branch holds is one the model says cannot happen (a part that is not one of the planned
parts, a dirty or misaligned curtain, a part that did not settle on a stable edge):
:meth:`Node.branch_for` raises :class:`UnexpectedReading` and the daemon treats it as a
fault to recover from (reject or re-catch the part), never as a branch to guess.

The dataclasses also carry explanations (the states each branch may be in, the usable
range of an action and its transitions) for the text rendering; they are excluded from
equality and from the JSON, so ``Plan.from_json(plan.to_json()) == plan``.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from planning import errors
from planning.errors import PlanningError

__all__ = [
    "EJECT_MODES",
    "FORMAT",
    "Act",
    "Branch",
    "EjectMode",
    "Goal",
    "InvalidPlan",
    "Node",
    "Plan",
    "Step",
    "UnexpectedReading",
]

#: The value of the ``format`` key of every plan this module writes or reads.
FORMAT = "celld.plan/1"

_MODES = ("sensorless", "sensor")

#: How a part leaves the station at its goal, and a rejected part (``[station] eject``).
EjectMode = Literal["stop", "release"]
#: The eject modes, in the order the config's errors list them.
EJECT_MODES: tuple[str, ...] = get_args(EjectMode)


class InvalidPlan(errors.InvalidPlan, ValueError):
    """A plan document that does not follow the ``celld.plan/1`` contract.

    A kind of :class:`planning.errors.InvalidPlan` (so one ``except`` catches both a
    malformed plan and one that fails in simulation) and of ``ValueError``.
    """


class UnexpectedReading(PlanningError):
    """A curtain reading that no branch of a plan node holds (a fault, see module doc)."""

    def __init__(self, reading: int, node: Node) -> None:
        spans = ", ".join(
            "any" if b.reading is None else f"{b.reading[0]}..{b.reading[1]}"
            for b in node.branches
        )
        super().__init__(f"reading {reading} is not expected here (expected one of: {spans})")
        self.reading = reading


@dataclass(frozen=True, slots=True)
class Goal:
    """The end of a branch: the part and the edge on the fence.

    ``edge`` is a hull edge (indices into the part's vertices); with a symmetric part
    (``Plan.symmetry_period_deg`` set) the part may rest on any congruent edge.
    ``states`` lists, for the text rendering, the states the part may be in here.
    """

    part: str
    edge: tuple[int, int]
    theta_deg: float
    states: tuple[str, ...] = field(default=(), compare=False)


@dataclass(frozen=True, slots=True)
class Act:
    """Turn the part by ``action_deg`` (in (-180, 180)), catch, and go on at ``next``.

    ``range_deg`` is the open interval of actions for which the rest of the plan holds
    (the plan's tolerance to action error: ``action_deg`` is its middle) and
    ``transitions`` says what the action does to each possible state (``a -> b | c``
    when it may end on either); both serve the text rendering only.
    """

    action_deg: float
    next: Node
    range_deg: tuple[float, float] | None = field(default=None, compare=False)
    transitions: tuple[str, ...] = field(default=(), compare=False)


Step = Goal | Act


@dataclass(frozen=True, slots=True)
class Branch:
    """One branch of a node: an inclusive reading interval (or None: any) and a step."""

    reading: tuple[int, int] | None
    then: Step
    states: tuple[str, ...] = field(default=(), compare=False)


@dataclass(frozen=True, slots=True)
class Node:
    """A sensing point: read the curtain, take the branch that holds the reading."""

    branches: tuple[Branch, ...]

    def branch_for(self, reading: int | None) -> Branch:
        """The branch for ``reading``.

        Raises
        ------
        UnexpectedReading
            When no branch holds the reading (the daemon's fault path).
        """
        for b in self.branches:
            if b.reading is None:
                return b
            if reading is not None and b.reading[0] <= reading <= b.reading[1]:
                return b
        raise UnexpectedReading(-1 if reading is None else reading, self)


@dataclass(frozen=True, slots=True)
class Plan:
    """An orienting plan (the ``celld.plan/1`` document).

    Attributes
    ----------
    part : str or tuple of str
        The part name, or the names of all parts for a multi-part plan.
    mode : {"sensorless", "sensor"}
    algorithm : str
    worst_case_actions : int
        Largest number of actions any initial orientation needs.
    expected_actions : float
        Mean number of actions with initial orientations uniform on the circle (each
        stable state weighted by its resting-range width; parts equally likely).
    planning_ms : float
        Wall time of the planner itself.
    symmetry_period_deg : float or None
        Set for a part oriented only up to symmetry: the plan may end on any edge
        congruent to its goal under rotation by a multiple of this period.
    root : Node
    expected_cycle_s, worst_cycle_s : float or None
        Set for a plan made for the least cycle time (``objective="time"``,
        :mod:`planning.orienting.timeplan`): its expected and worst cycle on the station
        it was made for under the cycle model (:mod:`planning.orienting.cycle`), station
        seconds. Written only when set (a plan of the other objectives is the same
        document as before).
    eject : {"stop", "release"}
        The eject mode the plan was made (and checked) for; JSON key ``eject``, absent:
        ``"stop"``.
    """

    part: str | tuple[str, ...]
    mode: str
    algorithm: str
    worst_case_actions: int
    expected_actions: float
    planning_ms: float
    root: Node
    symmetry_period_deg: float | None = None
    expected_cycle_s: float | None = None
    worst_cycle_s: float | None = None
    eject: EjectMode = "stop"

    # -- traversal ---------------------------------------------------------------------

    def goals(self) -> Iterator[Goal]:
        """Every goal reachable in the tree (with repetitions)."""
        stack: list[Node] = [self.root]
        while stack:
            node = stack.pop()
            for b in node.branches:
                if isinstance(b.then, Goal):
                    yield b.then
                else:
                    stack.append(b.then.next)

    def depth(self) -> int:
        """Largest number of actions on any path of the tree."""

        def rec(node: Node) -> int:
            return max(
                (0 if isinstance(b.then, Goal) else 1 + rec(b.then.next)) for b in node.branches
            )

        return rec(self.root)

    # -- JSON --------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The plan as the plain JSON-able mapping of the contract."""
        out: dict[str, Any] = {
            "format": FORMAT,
            "part": self.part if isinstance(self.part, str) else list(self.part),
            "mode": self.mode,
            "algorithm": self.algorithm,
            "worst_case_actions": self.worst_case_actions,
            "expected_actions": self.expected_actions,
            "planning_ms": self.planning_ms,
        }
        if self.symmetry_period_deg is not None:
            out["symmetry_period_deg"] = self.symmetry_period_deg
        if self.expected_cycle_s is not None:
            out["expected_cycle_s"] = self.expected_cycle_s
        if self.worst_cycle_s is not None:
            out["worst_cycle_s"] = self.worst_cycle_s
        if self.eject != "stop":  # absent means "stop" (see the module docstring)
            out["eject"] = self.eject
        out["root"] = _node_to_dict(self.root)
        return out

    def to_json(self, *, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, doc: Any) -> Plan:
        """Validate a decoded ``celld.plan/1`` document and build the plan.

        Raises
        ------
        InvalidPlan
            Naming the JSON path of the first problem and what was expected.
        """
        d = _mapping(doc, "$")
        _keys(
            d,
            "$",
            required={"format", "part", "mode", "algorithm", "worst_case_actions",
                      "expected_actions", "planning_ms", "root"},
            optional={"symmetry_period_deg", "expected_cycle_s", "worst_cycle_s",
                      "eject"},
        )
        if d["format"] != FORMAT:
            raise InvalidPlan(f"$.format: expected {FORMAT!r}, got {d['format']!r}")
        part_raw = d["part"]
        part: str | tuple[str, ...]
        if isinstance(part_raw, str) and part_raw:
            part = part_raw
        elif (
            isinstance(part_raw, list)
            and part_raw
            and all(isinstance(p, str) and p for p in part_raw)
        ):
            part = tuple(part_raw)
        else:
            raise InvalidPlan("$.part: expected a part name or a non-empty list of names")
        mode = d["mode"]
        if mode not in _MODES:
            raise InvalidPlan(f"$.mode: expected one of {list(_MODES)}, got {mode!r}")
        if not isinstance(d["algorithm"], str) or not d["algorithm"]:
            raise InvalidPlan("$.algorithm: expected a non-empty string")
        worst = d["worst_case_actions"]
        if isinstance(worst, bool) or not isinstance(worst, int) or worst < 0:
            raise InvalidPlan(f"$.worst_case_actions: expected an integer >= 0, got {worst!r}")
        expected = _number(d["expected_actions"], "$.expected_actions", minimum=0.0)
        planning_ms = _number(d["planning_ms"], "$.planning_ms", minimum=0.0)
        period = None
        if "symmetry_period_deg" in d:
            period = _number(d["symmetry_period_deg"], "$.symmetry_period_deg", minimum=0.0)
            if not 0.0 < period < 360.0:
                raise InvalidPlan(f"$.symmetry_period_deg: expected in (0, 360), got {period}")
        cycles = {k: _number(d[k], f"$.{k}", minimum=0.0) if k in d else None
                  for k in ("expected_cycle_s", "worst_cycle_s")}
        eject = d.get("eject", "stop")
        if eject not in EJECT_MODES:
            raise InvalidPlan(f"$.eject: expected one of {list(EJECT_MODES)}, got {eject!r}")
        names = {part} if isinstance(part, str) else set(part)
        root = _node_from(d["root"], "$.root", names, mode)
        plan = cls(
            part=part,
            mode=mode,
            algorithm=d["algorithm"],
            worst_case_actions=worst,
            expected_actions=expected,
            planning_ms=planning_ms,
            root=root,
            symmetry_period_deg=period,
            **cycles,
            eject=eject,
        )
        if plan.depth() != worst:
            raise InvalidPlan(
                f"$.worst_case_actions: {worst} but the tree's longest path has "
                f"{plan.depth()} actions"
            )
        return plan

    @classmethod
    def from_json(cls, text: str | bytes) -> Plan:
        """Parse and validate a ``celld.plan/1`` JSON document (see :meth:`from_dict`)."""
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InvalidPlan(f"not JSON: {exc}") from exc
        return cls.from_dict(doc)

    # -- text --------------------------------------------------------------------------

    def render(self) -> str:
        """A text rendering a person can read: the tree with readings, actions and why."""
        parts = self.part if isinstance(self.part, str) else ", ".join(self.part)
        lines = [
            f"{'Sensorless' if self.mode == 'sensorless' else 'Sensor-based'} orienting plan "
            f"for {parts} ({self.algorithm})",
            f"  worst case {self.worst_case_actions} action"
            f"{'' if self.worst_case_actions == 1 else 's'}, expected "
            f"{self.expected_actions:.2f}, planned in {self.planning_ms:.1f} ms",
        ]
        if self.symmetry_period_deg is not None:
            lines.append(
                f"  the part is symmetric (period {self.symmetry_period_deg:g} deg): oriented up "
                "to symmetry, it may end on any edge congruent to the goal"
            )
        lines.append("")
        _render_node(self.root, lines, 0, self.mode == "sensorless")
        lines.append("")
        lines.append(
            "A reading outside every listed interval is a fault (not a planned part, or a "
            "curtain problem)."
            if self.mode == "sensor"
            else "The curtain is not read: every branch holds any reading."
        )
        return "\n".join(lines)


# --------------------------------------------------------------------------------------
# helpers


def _fmt_deg(x: float) -> str:
    return f"{x:+.1f}"


def _render_node(node: Node, lines: list[str], depth: int, sensorless: bool) -> None:
    pad = "  " * depth
    lines.append(f"{pad}catch{'' if sensorless else ', read the curtain'}:")
    for b in node.branches:
        head = "any reading" if b.reading is None else (
            f"reading {b.reading[0]}" if b.reading[0] == b.reading[1]
            else f"reading {b.reading[0]}..{b.reading[1]}"
        )
        why = f"   [part may be on: {'; '.join(b.states)}]" if b.states else ""
        lines.append(f"{pad}  {head}{why}")
        step = b.then
        if isinstance(step, Goal):
            lines.append(
                f"{pad}    GOAL: {step.part} rests on edge ({step.edge[0]}, {step.edge[1]}), "
                f"theta {step.theta_deg:.1f} deg"
            )
        else:
            rng = (
                f" (works for any action in {step.range_deg[0]:+.1f}..{step.range_deg[1]:+.1f}"
                " deg)"
                if step.range_deg is not None
                else ""
            )
            lines.append(f"{pad}    turn {_fmt_deg(step.action_deg)} deg{rng}")
            if step.transitions:
                lines.append(f"{pad}      {'; '.join(step.transitions)}")
            _render_node(step.next, lines, depth + 2, sensorless)


def _node_to_dict(node: Node) -> dict[str, Any]:
    branches = []
    for b in node.branches:
        then: dict[str, Any]
        if isinstance(b.then, Goal):
            then = {
                "goal": {
                    "part": b.then.part,
                    "edge": [b.then.edge[0], b.then.edge[1]],
                    "theta_deg": b.then.theta_deg,
                }
            }
        else:
            then = {"action_deg": b.then.action_deg, "next": _node_to_dict(b.then.next)}
        branches.append(
            {"reading": None if b.reading is None else [b.reading[0], b.reading[1]], "then": then}
        )
    return {"branches": branches}


def _mapping(x: Any, path: str) -> Mapping[str, Any]:
    if not isinstance(x, Mapping):
        raise InvalidPlan(f"{path}: expected an object, got {type(x).__name__}")
    return x


def _keys(d: Mapping[str, Any], path: str, *, required: set[str], optional: set[str]) -> None:
    missing = sorted(required - set(d))
    if missing:
        raise InvalidPlan(f"{path}: missing key {missing[0]!r}")
    extra = sorted(set(d) - required - optional)
    if extra:
        raise InvalidPlan(f"{path}: unknown key {extra[0]!r}")


def _number(x: Any, path: str, *, minimum: float | None = None) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise InvalidPlan(f"{path}: expected a finite number, got {x!r}")
    if minimum is not None and x < minimum:
        raise InvalidPlan(f"{path}: expected >= {minimum:g}, got {x!r}")
    return float(x)


def _int(x: Any, path: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise InvalidPlan(f"{path}: expected an integer, got {x!r}")
    return x


def _node_from(x: Any, path: str, names: set[str], mode: str) -> Node:
    d = _mapping(x, path)
    _keys(d, path, required={"branches"}, optional=set())
    raw = d["branches"]
    if not isinstance(raw, list) or not raw:
        raise InvalidPlan(f"{path}.branches: expected a non-empty list")
    branches: list[Branch] = []
    for k, bx in enumerate(raw):
        bp = f"{path}.branches[{k}]"
        bd = _mapping(bx, bp)
        _keys(bd, bp, required={"reading", "then"}, optional=set())
        reading: tuple[int, int] | None
        if bd["reading"] is None:
            reading = None
        else:
            r = bd["reading"]
            if not isinstance(r, list) or len(r) != 2:
                raise InvalidPlan(f"{bp}.reading: expected [LO, HI] or null")
            lo, hi = _int(r[0], f"{bp}.reading[0]"), _int(r[1], f"{bp}.reading[1]")
            if lo < 0 or hi < lo:
                raise InvalidPlan(f"{bp}.reading: expected 0 <= LO <= HI, got [{lo}, {hi}]")
            reading = (lo, hi)
        branches.append(Branch(reading, _step_from(bd["then"], f"{bp}.then", names, mode)))
    if mode == "sensorless" and (len(branches) != 1 or branches[0].reading is not None):
        raise InvalidPlan(f"{path}: a sensorless plan has exactly one null branch per node")
    if any(b.reading is None for b in branches) and len(branches) != 1:
        raise InvalidPlan(f"{path}: a null (any reading) branch must be the only branch")
    spans = sorted(b.reading for b in branches if b.reading is not None)
    for a, b in itertools.pairwise(spans):
        if b[0] <= a[1]:
            raise InvalidPlan(f"{path}: reading intervals {list(a)} and {list(b)} overlap")
    return Node(tuple(branches))


def _step_from(x: Any, path: str, names: set[str], mode: str) -> Step:
    d = _mapping(x, path)
    if "goal" in d:
        _keys(d, path, required={"goal"}, optional=set())
        g = _mapping(d["goal"], f"{path}.goal")
        _keys(g, f"{path}.goal", required={"part", "edge", "theta_deg"}, optional=set())
        if g["part"] not in names:
            raise InvalidPlan(f"{path}.goal.part: {g['part']!r} is not one of the plan's parts")
        e = g["edge"]
        if not isinstance(e, list) or len(e) != 2:
            raise InvalidPlan(f"{path}.goal.edge: expected [i, j]")
        i, j = _int(e[0], f"{path}.goal.edge[0]"), _int(e[1], f"{path}.goal.edge[1]")
        if i < 0 or j < 0:
            raise InvalidPlan(f"{path}.goal.edge: expected vertex indices >= 0")
        theta = _number(g["theta_deg"], f"{path}.goal.theta_deg")
        return Goal(g["part"], (i, j), theta)
    if "action_deg" in d:
        _keys(d, path, required={"action_deg", "next"}, optional=set())
        a = _number(d["action_deg"], f"{path}.action_deg")
        if not -180.0 < a < 180.0:
            raise InvalidPlan(f"{path}.action_deg: expected strictly inside (-180, 180), got {a}")
        return Act(a, _node_from(d["next"], f"{path}.next", names, mode))
    raise InvalidPlan(f"{path}: expected {{'goal': ...}} or {{'action_deg': ..., 'next': ...}}")
