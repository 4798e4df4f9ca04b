"""How much tolerance a part can take (thesis §6.11 future work) and a designer's report.

:func:`largest_vertex_mm` bisects on ``vertex_mm`` (at a fixed ``com_mm``, or with the
App. C estimate recomputed at every step) for the largest value at which the planner
still finds a plan for the whole class. The search interval ends at the largest
``vertex_mm`` the §6.1 model accepts (:func:`model_limit_vertex_mm`, itself a
bisection: every assumption check is monotone in the radius).

Monotonicity: every bound of the toleranced model grows with ``vertex_mm`` (orientation,
diameter and limit ranges, the sometimes-stable set), so outcome sets and reading ranges
only grow and a plan for a larger tolerance is a plan for a smaller one. The one
exception is the minimum action-range width: a representative action of the larger
model may sit in a narrower range of the smaller one. Bisection therefore returns a
value with a plan and a value above it without one (``failed_mm``), both checked, not a
proof that no plan exists anywhere above the former.

:func:`tolerance_report` gathers what ``celld analyze`` prints for a toleranced part:
the edge classification, the reading ranges, the plan at the given tolerances checked
on sampled instances (:mod:`planning.orienting.uncertainty.verify`), and the tolerance limit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from planning.errors import NoPlanExists, PlanningError, ToleranceModelInvalid
from planning.orienting.model import ACTION_MAX_DEG
from planning.orienting.sensor import Curtain
from planning.orienting.uncertainty.build import TolerancedModel, build_toleranced_model
from planning.orienting.uncertainty.planner import plan_toleranced_model
from planning.orienting.uncertainty.tolerance import make_tolerance_model
from planning.orienting.uncertainty.verify import InstanceCheck, verify_on_instances
from planning.part import Part

__all__ = [
    "ToleranceLimit",
    "ToleranceReport",
    "largest_com_mm",
    "largest_vertex_mm",
    "model_limit_vertex_mm",
    "tolerance_report",
]


@dataclass(frozen=True, slots=True)
class ToleranceLimit:
    """Result of :func:`largest_vertex_mm`.

    Attributes
    ----------
    which : {"vertex_mm", "com_mm"}
        The radius that was varied.
    radius_mm : float
        Largest tested value with a plan (0.0 when even the nominal part has none).
    failed_mm : float or None
        Smallest tested value above it without a plan; None when the model's own limit
        still had a plan.
    model_limit_mm : float
        Largest ``vertex_mm`` the §6.1 model accepts at this ``com_mm``.
    reason : str
        Why there is no plan at ``failed_mm`` (empty when there is no such value).
    worst_case_actions : int or None
        Of the plan at ``vertex_mm``.
    evaluations : int
        Models built and planned.
    """

    which: str
    radius_mm: float
    failed_mm: float | None
    model_limit_mm: float
    reason: str
    worst_case_actions: int | None
    evaluations: int


def model_limit_vertex_mm(
    part: Part, *, com_mm: float | None, tol_mm: float = 1e-3, samples: int = 2_000
) -> float:
    """Largest ``vertex_mm`` for which :func:`make_tolerance_model` accepts the class."""
    return _model_limit_mm(part, lambda r: (r, com_mm), tol_mm=tol_mm, samples=samples)


def _model_limit_mm(
    part: Part,
    radii: Callable[[float], tuple[float, float | None]],
    *,
    tol_mm: float = 1e-3,
    samples: int = 2_000,
) -> float:
    """Largest radius r for which :func:`make_tolerance_model` accepts the class with
    ``(vertex_mm, com_mm) = radii(r)``, by bisection to ``tol_mm`` (every assumption
    check is monotone in the radius)."""

    def ok(r: float) -> bool:
        vertex_mm, com_mm = radii(r)
        try:
            make_tolerance_model(part, vertex_mm=vertex_mm, com_mm=com_mm, samples=samples)
        except ToleranceModelInvalid:
            return False
        return True

    if not ok(0.0):
        return 0.0
    lo, hi = 0.0, max(part.size_mm, 1e-3)
    while ok(hi):  # pragma: no cover - the size is always past the limit
        lo, hi = hi, 2.0 * hi
    while hi - lo > tol_mm:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def largest_vertex_mm(
    part: Part,
    curtain: Curtain,
    *,
    com_mm: float | None,
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    min_action_range_deg: float = 5.0,
    sharpen: bool = True,
    tol_mm: float = 0.005,
    samples: int = 20_000,
    max_action_deg: float = ACTION_MAX_DEG,
) -> ToleranceLimit:
    """Largest vertex tolerance with a plan for the whole class, by bisection.

    Parameters
    ----------
    part : Part
    curtain : Curtain
    com_mm : float or None, keyword-only
        Fixed centre-of-mass radius; None re-estimates it (App. C) at each step.
    sensorless, algorithm, goal, min_action_range_deg : keyword-only
        As for :func:`planning.orienting.uncertainty.planner.plan_toleranced_model` (default
        algorithm ``andor`` or ``bfs``: complete on the model; shape tracking included).
    sharpen : bool, keyword-only
        Use the §6.6 joint bounds (True) or the independence assumption (False).
    tol_mm : float, keyword-only
        Bisection stops when the bracket is narrower.
    samples : int, keyword-only
        App. C samples per step when ``com_mm`` is None.
    max_action_deg : float, keyword-only
        Largest rotation the station's fence executes (``[fence].max_action_deg``):
        every plan tried stays inside it.
    """
    limit = model_limit_vertex_mm(part, com_mm=com_mm, samples=min(samples, 2_000))
    return _bisect(
        "vertex_mm",
        lambda r: (r, com_mm),
        limit,
        part,
        curtain,
        sensorless=sensorless,
        algorithm=algorithm,
        goal=goal,
        min_action_range_deg=min_action_range_deg,
        sharpen=sharpen,
        tol_mm=tol_mm,
        samples=samples,
        max_action_deg=max_action_deg,
    )


def largest_com_mm(
    part: Part,
    curtain: Curtain,
    *,
    vertex_mm: float = 0.0,
    sensorless: bool = False,
    algorithm: str | None = None,
    goal: str = "any",
    min_action_range_deg: float = 5.0,
    sharpen: bool = True,
    tol_mm: float = 0.005,
    max_action_deg: float = ACTION_MAX_DEG,
) -> ToleranceLimit:
    """Largest centre-of-mass tolerance with a plan at a fixed ``vertex_mm`` (§6.11).

    With ``vertex_mm = 0`` this is the thesis's bound on the centre-of-mass radius alone.
    Parameters as for :func:`largest_vertex_mm`.
    """
    limit = _model_limit_mm(part, lambda r: (vertex_mm, r))
    return _bisect(
        "com_mm",
        lambda r: (vertex_mm, r),
        limit,
        part,
        curtain,
        sensorless=sensorless,
        algorithm=algorithm,
        goal=goal,
        min_action_range_deg=min_action_range_deg,
        sharpen=sharpen,
        tol_mm=tol_mm,
        samples=2_000,
        max_action_deg=max_action_deg,
    )


def _bisect(
    which: str,
    radii: Callable[[float], tuple[float, float | None]],
    limit: float,
    part: Part,
    curtain: Curtain,
    *,
    sensorless: bool,
    algorithm: str | None,
    goal: str,
    min_action_range_deg: float,
    sharpen: bool,
    tol_mm: float,
    samples: int,
    max_action_deg: float,
) -> ToleranceLimit:
    """Bisect on one radius in [0, limit]; ``radii(r)`` gives (vertex_mm, com_mm)."""
    algo = algorithm or ("bfs" if sensorless else "andor")
    evals = 0

    def attempt(r: float) -> tuple[int | None, str]:
        nonlocal evals
        evals += 1
        vertex_mm, com_mm = radii(r)
        try:
            tmod = build_toleranced_model(
                part,
                curtain,
                vertex_mm=vertex_mm,
                com_mm=com_mm,
                com_samples=samples,
                min_action_range_deg=min_action_range_deg,
                sharpen=sharpen,
            )
            plan = plan_toleranced_model(tmod, sensorless=sensorless, algorithm=algo, goal=goal,
                                         max_action_deg=max_action_deg)
        except NoPlanExists as exc:
            return None, exc.reason
        except ToleranceModelInvalid as exc:
            return None, str(exc)
        return plan.worst_case_actions, ""

    top, why = attempt(limit)
    if top is not None:
        return ToleranceLimit(which, limit, None, limit, "", top, evals)
    base, base_why = attempt(0.0)
    if base is None:
        return ToleranceLimit(which, 0.0, 0.0, limit, base_why, None, evals)
    lo, hi, lo_len, hi_why = 0.0, limit, base, why
    while hi - lo > tol_mm:
        mid = 0.5 * (lo + hi)
        n, reason = attempt(mid)
        if n is not None:
            lo, lo_len = mid, n
        else:
            hi, hi_why = mid, reason
    return ToleranceLimit(which, lo, hi, limit, hi_why, lo_len, evals)


@dataclass(frozen=True, slots=True)
class ToleranceReport:
    """What ``celld analyze`` shows for a toleranced part (see :func:`tolerance_report`)."""

    model: TolerancedModel
    limit: ToleranceLimit | None
    plan_actions: int | None = None
    plan_reason: str = ""
    check: InstanceCheck | None = None

    def render(self) -> str:
        """A plain-text report a designer can read."""
        tm = self.model.tolerance
        lines = [
            f"part {tm.part.name}: vertex_mm {tm.vertex_mm:g}, com_mm {tm.com_mm:.4g}"
            + (" (estimated, App. C)" if tm.com_estimate is not None else ""),
            f"qualitative shapes: {len(self.model.shapes)}; "
            f"{'sharpened' if self.model.sharpened else 'independence-assumption'} ranges",
            "",
            "edge        class              nominal  theta range (deg)     diameter (mm)"
            "       reading",
        ]
        by_edge = {ts.edge: ts for ts in self.model.states}
        for es in self.model.stability:
            ts = by_edge.get(es.edge)
            nominal = "stable" if es.nominal_stable else "unstable"
            if ts is None:
                lines.append(f"{es.edge!s:11} {es.stability.value:18} {nominal:8}")
                continue
            lo, hi = ts.theta_range_deg
            d_lo, d_hi = ts.diameter_range_mm
            r_lo, r_hi = ts.reading
            lines.append(
                f"{es.edge!s:11} {es.stability.value:18} {nominal:8} "
                f"{lo:8.2f} .. {hi:8.2f}   {d_lo:8.3f} .. {d_hi:8.3f}   {r_lo}..{r_hi}"
            )
        nondet = sum(len(r.outcome) > 1 for rs in self.model.model.action_ranges for r in rs)
        lines.append(f"\nnondeterministic action ranges: {nondet}")
        if self.plan_actions is not None:
            lines.append(f"plan at these tolerances: worst case {self.plan_actions} actions")
        elif self.plan_reason:
            lines.append(f"no plan at these tolerances: {self.plan_reason}")
        if self.check is not None:
            c = self.check
            lines.append(
                f"executed on {c.instances} sampled instances x {c.runs // max(c.instances, 1)} "
                f"orientations: {c.runs - c.failures}/{c.runs} on the goal edge"
                + (f"; first failure: {c.first_failure}" if c.failures else "")
            )
        if self.limit is not None:
            lim = self.limit
            lines.append(
                f"largest vertex_mm with a plan: {lim.radius_mm:.4g} mm "
                f"(model accepts up to {lim.model_limit_mm:.4g} mm)"
            )
            if lim.failed_mm is not None:
                lines.append(f"no plan at {lim.failed_mm:.4g} mm: {lim.reason}")
        return "\n".join(lines)


def tolerance_report(
    part: Part,
    curtain: Curtain,
    *,
    vertex_mm: float,
    com_mm: float | None,
    sensorless: bool = False,
    goal: str = "any",
    min_action_range_deg: float = 5.0,
    with_limit: bool = True,
    check_instances: int = 100,
    max_action_deg: float = ACTION_MAX_DEG,
) -> ToleranceReport:
    """Classification, reading ranges and tolerance limit of a toleranced part.

    The class plan and every plan of the limit search stay inside ``max_action_deg``
    (the station's ``[fence].max_action_deg``).

    Raises
    ------
    ToleranceModelInvalid, SymmetricClass
        The class itself cannot be modelled or oriented.
    """
    tmod = build_toleranced_model(
        part,
        curtain,
        vertex_mm=vertex_mm,
        com_mm=com_mm,
        min_action_range_deg=min_action_range_deg,
    )
    plan_actions: int | None = None
    plan_reason = ""
    check: InstanceCheck | None = None
    try:
        plan = plan_toleranced_model(tmod, sensorless=sensorless, goal=goal,
                                     max_action_deg=max_action_deg)
    except NoPlanExists as exc:
        plan_reason = exc.reason
    else:
        plan_actions = plan.worst_case_actions
        if check_instances > 0:
            check = verify_on_instances(plan, tmod.tolerance, curtain, instances=check_instances)
    limit = None
    if with_limit:
        try:
            limit = largest_vertex_mm(
                part,
                curtain,
                com_mm=com_mm,
                sensorless=sensorless,
                goal=goal,
                min_action_range_deg=min_action_range_deg,
                max_action_deg=max_action_deg,
            )
        except PlanningError:  # the class itself was modelled above; keep the report
            limit = None
    return ToleranceReport(tmod, limit, plan_actions, plan_reason, check)
