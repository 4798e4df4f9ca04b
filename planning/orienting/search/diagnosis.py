"""Why there is no plan: unrecognisable parts (Lemma 5.7, Theorem 5.8) and the
smallest obstruction a search finds.

* :func:`refuse_unrecognisable`: several parts that no plan can tell apart, refused
  before any search: a sensorless plan never recognises parts; two parts with the same
  push-diameter function cannot be recognised (Lemma 5.7); nor can parts whose stable
  states all give one reading (Theorem 5.8 needs more than one distinct diameter).
* :func:`diagnose`: one actionable line for a problem the search found no plan for: a
  state that cannot reach its goal edge, or a pair of states no plan tells apart, and
  whether narrower action ranges would help.
"""

from __future__ import annotations

from planning.errors import NotRecognizable, SearchBudgetExceeded
from planning.orienting.model import OrientingModel
from planning.orienting.search.graph import explore_layered
from planning.orienting.search.problem import SearchProblem

__all__ = ["diagnose", "refuse_unrecognisable"]


def refuse_unrecognisable(problem: SearchProblem) -> None:
    """Raise :class:`~planning.errors.NotRecognizable` when no plan can recognise the
    parts of ``problem`` (several parts without the curtain, Lemma 5.7, Theorem 5.8)."""
    m = problem.model
    if len(m.parts) < 2:
        return
    names = ", ".join(p.name for p in m.parts)
    if problem.sensorless:
        raise NotRecognizable(
            f"a sensorless plan cannot tell parts apart ({names}); plan with the curtain"
        )
    # Lemma 5.7 / Theorem 5.8 on the model itself (the same tests as
    # planning.orienting.build.check_recognizable, which reads the parts' mechanics instead; on a
    # model built by build_model the two agree, and this one also serves hand-made models).
    for a in range(len(m.parts)):
        for b in range(a + 1, len(m.parts)):
            if _same_push_diameter(m, a, b):
                raise NotRecognizable(
                    f"parts {m.parts[a].name!r} and {m.parts[b].name!r} have the same "
                    "push-diameter function and cannot be recognised (Lemma 5.7)"
                )
    readings = {st.reading for st in m.states}
    if len(readings) == 1:
        raise NotRecognizable(
            f"every stable state of {names} gives the same curtain reading "
            f"{next(iter(readings))}: the parts cannot be recognised (Theorem 5.8 needs more "
            "than one distinct diameter)"
        )


def _same_push_diameter(m: OrientingModel, a: int, b: int) -> bool:
    sa = sorted((st for st in m.states if st.part_index == a), key=lambda s: s.theta_deg)
    sb = sorted((st for st in m.states if st.part_index == b), key=lambda s: s.theta_deg)
    if len(sa) != len(sb):
        return False
    n = len(sa)
    tol = 1e-6

    def ang(x: float) -> float:
        return (x + 180.0) % 360.0 - 180.0

    for k in range(n):
        shift = sb[k].theta_deg - sa[0].theta_deg
        ok = True
        for i in range(n):
            x, y = sa[i], sb[(i + k) % n]
            if (
                abs(ang(y.theta_deg - x.theta_deg - shift)) > tol
                or abs(ang(y.resting_range_deg[0] - x.resting_range_deg[0] - shift)) > tol
                or abs(ang(y.resting_range_deg[1] - x.resting_range_deg[1] - shift)) > tol
                or x.reading != y.reading
            ):
                ok = False
                break
        if ok:
            return True
    return False


def _solvable(problem: SearchProblem, mask: int) -> bool:
    _, value, solved = explore_layered(problem, [mask])
    return solved and mask in value


def _pair_text(problem: SearchProblem, s: int, t: int) -> str:
    a, b = problem.model.states[s], problem.model.states[t]
    if a.part_index == b.part_index:
        return (
            f"edges ({a.edge[0]},{a.edge[1]}) and ({b.edge[0]},{b.edge[1]})"
            + (f" of part {a.part!r}" if len(problem.model.parts) > 1 else "")
        )
    return (
        f"edge ({a.edge[0]},{a.edge[1]}) of part {a.part!r} and edge "
        f"({b.edge[0]},{b.edge[1]}) of part {b.part!r}"
    )


def diagnose(problem: SearchProblem) -> str:
    """One actionable line saying why no plan exists for ``problem``.

    Looks for the smallest obstruction: a state that cannot reach the goal edge, or a
    pair of states no plan can tell apart, and whether narrower action ranges (a smaller
    ``min_action_range_deg``) would help.
    """
    width = problem.min_width_deg
    assert width is not None
    # The diagnosis gets a budget of its own (the search that failed may have used all
    # of the problem's); when it runs out, the reason is the general one.
    problem.spent[0] = 0
    try:
        return _diagnose(problem)
    except SearchBudgetExceeded:
        states = ", ".join(problem.labels(problem.all_mask))
        return f"no plan with action ranges of at least {width:g} deg orients the states {states}"


def _diagnose(problem: SearchProblem) -> str:
    m = problem.model
    width = problem.min_width_deg
    assert width is not None
    loose = SearchProblem(
        m,
        sensorless=problem.sensorless,
        goal=problem.goal,
        min_width_deg=1e-9,
        max_action_deg=problem.max_action_deg,
        max_nodes=problem.max_nodes,
        spent=problem.spent,
        max_seconds=problem.max_seconds,
        max_memory_mb=problem.max_memory_mb,
        deadline=problem.deadline,
    )
    n = len(m.states)
    if problem.goal == "edge":
        for s in range(n):
            if not _solvable(problem, 1 << s):
                st = m.states[s]
                g = m.parts[st.part_index].goal_edge
                assert g is not None
                hint = (
                    f"; narrower ranges would do: lower [planner] min_action_range_deg "
                    f"below {width:g}"
                    if _solvable(loose, 1 << s)
                    else ""
                )
                return (
                    f"no action range of at least {width:g} deg leads from edge "
                    f"({st.edge[0]},{st.edge[1]}) of part {st.part!r} to its goal edge "
                    f"({g[0]},{g[1]}){hint}"
                )
    for s in range(n):
        for t in range(s + 1, n):
            if problem.terminal((1 << s) | (1 << t)):
                continue
            if not problem.sensorless and not m.indistinguishable(s, t):
                continue
            if _solvable(problem, (1 << s) | (1 << t)):
                continue
            what = _pair_text(problem, s, t)
            if _solvable(loose, (1 << s) | (1 << t)):
                return (
                    f"no action range of at least {width:g} deg separates {what}; lower "
                    f"[planner] min_action_range_deg to plan with narrower ranges"
                )
            if m.states[s].part_index != m.states[t].part_index:
                return (
                    f"parts {m.states[s].part!r} and {m.states[t].part!r} cannot be told "
                    f"apart: {what} give the same readings after every action"
                )
            return (
                f"no plan tells {what} apart: they give the same readings after every action "
                "(change the curtain's pitch or noise, or the part)"
            )
    states = ", ".join(problem.labels(problem.all_mask))
    return (
        f"no plan with action ranges of at least {width:g} deg orients the states {states}"
        + ("" if _solvable(loose, problem.all_mask)
           else " (no plan exists even with narrower ranges)")
    )
