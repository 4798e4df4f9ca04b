"""The pose vector equation and its programs (thesis §2.3.2, §2.5).

Once the reorient sequence is fixed, every push is a vector along a known unit direction
``u_k`` with an unknown length ``x_k >= lower_k`` (0 for translation pushes, the Peshkin
distance times the safety factor for reorient pushes), and the pose vector equation is

    sum_k x_k u_k = T'        (T' = goal - start - sum of centre-of-mass vectors c_i)

Three ways to choose the lengths:

* :func:`solve_distance_lp`: the LP of §2.3.2, minimise the total push distance, with
  OSQP (an ADMM QP solver run with P = 0 and solution polishing) or with HiGHS through
  ``scipy.optimize.linprog`` (dual simplex, a vertex solution);
* :func:`solve_time_mip`: the MIP of §2.5, minimise ``k_d * distance + k_p * pushes``
  with binary "this translation push is used" variables (``scipy.optimize.milp``);
* :func:`solve_two_push`: the polynomial algorithm behind "no more than two translation
  pushes" (§2.5). With the reorient count fixed, shifting ``y = x - lower`` leaves two
  equality rows, so some optimal solution of the LP over any chosen set of variables is a
  vertex with at most two nonzero ``y``; the best support of size <= 2 is therefore
  optimal for any nonnegative combination of distance and push count. Because every
  column is a unit vector, the best pair of each kind is the closest column on each side
  of the target, so the search takes O(k) for k variables (all O(k^2) pairs are kept as
  the tests' oracle).

OSQP is an ADMM method and reaches tight tolerances on these often degenerate LPs only
slowly; when it stops unpolished, its dual estimate is crossed over to a vertex with an
optimality certificate (its own dual feasible), and only without one HiGHS decides.

Every solution is *exactified*: the residual of the equality is removed by a least-norm
correction on the variables in the solution's support, so plans land on the goal to
float precision, not to the solver's tolerance.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import Bounds, LinearConstraint, linprog, milp

from planning.errors import InvalidParameters

__all__ = [
    "PushLP",
    "PushSolution",
    "is_feasible",
    "solve_distance_lp",
    "solve_time_mip",
    "solve_two_push",
    "time_objective",
]

log = logging.getLogger(__name__)

#: Equality residual (mm) below which a solution needs no correction.
_RESIDUAL_MM = 1e-11


@dataclass(frozen=True, slots=True, eq=False)
class PushLP:
    """The pose vector equation for one reorient sequence.

    Attributes
    ----------
    directions : ndarray, shape (k, 2)
        Unit push directions.
    lower_mm : ndarray, shape (k,)
        Lower bounds of the push lengths (>= 0).
    translation : ndarray of bool, shape (k,)
        True for translation pushes (they count as a push only when used), False for
        reorient pushes (always executed).
    target_mm : ndarray, shape (2,)
        ``T'``: the displacement the pushes must add up to.
    """

    directions: NDArray[np.float64]
    lower_mm: NDArray[np.float64]
    translation: NDArray[np.bool_]
    target_mm: NDArray[np.float64]

    def __post_init__(self) -> None:
        k = len(self.lower_mm)
        if self.directions.shape != (k, 2) or self.translation.shape != (k,):
            raise InvalidParameters("PushLP: directions, lower_mm and translation disagree")
        if self.target_mm.shape != (2,) or not np.all(np.isfinite(self.target_mm)):
            raise InvalidParameters("PushLP: target_mm must be a finite 2-vector")
        if not np.all(self.lower_mm >= 0.0) or not np.all(np.isfinite(self.lower_mm)):
            raise InvalidParameters("PushLP: lower_mm must be finite and >= 0")

    @property
    def n_reorients(self) -> int:
        return int(np.count_nonzero(~self.translation))

    @property
    def shifted_target_mm(self) -> NDArray[np.float64]:
        """``T''`` of §2.3.3: the target less the forced part of the reorient pushes."""
        t: NDArray[np.float64] = self.target_mm - self.lower_mm @ self.directions
        return t


@dataclass(frozen=True, slots=True, eq=False)
class PushSolution:
    """Push lengths solving a :class:`PushLP`.

    Attributes
    ----------
    x_mm : ndarray, shape (k,)
    objective : float
        The program's own objective (mm for the distance LP, s for the time MIP).
    solver : str
        "osqp", "highs", "milp" or "two-push".
    residual_mm : float
        ``|sum x_k u_k - T'|`` after exactification.
    """

    x_mm: NDArray[np.float64]
    objective: float
    solver: str
    residual_mm: float

    @property
    def distance_mm(self) -> float:
        return float(np.sum(self.x_mm))


def time_objective(lp: PushLP, x_mm: NDArray[np.float64], *, k_d: float, k_p: float,
                   used_tol_mm: float = 1e-9) -> float:
    """``k_d * sum(x) + k_p * (reorients + translations with x > used_tol_mm)`` (s)."""
    used = int(np.count_nonzero(lp.translation & (x_mm > used_tol_mm)))
    return float(k_d * np.sum(x_mm) + k_p * (lp.n_reorients + used))


def _scale(lp: PushLP) -> float:
    return max(1.0, float(np.abs(lp.target_mm).max()), float(lp.lower_mm.sum()))


def _exactify(lp: PushLP, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Clip to the bounds and remove the equality residual on the solution's support."""
    x = np.maximum(np.asarray(x, dtype=np.float64), lp.lower_mm)
    for _ in range(3):
        res = lp.target_mm - x @ lp.directions
        if float(np.hypot(*res)) <= _RESIDUAL_MM * _scale(lp):
            break
        slack = x - lp.lower_mm
        support = np.flatnonzero(slack > 1e-9 * _scale(lp))
        if len(support) == 0:
            support = np.arange(len(x))
        u = lp.directions[support].T  # (2, s)
        dx = np.linalg.lstsq(u, res, rcond=None)[0]
        x_new = x.copy()
        x_new[support] += dx
        if np.any(x_new < lp.lower_mm - 1e-12 * _scale(lp)):
            # Fall back to all variables (least-norm), then clip again.
            dx = np.linalg.lstsq(lp.directions.T, res, rcond=None)[0]
            x_new = np.maximum(x + dx, lp.lower_mm)
        x = np.maximum(x_new, lp.lower_mm)
    res = lp.target_mm - x @ lp.directions
    return x, float(np.hypot(*res))


def is_feasible(lp: PushLP) -> bool:
    """Exact feasibility: whether ``T''`` lies in the cone of the push directions."""
    return _best_support(lp, k_d=1.0, k_p=0.0) is not None


def _best_support(lp: PushLP, *, k_d: float, k_p: float) -> NDArray[np.float64] | None:
    """The cheapest support of size 0, 1 or 2 of the shifted problem, in O(k); or None.

    Every column is a unit vector, so writing ``T''`` (length L) as ``y_i u_i + y_j u_j``
    with ``u_i`` at angle a on one side of ``T''`` and ``u_j`` at angle b on the other costs
    ``y_i + y_j = L cos((a - b) / 2) / cos((a + b) / 2)``, increasing in both a and b (for
    a + b < 180 deg; otherwise the pair cannot reach ``T''``). Within each class of pairs
    (reorient/translation on each side; translations carry the set-up cost) the best pair
    is therefore the closest column of that class on each side, and the optimum is the
    best of those four pairs and of the single columns parallel to ``T''``.
    """
    t = lp.shifted_target_mm
    u = lp.directions
    scale = _scale(lp)
    tnorm = float(np.hypot(*t))
    x0 = lp.lower_mm.copy()
    if tnorm <= 1e-12 * scale:
        return x0
    ang = np.arctan2(u[:, 1] * t[0] - u[:, 0] * t[1], u @ t)  # angle of u_k from T''
    best: NDArray[np.float64] | None = None
    best_cost = math.inf

    def consider(idx: list[int], y: list[float]) -> None:
        nonlocal best, best_cost
        cost = k_d * float(sum(y)) + k_p * sum(
            1 for i, v in zip(idx, y, strict=True) if lp.translation[i] and v > 0.0
        )
        if cost < best_cost - 1e-12 * max(1.0, cost):
            x = x0.copy()
            for i, v in zip(idx, y, strict=True):
                x[i] += v
            best, best_cost = x, cost

    par = np.flatnonzero(np.abs(ang) <= 1e-12)
    for is_t in (False, True):
        cand = par[lp.translation[par] == is_t]
        if len(cand):
            consider([int(cand[0])], [tnorm * float(np.cos(ang[cand[0]]))])
    left_all = ang > 1e-12
    right_all = ang < -1e-12
    picks: dict[tuple[bool, bool], tuple[int, int]] = {}
    for lt in (False, True):
        lm = left_all & (lp.translation == lt)
        if not lm.any():
            continue
        i = int(np.flatnonzero(lm)[np.argmin(ang[lm])])
        for rt in (False, True):
            rm = right_all & (lp.translation == rt)
            if not rm.any():
                continue
            j = int(np.flatnonzero(rm)[np.argmax(ang[rm])])
            picks[(lt, rt)] = (i, j)
    for i, j in picks.values():
        a, b = float(ang[i]), float(-ang[j])
        if a + b >= math.pi - 1e-12:
            continue
        m = np.array([u[i], u[j]]).T
        y = np.linalg.solve(m, t)
        if np.all(y >= -1e-12 * scale):
            consider([i, j], [max(float(y[0]), 0.0), max(float(y[1]), 0.0)])
    return best


def _best_support_bruteforce(lp: PushLP, *, k_d: float, k_p: float) -> NDArray[np.float64] | None:
    """All supports of size 0, 1, 2, O(k^2): the test oracle of :func:`_best_support`."""
    t = lp.shifted_target_mm
    u = lp.directions
    k = len(u)
    scale = _scale(lp)
    tol = 1e-12 * scale
    best: NDArray[np.float64] | None = None
    best_cost = math.inf
    base = lp.lower_mm.copy()

    def consider(y: NDArray[np.float64]) -> None:
        nonlocal best, best_cost
        x = base + y
        cost = time_objective(lp, x, k_d=k_d, k_p=k_p, used_tol_mm=tol) if k_p else float(
            k_d * np.sum(x)
        )
        if cost < best_cost - 1e-12 * max(1.0, abs(cost)):
            best, best_cost = x, cost

    tnorm = float(np.hypot(*t))
    if tnorm <= tol:
        consider(np.zeros(k))
        return best
    # Single directions parallel to T''.
    cross1 = u[:, 0] * t[1] - u[:, 1] * t[0]
    dot1 = u @ t
    for i in np.flatnonzero((np.abs(cross1) <= 1e-12 * tnorm) & (dot1 > 0.0)):
        y = np.zeros(k)
        y[i] = dot1[i]
        consider(y)
    # Pairs: y_i u_i + y_j u_j = t.
    ii, jj = np.triu_indices(k, 1)
    det = u[ii, 0] * u[jj, 1] - u[ii, 1] * u[jj, 0]
    ok = np.abs(det) > 1e-12
    ii, jj, det = ii[ok], jj[ok], det[ok]
    yi = (t[0] * u[jj, 1] - t[1] * u[jj, 0]) / det
    yj = (u[ii, 0] * t[1] - u[ii, 1] * t[0]) / det
    good = (yi >= -tol) & (yj >= -tol)
    if np.any(good):
        ii, jj, yi, yj = ii[good], jj[good], np.maximum(yi[good], 0.0), np.maximum(yj[good], 0.0)
        cost = k_d * (yi + yj)
        if k_p:
            cost = cost + k_p * (lp.translation[ii] & (yi > tol)) + k_p * (
                lp.translation[jj] & (yj > tol)
            )
        order = np.argsort(cost, kind="stable")[:4]
        for n in order:
            y = np.zeros(k)
            y[ii[n]] = yi[n]
            y[jj[n]] = yj[n]
            consider(y)
    return best


def solve_two_push(lp: PushLP, *, k_d: float = 1.0, k_p: float = 0.0) -> PushSolution | None:
    """Exact minimum of ``k_d * distance + k_p * pushes`` by support enumeration (§2.5).

    With ``k_p = 0`` and ``k_d = 1`` this is the distance LP's exact optimum. Returns None
    when the pose vector equation has no solution for this sequence.
    """
    _check_costs(k_d, k_p)
    x = _best_support(lp, k_d=k_d, k_p=k_p)
    if x is None:
        return None
    x, res = _exactify(lp, x)
    obj = time_objective(lp, x, k_d=k_d, k_p=k_p) if k_p else float(k_d * np.sum(x))
    return PushSolution(x_mm=x, objective=obj, solver="two-push", residual_mm=res)


def _check_costs(k_d: float, k_p: float) -> None:
    if not (math.isfinite(k_d) and k_d > 0.0):
        raise InvalidParameters(f"k_d: expected a number > 0 (s/mm), got {k_d!r}")
    if not (math.isfinite(k_p) and k_p >= 0.0):
        raise InvalidParameters(f"k_p: expected a number >= 0 (s/push), got {k_p!r}")


def solve_distance_lp(lp: PushLP, *, solver: str = "osqp") -> PushSolution | None:
    """Minimise the total push distance (the LP of §2.3.2).

    Parameters
    ----------
    lp : PushLP
    solver : {"osqp", "highs"}, keyword-only

    Returns
    -------
    PushSolution or None
        None when the LP is infeasible.

    Raises
    ------
    InvalidParameters
        An unknown solver.
    RuntimeError
        The solver neither solved the LP nor proved it infeasible.
    """
    k = len(lp.lower_mm)
    if solver == "highs":
        res = linprog(
            np.ones(k),
            A_eq=lp.directions.T,
            b_eq=lp.target_mm,
            bounds=list(zip(lp.lower_mm, [None] * k, strict=True)),
            method="highs",
            options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        )
        if res.status == 2:
            return None
        if res.status != 0:
            raise RuntimeError(f"HiGHS failed on the pose LP: {res.message}")
        x = np.asarray(res.x, dtype=np.float64)
    elif solver == "osqp":
        got = _solve_osqp(lp)
        if got is None:
            return None
        x, solver = got
    else:
        raise InvalidParameters(f"solver: expected 'osqp' or 'highs', got {solver!r}")
    x, resid = _exactify(lp, x)
    return PushSolution(x_mm=x, objective=float(np.sum(x)), solver=solver, residual_mm=resid)


def _solve_osqp(lp: PushLP) -> tuple[NDArray[np.float64], str] | None:
    """OSQP on the shifted, scaled LP; a crossover to a certified vertex when ADMM stalls.

    OSQP is an ADMM method: it reaches the tolerances of a degenerate LP only slowly, and
    the pose LPs (many nearly parallel push directions) often are. When it stops without
    a polished solution, its dual estimate ``w`` (2 numbers) still points at the optimal
    basis: the pairs of columns with the smallest reduced costs ``1 - u_k . w`` are tried,
    and a pair is accepted only with an optimality certificate (its own dual is feasible,
    ``u_k . w_pair <= 1`` for every k). Without one, HiGHS decides (logged).
    """
    k = len(lp.lower_mm)
    t2 = lp.shifted_target_mm
    sc = 1.0 / max(1.0, float(np.abs(t2).max()))
    a = sp.vstack([sp.csc_matrix(lp.directions.T), sp.identity(k, format="csc")]).tocsc()
    lo = np.concatenate([t2 * sc, np.zeros(k)])
    hi = np.concatenate([t2 * sc, np.full(k, np.inf)])
    prob = osqp.OSQP()
    prob.setup(
        sp.csc_matrix((k, k)), np.ones(k), a, lo, hi,
        verbose=False, eps_abs=1e-6, eps_rel=1e-6, eps_prim_inf=1e-7, eps_dual_inf=1e-7,
        polishing=True, max_iter=2_000, rho=0.1,
    )
    out = prob.solve(raise_error=False)
    status = out.info.status_val
    if status in (
        osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
        osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
    ):
        return None
    if status == osqp.SolverStatus.OSQP_SOLVED and out.info.status_polish == 1:
        return lp.lower_mm + np.maximum(np.asarray(out.x, dtype=np.float64), 0.0) / sc, "osqp"
    if out.y is not None and np.all(np.isfinite(out.y[:2])):
        x = _crossover(lp, -np.asarray(out.y[:2], dtype=np.float64))
        if x is not None:
            return x, "osqp+crossover"
    log.warning(
        "OSQP stopped with status %r on a pose LP and no certified vertex; using HiGHS",
        out.info.status,
    )
    res = linprog(
        np.ones(k), A_eq=lp.directions.T, b_eq=lp.target_mm,
        bounds=list(zip(lp.lower_mm, [None] * k, strict=True)), method="highs",
    )
    if res.status == 2:
        return None
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on the pose LP: {res.message}")
    return np.asarray(res.x, dtype=np.float64), "highs"


def _crossover(lp: PushLP, w: NDArray[np.float64], *, top: int = 24) -> NDArray[np.float64] | None:
    """A certified optimal vertex from an approximate dual ``w`` (see :func:`_solve_osqp`)."""
    u = lp.directions
    t2 = lp.shifted_target_mm
    rc = np.abs(1.0 - u @ w)
    cand = np.argsort(rc, kind="stable")[:top]
    best: NDArray[np.float64] | None = None
    best_cost = math.inf
    for n, i in enumerate(cand):
        for j in cand[n + 1:]:
            m = np.array([u[i], u[j]])  # rows u_i, u_j
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            y = np.linalg.solve(m.T, t2)
            if np.any(y < -1e-12 * max(1.0, float(np.abs(t2).max()))):
                continue
            w_pair = np.linalg.solve(m, np.ones(2))
            if float(np.max(u @ w_pair)) > 1.0 + 1e-9:
                continue
            cost = float(y.sum())
            if cost < best_cost:
                x = lp.lower_mm.copy()
                x[i] += max(y[0], 0.0)
                x[j] += max(y[1], 0.0)
                best, best_cost = x, cost
    return best


def solve_time_mip(
    lp: PushLP, *, k_d: float, k_p: float, upper_s: float | None = None
) -> PushSolution | None:
    """Minimise ``k_d * distance + k_p * pushes`` (the MIP of §2.5) with HiGHS' branch and cut.

    Parameters
    ----------
    lp : PushLP
    k_d : float, keyword-only
        Seconds per mm pushed.
    k_p : float, keyword-only
        Seconds per push (set-up time).
    upper_s : float, keyword-only, optional
        Cost of any known feasible solution; it bounds every push length in an optimal
        solution and so gives the big-M of the formulation. Default: the distance LP's.

    Returns
    -------
    PushSolution or None
        None when infeasible.
    """
    _check_costs(k_d, k_p)
    if upper_s is None:
        seed = solve_two_push(lp)
        if seed is None:
            return None
        upper_s = time_objective(lp, seed.x_mm, k_d=k_d, k_p=k_p)
    k = len(lp.lower_mm)
    trans = np.flatnonzero(lp.translation)
    nt = len(trans)
    big_m = upper_s / k_d * 1.01 + 1.0
    c = np.concatenate([np.full(k, k_d), np.full(nt, k_p)])
    rows_eq = np.hstack([lp.directions.T, np.zeros((2, nt))])
    cons = [LinearConstraint(rows_eq, lp.target_mm, lp.target_mm)]
    if nt:
        link = np.zeros((nt, k + nt))
        link[np.arange(nt), trans] = 1.0
        link[np.arange(nt), k + np.arange(nt)] = -big_m
        # x_t <= M alpha_t. The thesis also has M x_t >= alpha_t; a minimisation never sets
        # alpha_t = 1 with x_t = 0 (it only costs k_p), so that row is left out.
        cons.append(LinearConstraint(link, -np.inf, 0.0))
    lb = np.concatenate([lp.lower_mm, np.zeros(nt)])
    ub = np.concatenate([np.full(k, big_m + lp.lower_mm.max(initial=0.0)), np.ones(nt)])
    integrality = np.concatenate([np.zeros(k), np.ones(nt)])
    res = milp(
        c, constraints=cons, bounds=Bounds(lb, ub), integrality=integrality,
        options={"mip_rel_gap": 1e-9},
    )
    if res.status == 2:
        return None
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"milp failed on the pose MIP: {res.message}")
    x = np.asarray(res.x[:k], dtype=np.float64)
    alpha = np.round(res.x[k:])
    # Translations the MIP switched off are exactly zero.
    x[trans[alpha < 0.5]] = 0.0
    x, resid = _exactify(lp, x)
    return PushSolution(
        x_mm=x, objective=time_objective(lp, x, k_d=k_d, k_p=k_p), solver="milp",
        residual_mm=resid,
    )
