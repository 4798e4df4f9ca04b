"""Execute orienting plans: on the exact mechanics, and exhaustively on a model.

:func:`simulate` runs a :class:`~planning.orienting.plan.Plan` the way a station does, on the real
polygon: :func:`planning.mechanics.push.catch` brings the part to rest, the curtain reading
comes from :meth:`planning.orienting.sensor.Curtain.reading` of the resting part's height (computed
here from the rotated hull, independently of the model), the branch is chosen, and the
action (plus an optional error) turns the part. It never looks at the model's transition
table, so it checks the model as much as the planner.

:func:`evaluate_on_model` walks a plan over *every* state, every reading a state can
produce and every outcome of a nondeterministic action, and reports whether every path
ends on its goal, the worst case and the expected number of actions (the numbers a
:class:`~planning.orienting.plan.Plan` reports).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planning.orienting.model import OrientingModel, mask_states
from planning.orienting.plan import Goal, Node, Plan, UnexpectedReading
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "ManyRuns",
    "ModelEvaluation",
    "SimStep",
    "Trajectory",
    "congruent",
    "evaluate_on_model",
    "resting_edge",
    "simulate",
    "simulate_many",
]

#: Longest plan execution simulated before giving up (a malformed, cyclic plan).
MAX_STEPS = 10_000


@dataclass(frozen=True, slots=True)
class SimStep:
    """One catch of a simulated execution.

    ``theta_in_deg`` is the orientation before the catch, ``theta_deg`` after it;
    ``action_deg`` the commanded action taken next (None at the goal) and
    ``applied_deg`` the action actually applied (with its error).
    """

    theta_in_deg: float
    theta_deg: float
    edge: tuple[int, int]
    diameter_mm: float
    reading: int | None
    action_deg: float | None
    applied_deg: float | None


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A simulated execution: its catches, the goal it reached and where the part is."""

    part: str
    steps: tuple[SimStep, ...]
    goal: Goal
    final_edge: tuple[int, int]
    final_theta_deg: float

    @property
    def actions(self) -> int:
        return sum(1 for s in self.steps if s.action_deg is not None)

    def reached(self, period_deg: float | None = None) -> bool:
        """True when the part is the goal's part and rests on the goal edge (or, with a
        symmetry period, on an edge congruent to it)."""
        if self.goal.part != self.part:
            return False
        if self.final_edge == self.goal.edge:
            return True
        return period_deg is not None and congruent(
            self.final_theta_deg, self.goal.theta_deg, period_deg
        )


def congruent(a_deg: float, b_deg: float, period_deg: float, *, tol_deg: float = 1e-6) -> bool:
    """True when two orientations differ by a multiple of ``period_deg``."""
    d = (a_deg - b_deg) % period_deg
    return bool(min(d, period_deg - d) <= tol_deg)


def resting_edge(part: Part, theta_deg: float) -> tuple[tuple[int, int], float]:
    """The hull edge flush on the fence at a resting orientation, and the part's height.

    Computed from the rotated hull (the two lowest hull vertices), not from the model.
    """
    q = part.hull_points - part.com
    t = np.deg2rad(theta_deg)
    y = q[:, 0] * np.sin(t) + q[:, 1] * np.cos(t)
    height = float(y.max() - y.min())
    h = part.hull
    m = len(h)
    k = int(np.argmin(y))
    # the flush edge is (k, k+1) or (k-1, k), whichever neighbour is as low
    nxt, prv = (k + 1) % m, (k - 1) % m
    edge = (h[k], h[nxt]) if abs(y[nxt] - y[k]) <= abs(y[prv] - y[k]) else (h[prv], h[k])
    return edge, height


ErrorSpec = float | Sequence[float] | Callable[[int], float]


def _error(spec: ErrorSpec, k: int) -> float:
    if callable(spec):
        return float(spec(k))
    if isinstance(spec, int | float):
        return float(spec)
    return float(spec[k % len(spec)])


def _part_on_belt(parts: Sequence[Part] | Part, part: int | str) -> Part:
    """The part ``part`` (index or name) of ``parts``: the one a simulation runs."""
    plist = [parts] if isinstance(parts, Part) else list(parts)
    if isinstance(part, str):
        names = [p.name for p in plist]
        if part not in names:
            raise ValueError(f"part: {part!r} is not one of {names}")
        return plist[names.index(part)]
    return plist[part]


def simulate(
    plan: Plan,
    parts: Sequence[Part] | Part,
    curtain: Curtain,
    *,
    part: int | str = 0,
    theta0_deg: float,
    action_error_deg: ErrorSpec = 0.0,
    diameter_error_mm: ErrorSpec = 0.0,
) -> Trajectory:
    """Execute ``plan`` on the exact push-align mechanics from ``theta0_deg``.

    Parameters
    ----------
    plan : Plan
    parts : Part or sequence of Part
        The parts the plan was made for.
    curtain : Curtain
    part : int or str, keyword-only
        Which part is on the belt (index or name).
    theta0_deg : float, keyword-only
        Orientation before the first catch.
    action_error_deg : float, sequence of float or callable, keyword-only
        Error added to the k-th action (a constant, a cycled sequence, or ``f(k)``).
    diameter_error_mm : float, sequence of float or callable, keyword-only
        Error added to the k-th measured height before the curtain reads it (use
        values within the station's ``noise_mm``).

    Returns
    -------
    Trajectory

    Raises
    ------
    planning.orienting.plan.UnexpectedReading
        When a reading falls in no branch (the plan or the model is wrong).
    """
    from planning.mechanics.push import catch  # the exact mechanics (late: optional in tests)

    the = _part_on_belt(parts, part)
    sensorless = plan.mode == "sensorless"
    theta = float(theta0_deg)
    node: Node = plan.root
    steps: list[SimStep] = []
    for k in range(MAX_STEPS):
        rest = float(catch(the, theta))
        edge, height = resting_edge(the, rest)
        measured = height + _error(diameter_error_mm, k)
        reading = None if sensorless else int(curtain.reading(measured))
        branch = node.branch_for(reading)
        step = branch.then
        if isinstance(step, Goal):
            steps.append(SimStep(theta, rest, edge, height, reading, None, None))
            return Trajectory(the.name, tuple(steps), step, edge, rest)
        applied = step.action_deg + _error(action_error_deg, k)
        steps.append(SimStep(theta, rest, edge, height, reading, step.action_deg, applied))
        theta = rest + applied
        node = step.next
    raise RuntimeError(f"plan did not reach a goal within {MAX_STEPS} catches")


@dataclass(frozen=True, slots=True)
class ManyRuns:
    """Many simulated executions of one plan (see :func:`simulate_many`).

    Arrays have one entry per initial orientation; ``goals[k]`` is the goal run k ended
    at, ``final_edge[k]`` the hull edge it really rests on.
    """

    part: str
    theta0_deg: NDArray[np.float64]
    final_theta_deg: NDArray[np.float64]
    final_edge: NDArray[np.int64]
    actions: NDArray[np.int64]
    goals: tuple[Goal, ...]

    def reached(self, period_deg: float | None = None) -> NDArray[np.bool_]:
        """Per run: on the goal's part and goal edge (or a congruent edge)."""
        out = np.zeros(len(self.goals), dtype=bool)
        for k, g in enumerate(self.goals):
            if g.part != self.part:
                continue
            if (int(self.final_edge[k, 0]), int(self.final_edge[k, 1])) == g.edge:
                out[k] = True
            elif period_deg is not None:
                out[k] = congruent(float(self.final_theta_deg[k]), g.theta_deg, period_deg)
        return out


def _resting_edges(part: Part, theta_deg: NDArray[np.float64]) -> tuple[
    NDArray[np.int64], NDArray[np.float64]
]:
    """Vectorised :func:`resting_edge`: edges (N, 2) and heights (N,)."""
    q = part.hull_points - part.com
    t = np.deg2rad(theta_deg)[:, None]
    y = q[None, :, 0] * np.sin(t) + q[None, :, 1] * np.cos(t)
    height = y.max(axis=1) - y.min(axis=1)
    m = q.shape[0]
    rows = np.arange(len(theta_deg))
    k = np.argmin(y, axis=1)
    nxt, prv = (k + 1) % m, (k - 1) % m
    use_next = np.abs(y[rows, nxt] - y[rows, k]) <= np.abs(y[rows, prv] - y[rows, k])
    h = np.asarray(part.hull, dtype=np.int64)
    a = np.where(use_next, h[k], h[prv])
    b = np.where(use_next, h[nxt], h[k])
    return np.stack([a, b], axis=1), height


def simulate_many(
    plan: Plan,
    parts: Sequence[Part] | Part,
    curtain: Curtain,
    *,
    part: int | str = 0,
    theta0_deg: ArrayLike,
    action_error_deg: float = 0.0,
    diameter_error_mm: float = 0.0,
) -> ManyRuns:
    """:func:`simulate` for many initial orientations at once (vectorised).

    The same exact mechanics and curtain; every action gets the error
    ``action_error_deg`` and every measured height ``diameter_error_mm``.

    Raises
    ------
    planning.orienting.plan.UnexpectedReading
        When some run's reading falls in no branch.
    """
    from planning.mechanics.push import catch

    the = _part_on_belt(parts, part)
    th0 = np.asarray(theta0_deg, dtype=np.float64).ravel()
    n = th0.size
    final_theta = np.full(n, np.nan)
    final_edge = np.full((n, 2), -1, dtype=np.int64)
    actions = np.zeros(n, dtype=np.int64)
    goals: list[Goal | None] = [None] * n
    sensorless = plan.mode == "sensorless"

    def run(node: Node, idx: NDArray[np.int64], theta: NDArray[np.float64], depth: int) -> None:
        if depth > MAX_STEPS:
            raise RuntimeError(f"plan did not reach a goal within {MAX_STEPS} catches")
        rest = np.asarray(catch(the, theta), dtype=np.float64)
        edges, height = _resting_edges(the, rest)
        reading = curtain.reading(height + diameter_error_mm)
        left = np.ones(idx.size, dtype=bool)
        for b in node.branches:
            if b.reading is None or sensorless:
                sel = left.copy()
            else:
                sel = left & (reading >= b.reading[0]) & (reading <= b.reading[1])
            left &= ~sel
            if not sel.any():
                continue
            if isinstance(b.then, Goal):
                ii = idx[sel]
                final_theta[ii] = rest[sel]
                final_edge[ii] = edges[sel]
                actions[ii] = depth
                for i in ii.tolist():
                    goals[i] = b.then
            else:
                run(b.then.next, idx[sel], rest[sel] + b.then.action_deg + action_error_deg,
                    depth + 1)
        if left.any():
            raise UnexpectedReading(int(reading[left][0]), node)

    run(plan.root, np.arange(n, dtype=np.int64), th0, 0)
    done = tuple(g for g in goals if g is not None)
    assert len(done) == n
    return ManyRuns(the.name, th0, final_theta, final_edge, actions, done)


@dataclass(frozen=True, slots=True)
class ModelEvaluation:
    """What a plan does over every state of a model (see :func:`evaluate_on_model`)."""

    ok: bool
    problem: str
    worst_case_actions: int
    expected_actions: float


def _goal_state(model: OrientingModel, goal: Goal) -> int | None:
    for s, st in enumerate(model.states):
        if st.part == goal.part and st.edge == goal.edge:
            return s
    return None


def evaluate_on_model(
    plan: Plan, model: OrientingModel, *, sensorless: bool | None = None
) -> ModelEvaluation:
    """Walk ``plan`` over every state, reading and outcome of ``model``.

    A state at a node may produce any reading of its range (each equally likely for
    the expectation); every reading must fall in a branch. An action is looked up in
    the action ranges of each possible state (an action exactly on a range boundary
    counts both neighbouring outcomes; a nondeterministic range splits equally). A goal
    is reached when every possible state is the goal's part and in the goal state's
    symmetry class.

    Parameters
    ----------
    sensorless : bool, optional
        Ignore readings (default: from ``plan.mode``).
    """
    if sensorless is None:
        sensorless = plan.mode == "sensorless"
    n = len(model.states)
    per_part: dict[int, float] = {}
    for st in model.states:
        w = st.resting_range_deg[1] - st.resting_range_deg[0]
        per_part[st.part_index] = per_part.get(st.part_index, 0.0) + w
    start = {
        s: (st.resting_range_deg[1] - st.resting_range_deg[0])
        / per_part[st.part_index]
        / len(per_part)
        for s, st in enumerate(model.states)
    }
    problems: list[str] = []
    worst = 0
    expected = 0.0

    def label(s: int) -> str:
        st = model.states[s]
        return f"{st.part} ({st.edge[0]},{st.edge[1]})"

    def at_node(node: Node, belief: dict[int, float], depth: int, path: str) -> None:
        nonlocal worst, expected
        if depth > 4 * n + 8:
            problems.append(f"{path}: plan deeper than any useful plan (cycle?)")
            return
        for s in belief:
            lo, hi = (0, 0) if sensorless else model.states[s].reading
            for r in range(lo, hi + 1):
                if not any(
                    b.reading is None or b.reading[0] <= r <= b.reading[1] for b in node.branches
                ):
                    problems.append(f"{path}: reading {r} of {label(s)} falls in no branch")
        for bi, b in enumerate(node.branches):
            sub: dict[int, float] = {}
            for s, w in belief.items():
                if sensorless or b.reading is None:
                    sub[s] = w
                    continue
                lo, hi = model.states[s].reading
                r0, r1 = max(lo, b.reading[0]), min(hi, b.reading[1])
                if r0 <= r1:
                    sub[s] = w * (r1 - r0 + 1) / (hi - lo + 1)
            if not sub:
                continue  # a branch no state can reach (allowed, never taken)
            where = f"{path}.branches[{bi}]"
            step = b.then
            if isinstance(step, Goal):
                g = _goal_state(model, step)
                if g is None:
                    problems.append(f"{where}: goal {step.part} {step.edge} is not a stable state")
                    continue
                gs = model.states[g]
                bad = [
                    s
                    for s in sub
                    if model.states[s].part_index != gs.part_index
                    or model.states[s].symmetry_class != gs.symmetry_class
                ]
                if bad:
                    problems.append(
                        f"{where}: goal {step.part} {step.edge} but the part may be on "
                        + ", ".join(label(s) for s in bad)
                    )
                worst = max(worst, depth)
                expected += depth * sum(sub.values())
                continue
            a = step.action_deg
            nxt: dict[int, float] = {}
            items = list(sub.items())
            masks = model.outcome_masks_at([s for s, _ in items], a)
            for (s, w), om in zip(items, masks, strict=True):
                outs = [om.bit_length() - 1] if om and om & (om - 1) == 0 else mask_states(om)
                if not outs:
                    problems.append(f"{where}: action {a} outside every range of {label(s)}")
                    continue
                for t in outs:
                    nxt[t] = nxt.get(t, 0.0) + w / len(outs)
            at_node(step.next, nxt, depth + 1, f"{where}.then.next")

    at_node(plan.root, start, 0, "root")
    return ModelEvaluation(
        ok=not problems,
        problem="; ".join(problems[:3]),
        worst_case_actions=worst,
        expected_actions=expected,
    )


