"""The plan cache: one plan per part type (or mixed supply), keyed by content.

The key is a SHA-256 over a canonical JSON document of everything a plan depends on:
the part outlines (names, vertices, centre of mass, goal edge) and tolerances
(``[part.tolerance]``), the curtain (pitch, first beam, beams, noise), the planner
parameters (algorithm, goal, objective, minimum action range), the station's fence
limit (``[fence].max_action_deg``) and the planner version (a hash of the ``planning`` package's
source, so any change to the planners invalidates old plans). Changing a part file
changes its key; unchanged parts keep theirs, so a reload recomputes only what
changed.

Entries are files ``<dir>/<key>.json`` written atomically (a temporary file in the
same directory, fsync, ``os.replace``, fsync of the directory): a crash leaves the old
entry or the new one, never half of one. A part for which no plan exists is cached too
(``"ok": false`` with the planner's reason), so the daemon can refuse to switch to it
without planning again.

Planning runs in a worker thread (``asyncio.to_thread``) so the event loop, the other
stations and Zenoh stay responsive; concurrent requests for one key share one
computation. Lookups of a computed plan are a dictionary access: switching to a
cached part type never waits on planning.

Entry format (``celld.plan-cache/1``)::

    {"format": "celld.plan-cache/1", "key": HEX, "parts": [NAME, ...],
     "planner_version": HEX, "created_utc": ISO-8601, "ok": true, "plan": PLAN-JSON}
    {... "ok": false, "error": "no action range of at least 5 deg separates ..."}
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as _dt
import hashlib
import json
import os
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import structlog

from celld.config import PlannerConfig
from planning.errors import NoPlanExists, PlanningError
from planning.orienting.plan import InvalidPlan, Plan
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "CACHE_FORMAT",
    "CachedPlan",
    "PlanCache",
    "PlanRequest",
    "Planner",
    "atomic_write_text",
    "default_planner",
    "planner_version",
]

CACHE_FORMAT = "celld.plan-cache/1"

log = structlog.get_logger("celld.cache")


@dataclass(frozen=True, slots=True, eq=False)
class PlanRequest:
    """What a plan is computed from.

    Attributes
    ----------
    parts : tuple of Part
        One part (a single-part plan) or several (a mixed supply, §5.7).
    curtain : Curtain
    planner : PlannerConfig
    max_action_deg : float
        Largest stable push the station executes (``[fence].max_action_deg``); the
        planner plans within it, so the executor never has to refuse the plan.
    tolerances : tuple of ((float, float or None) or None) or None
        ``[part.tolerance]`` of each part, ``(vertex_mm, com_mm)``, None for an exact
        part; None (default) when every part is exact. With any toleranced part the
        plan holds for the parts' whole variational classes (thesis ch. 6).
    """

    parts: tuple[Part, ...]
    curtain: Curtain
    planner: PlannerConfig
    max_action_deg: float = 180.0
    tolerances: tuple[tuple[float, float | None] | None, ...] | None = None

    @property
    def toleranced(self) -> bool:
        """True when some part has a ``[part.tolerance]`` table."""
        return self.tolerances is not None and any(t is not None for t in self.tolerances)

    @property
    def label(self) -> str:
        """The part name, or ``a+b+c`` for a mixed supply."""
        return "+".join(p.name for p in self.parts)

    def document(self, version: str) -> dict[str, Any]:
        """The canonical content the key is hashed from."""
        parts = []
        for p in self.parts:
            parts.append({
                "name": p.name,
                "vertices": [[float(x), float(y)] for x, y in p.vertices.tolist()],
                "com": [float(c) for c in p.com.tolist()],
                "goal_edge": list(p.goal_edge) if p.goal_edge else None,
            })
        c, q = self.curtain, self.planner
        goal = q.goal if all(p.goal_edge is not None for p in self.parts) else "any"
        return {
            "format": CACHE_FORMAT,
            "parts": parts,
            "sensor": {"pitch_mm": c.pitch_mm, "first_beam_mm": c.first_beam_mm,
                       "beams": c.beams, "noise_mm": c.noise_mm},
            "planner": {"algorithm": q.algorithm, "goal": goal, "objective": q.objective,
                        "min_action_range_deg": q.min_action_range_deg,
                        "max_action_deg": float(self.max_action_deg)},
            "tolerances": self._tolerance_document(),
            "planner_version": version,
        }

    def _tolerance_document(self) -> list[list[float | None] | None] | None:
        if not self.toleranced or self.tolerances is None:
            return None  # exact parts: the same key as before tolerances were keyed
        return [None if t is None else [float(t[0]), None if t[1] is None else float(t[1])]
                for t in self.tolerances]

    def key(self, version: str) -> str:
        doc = json.dumps(self.document(version), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(doc.encode()).hexdigest()


#: A planner: compute the plan of a request or raise NoPlanExists / PlanningError.
Planner = Callable[[PlanRequest], Plan]


def default_planner(request: PlanRequest) -> Plan:
    """The orienting planner with the station's parameters and fence limit.

    Exact parts go to :func:`planning.orienting.planner.plan_orienting`; when some part has a
    ``[part.tolerance]`` table, :func:`planning.orienting.uncertainty.plan_orienting_uncertain`
    plans for the whole variational class. Both plan within ``max_action_deg``.
    """
    q = request.planner
    goal = q.goal if all(p.goal_edge is not None for p in request.parts) else "any"
    if request.toleranced:
        from planning.orienting.uncertainty import plan_orienting_uncertain

        assert request.tolerances is not None
        return plan_orienting_uncertain(
            list(request.parts),
            request.curtain,
            tolerances=list(request.tolerances),
            sensorless=q.sensorless,
            algorithm=q.algorithm,
            goal=goal,
            objective=q.objective,
            min_action_range_deg=q.min_action_range_deg,
            max_action_deg=request.max_action_deg,
        )
    from planning.orienting.planner import plan_orienting

    return plan_orienting(
        list(request.parts),
        request.curtain,
        sensorless=q.sensorless,
        algorithm=q.algorithm,
        goal=goal,
        objective=q.objective,
        min_action_range_deg=q.min_action_range_deg,
        max_action_deg=request.max_action_deg,
    )


_VERSION: str | None = None


def planner_version() -> str:
    """SHA-256 of the ``planning`` package's Python sources (sorted by path)."""
    global _VERSION
    if _VERSION is None:
        import planning

        root = Path(planning.__file__).parent
        h = hashlib.sha256()
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(b"\0")
            h.update(f.read_bytes())
        _VERSION = h.hexdigest()[:16]
    return _VERSION


@dataclass(frozen=True, slots=True)
class CachedPlan:
    """A cache entry: a plan, or the reason none exists.

    ``source`` says where it came from: ``disk`` or ``computed``.
    """

    key: str
    label: str
    plan: Plan | None
    error: str | None
    source: str
    planning_ms: float

    @property
    def ok(self) -> bool:
        return self.plan is not None


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file, fsync, rename, fsync dir)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class PlanCache:
    """Plans by content key, in memory and in ``directory``.

    Parameters
    ----------
    directory : path-like
        Where entries live (created on first write).
    planner : Planner, keyword-only
        Default :func:`default_planner`; tests inject their own.
    version : str, keyword-only
        Planner version in the key; default :func:`planner_version`.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        planner: Planner = default_planner,
        version: str | None = None,
    ) -> None:
        self.directory = Path(directory)
        self._planner = planner
        self.version = version if version is not None else planner_version()
        self._memory: dict[str, CachedPlan] = {}
        self._pending: dict[str, asyncio.Future[CachedPlan]] = {}
        self.computed = 0
        self.loaded = 0

    def key(self, request: PlanRequest) -> str:
        return request.key(self.version)

    def _path(self, key: str) -> Path:
        return self.directory / f"{key}.json"

    def peek(self, request: PlanRequest) -> CachedPlan | None:
        """The entry in memory or on disk, without planning (never blocks on a planner)."""
        key = self.key(request)
        hit = self._memory.get(key)
        if hit is not None:
            return hit
        entry = self._load(key, request.label)
        if entry is not None:
            self._memory[key] = entry
        return entry

    def _load(self, key: str, label: str) -> CachedPlan | None:
        path = self._path(key)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as exc:
            log.warning("plan cache entry unreadable, recomputing", path=str(path),
                        error=str(exc))
            return None
        try:
            if doc.get("format") != CACHE_FORMAT or doc.get("key") != key:
                raise InvalidPlan("format or key mismatch")
            if doc.get("ok") is True:
                plan = Plan.from_dict(doc["plan"])
                entry = CachedPlan(key, label, plan, None, "disk", float(plan.planning_ms))
            elif doc.get("ok") is False and isinstance(doc.get("error"), str):
                entry = CachedPlan(key, label, None, doc["error"], "disk", 0.0)
            else:
                raise InvalidPlan("'ok' must be true or false")
        except (InvalidPlan, KeyError, TypeError, ValueError, AttributeError) as exc:
            log.warning("plan cache entry invalid, recomputing", path=str(path), error=str(exc))
            return None
        self.loaded += 1
        return entry

    def _store(self, key: str, request: PlanRequest, entry: CachedPlan) -> None:
        doc: dict[str, Any] = {
            "format": CACHE_FORMAT,
            "key": key,
            "parts": [p.name for p in request.parts],
            "planner_version": self.version,
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "ok": entry.ok,
        }
        if entry.plan is not None:
            doc["plan"] = entry.plan.to_dict()
        else:
            doc["error"] = entry.error
        try:
            atomic_write_text(self._path(key), json.dumps(doc, indent=1))
        except OSError as exc:  # a full or read-only disk must not stop the station
            log.error("plan cache write failed; keeping the plan in memory only",
                      path=str(self._path(key)), error=str(exc))

    def _compute(self, key: str, request: PlanRequest) -> CachedPlan:
        t0 = time.perf_counter()
        try:
            plan = self._planner(request)
        except NoPlanExists as exc:
            entry = CachedPlan(key, request.label, None, exc.reason, "computed",
                               (time.perf_counter() - t0) * 1e3)
        except PlanningError as exc:
            entry = CachedPlan(key, request.label, None, str(exc), "computed",
                               (time.perf_counter() - t0) * 1e3)
        except Exception as exc:  # a planner bug: report it, never cache it as "no plan"
            log.exception("planner failed", part=request.label)
            return CachedPlan(key, request.label, None,
                              f"planner failed: {type(exc).__name__}: {exc}", "failed",
                              (time.perf_counter() - t0) * 1e3)
        else:
            entry = CachedPlan(key, request.label, plan, None, "computed",
                               (time.perf_counter() - t0) * 1e3)
        self._store(key, request, entry)
        return entry

    async def get(self, request: PlanRequest) -> CachedPlan:
        """The entry for ``request``, planning in a worker thread when it is missing."""
        hit = self.peek(request)
        if hit is not None:
            return hit
        key = self.key(request)
        pending = self._pending.get(key)
        if pending is not None:
            return await asyncio.shield(pending)
        fut: asyncio.Future[CachedPlan] = asyncio.get_running_loop().create_future()
        self._pending[key] = fut
        try:
            entry = await asyncio.to_thread(self._compute, key, request)
        except BaseException as exc:
            fut.set_exception(exc)
            fut.exception()  # mark retrieved: waiters re-raise it themselves
            raise
        finally:
            self._pending.pop(key, None)
        if entry.source != "failed":
            self.computed += 1
            self._memory[key] = entry
        fut.set_result(entry)
        return entry

    async def warm(
        self, requests: Iterable[PlanRequest], *, logger: Any = None
    ) -> list[CachedPlan]:
        """Make sure every request has an entry, logging progress (``k/n``)."""
        reqs = list(requests)
        lg = logger if logger is not None else log
        out: list[CachedPlan] = []
        for k, r in enumerate(reqs, start=1):
            entry = await self.get(r)
            fields = {"part": r.label, "progress": f"{k}/{len(reqs)}", "source": entry.source,
                      "key": entry.key[:12]}
            if entry.ok and entry.plan is not None:
                lg.info("plan ready", worst_case_actions=entry.plan.worst_case_actions,
                        planning_ms=round(entry.planning_ms, 3), **fields)
            else:
                lg.warning("no plan for part", reason=entry.error, **fields)
            out.append(entry)
        return out

    def forget_memory(self) -> None:
        """Drop the in-memory entries (disk entries stay; used by tests and reload)."""
        self._memory.clear()


