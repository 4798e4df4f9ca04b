"""Build the :class:`~planning.orienting.model.OrientingModel` the planners search (thesis §5.2.6).

One or several parts, a curtain and the planner's minimum action range go in; stable
states (with their resting ranges, diameters and curtain readings), per-state action
ranges and symmetry come out. This is the only place the mechanics meet the planners.

Symmetry (§5.5.2 cases 4 and 6). States of one part that a rotation of the part's push
function (sensorless) or *sensed* push-diameter function (sensor-based) maps onto each
other share a ``symmetry_class``: no action and no reading can ever tell them apart, so a
plan orients the part up to that symmetry. "Sensed" means the diameters are compared
through the curtain: two states whose reading ranges are identical are the same
diameter value for this station (§5.5.2 counts "sensed diameter values"), so a part
whose diameters differ by less than the curtain resolves is symmetric for it.

Recognising several parts (§5.7.2). :func:`same_push_diameter_function`,
:func:`recognition_obstacle` and :func:`check_recognizable` give the reasons of
Lemma 5.7 and Theorem 5.8 in words a person can act on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from planning.errors import InvalidParameters, NotRecognizable, SearchBudgetExceeded
from planning.mechanics.push import (
    DIAMETER_REL_TOL,
    SYMMETRY_TOL_DEG,
    PushAlign,
    action_range_table,
    push_align,
    symmetry_shift,
)
from planning.mechanics.station import StationGeometry
from planning.mechanics.workspace import Workspace
from planning.orienting.model import ActionRangeTable, OrientingModel, StableState
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "build_model",
    "check_recognizable",
    "executable_actions",
    "on_station",
    "readings",
    "recognition_obstacle",
    "same_push_diameter_function",
    "same_push_function",
    "sensed_symmetry_shift",
]


def readings(pa: PushAlign, curtain: Curtain) -> NDArray[np.int64]:
    """Inclusive reading range of each state of ``pa``, shape (n, 2).

    A diameter is known only to a tolerance: the mechanics snap near-equal diameters to
    one value (chains of them, so a snapped value can move by more than
    ``DIAMETER_REL_TOL`` times the part size), while the curtain sees the resting hull's
    true height. The range therefore covers both the snapped diameter and the true
    height, each widened by ``noise_mm`` and that tolerance: a state whose ``d +- noise``
    lies close to a beam height holds both readings, never only the one the snapped
    value falls on (a 99.839993 mm diameter snapped above the beam at 99.84 mm was
    labelled 43 where the curtain reads 42).
    """
    d = np.asarray(pa.diameter_mm, dtype=np.float64)
    true = _resting_heights(pa.part, np.asarray(pa.theta_deg, dtype=np.float64))
    both = np.stack([np.minimum(d, true), np.maximum(d, true)], axis=1)
    return curtain.readings(both, tol_mm=DIAMETER_REL_TOL * pa.part.size_mm)


def _resting_heights(part: Part, theta_deg: NDArray[np.float64]) -> NDArray[np.float64]:
    """Height of the hull above the fence at each resting orientation, mm (as
    :func:`planning.orienting.simulate.resting_edge` measures it), in chunks of states."""
    q = part.hull_points - part.com
    out = np.empty(theta_deg.size, dtype=np.float64)
    for a in range(0, theta_deg.size, 512):
        t = np.deg2rad(theta_deg[a : a + 512])[:, None]
        y = q[None, :, 0] * np.sin(t) + q[None, :, 1] * np.cos(t)
        out[a : a + 512] = y.max(axis=1) - y.min(axis=1)
    return out


def sensed_symmetry_shift(pa: PushAlign, curtain: Curtain | None) -> int:
    """State shift of the push function's symmetry (``curtain`` None) or of the sensed
    push-diameter function's (reading ranges must repeat too); n when asymmetric."""
    if curtain is None:
        return symmetry_shift(pa)
    return symmetry_shift(pa, values=readings(pa, curtain))


def _check_parts(parts: Part | Sequence[Part]) -> tuple[Part, ...]:
    plist = (parts,) if isinstance(parts, Part) else tuple(parts)
    if not plist:
        raise InvalidParameters("parts: expected at least one part")
    for p in plist:
        if not isinstance(p, Part):
            raise InvalidParameters(f"parts: expected Part objects, got {type(p).__name__}")
    names = [p.name for p in plist]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InvalidParameters(f"parts: part names must be unique, {dup} appear twice")
    return plist


def build_model(
    parts: Part | Sequence[Part],
    curtain: Curtain,
    *,
    min_action_range_deg: float = 5.0,
    sensorless: bool = False,
    station: StationGeometry | None = None,
    supports: int = 50,
    deadline: float | None = None,
) -> OrientingModel:
    """The orienting model of one or several parts on a station.

    Parameters
    ----------
    parts : Part or sequence of Part
        Part names must be unique (plans name parts).
    curtain : Curtain
        Gives each state's inclusive reading range (noise included).
    min_action_range_deg : float, keyword-only
        Narrowest overlap range a plan may use (§4.3), in [0, 360).
    sensorless : bool, keyword-only
        Symmetry classes from the push function (True) or from the sensed
        push-diameter function (False, the default).
    station : StationGeometry or None, keyword-only
        The station's belt and fence: each state's actions are then restricted to those
        the station executes (:func:`executable_actions`). None: every action.
    supports : int, keyword-only
        Support points of the uniform pressure for the stable-push condition.
    deadline : float or None, keyword-only
        ``time.monotonic()`` after which the station's workspace stops with
        :class:`~planning.errors.SearchBudgetExceeded`.

    Returns
    -------
    OrientingModel
        States ordered by part, then by resting orientation. ``symmetry_period_deg[p]``
        is the period of part p's push (sensorless) or sensed push-diameter function
        when less than 360 degrees, else None.

    Raises
    ------
    InvalidParameters
        A bad ``min_action_range_deg``, no parts, or two parts with the same name.
    """
    plist = _check_parts(parts)
    if not isinstance(curtain, Curtain):
        raise InvalidParameters(f"curtain: expected a Curtain, got {type(curtain).__name__}")
    w = min_action_range_deg
    if isinstance(w, bool) or not isinstance(w, int | float) or not math.isfinite(w):
        raise InvalidParameters(f"min_action_range_deg: expected a finite number, got {w!r}")
    if not 0.0 <= w < 360.0:
        raise InvalidParameters(f"min_action_range_deg: expected 0 <= value < 360, got {w}")

    states: list[StableState] = []
    tables: list[ActionRangeTable] = []
    periods: list[float | None] = []
    for pi, part in enumerate(plist):
        pa = push_align(part)
        n = pa.n_states
        rd = readings(pa, curtain)
        k = symmetry_shift(pa) if sensorless else symmetry_shift(pa, values=rd)
        periods.append(360.0 * k / n if k < n else None)
        offset = len(states)
        for j, edge in enumerate(pa.edges):
            states.append(
                StableState(
                    part=part.name,
                    part_index=pi,
                    edge=edge,
                    theta_deg=float(pa.theta_deg[j]),
                    diameter_mm=float(pa.diameter_mm[j]),
                    resting_range_deg=(float(pa.resting_lo_deg[j]), float(pa.resting_hi_deg[j])),
                    reading=(int(rd[j, 0]), int(rd[j, 1])),
                    symmetry_class=j % k,
                )
            )
        tables.append(action_range_table(part, outcome_offset=offset))
    model = OrientingModel(
        parts=plist,
        states=tuple(states),
        action_ranges=ActionRangeTable.concatenate(tables),
        min_action_range_deg=float(w),
        symmetry_period_deg=tuple(periods),
    )
    return model if station is None else on_station(model, station, supports=supports,
                                                    deadline=deadline)


def executable_actions(model: OrientingModel, station: StationGeometry, *,
                       supports: int = 50, margin_deg: Sequence[float] | None = None,
                       deadline: float | None = None,
                       ) -> tuple[NDArray[np.float64], ...]:
    """Per state of ``model``: the flat ends of the open action intervals the station
    executes from it (:meth:`planning.mechanics.workspace.Workspace.executable`), each
    interval narrowed by ``margin_deg[s]`` at both ends (a class of shapes rests within
    that of the nominal orientation, §6.3), computed for the nominal part resting on the
    state's edge. ``deadline`` (``time.monotonic()``): past it, raise
    :class:`~planning.errors.SearchBudgetExceeded` (the planners' time budget; each state
    takes a fraction of a second)."""
    ws = Workspace(station, supports=supports)
    by_name = {p.name: p for p in model.parts}
    rests = {p.name: set(push_align(p).edges) for p in model.parts}
    out = []
    for s, st in enumerate(model.states):
        if deadline is not None and time.monotonic() > deadline:
            raise SearchBudgetExceeded(
                f"model: ran out of time (max_seconds) computing the station's workspace: "
                f"{s} of {len(model.states)} stable states done; simplify the outline "
                "(fewer hull vertices), or raise --max-seconds", nodes=0, max_nodes=0,
                budget="max_seconds")
        part = by_name[st.part]
        # A class state on an edge the nominal part does not rest on (§6.4): the nominal
        # part cannot be held there, so its stable push is not checked (belt, release
        # and re-catch are).
        ivs = ws.executable(part, _flush_deg(part, st.edge, st.theta_deg),
                            hold=tuple(st.edge) in rests[st.part])
        m = 0.0 if margin_deg is None else float(margin_deg[s])
        ends = np.array([x for lo, hi in ivs if hi - lo > 2.0 * m for x in (lo + m, hi - m)],
                        dtype=np.float64)
        ends.setflags(write=False)
        out.append(ends)
    return tuple(out)


def _flush_deg(part: Part, edge: tuple[int, int], theta_deg: float) -> float:
    """The orientation at which the nominal part's ``edge`` lies flush on the fence (the
    state's own theta for an exact part; a class state's theta may differ from it by
    its orientation tolerance)."""
    a, b = part.vertices[edge[0]], part.vertices[edge[1]]
    flush = -math.degrees(math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))) % 360.0
    return float(theta_deg) if abs((flush - theta_deg + 180.0) % 360.0 - 180.0) < 1e-6 \
        else flush


def on_station(model: OrientingModel, station: StationGeometry, *, supports: int = 50,
               margin_deg: Sequence[float] | None = None,
               deadline: float | None = None) -> OrientingModel:
    """``model`` with its actions restricted to those ``station`` executes
    (:func:`executable_actions`)."""
    return replace(model, executable=executable_actions(
        model, station, supports=supports, margin_deg=margin_deg, deadline=deadline),
        station=station)


# ------------------------------------------------------------------ several parts


def _same_structure(
    a: PushAlign,
    b: PushAlign,
    va: NDArray[np.generic] | None,
    vb: NDArray[np.generic] | None,
) -> bool:
    """True when b's push function (and values) is a's turned by some angle."""
    n = a.n_states
    if b.n_states != n:
        return False

    def wrap(x: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = np.mod(x + 180.0, 360.0) - 180.0
        return out

    for k in range(n):
        shift = b.theta_deg[k] - a.theta_deg[0]
        bt = np.roll(b.theta_deg, -k)
        blo = np.roll(b.resting_lo_deg, -k)
        if np.max(np.abs(wrap(bt - a.theta_deg - shift))) > SYMMETRY_TOL_DEG:
            continue
        if np.max(np.abs(wrap(blo - a.resting_lo_deg - shift))) > SYMMETRY_TOL_DEG:
            continue
        if va is not None and vb is not None and not np.array_equal(np.roll(vb, -k, axis=0), va):
            continue
        return True
    return False


def same_push_function(a: Part, b: Part) -> bool:
    """True when b's push function is a's up to a rotation (§5.7.1, Lemma 5.4)."""
    return _same_structure(push_align(a), push_align(b), None, None)


def same_push_diameter_function(a: Part, b: Part, curtain: Curtain) -> bool:
    """True when b's sensed push-diameter function is a's up to a rotation (Lemma 5.7):
    same push function and, state for state, the same curtain reading ranges."""
    pa, pb = push_align(a), push_align(b)
    return _same_structure(pa, pb, readings(pa, curtain), readings(pb, curtain))


def recognition_obstacle(
    parts: Sequence[Part], curtain: Curtain, *, sensorless: bool = False
) -> str | None:
    """Why no plan can orient *and recognise* every part of ``parts``, or None.

    Only certain obstacles are reported (Lemma 5.7, Theorem 5.8): a sensorless plan for
    several parts; two parts with the same sensed push-diameter function; every state of
    every part giving the same reading range. Otherwise (Theorem 5.10) a plan exists,
    though the minimum action range may still rule it out.
    """
    plist = _check_parts(parts)
    if len(plist) < 2:
        return None
    names = ", ".join(repr(p.name) for p in plist)
    if sensorless:
        return f"a sensorless plan cannot tell parts apart ({names}); plan with the curtain"
    pas = [push_align(p) for p in plist]
    rds = [readings(pa, curtain) for pa in pas]
    for i in range(len(plist)):
        for j in range(i + 1, len(plist)):
            if _same_structure(pas[i], pas[j], rds[i], rds[j]):
                return (
                    f"parts {plist[i].name!r} and {plist[j].name!r} have the same "
                    "push-diameter function and cannot be recognised (Lemma 5.7)"
                )
    distinct = {tuple(r) for rd in rds for r in rd.tolist()}
    if len(distinct) == 1:
        lo, hi = next(iter(distinct))
        shown = f"{lo}" if lo == hi else f"{lo}..{hi}"
        return (
            f"every stable state of {names} gives the same curtain reading {shown}: the "
            "parts cannot be recognised (Theorem 5.8 needs more than one sensed diameter)"
        )
    return None


def check_recognizable(model: OrientingModel, *, sensorless: bool = False) -> None:
    """Raise :class:`NotRecognizable` when ``model``'s parts cannot all be recognised.

    Uses the readings stored in the model's states, so it agrees with the curtain the
    model was built for.
    """
    if len(model.parts) < 2:
        return
    names = ", ".join(repr(p.name) for p in model.parts)
    if sensorless:
        raise NotRecognizable(
            f"a sensorless plan cannot tell parts apart ({names}); plan with the curtain"
        )
    pas = [push_align(p) for p in model.parts]
    rds: list[NDArray[np.int64]] = []
    for pi, pa in enumerate(pas):
        mine = sorted((s for s in model.states if s.part_index == pi), key=lambda s: s.theta_deg)
        rds.append(np.array([s.reading for s in mine], dtype=np.int64).reshape(-1, 2))
        if len(mine) != pa.n_states:  # a model not built by build_model
            raise InvalidParameters(
                f"model: part {model.parts[pi].name!r} has {len(mine)} states, its mechanics "
                f"{pa.n_states}"
            )
    for i in range(len(pas)):
        for j in range(i + 1, len(pas)):
            if _same_structure(pas[i], pas[j], rds[i], rds[j]):
                raise NotRecognizable(
                    f"parts {model.parts[i].name!r} and {model.parts[j].name!r} have the same "
                    "push-diameter function and cannot be recognised (Lemma 5.7)"
                )
    distinct = {s.reading for s in model.states}
    if len(distinct) == 1:
        lo, hi = next(iter(distinct))
        shown = f"{lo}" if lo == hi else f"{lo}..{hi}"
        raise NotRecognizable(
            f"every stable state of {names} gives the same curtain reading {shown}: the "
            "parts cannot be recognised (Theorem 5.8 needs more than one sensed diameter)"
        )
