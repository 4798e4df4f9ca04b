"""1JOC transfer plans (``celld.1joc-plan/1``, thesis ch. 3) run in the twin, trial by trial.

Each trial builds a fresh :class:`~drivers.twin.plant.TwinPlant` (seeded ``seed + k``: the
twin's only randomness is the belt friction's spread from one support to the next,
``[twin].friction_spread``; with 0 every trial is the same physics) and runs the plan with
the one 1JOC executor, :func:`drivers.onejoc.run_onejoc_plan`: the part is put on the
start edge at the start radius, every jog and turn is a fence motion, every landing the
twin's settle rule. A trial reports where the part ends: its edge and its contact radius
(pivot to vertex i along the fence), and the radius error against the plan's goal.

Failure kinds: ``wrong-edge`` (the plan ran, the part ends on another edge), ``lost``
(it left the fence or the belt), ``no-settle`` (a landing did not settle).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from drivers.onejoc import OneJocRun, run_onejoc_plan
from drivers.twin.plant import TwinPlant
from drivers.twin.station import TwinStation
from planning.part import Part

__all__ = ["OneJocTrial", "OneJocTrials", "run_onejoc_trials"]


@dataclass(frozen=True, slots=True)
class OneJocTrial:
    """One run of a 1JOC plan in the twin.

    Attributes
    ----------
    index, seed : int
    edge : (int, int) or None
        The edge the part ends on (None when it was lost or did not settle).
    r_mm : float
        Its final contact radius (nan when not resting).
    r_error_mm : float
        ``r_mm`` minus the plan's goal radius (nan when not on the goal edge).
    after_step : tuple of ((int, int) or None, float)
        Edge and radius after each step that completed.
    failure : str or None
    sim_s, wall_s : float
    """

    index: int
    seed: int
    edge: tuple[int, int] | None
    r_mm: float
    r_error_mm: float
    after_step: tuple[tuple[tuple[int, int] | None, float], ...]
    failure: str | None
    sim_s: float
    wall_s: float

    @property
    def ok(self) -> bool:
        return self.failure is None

    def to_json(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if math.isnan(v) else round(v, 4)

        return {"index": self.index, "seed": self.seed,
                "edge": None if self.edge is None else list(self.edge),
                "r_mm": num(self.r_mm), "r_error_mm": num(self.r_error_mm),
                "failure": self.failure, "sim_s": round(self.sim_s, 3),
                "after_step": [{"edge": None if e is None else list(e), "r_mm": num(r)}
                               for e, r in self.after_step]}


@dataclass(frozen=True, slots=True)
class OneJocTrials:
    """Every trial of one plan, and the summary."""

    part: str
    goal_edge: tuple[int, int]
    goal_r_mm: float
    trials: tuple[OneJocTrial, ...]

    @property
    def on_goal_edge(self) -> int:
        return sum(t.ok for t in self.trials)

    @property
    def failures(self) -> dict[str, int]:
        return dict(Counter(t.failure for t in self.trials if t.failure is not None))

    @property
    def max_abs_r_error_mm(self) -> float:
        errs = [abs(t.r_error_mm) for t in self.trials if t.ok]
        return max(errs) if errs else math.nan

    @property
    def mean_r_error_mm(self) -> float:
        errs = [t.r_error_mm for t in self.trials if t.ok]
        return sum(errs) / len(errs) if errs else math.nan

    def to_json(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if math.isnan(v) else round(v, 4)

        return {"part": self.part, "goal": {"edge": list(self.goal_edge),
                                            "r_mm": self.goal_r_mm},
                "trials": [t.to_json() for t in self.trials],
                "summary": {"trials": len(self.trials), "on_goal_edge": self.on_goal_edge,
                            "mean_r_error_mm": num(self.mean_r_error_mm),
                            "max_abs_r_error_mm": num(self.max_abs_r_error_mm),
                            "failures": self.failures}}

    def table(self) -> str:
        lines = [f"1JOC plan for {self.part!r} in the twin: goal edge {list(self.goal_edge)} "
                 f"at r = {self.goal_r_mm:.2f} mm"]
        for t in self.trials:
            where = "lost" if t.edge is None else f"edge {list(t.edge)} r = {t.r_mm:.2f} mm"
            err = "" if math.isnan(t.r_error_mm) else f", radius error {t.r_error_mm:+.2f} mm"
            lines.append(f"  trial {t.index + 1}: {where}{err}"
                         + ("" if t.ok else f"  FAILED: {t.failure}"))
        lines.append(f"  {self.on_goal_edge}/{len(self.trials)} on the goal edge; radius error "
                     f"mean {self.mean_r_error_mm:+.2f} mm, largest "
                     f"{self.max_abs_r_error_mm:.2f} mm"
                     + ("".join(f"; {k}: {v}" for k, v in sorted(self.failures.items()))))
        return "\n".join(lines)


def _trial(k: int, seed: int, run: OneJocRun, wall_s: float) -> OneJocTrial:
    final = run.final
    failure = run.failure
    if failure is None and final.edge != run.goal_edge:
        failure = "wrong-edge"
    r = math.nan if failure in ("lost", "no-settle") or final.r_mm is None else final.r_mm
    err = run.r_error_mm if failure is None else math.nan
    return OneJocTrial(
        index=k, seed=seed, edge=None if failure in ("lost", "no-settle") else final.edge,
        r_mm=r, r_error_mm=err,
        after_step=tuple((s.edge, math.nan if s.r_mm is None else s.r_mm)
                         for s in run.after_step),
        failure=failure, sim_s=run.time_s, wall_s=wall_s)


def run_onejoc_trials(
    station: TwinStation,
    part: Part,
    plan: Mapping[str, Any],
    *,
    trials: int = 1,
    seed: int = 0,
    progress: Callable[[OneJocTrial], None] | None = None,
) -> OneJocTrials:
    """Run the 1JOC ``plan`` ``trials`` times in the twin of ``station``.

    ``station`` must be a 1JOC: ``fence.pivot_along_mm == 0`` (the fence runs along +x
    from the pivot). Raises ``ValueError`` otherwise or for a malformed plan.
    """
    if trials < 1:
        raise ValueError(f"trials: expected at least 1, got {trials!r}")
    if station.fence.pivot_along_mm != 0.0:
        raise ValueError(
            f"[fence].pivot_along_mm: a 1JOC has its pivot at the fence's left end (0), got "
            f"{station.fence.pivot_along_mm!r}")
    out: list[OneJocTrial] = []
    for k in range(trials):
        wall0 = time.perf_counter()
        plant = TwinPlant(station, None, seed=seed + k)
        run = run_onejoc_plan(plant, part, plan)
        t = _trial(k, seed + k, run, time.perf_counter() - wall0)
        out.append(t)
        if progress is not None:
            progress(t)
    goal = plan["goal"]
    return OneJocTrials(part.name, (int(goal["edge"][0]), int(goal["edge"][1])),
                        float(goal["r_mm"]), tuple(out))
