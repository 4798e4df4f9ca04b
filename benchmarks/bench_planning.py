"""Planning time per algorithm: thesis-like parts and random n-gons, n = 3..200.

Run ``.venv/bin/python benchmarks/bench_planning.py`` (``make bench`` runs every
benchmark); it prints markdown tables for the README. Times are the best (minimum) wall time
of the planner itself (``plan_on_model``: the search and the plan tree, after the model
is built) over several repetitions, and separately the model build
(``build_model``). Random polygons are seeded, so the table is reproducible up to the
machine's noise. A third table plans near-regular n-gons with many stable states through
``plan_orienting`` (``planning_ms``, model building included); exact searches that hit
their budget (``max_nodes``) are reported as ``budget``.

Targets (issue 2): sensorless backchaining under 10 ms for n <= 200; optimal
sensor-based plans under 20 ms for parts with up to 12 stable edges.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np

from planning.errors import InvalidParameters, NoPlanExists, SearchBudgetExceeded
from planning.orienting.build import build_model
from planning.orienting.planner import plan_on_model, plan_orienting
from planning.orienting.sensor import Curtain
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=64, noise_mm=0.2)

THESIS_PARTS = {
    "rectangle 40x20": [[0, 0], [40, 0], [40, 20], [0, 20]],
    "isosceles right triangle": [[0, 0], [40, 0], [0, 40]],
    "right triangle 50x30": [[0, 0], [50, 0], [0, 30]],
    "octagon": [[0, 0], [30, -4], [46, 6], [52, 22], [44, 36], [24, 42], [6, 34], [-4, 16]],
    "bracket (nonconvex)": [[0, 0], [40, 0], [40, 10], [10, 10], [10, 30], [0, 30]],
    "trapezoid": [[0, 0], [60, 0], [45, 25], [10, 25]],
}

SENSOR = ("andor", "bottom-up", "greedy")
SENSORLESS = ("bfs", "backchain")
#: Exponential planners are skipped above this many stable states (they are exact
#: searches over sets of states; the polynomial ones run everywhere).
MAX_STATES = {"andor": 24, "bottom-up": 16, "bfs": 16, "greedy": 60, "backchain": 10_000}


def random_ngon(n: int, rng: np.random.Generator) -> Part:
    """A random convex n-gon: sorted random angles on a randomly stretched circle."""
    while True:
        ang = np.sort(rng.uniform(0.0, 2 * math.pi, n))
        if np.min(np.diff(np.r_[ang, ang[0] + 2 * math.pi])) < 1e-3:
            continue
        a, b = rng.uniform(20.0, 40.0, 2)
        pts = np.stack([a * np.cos(ang), b * np.sin(ang)], axis=1)
        try:
            part = make_part(f"ngon{n}", pts)
        except Exception:
            continue
        if len(part.hull) == n:
            return part


def timed(fn: Callable[[], object], reps: int) -> tuple[float, object]:
    out: object = None
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return min(times), out


def run_one(part: Part, algorithm: str, reps: int) -> str:
    sensorless = algorithm in SENSORLESS
    model = build_model([part], CURTAIN, sensorless=sensorless)
    try:
        ms, plan = timed(
            lambda: plan_on_model(model, sensorless=sensorless, algorithm=algorithm), reps
        )
    except NoPlanExists as exc:
        return f"no plan ({exc.reason[:40]}...)"
    except InvalidParameters as exc:
        return f"refused ({str(exc)[:30]}...)"
    except SearchBudgetExceeded as exc:
        return f"budget ({exc.nodes} sets)"
    return f"{ms:.2f} ({plan.worst_case_actions})"  # type: ignore[attr-defined]


def near_regular_ngon(n: int, rng: np.random.Generator) -> Part:
    """A near-regular n-gon with its com 0.5 mm off centre: about 0.8 n stable states
    with nearly equal diameters (the hard case for set searches)."""
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False) + rng.uniform(-0.05, 0.05, n) * (
        2 * math.pi / n
    )
    r = 30.0 + rng.uniform(-0.001, 0.001, n)
    return make_part(f"near-regular {n}-gon", np.stack([r * np.cos(ang), r * np.sin(ang)], 1),
                     com=[0.5, 0.0])


def run_total(part: Part, algorithm: str, reps: int) -> str:
    """``planning_ms`` of :func:`plan_orienting`: model building included."""
    best = math.inf
    plan = None
    for _ in range(reps):
        try:
            plan = plan_orienting([part], CURTAIN, algorithm=algorithm)
        except NoPlanExists as exc:
            return f"no plan ({exc.reason[:40]}...)"
        except SearchBudgetExceeded as exc:
            return f"budget ({exc.nodes} sets)"
        best = min(best, plan.planning_ms)
    assert plan is not None
    return f"{best:.2f} ({plan.worst_case_actions})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1996)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)

    algos = SENSOR + SENSORLESS
    print("### Planning time, thesis-like parts\n")
    print(f"ms (best of {args.reps}; the machine is shared), worst-case actions in parentheses\n")
    print("| part | stable states | build ms | " + " | ".join(algos) + " |")
    print("|---|---|---|" + "---|" * len(algos))
    for name, verts in THESIS_PARTS.items():
        part = make_part(name, verts)
        bms, model = timed(lambda part=part: build_model([part], CURTAIN), args.reps)
        cells = [run_one(part, a, args.reps) for a in algos]
        print(f"| {name} | {len(model.states)} | {bms:.2f} | " + " | ".join(cells) + " |")  # type: ignore[attr-defined]

    print("\n### Planning time, random convex n-gons\n")
    print("| n | stable states | build ms | " + " | ".join(algos) + " |")
    print("|---|---|---|" + "---|" * len(algos))
    for n in (3, 4, 5, 6, 8, 10, 12, 16, 20, 30, 50, 100, 150, 200):
        part = random_ngon(n, rng)
        bms, model = timed(lambda part=part: build_model([part], CURTAIN), args.reps)
        k = len(model.states)  # type: ignore[attr-defined]
        cells = []
        for a in algos:
            if k > MAX_STATES[a]:
                cells.append("skipped")
            else:
                cells.append(run_one(part, a, args.reps))
        print(f"| {n} | {k} | {bms:.2f} | " + " | ".join(cells) + " |")

    print("\n### Many stable states: near-regular n-gons, planning_ms with model building\n")
    print("ms (best of reps), worst-case actions in parentheses; `budget`: the exact search "
          "stopped at max_nodes (SearchBudgetExceeded) after the given state sets\n")
    heavy = ("backchain", "greedy", "andor", "bfs")
    print("| n | stable states | " + " | ".join(heavy) + " |")
    print("|---|---|" + "---|" * len(heavy))
    for n in (20, 50, 100, 150, 200):
        part = near_regular_ngon(n, np.random.default_rng(n))
        k = len(build_model([part], CURTAIN).states)
        cells = [run_total(part, a, args.reps if a == "backchain" else 1) for a in heavy]
        print(f"| {n} | {k} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
