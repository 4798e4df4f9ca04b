"""An outside checker's own push-align simulator and CLI helpers (no project imports).

Everything here is written from the published contract alone (README "Contracts",
issues 2, 4 and 6): the frames, the catch, the curtain reading and the plan formats.
It never imports ``planning``, ``drivers`` or ``celld``; the project is reached only
through its command line and its Zenoh keys.

The simulator is deliberately simple and numeric: the radius function (height of the
centre of mass above the fence when the part touches it) is sampled on a fine grid of
orientations and a catch is a descent of that sampled function, found for every grid
point at once by pointer jumping. The resting orientation is then snapped to the exact
flush angle of the hull edge it lies on.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CELLD",
    "Curtain",
    "Outcome",
    "Part",
    "check_plan_schema",
    "execute_plan",
    "run_celld",
    "write_part",
    "write_station",
]

CELLD = [sys.executable, "-m", "celld"]
_VENV_CELLD = Path(sys.executable).with_name("celld")
if _VENV_CELLD.exists():
    CELLD = [str(_VENV_CELLD)]

GRID_STEP_DEG = 0.01


def run_celld(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run the ``celld`` console script with ``args``; capture text output."""
    return subprocess.run(
        [*CELLD, *args], capture_output=True, text=True, timeout=timeout_s, check=False
    )


def write_part(path: Path, name: str, vertices: list[list[float]],
               goal_edge: tuple[int, int] | None = None,
               com: tuple[float, float] | None = None) -> Path:
    """Write a part file in the contract's TOML format."""
    lines = ["[part]", f'name = "{name}"', f"vertices = {json.dumps(vertices)}"]
    if com is not None:
        lines.append(f"com = [{com[0]}, {com[1]}]")
    if goal_edge is not None:
        lines.append(f"goal_edge = [{goal_edge[0]}, {goal_edge[1]}]")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_station(path: Path, *, pitch_mm: float = 2.0, first_beam_mm: float = 1.0,
                  beams: int = 48, noise_mm: float = 0.4,
                  min_action_range_deg: float = 5.0, extra: str = "") -> Path:
    """Write a station file with the contract's ``[sensor]`` and ``[planner]`` tables."""
    path.write_text(
        "[sensor]\n"
        f"pitch_mm = {pitch_mm}\nfirst_beam_mm = {first_beam_mm}\n"
        f"beams = {beams}\nnoise_mm = {noise_mm}\n"
        "[planner]\n"
        f"min_action_range_deg = {min_action_range_deg}\n" + extra
    )
    return path


# --------------------------------------------------------------------------- geometry


def _convex_hull_ccw(points: np.ndarray) -> list[int]:
    """Indices of the strict convex hull, counter-clockwise (Andrew's monotone chain)."""
    order = sorted(range(len(points)), key=lambda i: (points[i, 0], points[i, 1]))

    def cross(o: int, a: int, b: int) -> float:
        return float((points[a, 0] - points[o, 0]) * (points[b, 1] - points[o, 1])
                     - (points[a, 1] - points[o, 1]) * (points[b, 0] - points[o, 0]))

    lower: list[int] = []
    for i in order:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], i) <= 1e-12:
            lower.pop()
        lower.append(i)
    upper: list[int] = []
    for i in reversed(order):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], i) <= 1e-12:
            upper.pop()
        upper.append(i)
    return lower[:-1] + upper[:-1]


def _area_centroid(points: np.ndarray) -> np.ndarray:
    """Centroid of a simple polygon's area (shoelace), vertices in the given order."""
    x, y = points[:, 0], points[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    a = c.sum() / 2.0
    return np.array([((x + xn) * c).sum() / (6 * a), ((y + yn) * c).sum() / (6 * a)])


def _wrap360(a: float) -> float:
    return a % 360.0


def angle_diff_deg(a: float, b: float, period: float = 360.0) -> float:
    """Smallest absolute difference of two angles modulo ``period``."""
    d = (a - b) % period
    return min(d, period - d)


@dataclass
class Part:
    """A polygonal part as the contract defines it, with its own push-align model."""

    name: str
    vertices: list[list[float]]
    goal_edge: tuple[int, int] | None = None
    com: np.ndarray = field(init=False)
    hull: list[int] = field(init=False)
    _rest_idx: np.ndarray = field(init=False, repr=False)
    _radius: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.vertices, dtype=float)
        self._pts = pts
        self.com = _area_centroid(pts)
        self.hull = _convex_hull_ccw(pts)
        n = round(360.0 / GRID_STEP_DEG)
        theta = np.radians(np.arange(n) * GRID_STEP_DEG)
        rel = pts[self.hull] - self.com
        # y of R(theta)(p - com) is sin(t) x + cos(t) y; the radius is minus its minimum
        ys = np.outer(np.sin(theta), rel[:, 0]) + np.outer(np.cos(theta), rel[:, 1])
        self._radius = -ys.min(axis=1)
        r = self._radius
        idx = np.arange(n)
        cand = np.stack([(idx - 1) % n, idx, (idx + 1) % n])
        nxt = cand[np.argmin(r[cand], axis=0), idx]
        for _ in range(20):  # pointer jumping: 2**20 > n steps of descent
            nxt = nxt[nxt]
        self._rest_idx = nxt

    # -- contract quantities ------------------------------------------------------------

    def hull_edges(self) -> list[tuple[int, int]]:
        """Hull edges ``(i, j)``, i then j counter-clockwise, as file indices."""
        h = self.hull
        return [(h[k], h[(k + 1) % len(h)]) for k in range(len(h))]

    def flush_theta_deg(self, edge: tuple[int, int]) -> float:
        """Orientation theta at which hull edge i->j lies flush on the fence (below)."""
        i, j = edge
        d = self._pts[j] - self._pts[i]
        return _wrap360(-math.degrees(math.atan2(d[1], d[0])))

    def radius(self, theta_deg: float) -> float:
        """Distance from the centre of mass to the lowest hull point at ``theta_deg``."""
        t = math.radians(theta_deg)
        rel = self._pts[self.hull] - self.com
        return float(-(math.sin(t) * rel[:, 0] + math.cos(t) * rel[:, 1]).min())

    def radius_maxima_deg(self) -> list[float]:
        """Orientations of the local maxima of the sampled radius function."""
        r = self._radius
        m = (r >= np.roll(r, 1)) & (r > np.roll(r, -1))
        return [float(i * GRID_STEP_DEG) for i in np.flatnonzero(m)]

    def stable_edges(self) -> list[tuple[tuple[int, int], float]]:
        """Edges on which a catch can end, with their flush orientation."""
        rest = np.unique(self._rest_idx)
        out = []
        for k in rest:
            out.append(self._snap(float(k * GRID_STEP_DEG)))
        return out

    def _snap(self, theta_deg: float) -> tuple[tuple[int, int], float]:
        best = min(self.hull_edges(),
                   key=lambda e: angle_diff_deg(self.flush_theta_deg(e), theta_deg))
        th = self.flush_theta_deg(best)
        assert angle_diff_deg(th, theta_deg) < 0.05, (theta_deg, best, th)
        return best, th

    def catch(self, theta_deg: float) -> tuple[tuple[int, int], float]:
        """Catch at ``theta_deg``: the edge it comes to rest on and its flush theta."""
        n = len(self._rest_idx)
        k = round(_wrap360(theta_deg) / GRID_STEP_DEG) % n
        return self._snap(float(self._rest_idx[k] * GRID_STEP_DEG))

    def diameter_mm(self, theta_deg: float) -> float:
        """Height of the part above the fence when resting at ``theta_deg``."""
        t = math.radians(theta_deg)
        rel = self._pts[self.hull] - self.com
        y = math.sin(t) * rel[:, 0] + math.cos(t) * rel[:, 1]
        return float(y.max() - y.min())

    def push_period_deg(self) -> float | None:
        """Smallest period 360/k (k >= 2) of the push and diameter functions, if any."""
        states = self.stable_edges()
        maxima = self.radius_maxima_deg()
        for k in range(len(self.hull), 1, -1):
            p = 360.0 / k
            if not all(min(angle_diff_deg(m + p, m2) for m2 in maxima) < 0.05
                       for m in maxima):
                continue
            ok = True
            for _, th in states:
                if abs(self.diameter_mm(th + p) - self.diameter_mm(th)) > 1e-6:
                    ok = False
                if min(angle_diff_deg(th + p, t2) for _, t2 in states) > 0.05:
                    ok = False
            if ok:
                return p
        return None

    def near_maximum(self, theta_deg: float, margin_deg: float) -> bool:
        """Whether ``theta_deg`` lies within ``margin_deg`` of a radius maximum."""
        return any(angle_diff_deg(theta_deg, m) < margin_deg
                   for m in self.radius_maxima_deg())


@dataclass(frozen=True)
class Curtain:
    """The LED curtain of the contract."""

    pitch_mm: float = 2.0
    first_beam_mm: float = 1.0
    beams: int = 48
    noise_mm: float = 0.4

    def reading(self, d_mm: float) -> int:
        """Number of beams strictly below the top ``d_mm`` of the part."""
        x = (d_mm - self.first_beam_mm) / self.pitch_mm
        if x <= 0:
            return 0
        return min(self.beams, math.ceil(x))

    def readings(self, d_mm: float) -> range:
        """Every reading a state of diameter ``d_mm`` can produce."""
        return range(self.reading(d_mm - self.noise_mm),
                     self.reading(d_mm + self.noise_mm) + 1)


# ----------------------------------------------------------------------- plan schema


def _is_num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_edge(e: Any, where: str) -> None:
    assert isinstance(e, list) and len(e) == 2 and all(_is_int(v) for v in e), where


def check_plan_schema(doc: Any, *, mode: str, algorithm: str,
                      part_names: list[str]) -> None:
    """Assert ``doc`` is exactly a ``celld.plan/1`` document."""
    assert isinstance(doc, dict)
    required = {"format", "part", "mode", "algorithm", "worst_case_actions",
                "expected_actions", "planning_ms", "root"}
    keys = set(doc)
    assert required <= keys, f"missing keys {required - keys}"
    assert keys - required <= {"symmetry_period_deg"}, f"unknown keys {keys - required}"
    assert doc["format"] == "celld.plan/1"
    if len(part_names) == 1:
        assert doc["part"] == part_names[0]
    else:
        assert isinstance(doc["part"], list) and sorted(doc["part"]) == sorted(part_names)
    assert doc["mode"] == mode
    assert doc["algorithm"] == algorithm
    assert _is_int(doc["worst_case_actions"]) and doc["worst_case_actions"] >= 0
    assert _is_num(doc["expected_actions"]) and doc["expected_actions"] >= 0
    assert _is_num(doc["planning_ms"]) and doc["planning_ms"] >= 0
    if "symmetry_period_deg" in doc:
        assert _is_num(doc["symmetry_period_deg"])
        assert 0 < doc["symmetry_period_deg"] < 360

    def node(n: Any, depth: int) -> None:
        assert isinstance(n, dict) and set(n) == {"branches"}, n.keys()
        br = n["branches"]
        assert isinstance(br, list) and br
        if mode == "sensorless":
            assert len(br) == 1 and br[0]["reading"] is None
        for b in br:
            assert isinstance(b, dict) and set(b) == {"reading", "then"}, b.keys()
            r = b["reading"]
            if r is not None:
                assert isinstance(r, list) and len(r) == 2
                assert all(_is_int(v) for v in r) and r[0] <= r[1]
            step = b["then"]
            assert isinstance(step, dict)
            if "goal" in step:
                assert set(step) == {"goal"}
                g = step["goal"]
                assert isinstance(g, dict) and set(g) == {"part", "edge", "theta_deg"}
                assert g["part"] in part_names
                _check_edge(g["edge"], "goal edge")
                assert _is_num(g["theta_deg"])
            else:
                assert set(step) == {"action_deg", "next"}, step.keys()
                a = step["action_deg"]
                assert _is_num(a) and -180.0 < a < 180.0, a
                node(step["next"], depth + 1)

    node(doc["root"], 0)


# --------------------------------------------------------------------------- execution


@dataclass(frozen=True)
class Outcome:
    """One way an execution of a plan ended."""

    actions: int
    edge: tuple[int, int]
    theta_deg: float
    goal: dict[str, Any]
    readings: tuple[int, ...]


class PlanViolation(AssertionError):
    """The plan could not be executed as the contract says."""


def execute_plan(root: dict[str, Any], part: Part, curtain: Curtain | None,
                 theta0_deg: float, errors_deg: Sequence[float]) -> list[Outcome]:
    """Execute a plan from ``theta0_deg`` for every reading that can occur.

    Action ``k`` of a path is applied with error ``errors_deg[k % len]`` (none when
    ``errors_deg`` is empty). Raises
    :class:`PlanViolation` when a reading that can occur matches no branch or
    more than one.
    """
    out: list[Outcome] = []

    def run(node: dict[str, Any], theta: float, actions: int, seen: tuple[int, ...]) -> None:
        edge, rest = part.catch(theta)
        if curtain is None:
            readings: list[int | None] = [None]
        else:
            readings = list(curtain.readings(part.diameter_mm(rest)))
        taken: dict[int, int | None] = {}  # branch index -> first reading that takes it
        for rd in readings:
            matches = [k for k, b in enumerate(node["branches"])
                       if b["reading"] is None
                       or (rd is not None and b["reading"][0] <= rd <= b["reading"][1])]
            if len(matches) != 1:
                raise PlanViolation(
                    f"{part.name}: theta0 {theta0_deg:.2f}: resting on {edge} "
                    f"(theta {rest:.2f}), reading {rd} matches {len(matches)} branches")
            taken.setdefault(matches[0], rd)
        # readings that take the same branch execute identically: follow each branch once
        for k, rd in taken.items():
            step = node["branches"][k]["then"]
            path = seen + (() if rd is None else (rd,))
            if "goal" in step:
                out.append(Outcome(actions, edge, rest, step["goal"], path))
            else:
                err = errors_deg[actions % len(errors_deg)] if errors_deg else 0.0
                if actions > 64:
                    raise PlanViolation(f"{part.name}: more than 64 actions (a loop?)")
                run(step["next"], rest + step["action_deg"] + err, actions + 1, path)

    run(root, theta0_deg, 0, ())
    return out
