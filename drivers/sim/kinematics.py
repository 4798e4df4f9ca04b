"""Contact kinematics of one part on a flat fence, for time-stepping the simulator.

This is the simulator's *physics*, deliberately independent of the planners' push
function (``planning.mechanics.push``): the tests check that the two agree on thousands of
catches, which they could not do if the simulator simply called the push function.

The model (thesis §4.1, §5.2.1, App. A). The part is its convex hull with the centre of
friction at the centre of mass. ``theta`` is its orientation relative to the fence (a
part point p is at R(theta)(p - com) in the fence frame, fence along +x, part above).
While the fence pushes the part with a normal speed ``v`` (relative to the belt), the
part pivots on its lowest hull vertex, turning toward lower radius. We use the
*sticking-slowest* rotation of Peshkin and Sanderson, the rate for which App. A's push
distance is exact:

    d(beta)/ds = c sin(beta) / (a^2 + c^2)

with ``a`` the radius of the smallest circle about the centre of mass containing the
part, ``c`` the distance from the contact vertex to the centre of mass and ``beta`` the
angle between the push direction and the line from the contact to the centre of mass.
It integrates in closed form, ``tan(beta / 2)`` grows as ``exp(c s / (a^2 + c^2))``,
so a step of any length is exact and the convergence time of a catch is the Peshkin
distance divided by the push speed. ``beta = 0`` (balanced on a vertex) never moves:
the thesis's unbounded convergence time.

Why not a library: rigid-body engines (MuJoCo, the project's optional twin) model
inertia and contact stiffness; quasistatic pushing on a belt is a first-order law that
is a few lines here and exact.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from drivers.world import stop_reach_mm
from planning.mechanics.push import EdgeClass, classify_edges
from planning.part import Part

__all__ = ["CatchStep", "PartKinematics"]

_TWO_PI = 2.0 * math.pi
#: Angular tolerance (rad) for "this edge is flush".
FLUSH_TOL_RAD = 1e-9


def wrap_pi(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def wrap_2pi(a: float) -> float:
    """Angle in [0, 2 pi)."""
    return a % _TWO_PI


class CatchStep(NamedTuple):
    """Result of advancing a catch.

    Attributes
    ----------
    theta_rad : float
        Orientation relative to the fence after the step.
    vertex : int
        Hull position of the contact vertex.
    rested_edge : int or None
        Hull position k of the stable edge (k, k+1) the part came to rest on.
    used_mm : float
        Push distance consumed (less than asked when the part came to rest).
    """

    theta_rad: float
    vertex: int
    rested_edge: int | None
    used_mm: float


class PartKinematics:
    """Precomputed hull geometry of one part, relative to its centre of mass.

    Hull positions ``k`` index ``part.hull``; edge ``k`` runs from hull vertex k to
    k + 1 (counter-clockwise), and :meth:`edge_indices` names it by vertex indices as
    given in the part file.
    """

    def __init__(self, part: Part) -> None:
        self.part = part
        pts = part.hull_points - part.com
        self.px: tuple[float, ...] = tuple(float(x) for x in pts[:, 0])
        self.py: tuple[float, ...] = tuple(float(y) for y in pts[:, 1])
        m = self.m = len(self.px)
        self.c = tuple(math.hypot(self.px[i], self.py[i]) for i in range(m))
        self.a = max(self.c)
        self.a2 = self.a * self.a
        # Orientation at which vertex i is straight below the centre of mass.
        self.theta_ref = tuple(
            wrap_2pi(-0.5 * math.pi - math.atan2(self.py[i], self.px[i])) for i in range(m)
        )
        flush = []
        for k in range(m):
            j = (k + 1) % m
            ex, ey = self.px[j] - self.px[k], self.py[j] - self.py[k]
            flush.append(wrap_2pi(-math.atan2(ey, ex)))
        #: Orientation at which edge k lies flush on the fence.
        self.flush = tuple(flush)
        # Which edges are resting states is the planners' definition (metastable edges
        # are not), so that simulator and plans always talk about the same states.
        self.stable = tuple(c is EdgeClass.STABLE for c in classify_edges(part))
        # Vertex i supports the part for theta in [flush[i], flush[i] + width[i]].
        self.width = tuple(wrap_2pi(self.flush[(i - 1) % m] - self.flush[i]) for i in range(m))
        self._stop_extent: dict[tuple[float, float], tuple[float, float]] = {}

    # -- geometry -----------------------------------------------------------------

    def edge_indices(self, k: int) -> tuple[int, int]:
        """Vertex indices (as given) of hull edge k."""
        h = self.part.hull
        return (h[k], h[(k + 1) % self.m])

    def edge_position(self, edge: tuple[int, int]) -> int:
        """Hull position of the edge named by vertex indices; ValueError if not a hull edge."""
        for k in range(self.m):
            if self.edge_indices(k) == (int(edge[0]), int(edge[1])):
                return k
        raise ValueError(
            f"part {self.part.name!r}: {list(edge)} is not a hull edge taken counter-clockwise;"
            f" hull edges are {[list(self.edge_indices(k)) for k in range(self.m)]}"
        )

    def stable_edges(self) -> tuple[int, ...]:
        """Hull positions of the stable edges."""
        return tuple(k for k in range(self.m) if self.stable[k])

    def rotated(self, theta: float) -> tuple[list[float], list[float]]:
        """Hull points in the fence frame (relative to the centre of mass) at ``theta``."""
        ct, st = math.cos(theta), math.sin(theta)
        xs = [ct * x - st * y for x, y in zip(self.px, self.py, strict=True)]
        ys = [st * x + ct * y for x, y in zip(self.px, self.py, strict=True)]
        return xs, ys

    def radius(self, theta: float) -> float:
        """Height of the centre of mass above the fence when touching it at ``theta``."""
        ct, st = math.cos(theta), math.sin(theta)
        return -min(st * x + ct * y for x, y in zip(self.px, self.py, strict=True))

    def support_vertex(self, theta: float, hint: int | None = None) -> int:
        """Hull position of the lowest vertex at ``theta``."""
        t = wrap_2pi(theta)
        if hint is not None and wrap_2pi(t - self.flush[hint]) <= self.width[hint] + 1e-12:
            return hint
        for i in range(self.m):
            if wrap_2pi(t - self.flush[i]) <= self.width[i] + 1e-12:
                return i
        # Numerically between two intervals: take the lower vertex.
        ct, st = math.cos(theta), math.sin(theta)
        return min(range(self.m), key=lambda i: st * self.px[i] + ct * self.py[i])

    def extent_along(self, theta: float) -> tuple[float, float]:
        """(min x, max x) of the hull in the fence frame, relative to the centre of mass."""
        xs, _ = self.rotated(theta)
        return min(xs), max(xs)

    def stop_extent(self, theta: float, stop_height_mm: float) -> tuple[float, float]:
        """(min x, max x) of the hull a stop can touch when the part lies on the fence at
        ``theta``: the hull clipped to the stop's height above the fence
        (:func:`drivers.world.stop_reach_mm`), relative to the centre of mass."""
        key = (theta, stop_height_mm)
        got = self._stop_extent.get(key)
        if got is None:
            xs, ys = self.rotated(theta)
            low = min(ys)
            got = stop_reach_mm(xs, [y - low for y in ys], stop_height_mm)
            if len(self._stop_extent) < 4096:
                self._stop_extent[key] = got
        return got

    def height(self, theta: float) -> float:
        """Diameter: the height of the part above the fence when resting at ``theta``."""
        _, ys = self.rotated(theta)
        return max(ys) - min(ys)

    def contact_x(self, vertex: int, theta: float) -> float:
        """Fence-frame x of a hull vertex relative to the centre of mass."""
        return math.cos(theta) * self.px[vertex] - math.sin(theta) * self.py[vertex]

    def stick_ratio(self, vertex: int, theta: float) -> float:
        """Tangential / normal contact force a pivot about ``vertex`` needs at ``theta``.

        With the contact at q (fence frame, relative to the centre of mass) pushed along
        the fence normal, and the support friction's limit surface taken as the ellipsoid
        with radius ``a`` (the same body the sticking-slowest rate assumes), a contact
        force (t, 1) leaves the contact point without tangential velocity when
        ``t = q_x q_y / (a^2 + q_y^2)``. The contact sticks if the fence's friction
        coefficient is at least ``|t|``.
        """
        ct, st = math.cos(theta), math.sin(theta)
        qx = ct * self.px[vertex] - st * self.py[vertex]
        qy = st * self.px[vertex] + ct * self.py[vertex]
        return abs(qx * qy) / (self.a2 + qy * qy)

    def resting_edge_at(self, theta: float, tol: float = 1e-7) -> int | None:
        """Stable edge flush at ``theta`` (within ``tol`` rad), else None."""
        for k in range(self.m):
            if self.stable[k] and abs(wrap_pi(theta - self.flush[k])) <= tol:
                return k
        return None

    # -- catch dynamics -----------------------------------------------------------

    def advance_catch(self, theta: float, push_mm: float, *, hint: int | None = None,
                      slowdown: float = 1.0) -> CatchStep:
        """Turn the part by a normal push of ``push_mm`` (sticking-slowest rate).

        ``slowdown`` > 1 turns it that many times slower (a short catch).
        """
        i = self.support_vertex(theta, hint)
        remaining = max(0.0, push_mm)
        used = 0.0
        for _ in range(2 * self.m + 2):
            beta = wrap_pi(theta - self.theta_ref[i])
            if beta == 0.0:  # balanced on a vertex: the catch never converges
                return CatchStep(theta, i, None, used)
            if beta > 0:  # turns counter-clockwise toward edge i-1 = (i-1, i)
                k = (i - 1) % self.m
                nxt = k
            else:  # turns clockwise toward edge i = (i, i+1)
                k = i
                nxt = (i + 1) % self.m
            beta_end = wrap_pi(self.flush[k] - self.theta_ref[i])
            b0, b1 = abs(beta), abs(beta_end)
            rate = self.c[i] / ((self.a2 + self.c[i] ** 2) * slowdown)
            if b1 <= b0:
                need = 0.0
            elif b1 >= 0.5 * math.pi:  # cannot happen for a support vertex; guard tan()
                need = math.inf
            else:
                need = math.log(math.tan(0.5 * b1) / math.tan(0.5 * b0)) / rate
            if need > remaining:
                b = 2.0 * math.atan(math.tan(0.5 * b0) * math.exp(rate * remaining))
                theta = self.theta_ref[i] + math.copysign(b, beta)
                return CatchStep(wrap_2pi(theta), i, None, used + remaining)
            remaining -= need
            used += need
            theta = self.flush[k]
            if self.stable[k]:
                return CatchStep(wrap_2pi(theta), i, k, used)
            # Unstable (or metastable) edge: roll over it onto the next vertex.
            i = nxt
            theta = self.flush[k] + math.copysign(1e-12, beta)
        return CatchStep(wrap_2pi(theta), i, None, used)

    def catch_distance(self, theta: float, *, slowdown: float = 1.0) -> float:
        """Push distance (mm) a catch from ``theta`` needs to settle; inf if it never does."""
        step = self.advance_catch(theta, math.inf, slowdown=slowdown)
        return step.used_mm if step.rested_edge is not None else math.inf

    def catch_result(self, theta: float) -> int | None:
        """Stable edge (hull position) a catch from ``theta`` ends on; None if balanced."""
        return self.advance_catch(theta, math.inf).rested_edge

    # -- tipping and tilting --------------------------------------------------------

    def tip_angle(self, k: int, direction: int) -> float:
        """Orientation of the radius maximum next to stable edge k.

        ``direction`` = +1 looks counter-clockwise (tipping over vertex k), -1 clockwise
        (over vertex k + 1). Past this orientation a catch takes the part to another
        edge.
        """
        if direction > 0:
            i = k
            for _ in range(self.m):
                lo = self.flush[i]
                d = wrap_2pi(self.theta_ref[i] - lo)
                if d <= self.width[i]:
                    return self.theta_ref[i]
                i = (i - 1) % self.m
            return self.flush[k] + math.pi
        i = (k + 1) % self.m
        for _ in range(self.m):
            lo = self.flush[i]
            d = wrap_2pi(self.theta_ref[i] - lo)
            if d <= self.width[i]:
                return self.theta_ref[i]
            i = (i + 1) % self.m
        return self.flush[k] - math.pi

    def margin_rad(self, k: int) -> float:
        """How far the part on stable edge k must turn (either way) before it tips."""
        ccw = wrap_2pi(self.tip_angle(k, +1) - self.flush[k])
        cw = wrap_2pi(self.flush[k] - self.tip_angle(k, -1))
        return min(ccw, cw)

    def max_tilt_rad(self, k: int, direction: int) -> float:
        """Maximum tilt angle (Fig. 4.3) for the part on stable edge k against a stop.

        ``direction`` = -1 for a clockwise tilt (the part slides to the right stop), +1 for
        counter-clockwise (left stop). The belt's friction on the part acts through the
        centre of friction along the belt motion; the frictionless fence pushes normal
        to it at the edge's two vertices and the stop pushes along the fence at the
        part's extreme points. The tilt ``tau`` is feasible while those contact forces
        can balance the belt's, that is while ``-y tan(tau)`` lies in [x1, x2] for a stop
        contact at height y (x1 < 0 < x2: the edge's ends, all relative to the centre
        of mass). Returns pi/2 when any tilt is feasible.
        """
        theta = self.flush[k]
        xs, ys = self.rotated(theta)
        x1 = xs[k]
        x2 = xs[(k + 1) % self.m]
        if direction > 0:  # mirror: left stop
            xs = [-x for x in xs]
            x1, x2 = -x2, -x1
        xmax = max(xs)
        tol = 1e-9 * max(1.0, self.a)
        at_stop = [ys[i] for i in range(self.m) if xs[i] >= xmax - tol]
        y_lo, y_hi = min(at_stop), max(at_stop)
        if y_lo <= 0.0 <= y_hi:
            return 0.5 * math.pi
        if y_lo > 0.0:
            return math.atan(-x1 / y_lo)
        return math.atan(x2 / -y_hi)

    def tip_direction_at_stop(self, k: int, direction: int) -> int:
        """Which way the part on edge k rolls when tilted past :meth:`max_tilt_rad`.

        +1: counter-clockwise (over vertex k), -1: clockwise (over vertex k + 1). A stop
        contact above the centre of mass lifts the edge's end nearer the stop, one below
        it lifts the far end (moment balance about the remaining fence contact).
        """
        xs, ys = self.rotated(self.flush[k])
        if direction > 0:
            xs = [-x for x in xs]
        xmax = max(xs)
        tol = 1e-9 * max(1.0, self.a)
        above = min(ys[i] for i in range(self.m) if xs[i] >= xmax - tol) > 0.0
        sense = 1 if above else -1
        return sense if direction < 0 else -sense
