"""The 1JOC feeding planner (thesis §3.3): jogs and turns from a start to a goal configuration.

A plan moves the part through a clockwise sequence of stable edges ``e_s, ..., e_g`` that
turns it less than 360 deg (any number of stages; subsets of the stable edges between
``e_s`` and ``e_g`` are enumerated, fewest stages first, up to ``max_sequences``). Stage i
(edge ``e_j`` to ``e_k``) is a translation ``g_i`` (a jog series) to the turn radius
``r_i^+`` followed by a turn with raise ``theta_i^+`` and drop ``theta_i^-``; a final
translation ``g_n`` reaches the goal radius. For each sequence the nonlinear program of
§3.3.2 is solved:

* variables ``r_i^+`` and ``theta_i^+`` (and, for a convergent turn, the landing
  mis-alignment ``kappa_i``); the equalities (3.5) ``r^+ = r^- + g``, (3.7)
  ``theta^+ - theta^- = phi_k - phi_j`` and the start and goal (3.15, 3.16) are eliminated;
* inequalities (3.8)-(3.14) as written in the thesis, with strict inequalities kept by
  small margins (0.5 deg from +-90 deg, 2 % on speeds, 0.05 s on times), plus: the part's
  radii allow the jogs' drops to release it (``omega_drop r cos(jog) > v``);
* objective (3.17): ``t_n g_n^2 + sum_i [t_i g_i^2 + (theta_i^+ - theta_i^-) / omega_stable
  + drift_i / v]`` with ``t_i = k cos(alpha_i) / (v (r_i^+ + r_{i-1}^-))``, ``k = 1000``,
  ``alpha_i`` the safe jog angle of the jogging edge;

with SLSQP from several starts (seeded). Each candidate plan is then executed by
:func:`planning.transfer.onejoc.simulate.execute_onejoc_plan`, which checks every
condition on the moving polygon; the fastest verified plan wins, and ``time_s`` is the
executor's time.

*Convergent turns* (§3.2.2) handle transitions too close to 180 deg for an ordinary turn
(over 178.95 deg: parts whose only two stable edges are parallel) and, generalising the
thesis, transitions beyond 180 deg: the fence drops to ``theta^- = theta^+ - (phi_k -
phi_j) + kappa``, the part lands on the far vertex q of ``e_k``, pivots onto ``e_k`` without
slip and is re-acquired (which needs ``|theta^-|`` within the fence's friction angle
``atan(mu)``: beyond it the belt drags the part down the fence while it pivots -- the twin
shows it, issue 14 -- so such turns are refused); then
``r^- = ((r^+ + a_q) cos theta^+ - p_q sin theta^+) / cos theta^- - l_k``
(which for ``kappa = 0`` is (3.6)). ``kappa`` is kept inside the edge's settling range.

The sensitivity of §3.5 (3.19-3.21) is reported per turn.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from planning.errors import InvalidParameters, InvalidPlan, NoPlanExists
from planning.mechanics.workspace import BELT_MARGIN_MM
from planning.part import Part
from planning.transfer.onejoc.model import JocEdge, OneJocStation, joc_edges
from planning.transfer.onejoc.simulate import Execution, execute_onejoc_plan

__all__ = [
    "ONEJOC_PLAN_FORMAT",
    "JogStep",
    "OneJocPlan",
    "StageSolution",
    "TurnSensitivity",
    "TurnStep",
    "edge_sequences",
    "jog_series",
    "plan_onejoc",
    "turn_radius_mm",
]

log = logging.getLogger(__name__)

#: The ``format`` of a 1JOC plan's JSON.
ONEJOC_PLAN_FORMAT = "celld.1joc-plan/1"

_K_JOG = 1000.0  # the thesis's constant in t_i
_ANGLE_MARGIN_DEG = 0.5
_SPEED_MARGIN = 1.02
_TIME_MARGIN_S = 0.05


@dataclass(frozen=True, slots=True)
class JogStep:
    """A jog: ``angle_deg > 0`` raises the fence and drops it (r -> r cos A); ``< 0`` lowers
    it and raises it back (r -> r / cos A)."""

    angle_deg: float
    edge_after: tuple[int, int]
    r_after_mm: float
    kind: str = "jog"

    def to_json(self) -> dict[str, Any]:
        return {"kind": "jog", "angle_deg": self.angle_deg, "edge_after": list(self.edge_after),
                "r_after_mm": self.r_after_mm}


@dataclass(frozen=True, slots=True)
class TurnStep:
    """A turn: raise to ``raise_deg`` with the part, drop to ``drop_deg``, re-acquire the
    part on ``edge_after`` and raise back to 0."""

    raise_deg: float
    drop_deg: float
    edge_after: tuple[int, int]
    r_after_mm: float
    convergent: bool = False
    kind: str = "turn"

    def to_json(self) -> dict[str, Any]:
        return {"kind": "turn", "raise_deg": self.raise_deg, "drop_deg": self.drop_deg,
                "edge_after": list(self.edge_after), "r_after_mm": self.r_after_mm}


@dataclass(frozen=True, slots=True)
class TurnSensitivity:
    """§3.5: partial derivatives of the radius after a turn (3.19-3.21).

    Attributes
    ----------
    stage : int
    dr_dr : float
        d r^- / d r^+ (mm/mm).
    dr_draise_mm_per_deg, dr_ddrop_mm_per_deg : float
        d r^- / d theta^+ and d r^- / d theta^- (mm per degree).
    """

    stage: int
    dr_dr: float
    dr_draise_mm_per_deg: float
    dr_ddrop_mm_per_deg: float

    def to_json(self) -> dict[str, Any]:
        return {"stage": self.stage, "dr_dr": self.dr_dr,
                "dr_draise_mm_per_deg": self.dr_draise_mm_per_deg,
                "dr_ddrop_mm_per_deg": self.dr_ddrop_mm_per_deg}


@dataclass(frozen=True, slots=True)
class StageSolution:
    """The NLP values of one stage (for checkers: constraints 3.5-3.16 in these terms)."""

    edge_from: tuple[int, int]
    edge_to: tuple[int, int]
    g_mm: float
    r_plus_mm: float
    r_minus_mm: float
    raise_deg: float
    drop_deg: float
    kappa_deg: float


@dataclass(frozen=True, slots=True)
class OneJocPlan:
    """A verified 1JOC feeding plan.

    Attributes
    ----------
    part : str
    start, goal : ((int, int), float)
        ``(edge, r_mm)``.
    steps : tuple of JogStep | TurnStep
    stages : int
        Number of turns.
    time_s : float
        Execution time according to the executor.
    objective : float
        The value of (3.17).
    sequence : tuple of (int, int)
        The edges the part rests on, in order.
    stage_solutions : tuple of StageSolution
    final_g_mm : float
    sensitivity : tuple of TurnSensitivity
    sequences_tried : int
    planning_ms : float
    """

    part: str
    start: tuple[tuple[int, int], float]
    goal: tuple[tuple[int, int], float]
    steps: tuple[JogStep | TurnStep, ...]
    stages: int
    time_s: float
    objective: float
    sequence: tuple[tuple[int, int], ...]
    stage_solutions: tuple[StageSolution, ...]
    final_g_mm: float
    sensitivity: tuple[TurnSensitivity, ...]
    sequences_tried: int = 0
    planning_ms: float = field(default=0.0, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The ``celld.1joc-plan/1`` JSON object (plus ``sensitivity``, §3.5)."""
        return {
            "format": ONEJOC_PLAN_FORMAT,
            "part": self.part,
            "start": {"edge": list(self.start[0]), "r_mm": self.start[1]},
            "goal": {"edge": list(self.goal[0]), "r_mm": self.goal[1]},
            "steps": [s.to_json() for s in self.steps],
            "stages": self.stages,
            "time_s": self.time_s,
            "sensitivity": [s.to_json() for s in self.sensitivity],
        }

    def describe(self) -> str:
        """A text rendering a person can read."""
        (es, rs), (eg, rg) = self.start, self.goal
        lines = [
            f"1JOC plan for {self.part!r}: edge {list(es)} at r = {rs:.2f} mm -> edge "
            f"{list(eg)} at r = {rg:.2f} mm",
            f"  edge sequence {[list(e) for e in self.sequence]}, {self.stages} stage(s), "
            f"{len(self.steps)} steps, {self.time_s:.2f} s",
        ]
        jogs: list[JogStep] = []

        def flush_jogs() -> None:
            if jogs:
                lines.append(
                    f"  {len(jogs)} jog(s) of {jogs[0].angle_deg:+.3f} deg"
                    + (f" (last {jogs[-1].angle_deg:+.3f})" if len(jogs) > 1 else "")
                    + f" -> r = {jogs[-1].r_after_mm:.3f} mm"
                )
                jogs.clear()

        for s in self.steps:
            if isinstance(s, JogStep):
                jogs.append(s)
                continue
            flush_jogs()
            lines.append(
                f"  {'convergent ' if s.convergent else ''}turn: raise {s.raise_deg:.3f} deg, "
                f"drop {s.drop_deg:.3f} deg -> edge {list(s.edge_after)} at "
                f"r = {s.r_after_mm:.3f} mm"
            )
        flush_jogs()
        for t in self.sensitivity:
            lines.append(
                f"  sensitivity of turn {t.stage}: dr-/dr+ = {t.dr_dr:.3f}, "
                f"dr-/dtheta+ = {t.dr_draise_mm_per_deg:.3f} mm/deg, "
                f"dr-/dtheta- = {t.dr_ddrop_mm_per_deg:.3f} mm/deg"
            )
        return "\n".join(lines)


def jog_series(
    r_from_mm: float, r_to_mm: float, edge: JocEdge, *, max_jogs: int = 5000
) -> tuple[float, ...]:
    """Jog angles (deg) taking the radius from ``r_from_mm`` to ``r_to_mm`` on ``edge``.

    m jogs of the edge's largest jog angle gamma, then one of rho (§3.3.2):
    decreasing ``r_to = r_from cos(gamma)^m cos(rho)``, increasing
    ``r_from = r_to cos(gamma)^m cos(rho)`` with negative angles.

    Raises
    ------
    NoPlanExists
        The edge has no jog range (zero friction) or more than ``max_jogs`` are needed.
    """
    if not (r_from_mm > 0.0 and r_to_mm > 0.0):
        raise InvalidParameters(f"radii must be > 0 mm, got {r_from_mm!r} -> {r_to_mm!r}")
    if math.isclose(r_from_mm, r_to_mm, rel_tol=0.0, abs_tol=1e-12):
        return ()
    shrink = r_to_mm < r_from_mm
    gamma = edge.jog_max_deg if shrink else edge.jog_min_deg
    if gamma == 0.0:
        raise NoPlanExists(
            f"edge {list(edge.edge)} has no jog range (fence friction 0 or the centre of mass "
            f"over an end), so its contact radius cannot be changed by jogs"
        )
    ratio = r_to_mm / r_from_mm if shrink else r_from_mm / r_to_mm
    cg = math.cos(math.radians(gamma))
    m = math.floor(math.log(ratio) / math.log(cg) + 1e-12)
    if m + 1 > max_jogs:
        raise NoPlanExists(
            f"edge {list(edge.edge)}: changing r from {r_from_mm:.6g} to {r_to_mm:.6g} mm "
            f"needs {m + 1} jogs of {gamma:.3g} deg (more than {max_jogs})"
        )
    rest = ratio / cg**m
    rho = math.degrees(math.acos(min(1.0, rest)))
    angles = [gamma] * m
    if rho > 1e-12:
        angles.append(rho if shrink else -rho)
    return tuple(angles)


def edge_sequences(
    edges: Sequence[JocEdge], start: tuple[int, int], goal: tuple[int, int], *,
    max_sequences: int = 256,
) -> list[tuple[JocEdge, ...]]:
    """Clockwise edge sequences from ``start`` to ``goal`` turning the part < 360 deg.

    Fewest stages first; at most ``max_sequences``.
    """
    by = {e.edge: e for e in edges}
    s, g = by[start], by[goal]
    if s.edge == g.edge:
        return [(s,)]
    span = (g.phi_deg - s.phi_deg) % 360.0
    between = sorted(
        (e for e in edges if 0.0 < (e.phi_deg - s.phi_deg) % 360.0 < span),
        key=lambda e: (e.phi_deg - s.phi_deg) % 360.0,
    )
    out: list[tuple[JocEdge, ...]] = []
    for size in range(len(between) + 1):
        for mid in itertools.combinations(between, size):
            out.append((s, *mid, g))
            if len(out) >= max_sequences:
                return out
    return out


@dataclass(frozen=True, slots=True, eq=False)
class _Turn:
    j: JocEdge
    k: JocEdge
    delta_deg: float
    convergent: bool
    d_j: float
    d_k: float
    a_q: float
    p_q: float
    kappa_lo: float
    kappa_hi: float


def _turn_geometry(j: JocEdge, k: JocEdge) -> _Turn:
    delta = (k.phi_deg - j.phi_deg) % 360.0
    q = k.hull_index + 1
    m = len(j.along_mm)
    p_idx, q_idx = k.hull_index % m, q % m
    a_p, p_p = j.vertex_frame(p_idx)
    a_q, p_q = j.vertex_frame(q_idx)
    # Ordinary turns need theta+ - theta- = delta < 180 - 2 margins; beyond, converge.
    convergent = delta > 180.0 - 2.0 * _ANGLE_MARGIN_DEG - 0.05
    d_j = d_k = 0.0
    if not convergent and abs(p_q - p_p) > 1e-12:
        v_x = a_p - p_p * (a_q - a_p) / (p_q - p_p)  # where e_k's line meets e_j's
        d_j = -v_x
        d_k = math.hypot(v_x - a_q, p_q)
    lo = hi = 0.0
    if convergent:
        settle = 0.8 * min(k.beta_j_deg, k.exterior_j_deg)
        lo = max(0.05, delta - 180.0 + 2.0 * _ANGLE_MARGIN_DEG + 0.05)
        hi = settle
    return _Turn(j, k, delta, convergent, d_j, d_k, a_q, p_q, lo, hi)


def _turn_radius(turn: _Turn, r_plus: float, raise_deg: float, drop_deg: float) -> float:
    """Contact radius after a turn: (3.6) for ordinary turns, the far-vertex form for
    convergent ones (identical at zero mis-alignment)."""
    cp, sp = math.cos(math.radians(raise_deg)), math.sin(math.radians(raise_deg))
    cm = math.cos(math.radians(drop_deg))
    if not turn.convergent:
        return (r_plus - turn.d_j) * cp / cm - (turn.k.length_mm + turn.d_k)
    return ((r_plus + turn.a_q) * cp - turn.p_q * sp) / cm - turn.k.length_mm


def turn_radius_mm(
    edge_from: JocEdge, edge_to: JocEdge, r_plus_mm: float, raise_deg: float, drop_deg: float
) -> float:
    """Contact radius (mm) on ``edge_to`` after a turn from ``edge_from`` at ``r_plus_mm``.

    (3.6) ``r^- = (r^+ - d_j) cos(theta^+) / cos(theta^-) - (l_k + d_k)`` for an ordinary
    turn; for a convergent one (transition near or beyond 180 deg) the far-vertex form of
    the module docstring.
    """
    return _turn_radius(_turn_geometry(edge_from, edge_to), r_plus_mm, raise_deg, drop_deg)


def _drift_mm(turn: _Turn, r_plus: float, r_minus: float, raise_deg: float, drop_deg: float
              ) -> float:
    sp = math.sin(math.radians(raise_deg))
    sm = math.sin(math.radians(drop_deg))
    if not turn.convergent:
        return (r_plus - turn.d_j) * sp - (r_minus + turn.k.length_mm + turn.d_k) * sm
    y_q = (r_plus + turn.a_q) * sp + turn.p_q * math.cos(math.radians(raise_deg))
    return y_q - (r_minus + turn.k.length_mm) * sm


def _release_radius(e: JocEdge, st: OneJocStation) -> float:
    worst = max(abs(e.jog_min_deg), e.jog_max_deg)
    cos_w = math.cos(math.radians(worst))
    return _SPEED_MARGIN * st.belt_speed_mm_s / (st.omega_drop_rad_s * cos_w)


class _NLP:
    """Variables x = [r^+_1..N, theta^+_1..N, kappa (convergent stages)]."""

    def __init__(self, seq: Sequence[JocEdge], st: OneJocStation, r_s: float, r_g: float,
                 max_sensitivity: float | None = None) -> None:
        self.max_sensitivity = max_sensitivity
        self.seq = seq
        self.st = st
        self.r_s, self.r_g = r_s, r_g
        self.turns = [_turn_geometry(a, b) for a, b in itertools.pairwise(seq)]
        self.n = len(self.turns)
        self.conv = [i for i, t in enumerate(self.turns) if t.convergent]
        self.friction_deg = math.degrees(math.atan(st.friction))

    def unpack(self, x: NDArray[np.float64]) -> tuple[list[float], list[float], list[float],
                                                     list[float], list[float]]:
        n = self.n
        rp = [float(v) for v in x[:n]]
        tp = [float(v) for v in x[n:2 * n]]
        kap = [0.0] * n
        for c, i in enumerate(self.conv):
            kap[i] = float(x[2 * n + c])
        tm = [tp[i] - self.turns[i].delta_deg + kap[i] for i in range(n)]
        rm = [_turn_radius(self.turns[i], rp[i], tp[i], tm[i]) for i in range(n)]
        return rp, tp, tm, rm, kap

    def _t(self, e: JocEdge, r_a: float, r_b: float) -> float:
        alpha = min(abs(e.jog_min_deg), abs(e.jog_max_deg))
        return _K_JOG * math.cos(math.radians(alpha)) / (self.st.belt_speed_mm_s * max(r_a + r_b,
                                                                                       1e-9))

    def objective(self, x: NDArray[np.float64]) -> float:
        rp, tp, tm, rm, _ = self.unpack(x)
        ws, v = self.st.push_speed_dps, self.st.belt_speed_mm_s
        total = 0.0
        prev = self.r_s
        for i, t in enumerate(self.turns):
            g = rp[i] - prev
            total += self._t(t.j, rp[i], prev) * g * g
            total += tp[i] / ws - tm[i] / ws + _drift_mm(t, rp[i], rm[i], tp[i], tm[i]) / v
            prev = rm[i]
        g_n = self.r_g - prev
        total += self._t(self.seq[-1], self.r_g, prev) * g_n * g_n
        return total

    def constraints(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """All inequalities as values >= 0 (3.8-3.14 and the jog releases)."""
        rp, tp, tm, rm, _ = self.unpack(x)
        st = self.st
        wd = st.omega_drop_rad_s
        c: list[float] = []
        prev = self.r_s
        for i, t in enumerate(self.turns):
            j, k = t.j, t.k
            c += [rp[i] - j.min_stable_radius_mm, j.r_max_mm - rp[i], rp[i] - j.r_min_mm - 1e-6]
            c += [rm[i] - k.min_stable_radius_mm, k.r_max_mm - rm[i], rm[i] - k.r_min_mm - 1e-6]
            c += [tp[i], 90.0 - _ANGLE_MARGIN_DEG - tp[i]]
            c += [-tm[i], tm[i] + 90.0 - _ANGLE_MARGIN_DEG]
            cp, sp = math.cos(math.radians(tp[i])), math.sin(math.radians(tp[i]))
            xs = (rp[i] + j.along_mm) * cp - j.perp_mm * sp
            c += [float(v) - st.belt_near_mm - 1e-6 for v in xs]  # (3.12)
            if st.belt_width_mm is not None:  # and the far side of the belt
                c.append(st.belt_width_mm - 1e-6 - float(xs.max()))
            c.append(wd * rp[i] * cp - _SPEED_MARGIN * st.belt_speed_mm_s)  # (3.13)
            drift_s = _drift_mm(t, rp[i], rm[i], tp[i], tm[i]) / st.belt_speed_mm_s
            c.append(drift_s - (tp[i] - tm[i]) / st.drop_speed_dps - _TIME_MARGIN_S)  # (3.14)
            if t.convergent:  # the landing pivot on q, without slip
                c.append(self.friction_deg - _ANGLE_MARGIN_DEG - abs(tm[i]))
            if self.max_sensitivity is not None:
                _, d_up, d_dn = _turn_partials(t, rp[i], tp[i], tm[i])
                c += [self.max_sensitivity - abs(d_up), self.max_sensitivity - abs(d_dn)]
            rel = _release_radius(j, st)
            if i > 0:
                c += [rp[i] - rel, prev - rel]
            elif self.r_s >= rel:
                c.append(rp[i] - rel)
            prev = rm[i]
        if self.n and self.r_g >= _release_radius(self.seq[-1], st):
            c.append(prev - _release_radius(self.seq[-1], st))
        return np.array(c)

    def bounds(self) -> list[tuple[float, float]]:
        b: list[tuple[float, float]] = []
        for t in self.turns:
            lo = max(t.j.min_stable_radius_mm, t.j.r_min_mm)
            b.append((lo, max(lo, t.j.r_max_mm)))
        for t in self.turns:
            kap_hi = t.kappa_hi if t.convergent else 0.0
            lo = max(0.0, t.delta_deg - kap_hi - 90.0 + _ANGLE_MARGIN_DEG)
            b.append((lo, 90.0 - _ANGLE_MARGIN_DEG))
        for i in self.conv:
            t = self.turns[i]
            b.append((t.kappa_lo, max(t.kappa_lo, t.kappa_hi)))
        return b


def _slipping_convergent_turn(nlp: _NLP) -> str | None:
    """Why a convergent turn of the sequence cannot land without slip, or None.

    The part lands on the far vertex q of the new edge with the fence at theta^- and must
    pivot onto the edge without slip: the belt drags it along -y, which leaves the
    contact's friction cone once ``|theta^-|`` exceeds the friction angle ``atan(mu)``
    (in the twin the part then slides down the fence, lands off the planned radius or
    falls off the fence's end). The smallest ``|theta^-|`` a convergent turn reaches is
    ``delta - kappa_max - (90 - margin)``.
    """
    for t in nlp.turns:
        if not t.convergent:
            continue
        least = max(0.0, t.delta_deg - t.kappa_hi - (90.0 - _ANGLE_MARGIN_DEG))
        if least > nlp.friction_deg - _ANGLE_MARGIN_DEG:
            need = math.tan(math.radians(least + _ANGLE_MARGIN_DEG))
            return (f"the convergent turn from edge {list(t.j.edge)} to {list(t.k.edge)} lands "
                    f"the part on a vertex with the fence lowered at least {least:.1f} deg, "
                    f"beyond the fence's friction angle {nlp.friction_deg:.1f} deg (friction "
                    f"{nlp.st.friction:g}): the part would slide down the fence while it "
                    f"pivots onto the new edge; a convergent turn needs a fence friction of "
                    f"at least {need:.3g}")
    return None


def _turn_time_bound_s(nlp: _NLP) -> float:
    """Lower bound (s) on any plan through the sequence: raise plus re-raise of each turn."""
    return sum(t.delta_deg - (t.kappa_hi if t.convergent else 0.0) for t in nlp.turns) / (
        nlp.st.push_speed_dps
    )


def _solve_sequence(
    nlp: _NLP, rng: np.random.Generator, starts: int
) -> list[NDArray[np.float64]]:
    """Feasible local optima of one sequence's NLP from several starts."""
    bounds = nlp.bounds()
    if any(lo > hi + 1e-12 for lo, hi in bounds):
        return []
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    eqs = []
    # Radii too small to release the part in a jog stay untouched (g = 0).
    if nlp.n and nlp.r_s < _release_radius(nlp.seq[0], nlp.st):
        eqs.append({"type": "eq", "fun": lambda x: np.array([x[0] - nlp.r_s])})
    if nlp.n and nlp.r_g < _release_radius(nlp.seq[-1], nlp.st):
        eqs.append({"type": "eq", "fun": lambda x: np.array([nlp.unpack(x)[3][-1] - nlp.r_g])})
    cons = [{"type": "ineq", "fun": nlp.constraints}, *eqs]
    found: list[NDArray[np.float64]] = []
    x0s = [0.5 * (lo + hi)] + [lo + rng.random(len(lo)) * (hi - lo) for _ in range(starts - 1)]
    for x0 in x0s:
        try:
            res = minimize(nlp.objective, x0, method="SLSQP", bounds=bounds, constraints=cons,
                           options={"maxiter": 300, "ftol": 1e-10})
        except (ValueError, ZeroDivisionError, OverflowError):
            continue
        x = np.clip(np.asarray(res.x, dtype=np.float64), lo, hi)
        if not np.all(np.isfinite(x)):
            continue
        if float(np.min(nlp.constraints(x))) < -1e-7:
            continue
        if any(abs(float(np.asarray(e["fun"](x))[0])) > 1e-7 for e in eqs):  # type: ignore[operator]
            continue
        found.append(x)
        # Two starts agreeing on the best optimum: the remaining starts rarely beat it.
        objs = sorted(nlp.objective(f) for f in found)
        if len(objs) >= 2 and objs[1] - objs[0] <= 1e-6 * max(1.0, abs(objs[0])):
            break
    return found


def _build_steps(
    nlp: _NLP, x: NDArray[np.float64], *, max_jogs: int
) -> tuple[list[JogStep | TurnStep], list[StageSolution], float]:
    rp, tp, tm, rm, kap = nlp.unpack(x)
    steps: list[JogStep | TurnStep] = []
    sols: list[StageSolution] = []
    r = nlp.r_s

    def jogs(e: JocEdge, r_from: float, r_to: float) -> float:
        cur = r_from
        for a in jog_series(r_from, r_to, e, max_jogs=max_jogs):
            c = math.cos(math.radians(a))
            cur = cur * c if a > 0 else cur / c
            steps.append(JogStep(a, e.edge, cur))
        if steps and isinstance(steps[-1], JogStep) and steps[-1].edge_after == e.edge:
            last = steps[-1]
            steps[-1] = JogStep(last.angle_deg, last.edge_after, r_to)  # exact by construction
        return r_to

    for i, t in enumerate(nlp.turns):
        r = jogs(t.j, r, rp[i])
        steps.append(TurnStep(tp[i], tm[i], t.k.edge, rm[i], convergent=t.convergent))
        sols.append(StageSolution(t.j.edge, t.k.edge, rp[i] - (nlp.r_s if i == 0 else rm[i - 1]),
                                  rp[i], rm[i], tp[i], tm[i], kap[i]))
        r = rm[i]
    g_n = nlp.r_g - r
    jogs(nlp.seq[-1], r, nlp.r_g)
    return steps, sols, g_n


def _turn_partials(t: _Turn, r_plus: float, up_deg: float, dn_deg: float
                   ) -> tuple[float, float, float]:
    """(3.19)-(3.21): d r^-/d r^+, d r^-/d theta^+ and d r^-/d theta^- (mm per deg)."""
    cp, sp = math.cos(math.radians(up_deg)), math.sin(math.radians(up_deg))
    cm, sm = math.cos(math.radians(dn_deg)), math.sin(math.radians(dn_deg))
    if t.convergent:  # the far-vertex form of r^-
        base = r_plus + t.a_q
        d_up = (-base * sp - t.p_q * cp) / cm
        d_dn = (base * cp - t.p_q * sp) * sm / (cm * cm)
    else:
        base = r_plus - t.d_j
        d_up = -base * sp / cm
        d_dn = base * cp * sm / (cm * cm)
    return cp / cm, math.radians(d_up), math.radians(d_dn)


def _sensitivity(nlp: _NLP, sols: Sequence[StageSolution]) -> tuple[TurnSensitivity, ...]:
    out = []
    for n, (t, s) in enumerate(zip(nlp.turns, sols, strict=True), 1):
        d_r, d_up, d_dn = _turn_partials(t, s.r_plus_mm, s.raise_deg, s.drop_deg)
        out.append(TurnSensitivity(n, d_r, d_up, d_dn))
    return tuple(out)


def _belt_limit(e: JocEdge, r: float, station: OneJocStation, what: str) -> str:
    """Why the part at ``r`` on ``e`` is off the belt (less its margin): the binding edge."""
    near = station.belt_near_mm - (r + float(e.along_mm.min()))
    far = -math.inf
    if station.belt_width_mm is not None:
        reach = np.hypot(r + e.along_mm, e.perp_mm)
        far = float(reach.max()) - station.belt_width_mm
    if near >= far:
        how, side, excess = "lies", "left", near
    else:
        how, side, excess = "swings (as the fence turns)", "right", far
    return (f"{what}: at r = {r:g} mm on edge {list(e.edge)} the part {how} {excess:.0f} mm "
            f"past the belt's {side} edge (margin {BELT_MARGIN_MM:g} mm); widen the belt or "
            f"move the pivot")


def _check_config(edges: Sequence[JocEdge], cfg: tuple[Sequence[int], float], what: str,
                  part: Part, station: OneJocStation) -> tuple[JocEdge, float]:
    edge, r = cfg
    try:
        key = (int(edge[0]), int(edge[1]))
    except (TypeError, ValueError, IndexError) as exc:
        raise InvalidParameters(f"{what}: expected an edge [i, j], got {edge!r}") from exc
    by = {e.edge: e for e in edges}
    if key not in by:
        hull = set(part.hull_edges)
        why = (
            "is a hull edge but not a stable one (or metastable)" if key in hull
            else "is not a hull edge taken counter-clockwise"
        )
        raise InvalidParameters(
            f"{what}: edge {list(key)} {why}; the part's stable edges are "
            f"{[list(k) for k in by]}"
        )
    e = by[key]
    r = float(r)
    lo_fence = max(0.0, -float(e.along_mm.min()))
    hi_fence = station.fence_length_mm - e.length_mm
    if (math.isfinite(r) and lo_fence < r <= hi_fence + 1e-9
            and not e.r_min_mm < r <= e.r_max_mm + 1e-9):
        raise NoPlanExists(_belt_limit(e, r, station, what))
    if not (math.isfinite(r) and e.r_min_mm < r <= e.r_max_mm + 1e-9):
        raise InvalidParameters(
            f"{what}: r = {r!r} mm on edge {list(key)} must be in ({e.r_min_mm:.6g}, "
            f"{e.r_max_mm:.6g}] mm (the part on the belt and the edge on the fence)"
        )
    return e, r


def plan_onejoc(
    part: Part,
    station: OneJocStation,
    start: tuple[Sequence[int], float],
    goal: tuple[Sequence[int], float],
    *,
    starts: int = 4,
    max_sequences: int = 256,
    max_jogs: int = 5000,
    max_sensitivity_mm_per_deg: float | None = None,
    rng: np.random.Generator | None = None,
) -> OneJocPlan:
    """Plan jogs and turns taking the part from ``start`` to ``goal`` (thesis §3.3).

    Parameters
    ----------
    part : Part
    station : OneJocStation
    start, goal : ((i, j), r_mm)
        Configurations: the stable edge on the fence at 0 deg and the contact radius.
    starts : int, keyword-only
        SLSQP starts per edge sequence (the midpoint of the bounds, then random ones).
    max_sequences : int, keyword-only
    max_jogs : int, keyword-only
        Refuse plans with longer jog series.
    max_sensitivity_mm_per_deg : float, keyword-only, optional
        Also require every turn's ``|d r^- / d theta^+|`` and ``|d r^- / d theta^-|``
        (3.20, 3.21) to stay below this, so that a fence angle error of a tenth of a degree
        moves the part at most a tenth of this; None (default, as in the thesis): no bound.
    rng : numpy.random.Generator, keyword-only, optional
        For the random starts; default ``numpy.random.default_rng(0)``.

    Raises
    ------
    InvalidParameters
        A start or goal that is not a stable edge or not on the belt and fence.
    NoPlanExists
        No edge sequence admits a feasible program, or the start or goal lies on the fence
        but off the belt (less its margin); the reason names what to change.
    """
    t0 = time.perf_counter()
    if starts < 1:
        raise InvalidParameters(f"starts: expected >= 1, got {starts!r}")
    if max_sensitivity_mm_per_deg is not None and not max_sensitivity_mm_per_deg > 0.0:
        raise InvalidParameters(
            f"max_sensitivity_mm_per_deg: expected a number > 0, got "
            f"{max_sensitivity_mm_per_deg!r}"
        )
    rng = np.random.default_rng(0) if rng is None else rng
    edges = joc_edges(part, station)
    es, r_s = _check_config(edges, start, "start", part, station)
    eg, r_g = _check_config(edges, goal, "goal", part, station)
    seqs = edge_sequences(edges, es.edge, eg.edge, max_sequences=max_sequences)
    best: tuple[float, float, OneJocPlan] | None = None
    reasons: list[str] = []
    for seq in seqs:
        nlp = _NLP(seq, station, r_s, r_g, max_sensitivity_mm_per_deg)
        # Branch and bound: a sequence's turns alone take at least their fence travel at
        # omega_stable; skip it when that already exceeds the best verified plan.
        if best is not None and _turn_time_bound_s(nlp) >= best[0]:
            continue
        if nlp.n == 0:
            candidates = [np.zeros(0)]
        else:
            unusable = [t.j for t in nlp.turns if t.j.min_stable_radius_mm > t.j.r_max_mm] + [
                t.k for t in nlp.turns if t.k.min_stable_radius_mm > t.k.r_max_mm]
            if unusable:
                e = unusable[0]
                reasons.append(
                    f"edge {list(e.edge)} needs a contact radius of at least "
                    f"{e.min_stable_radius_mm:.4g} mm for a stable turn but the fence and "
                    f"the belt allow at most {e.r_max_mm:.4g} mm"
                    + ("" if e.min_stable_radius_given else
                       " (a conservative estimate; measured values can be given in the "
                       "station's [onejoc] min_stable_radius_mm)")
                )
                continue
            slipping = _slipping_convergent_turn(nlp)
            if slipping is not None:
                reasons.append(slipping)
                continue
            candidates = _solve_sequence(nlp, rng, starts)
            if not candidates:
                reasons.append(
                    f"sequence {[list(e.edge) for e in seq]}: constraints 3.8-3.14 infeasible"
                )
        # Execute the sequence's local optima best objective first; the first that the
        # executor verifies represents the sequence.
        for x in sorted(candidates, key=nlp.objective):
            try:
                steps, sols, g_n = _build_steps(nlp, x, max_jogs=max_jogs)
                run: Execution = execute_onejoc_plan(part, station, es.edge, r_s, steps,
                                                     edges=edges)
            except (NoPlanExists, InvalidPlan) as exc:
                reasons.append(f"sequence {[list(e.edge) for e in seq]}: {exc}")
                continue
            if run.edge != eg.edge or abs(run.r_mm - r_g) > 1e-6:
                reasons.append(f"sequence {[list(e.edge) for e in seq]}: execution ended at "
                               f"{list(run.edge)}, r = {run.r_mm:.6g}")
                continue
            obj = nlp.objective(x)
            plan = OneJocPlan(
                part=part.name, start=(es.edge, r_s), goal=(eg.edge, r_g), steps=tuple(steps),
                stages=nlp.n, time_s=run.time_s, objective=obj,
                sequence=tuple(e.edge for e in seq), stage_solutions=tuple(sols),
                final_g_mm=g_n, sensitivity=_sensitivity(nlp, sols),
                sequences_tried=len(seqs),
            )
            if best is None or (run.time_s, obj) < best[:2]:
                best = (run.time_s, obj, plan)
            break
    if best is None:
        why = reasons[0] if reasons else "no clockwise edge sequence"
        raise NoPlanExists(
            f"part {part.name!r}: no 1JOC plan from edge {list(es.edge)} at {r_s:g} mm to edge "
            f"{list(eg.edge)} at {r_g:g} mm: {why}"
        )
    return dataclasses.replace(best[2], planning_ms=(time.perf_counter() - t0) * 1e3)
