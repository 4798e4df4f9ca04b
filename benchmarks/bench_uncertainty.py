"""Benchmark planning with shape uncertainty (thesis ch. 6; not a test: prints tables).

Usage::

    .venv/bin/python benchmarks/bench_uncertainty.py [--repeat N] [--max-s S]

1. **Planning time** for the toleranced test parts: building the class's model
   (assumption checks, symmetry search, effects, stability, qualitative shapes, action
   ranges) and planning on it (AND/OR with the curtain, breadth-first sensorless), in ms,
   median of ``--repeat`` runs. The thesis's Lisp planners took 0.19-1.87 s on a Sparc ELC
   (§6.8).
2. **Sharper ranges** (issue item 7): the largest ``vertex_mm`` with a plan (``com_mm``
   0.1 mm, bisection to 0.005 mm) with the independence assumption and with the §6.6
   joint bounds.
3. **Conservatism**: per state, the degrees of actions that may have several outcomes,
   predicted (sharpened and independence) against those seen on sampled instances.
4. **Shape tracking** (§6.10, sharper): the largest ``vertex_mm`` with a plan when the
   planner keeps each instance's qualitative shape, against the composite ranges.
5. **Qualitative shapes** (§6.10): a 24-gon whose first wedges are made marginal so that
   ``s`` edges are sometimes stable; the cost of enumerating the ``2**s`` shapes and of
   the composite action ranges as ``s`` grows.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planning.orienting.planner import plan_on_model
from planning.orienting.sensor import Curtain
from planning.orienting.uncertainty import build_toleranced_model
from planning.orienting.uncertainty.actions import (
    RestingLimits,
    action_ranges_from_possible,
    possible_ranges,
)
from planning.orienting.uncertainty.analysis import largest_vertex_mm
from planning.orienting.uncertainty.effects import class_effects
from planning.orienting.uncertainty.qualitative import qualitative_shapes
from planning.orienting.uncertainty.stability import Stability, stability_regions
from planning.orienting.uncertainty.tolerance import make_tolerance_model
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=1.0, first_beam_mm=0.5, beams=80, noise_mm=0.2)

ISO = make_part("iso", [[0, 0], [22.63, 0], [11.315, 11.315]], goal_edge=[0, 1])
TRI63 = make_part("tri63", [[0, 0], [63.2, 0], [40, 30]], goal_edge=[0, 1])
SKEW = make_part("skew", [[0, 0], [30, 0], [2.0, 7.5]], goal_edge=[0, 1])
QUAD = make_part("quad", [[6.45, 1.57], [0.47, 7.05], [-4.98, 3.12], [5.79, -5.7]])
PENTA = make_part("penta", [[0, 0], [-6, 12], [8, 20], [22, 13], [18, 0]], goal_edge=[0, 4])

CASES: list[tuple[Part, float, float]] = [
    (ISO, 0.1, 0.1),
    (ISO, 0.4, 0.4),
    (TRI63, 1.0, 1.0),
    (TRI63, 2.0, 2.0),
    (QUAD, 0.5, 0.5),
    (SKEW, 1.0, 1.0),
    (PENTA, 0.5, 0.3),
]


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def _plan_cell(model: object, sensorless: bool, repeat: int) -> str:
    try:
        plan = plan_on_model(
            model,
            sensorless=sensorless,  # type: ignore[arg-type]
            algorithm="bfs" if sensorless else "andor",
        )
    except Exception as exc:
        return f"no plan ({type(exc).__name__})"
    ms = _median_ms(
        lambda: plan_on_model(
            model,
            sensorless=sensorless,  # type: ignore[arg-type]
            algorithm="bfs" if sensorless else "andor",
        ),
        repeat,
    )
    return f"{ms:.2f} ({plan.worst_case_actions})"


def planning_times(repeat: int) -> None:
    print("## Planning with shape uncertainty (ms, median; worst-case actions)\n")
    print(
        "| part | vertex_mm | com_mm | states | shapes | nondet. ranges | build | "
        "andor | bfs sensorless |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for part, rv, rc in CASES:
        tmod = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
        build = _median_ms(
            lambda part=part, rv=rv, rc=rc: build_toleranced_model(
                part, CURTAIN, vertex_mm=rv, com_mm=rc
            ),
            repeat,
        )
        nondet = sum(len(r.outcome) > 1 for rs in tmod.model.action_ranges for r in rs)
        print(
            f"| {part.name} | {rv:g} | {rc:g} | {len(tmod.model.states)} | "
            f"{len(tmod.shapes)} | {nondet} | {build:.2f} | "
            f"{_plan_cell(tmod.model, False, repeat)} | {_plan_cell(tmod.model, True, repeat)} |"
        )
    print()


def sharper_limits() -> None:
    print("## Largest vertex_mm with a plan (com_mm 0.1): independence vs joint bounds\n")
    print("| part | mode | independence | sharpened | gain |")
    print("|---|---|---|---|---|")
    for part in (ISO, TRI63, QUAD, PENTA):
        for sensorless in (False, True):
            a = largest_vertex_mm(part, CURTAIN, com_mm=0.1, sensorless=sensorless, sharpen=False)
            b = largest_vertex_mm(part, CURTAIN, com_mm=0.1, sensorless=sensorless, sharpen=True)
            gain = (b.radius_mm / a.radius_mm - 1.0) * 100.0 if a.radius_mm > 0 else math.inf
            mode = "sensorless" if sensorless else "sensor"
            print(
                f"| {part.name} | {mode} | {a.radius_mm:.3f} | {b.radius_mm:.3f} | {gain:+.0f} % |"
            )
    print()


def conservatism(instances: int) -> None:
    """Predicted vs observed nondeterminism: degrees of actions with several outcomes."""
    import numpy as np

    from planning.mechanics.push import push_align
    from planning.orienting.uncertainty.tolerance import sample_instances

    print(
        f"## How conservative: nondeterministic action degrees per state, "
        f"predicted vs seen on {instances} sampled instances\n"
    )
    print("| part | vertex_mm | observed | sharpened | independence |")
    print("|---|---|---|---|---|")
    alphas = np.linspace(-179.95, 179.95, 3600)
    for part, rv, rc in CASES:
        sharp = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc)
        plain = build_toleranced_model(part, CURTAIN, vertex_mm=rv, com_mm=rc, sharpen=False)
        index = {st.edge: k for k, st in enumerate(sharp.model.states)}
        n = len(index)
        seen = [np.zeros((len(alphas), n), dtype=bool) for _ in range(n)]
        v, c = sample_instances(
            part, rv, rc, instances, rng=np.random.default_rng(3), boundary_fraction=0.5
        )
        for k in range(instances):
            inst = make_part(part.name, v[k], com=c[k])
            pa = push_align(inst)
            edges = pa.edges
            for s_i, e in enumerate(edges):
                out = pa.state_of(pa.theta_deg[s_i] + alphas)
                seen[index[e]][np.arange(len(alphas)), [index[edges[o]] for o in out]] = True
        step = alphas[1] - alphas[0]
        observed = sum(float((x.sum(axis=1) > 1).sum()) * step for x in seen) / n

        def predicted(model: object, n: int = n) -> float:
            rs = model.action_ranges  # type: ignore[attr-defined]
            return sum(r.width_deg for per in rs for r in per if len(r.outcome) > 1) / n

        print(
            f"| {part.name} | {rv:g} | {observed:.1f} | {predicted(sharp.model):.1f} | "
            f"{predicted(plain.model):.1f} |"
        )
    print()


def tracked_limits() -> None:
    """Largest vertex_mm (com_mm 0.1) with composite ranges vs shape tracking (§6.10)."""
    from planning.errors import PlanningError
    from planning.orienting.uncertainty import plan_orienting_uncertain

    def ok(part: Part, r: float, track: bool, sensorless: bool) -> bool:
        try:
            plan_orienting_uncertain(
                part, CURTAIN, tolerances=[(r, 0.1)], sensorless=sensorless, track_shapes=track
            )
        except PlanningError:
            return False
        return True

    print(
        "## Qualitative shapes: composite ranges vs shape tracking "
        "(largest vertex_mm, com_mm 0.1)\n"
    )
    print("| part | mode | composite | shape-tracked |")
    print("|---|---|---|---|")
    for part in (QUAD, SKEW):
        for sensorless in (False, True):
            cells = []
            for track in (False, True):
                lo, hi = 0.0, 3.0
                if not ok(part, lo, track, sensorless):
                    cells.append("none")
                    continue
                while hi - lo > 0.01:
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if ok(part, mid, track, sensorless) else (lo, mid)
                cells.append(f"{lo:.3f}")
            mode = "sensorless" if sensorless else "sensor"
            print(f"| {part.name} | {mode} | {cells[0]} | {cells[1]} |")
    print()


def _wedge_part(marginal: int, n: int = 24, r_out: float = 30.0) -> Part:
    """A 24-gon of alternating radii; the first ``marginal`` inner vertices are shallow."""
    w = 2.0 * math.pi / n
    pts = []
    for k in range(n):
        r = r_out if k % 2 == 0 else r_out * math.cos(w) + (0.1 if k // 2 < marginal else 0.3)
        pts.append([r * math.cos(k * w), r * math.sin(k * w)])
    return make_part(f"wedge{marginal}", pts, com=[0.05, 0.03])


def qualitative_cost(max_s: int) -> None:
    print(
        "## Qualitative shapes as sometimes-stable edges grow "
        "(24-gon, vertex_mm 0.05, com_mm 0.05)\n"
    )
    print("| sometimes-stable s | shapes | enumerate (ms) | composite action ranges (ms) |")
    print("|---|---|---|---|")
    for marginal in range(0, max_s // 2 + 1):
        part = _wedge_part(marginal)
        tm = make_tolerance_model(part, vertex_mm=0.05, com_mm=0.05)
        fx = class_effects(tm)
        t = time.perf_counter()
        stab = stability_regions(fx)
        shapes = qualitative_shapes(stab, max_shapes=1 << 20)
        t_enum = (time.perf_counter() - t) * 1e3
        s = sum(1 for x in stab if x.stability is Stability.SOMETIMES)
        edges = [x.hull_index for x in stab if x.stability is not Stability.NEVER]
        index = {k: i for i, k in enumerate(edges)}
        lim = RestingLimits(fx, True)
        t = time.perf_counter()
        for k in edges:
            action_ranges_from_possible(possible_ranges(fx, shapes, k, limits=lim), index)
        t_act = (time.perf_counter() - t) * 1e3
        print(f"| {s} | {len(shapes)} | {t_enum:.1f} | {t_act:.1f} |")
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--instances", type=int, default=300, help="instances for the conservatism")
    ap.add_argument(
        "--max-s", type=int, default=10, help="largest number of sometimes-stable edges"
    )
    args = ap.parse_args()
    planning_times(args.repeat)
    sharper_limits()
    conservatism(args.instances)
    tracked_limits()
    qualitative_cost(args.max_s)


if __name__ == "__main__":
    main()
