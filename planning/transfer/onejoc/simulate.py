"""An executor for 1JOC feeding plans: moves the part step by step and checks every condition.

Independent of the planner's formulas (3.5-3.16): it moves the part polygon in the world
(:mod:`planning.transfer.onejoc.model` frames). A *carry* rotates the part rigidly with the fence
about the pivot; a *drop* leaves the part to drift straight down (-y) with the belt until
its first vertex meets the fence line; the part then pivots without slip about that vertex
until a stable edge is flush (:func:`planning.mechanics.contact.settle_on_fence`). Each step is
checked:

* carries: a turn's raise and re-acquisition need the contact radius at least the edge's
  minimum stable radius; a jog's fence angle must lie in the edge's jog range; fence angles
  strictly inside (-90, 90); the part stays on the belt (belt_near_mm < x < belt_width_mm, checked
  on a 33-point grid of each carry) and its contact edge on the fence;
* drops: the fence, dropping at omega_drop, leaves the part (omega_drop * x > v at the
  contact nearest the pivot, 3.13) and reaches its new angle before the part lands (3.14);
  the part lands on the fence segment, on the edge the plan says (the same edge for a
  jog), at the radius the plan says; a part that lands on a vertex and pivots onto its
  edge does so on a fence lowered by at most the friction angle ``atan(friction)``
  (beyond it the belt's drag, along -y, leaves the contact's friction cone and the part
  slides down the fence while it pivots: the twin shows it, issue 14).

Times: carries at omega_stable, drops at omega_drop, drifts at the belt speed, and each
settling pivot its Peshkin distance (App. A) at the belt speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from planning.errors import InvalidPlan
from planning.mechanics.contact import rotation_matrix, settle_on_fence, world_hull
from planning.mechanics.peshkin import pivot_distance_mm
from planning.part import Part
from planning.transfer.onejoc.model import JocEdge, OneJocStation, joc_edges

__all__ = [
    "ExecutedStep",
    "Execution",
    "StepLike",
    "configuration_pose",
    "execute_onejoc_plan",
]

Pose = tuple[float, float, float]

#: A landing that turns the part by more than this (deg) pivots it on a vertex.
_PIVOT_TOL_DEG = 1e-4


class StepLike(Protocol):
    """What the executor reads from a plan step (``planning.transfer.onejoc.planner``
    steps have it)."""

    @property
    def kind(self) -> str: ...
    @property
    def edge_after(self) -> tuple[int, int]: ...
    @property
    def r_after_mm(self) -> float: ...


@dataclass(frozen=True, slots=True)
class ExecutedStep:
    """One executed step: where it left the part and how long it took.

    ``snapshots`` are ``(fence_deg, pose)`` pairs, world poses of the part with the fence
    at that angle: for a turn, raised with the part, landed on the dropped fence and back
    at 0; for a jog, back at 0.
    """

    kind: str
    edge_after: tuple[int, int]
    r_after_mm: float
    time_s: float
    snapshots: tuple[tuple[float, Pose], ...] = ()


@dataclass(frozen=True, slots=True)
class Execution:
    """Result of :func:`execute_onejoc_plan`."""

    edge: tuple[int, int]
    r_mm: float
    time_s: float
    steps: tuple[ExecutedStep, ...]
    start_pose: Pose = (0.0, 0.0, 0.0)


def configuration_pose(part: Part, edge: JocEdge, r_mm: float) -> Pose:
    """World pose of configuration ``(edge, r)`` (fence at 0)."""
    s, h = edge.com_mm
    return (r_mm + s, h, edge.phi_deg)


def _rotate(pose: Pose, angle_deg: float) -> Pose:
    p = rotation_matrix(angle_deg) @ np.array(pose[:2])
    return (float(p[0]), float(p[1]), pose[2] + angle_deg)


class _Run:
    def __init__(self, part: Part, station: OneJocStation, edges: Sequence[JocEdge]) -> None:
        self.part = part
        self.st = station
        self.by_edge = {e.edge: e for e in edges}
        self.tol = 1e-9 * max(1.0, part.size_mm)
        self.friction_deg = math.degrees(math.atan(station.friction))

    def edge(self, edge: tuple[int, int], what: str) -> JocEdge:
        e = self.by_edge.get((int(edge[0]), int(edge[1])))
        if e is None:
            raise InvalidPlan(
                f"{what}: edge {list(edge)} is not a stable edge of part {self.part.name!r} "
                f"for the 1JOC; stable edges: {[list(k) for k in self.by_edge]}"
            )
        return e

    def on_belt(self, pose: Pose, what: str) -> None:
        xs = world_hull(self.part, pose)[:, 0]
        near = self.st.belt_near_mm
        if float(xs.min()) <= near + self.tol:
            raise InvalidPlan(f"{what}: the part leaves the belt (a vertex at x = "
                              f"{xs.min():.6g} mm, the belt's near edge at {near:g} mm)")
        w = self.st.belt_width_mm
        if w is not None and float(xs.max()) > w + self.tol:
            raise InvalidPlan(
                f"{what}: the part leaves the belt on the far side (a vertex at x = "
                f"{xs.max():.6g} mm, belt width {w:g} mm)"
            )

    def contact(self, pose: Pose, fence_deg: float, what: str) -> tuple[JocEdge, float]:
        """The flush edge at ``fence_deg`` and its contact radius."""
        rf = rotation_matrix(-fence_deg)
        pts = world_hull(self.part, pose) @ rf.T
        low = pts[:, 1] <= pts[:, 1].min() + 1e-7 * max(1.0, self.part.size_mm)
        m = len(pts)
        for k in range(m):
            k1 = (k + 1) % m
            if low[k] and low[k1] and pts[k1, 0] > pts[k, 0]:
                e = self.edge((self.part.hull[k], self.part.hull[k1]), what)
                r = float(pts[k, 0])
                if r < -self.tol or pts[k1, 0] > self.st.fence_length_mm + self.tol:
                    raise InvalidPlan(
                        f"{what}: edge {list(e.edge)} lies at [{r:.6g}, {pts[k1, 0]:.6g}] mm "
                        f"along the fence, not within [0, {self.st.fence_length_mm:g}]"
                    )
                return e, r
        raise InvalidPlan(f"{what}: no edge lies flush on the fence")

    def carry(self, pose: Pose, f0: float, f1: float, edge: JocEdge, r: float, *, turn: bool,
              what: str) -> tuple[Pose, float]:
        for f in (f0, f1):
            if not -90.0 < f < 90.0:
                raise InvalidPlan(f"{what}: fence angle {f:.6g} deg outside (-90, 90)")
        if turn:
            if r < edge.min_stable_radius_mm - 1e-9:
                raise InvalidPlan(
                    f"{what}: contact radius {r:.6g} mm on edge {list(edge.edge)} is below its "
                    f"minimum stable radius {edge.min_stable_radius_mm:.6g} mm"
                )
        else:
            for f in (f0, f1):
                if not edge.jog_min_deg - 1e-12 <= f <= edge.jog_max_deg + 1e-12:
                    raise InvalidPlan(
                        f"{what}: jog angle {f:.6g} deg outside edge {list(edge.edge)}'s jog "
                        f"range [{edge.jog_min_deg:.6g}, {edge.jog_max_deg:.6g}]"
                    )
        out = _rotate(pose, f1 - f0)
        # x of a vertex is a sinusoid of the fence angle: ends and a fine grid cover it.
        for frac in np.linspace(0.0, 1.0, 33):
            self.on_belt(_rotate(pose, frac * (f1 - f0)), what)
        return out, abs(f1 - f0) / self.st.push_speed_dps

    def drop(self, pose: Pose, f0: float, f1: float, what: str) -> tuple[Pose, float]:
        """Release the part at fence ``f0``, drop the fence to ``f1``, let the part land."""
        if not f1 <= f0:
            raise InvalidPlan(f"{what}: a drop must lower the fence ({f0:.6g} -> {f1:.6g})")
        if not f1 > -90.0:
            raise InvalidPlan(f"{what}: fence angle {f1:.6g} deg outside (-90, 90)")
        pts = world_hull(self.part, pose)
        # The fence points under the part move down at omega * x (at fixed x) or faster.
        rf = rotation_matrix(-f0)
        fr = pts @ rf.T
        touching = fr[:, 1] <= fr[:, 1].min() + 1e-7 * max(1.0, self.part.size_mm)
        x_near = float(pts[touching, 0].min())
        omega = self.st.omega_drop_rad_s
        if omega * x_near <= self.st.belt_speed_mm_s:
            raise InvalidPlan(
                f"{what}: the fence cannot leave the part: omega_drop * x = "
                f"{omega * x_near:.6g} mm/s at x = {x_near:.6g} mm is not above the belt "
                f"speed {self.st.belt_speed_mm_s:g} mm/s (3.13)"
            )
        tan1 = math.tan(math.radians(f1))
        gaps = pts[:, 1] - pts[:, 0] * tan1
        k = int(np.argmin(gaps))
        dy = float(gaps[k])
        drift_s = dy / self.st.belt_speed_mm_s
        drop_s = (f0 - f1) / self.st.drop_speed_dps
        if drift_s <= drop_s and f0 != f1:
            raise InvalidPlan(
                f"{what}: the part lands after {drift_s:.6g} s, before the fence has dropped "
                f"({drop_s:.6g} s) (3.14)"
            )
        landed = (pose[0], pose[1] - dy, pose[2])
        # Pivot onto the fence line (fence frame: rotate the world by -f1).
        rf1 = rotation_matrix(-f1)
        c = rf1 @ np.array(landed[:2])
        s = settle_on_fence(self.part, (float(c[0]), float(c[1]), landed[2] - f1))
        pivot_deg = abs(s.pose[2] - (landed[2] - f1))
        if pivot_deg > _PIVOT_TOL_DEG and abs(f1) > self.friction_deg + 1e-9:
            raise InvalidPlan(
                f"{what}: the part lands on a vertex of the fence at {f1:.6g} deg and must "
                f"pivot {pivot_deg:.3g} deg onto its edge, but the fence is lowered beyond its "
                f"friction angle ({self.friction_deg:.3g} deg, friction {self.st.friction:g}): "
                "the belt drags it down the fence while it pivots"
            )
        settle_s = sum(pivot_distance_mm(self.part, g) for g in s.segments)
        settle_s /= self.st.belt_speed_mm_s
        # The fence line passes through the pivot (the origin) in both frames.
        back = rotation_matrix(f1) @ np.array(s.pose[:2])
        out = (float(back[0]), float(back[1]), s.pose[2] + f1)
        return out, max(drift_s, drop_s) + settle_s


def execute_onejoc_plan(
    part: Part,
    station: OneJocStation,
    start_edge: tuple[int, int],
    start_r_mm: float,
    steps: Sequence[StepLike],
    *,
    edges: Sequence[JocEdge] | None = None,
    tol_mm: float = 1e-6,
) -> Execution:
    """Execute a 1JOC plan from ``(start_edge, start_r_mm)`` and check every step.

    Steps are read by ``kind``: "jog" (``angle_deg``) or "turn" (``raise_deg``,
    ``drop_deg``); each step's claimed ``edge_after`` and ``r_after_mm`` are compared with
    the simulation (within ``tol_mm``).

    Raises
    ------
    InvalidPlan
        Naming the step (1-based) and the violated condition.
    """
    edges = joc_edges(part, station) if edges is None else edges
    run = _Run(part, station, edges)
    e = run.edge(tuple(start_edge), "start")  # type: ignore[arg-type]
    if not (e.r_min_mm < start_r_mm <= e.r_max_mm + 1e-9):
        raise InvalidPlan(
            f"start: r = {start_r_mm:.6g} mm on edge {list(e.edge)} must be in "
            f"({e.r_min_mm:.6g}, {e.r_max_mm:.6g}] (on the belt and on the fence)"
        )
    pose = configuration_pose(part, e, start_r_mm)
    start_pose = pose
    r = start_r_mm
    total = 0.0
    done: list[ExecutedStep] = []
    for n, step in enumerate(steps, 1):
        what = f"step {n} ({step.kind})"
        snaps: list[tuple[float, Pose]] = []
        if step.kind == "jog":
            a = float(step.angle_deg)  # type: ignore[attr-defined]
            if a > 0.0:
                pose, t1 = run.carry(pose, 0.0, a, e, r, turn=False, what=what)
                pose, t2 = run.drop(pose, a, 0.0, what)
            elif a < 0.0:
                pose, t1 = run.drop(pose, 0.0, a, what)
                e_mid, r_mid = run.contact(pose, a, what)
                if e_mid.edge != e.edge:
                    raise InvalidPlan(f"{what}: the part landed on edge {list(e_mid.edge)}, "
                                      f"not on {list(e.edge)}")
                pose, t2 = run.carry(pose, a, 0.0, e, r_mid, turn=False, what=what)
            else:
                t1 = t2 = 0.0
            new_e, r = run.contact(pose, 0.0, what)
            if new_e.edge != e.edge:
                raise InvalidPlan(f"{what}: a jog must keep edge {list(e.edge)} on the fence, "
                                  f"the part ends on {list(new_e.edge)}")
        elif step.kind == "turn":
            p = float(step.raise_deg)  # type: ignore[attr-defined]
            q = float(step.drop_deg)  # type: ignore[attr-defined]
            if not (0.0 <= p < 90.0 and -90.0 < q <= 0.0):
                raise InvalidPlan(f"{what}: raise {p:.6g} must be in [0, 90) and drop {q:.6g} "
                                  f"in (-90, 0]")
            pose, t1 = run.carry(pose, 0.0, p, e, r, turn=True, what=what)
            snaps.append((p, pose))
            pose, t2 = run.drop(pose, p, q, what)
            snaps.append((q, pose))
            new_e, r_land = run.contact(pose, q, what)
            pose, t3 = run.carry(pose, q, 0.0, new_e, r_land, turn=True, what=what)
            t2 += t3
            new_e, r = run.contact(pose, 0.0, what)
        else:
            raise InvalidPlan(f"step {n}: unknown kind {step.kind!r} (expected 'jog' or 'turn')")
        e = new_e
        if tuple(step.edge_after) != e.edge:
            raise InvalidPlan(f"{what}: the plan says edge {list(step.edge_after)}, the "
                              f"simulation edge {list(e.edge)}")
        if abs(step.r_after_mm - r) > tol_mm:
            raise InvalidPlan(f"{what}: the plan says r = {step.r_after_mm:.9g} mm, the "
                              f"simulation {r:.9g} mm")
        total += t1 + t2
        snaps.append((0.0, pose))
        done.append(ExecutedStep(step.kind, e.edge, r, t1 + t2, tuple(snaps)))
    return Execution(edge=e.edge, r_mm=r, time_s=total, steps=tuple(done),
                     start_pose=start_pose)
