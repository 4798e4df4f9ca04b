"""Check a plan on sampled instances of a class, each with its own exact mechanics.

The toleranced model guarantees its plans by construction; :func:`verify_on_instances`
is the independent check a designer can run (and ``celld analyze`` can print): it
samples instances of the variational class (seeded; a share of the offsets on the disc
boundaries, where failures would show first), builds each as a real
:class:`~planning.part.Part`, and executes the plan with
:func:`planning.orienting.simulate.simulate` from a grid of initial orientations, with curtain
noise and action errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.errors import PlanningError
from planning.orienting.plan import Plan
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import simulate
from planning.orienting.uncertainty.tolerance import ToleranceModel, sample_instances
from planning.part import make_part

__all__ = ["InstanceCheck", "verify_on_instances"]


@dataclass(frozen=True, slots=True)
class InstanceCheck:
    """Result of :func:`verify_on_instances`.

    Attributes
    ----------
    instances, runs, failures : int
        Sampled instances, executions (instances x orientations), failed executions.
    worst_actions : int
        Most actions any execution took.
    first_failure : str
        What went wrong first (empty when nothing did).
    """

    instances: int
    runs: int
    failures: int
    worst_actions: int
    first_failure: str

    @property
    def ok(self) -> bool:
        return self.failures == 0


def verify_on_instances(
    plan: Plan,
    tolerance: ToleranceModel,
    curtain: Curtain,
    *,
    instances: int = 200,
    orientations: int = 72,
    action_error_deg: float = 1.0,
    rng: np.random.Generator | int | None = 0,
) -> InstanceCheck:
    """Execute ``plan`` on sampled instances of ``tolerance``'s class.

    Parameters
    ----------
    plan : Plan
        A plan for the class's part (goal edges are the part's).
    tolerance : ToleranceModel
    curtain : Curtain
    instances : int, keyword-only
    orientations : int, keyword-only
        Initial orientations per instance, evenly spaced (with a seeded offset).
    action_error_deg : float, keyword-only
        Each action gets a uniform error in +-this; readings get +-``noise_mm``.
    rng : Generator, int or None, keyword-only
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    part = tolerance.part
    verts, coms = sample_instances(
        part, tolerance.vertex_mm, tolerance.com_mm, instances, rng=gen, boundary_fraction=0.5
    )
    grid = np.arange(orientations) * (360.0 / orientations) + gen.uniform(0, 360.0 / orientations)
    runs = failures = worst = 0
    first = ""
    for k in range(instances):
        inst = make_part(part.name, verts[k], com=coms[k], goal_edge=part.goal_edge)
        for theta0 in grid.tolist():
            runs += 1
            act = gen.uniform(-action_error_deg, action_error_deg, 32).tolist()
            noise = gen.uniform(-curtain.noise_mm, curtain.noise_mm, 32).tolist()
            try:
                traj = simulate(
                    plan,
                    inst,
                    curtain,
                    theta0_deg=theta0,
                    action_error_deg=act,
                    diameter_error_mm=noise,
                )
            except PlanningError as exc:  # an unexpected reading: a failed feed
                failures += 1
                first = first or f"instance {k} from {theta0:.2f} deg: {exc}"
                continue
            worst = max(worst, traj.actions)
            goal_edge = traj.goal.edge
            if not traj.reached() or traj.final_edge != goal_edge:
                failures += 1
                first = first or (
                    f"instance {k} from {theta0:.2f} deg ended on {traj.final_edge}, "
                    f"not {goal_edge}"
                )
    return InstanceCheck(instances, runs, failures, worst, first)
