"""An exact simulator of linear normal pushes, to check pose plans (thesis ch. 2).

Independent of the planner's bookkeeping: each push is given only as a world push
direction and a distance. The fence, a line normal to the push direction, approaches from
behind the part; the first hull vertex it meets is the contact. If an edge is flush the push
translates the part; otherwise the part pivots without slip about the contact until a stable
edge is flush (:func:`planning.mechanics.contact.settle_on_fence`), which needs the Peshkin distance
(App. A) of every pivot; a push shorter than that is *incomplete* and leaves the pose
unknown, which the simulator reports as an invalid plan. The rest of the push translates.

Poses are ``(x_mm, y_mm, theta_deg)`` (centre of mass and orientation, the plan contract).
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

__all__ = ["PushLike", "SimulatedPush", "angle_diff_deg", "simulate_pose_plan", "simulate_push"]


class PushLike(Protocol):
    """What the simulator reads from a plan's push
    (``planning.transfer.pose.planner.PosePush`` has it)."""

    @property
    def kind(self) -> str: ...
    @property
    def edge(self) -> tuple[int, int]: ...
    @property
    def push_dir_deg(self) -> float: ...
    @property
    def distance_mm(self) -> float: ...
    @property
    def pose_after(self) -> tuple[float, float, float]: ...


@dataclass(frozen=True, slots=True)
class SimulatedPush:
    """Outcome of one simulated push.

    Attributes
    ----------
    pose_after : (float, float, float)
        ``(x_mm, y_mm, theta_deg)``, theta unwrapped from the pose before.
    kind : str
        "translate" (an edge was flush from the start) or "reorient".
    edge : (int, int)
        The edge flush on the fence at the end of the push.
    rotation_deg : float
        Signed rotation of the part, counter-clockwise positive.
    required_mm : float
        The Peshkin distance the rotation needed (0 for a translation).
    """

    pose_after: tuple[float, float, float]
    kind: str
    edge: tuple[int, int]
    rotation_deg: float
    required_mm: float


def angle_diff_deg(a_deg: float, b_deg: float) -> float:
    """``a - b`` wrapped into [-180, 180)."""
    return (a_deg - b_deg + 180.0) % 360.0 - 180.0


def simulate_push(
    part: Part, pose: tuple[float, float, float], *, push_dir_deg: float, distance_mm: float
) -> SimulatedPush:
    """Push ``part`` at ``pose`` with a fence moving along ``push_dir_deg`` for ``distance_mm``.

    ``distance_mm`` is the distance the fence travels in contact with the part (the push
    offset travelled before contact is not part of it).

    Raises
    ------
    InvalidPlan
        A negative or non-finite distance, a part balanced on a vertex, or an incomplete
        push (shorter than the Peshkin distance of the rotation it starts).
    """
    if not (math.isfinite(distance_mm) and distance_mm >= 0.0):
        raise InvalidPlan(f"push distance must be a finite number >= 0 mm, got {distance_mm!r}")
    if not math.isfinite(push_dir_deg):
        raise InvalidPlan(f"push direction must be finite, got {push_dir_deg!r}")
    phi = 90.0 - push_dir_deg  # rotating the world by phi maps the push direction to +y
    rf = rotation_matrix(phi)
    x, y, th = pose
    pf = rf @ np.array([x, y])
    start_f = (float(pf[0]), float(pf[1]), th + phi)
    ymin = float(world_hull(part, start_f)[:, 1].min())
    s = settle_on_fence(part, start_f)
    required = float(sum(pivot_distance_mm(part, seg) for seg in s.segments))
    if distance_mm < required * (1.0 - 1e-12):
        raise InvalidPlan(
            f"incomplete push along {push_dir_deg:.6g} deg: {distance_mm:.6g} mm is shorter "
            f"than the Peshkin distance {required:.6g} mm of the {s.rotation_deg:.6g} deg turn"
        )
    xf, yf, thf = s.pose
    end = rotation_matrix(-phi) @ np.array([xf, yf + ymin + distance_mm])
    return SimulatedPush(
        pose_after=(float(end[0]), float(end[1]), thf - phi),
        kind="reorient" if s.segments else "translate",
        edge=s.edge,
        rotation_deg=s.rotation_deg,
        required_mm=required,
    )


def simulate_pose_plan(
    part: Part,
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    pushes: Sequence[PushLike],
    *,
    tol_mm: float = 1e-6,
    tol_deg: float = 1e-6,
) -> tuple[SimulatedPush, ...]:
    """Execute a pose plan push by push and check it against its own claims and the goal.

    Checks, for every push: its kind (translate / reorient) and edge are what the
    simulation gives, its ``pose_after`` is the simulated pose within the tolerances; and
    that the last pose is the goal.

    Raises
    ------
    InvalidPlan
        Naming the push (1-based) and what differs.
    """
    pose = (float(start[0]), float(start[1]), float(start[2]))
    out: list[SimulatedPush] = []
    for n, p in enumerate(pushes, 1):
        try:
            r = simulate_push(part, pose, push_dir_deg=p.push_dir_deg, distance_mm=p.distance_mm)
        except InvalidPlan as exc:
            raise InvalidPlan(f"push {n}: {exc}") from exc
        if r.kind != p.kind:
            raise InvalidPlan(f"push {n}: the plan says {p.kind!r}, the simulation {r.kind!r}")
        if tuple(r.edge) != tuple(p.edge):
            raise InvalidPlan(
                f"push {n}: the plan says edge {list(p.edge)} ends on the fence, the "
                f"simulation edge {list(r.edge)}"
            )
        _check_pose(f"push {n}: pose_after", r.pose_after, p.pose_after, tol_mm, tol_deg)
        out.append(r)
        pose = r.pose_after
    _check_pose("final pose vs goal", pose, goal, tol_mm, tol_deg)
    return tuple(out)


def _check_pose(
    what: str,
    got: tuple[float, float, float],
    want: tuple[float, float, float],
    tol_mm: float,
    tol_deg: float,
) -> None:
    dx = math.hypot(got[0] - want[0], got[1] - want[1])
    dth = abs(angle_diff_deg(got[2], want[2]))
    if dx > tol_mm or dth > tol_deg:
        raise InvalidPlan(
            f"{what}: simulated [{got[0]:.9g}, {got[1]:.9g}, {got[2] % 360.0:.9g}] differs from "
            f"[{want[0]:.9g}, {want[1]:.9g}, {want[2] % 360.0:.9g}] by {dx:.3g} mm, {dth:.3g} deg"
        )
