"""The plan cache: one plan per part type (or mixed supply), keyed by content.

The key is a SHA-256 over a canonical JSON document of everything a plan depends on:
the part outlines (names, vertices, centre of mass, goal edge) and tolerances
(``[part.tolerance]``), the curtain (pitch, first beam, beams, noise), the planner
parameters (algorithm, goal, objective, minimum action range), the station's fence
limit (``[fence].max_action_deg``), the station's workspace (every ``[belt]`` and
``[fence]`` field, :class:`planning.mechanics.station.StationGeometry`: a plan made for
one belt or fence is never reused on another), the eject mode (``[station] eject``, in
the key only when ``"release"``, so ``"stop"`` plans keep the keys they had: a plan made
for one mode is never found for the other) and the planner version (a hash of the
``planning`` package's source, so any change to the planners invalidates old plans).
Changing a part file changes its key; unchanged parts keep theirs, so a reload
recomputes only what changed. Entries written before the workspace was keyed have
other keys: they are never found again (planned anew) and may be deleted.

One way to plan for a station: :func:`plan_request` makes the request of a loaded
station file and its part files, :func:`default_planner` plans it. ``celld plan``,
``celld twin``, ``celld analyze`` and the daemon all go through these two, so they get
the same plan for the same station file.

Entries are files ``<dir>/<key>.json`` written atomically (a temporary file in the
same directory, fsync, ``os.replace``, fsync of the directory): a crash leaves the old
entry or the new one, never half of one. A part for which no plan exists is cached too
(``"ok": false`` with the planner's reason), so the daemon can refuse to switch to it
without planning again.

Planning runs off the event loop so the loop, the other stations and Zenoh stay
responsive; concurrent requests for one key share one computation (a waiter that is
cancelled leaves it running for the others). The daemon plans in a child process
(:class:`PlanWorker`, one per computation, from a ``forkserver``) that it can abandon:
a part type that is not planned within the daemon's budget (:data:`PLAN_BUDGET_S`,
beside the planner's own ``max_seconds``) has its process killed and fails with that
reason (in memory only: a later reload tries again), and :meth:`PlanCache.aclose` kills
whatever is still being computed, so SIGTERM never waits on a planner. Without a
worker (tests that inject planners which cannot be pickled) planning runs in a thread
(``asyncio.to_thread``), which cannot be abandoned. Lookups of a computed plan are a
dictionary access: switching to a cached part type never waits on planning.

Entry format (``celld.plan-cache/1``)::

    {"format": "celld.plan-cache/1", "key": HEX, "parts": [NAME, ...],
     "planner_version": HEX, "created_utc": ISO-8601, "ok": true, "plan": PLAN-JSON,
     "qualification": QUALIFICATION (optional, celld.qualify)}
    {... "ok": false, "error": "no action range of at least 5 deg separates ..."}

A plan's qualification in the physics twin (:mod:`celld.qualify`, ``[qualify]``) is
stored in the plan's own entry (same key) with the settings it was run with; a
restart reuses it, other settings run it again (:meth:`PlanCache.qualify`).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import datetime as _dt
import functools
import hashlib
import importlib
import json
import multiprocessing
import os
import tempfile
import time
import traceback
from collections.abc import AsyncIterator, Callable, Coroutine, Iterable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

import structlog

from celld.config import PartFile, PlannerConfig, StationFile
from celld.qualify import (
    QUALIFY_BUDGET_PER_TRIAL_S,
    Qualification,
    QualifyJob,
    QualifySpec,
    run_qualification,
)
from planning.errors import NoPlanExists, PlanningError, SearchBudgetExceeded
from planning.mechanics.station import StationGeometry
from planning.orienting.plan import EjectMode, InvalidPlan, Plan
from planning.orienting.sensor import Curtain
from planning.part import Part

__all__ = [
    "CACHE_FORMAT",
    "PLAN_BUDGET_S",
    "CachedPlan",
    "PlanCache",
    "PlanRequest",
    "PlanWorker",
    "Planner",
    "PlannerCrashed",
    "atomic_write_text",
    "default_planner",
    "plan_request",
    "planner_version",
    "source_version",
]

CACHE_FORMAT = "celld.plan-cache/1"

#: The daemon's wall-time budget for planning one part type (or mixed supply), s. The
#: planner stops itself at its own ``max_seconds`` (planning's default, 60 s) with a
#: reason; this is the backstop for what it does not check (e.g. building a model), after
#: which the planner's process is killed.
PLAN_BUDGET_S = 90.0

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
    station : StationGeometry or None
        The station's workspace (belt edges, fence, stops): the planner restricts every
        action to what the part can do on it. None: no workspace (a request made
        without a station file, e.g. in tests). Part of the key.
    eject : {"stop", "release"}
        The station's eject mode (``[station] eject``): the plan is made and checked for
        it and records it (``Plan.eject``). Part of the key.
    stop_sensors : bool
        The station has stop sensors (``[stop_sensors]``): the time objective's cycle
        model waits for them instead of the longest slides. Part of the key of a time
        plan only (no other objective depends on it).

    Make requests for a station with :func:`plan_request`.
    """

    parts: tuple[Part, ...]
    curtain: Curtain
    planner: PlannerConfig
    max_action_deg: float = 180.0
    tolerances: tuple[tuple[float, float | None] | None, ...] | None = None
    station: StationGeometry | None = None
    eject: EjectMode = "stop"
    stop_sensors: bool = False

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
        doc: dict[str, Any] = {
            "format": CACHE_FORMAT,
            "parts": parts,
            "sensor": {"pitch_mm": c.pitch_mm, "first_beam_mm": c.first_beam_mm,
                       "beams": c.beams, "noise_mm": c.noise_mm},
            "planner": {"algorithm": q.algorithm, "goal": goal, "objective": q.objective,
                        "min_action_range_deg": q.min_action_range_deg,
                        "max_action_deg": float(self.max_action_deg)},
            "tolerances": self._tolerance_document(),
            "station": None if self.station is None else dataclasses.asdict(self.station),
            "planner_version": version,
        }
        if self.eject != "stop":  # "stop" plans keep the keys they had before the mode
            doc["eject"] = self.eject
        if q.objective == "time":
            doc["stop_sensors"] = self.stop_sensors
        return doc

    def _tolerance_document(self) -> list[list[float | None] | None] | None:
        if not self.toleranced or self.tolerances is None:
            return None  # exact parts: the same key as before tolerances were keyed
        return [None if t is None else [float(t[0]), None if t[1] is None else float(t[1])]
                for t in self.tolerances]

    def key(self, version: str) -> str:
        doc = json.dumps(self.document(version), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(doc.encode()).hexdigest()


def plan_request(
    sf: StationFile,
    parts: Sequence[PartFile],
    *,
    planner: PlannerConfig | None = None,
    nominal: bool = False,
) -> PlanRequest:
    """The request that plans ``parts`` for the station ``sf``: its curtain, its
    ``[planner]`` (or ``planner``), its action limit (``[fence].max_action_deg``, 180
    deg for a file without a ``[fence]`` table: :attr:`StationFile.action_limit_deg`)
    and its workspace.

    Parameters
    ----------
    sf : StationFile
    parts : sequence of PartFile
        One part type, or a mixed supply's.
    planner : PlannerConfig, keyword-only
        In place of the station's ``[planner]`` (a command line's options).
    nominal : bool, keyword-only
        Ignore ``[part.tolerance]``: plan for the nominal shapes only.
    """
    tolerances = None if nominal else tuple(p.tolerance for p in parts)
    return PlanRequest(tuple(p.part for p in parts), sf.sensor,
                       planner if planner is not None else sf.planner,
                       max_action_deg=sf.action_limit_deg, tolerances=tolerances,
                       station=sf.geometry, eject=sf.station.eject,
                       stop_sensors=sf.stop_sensors is not None)


#: A planner: compute the plan of a request or raise NoPlanExists / PlanningError.
Planner = Callable[[PlanRequest], Plan]


def default_planner(
    request: PlanRequest,
    *,
    max_nodes: int | None = None,
    max_seconds: float | None = None,
    max_memory_mb: float | None = None,
) -> Plan:
    """The orienting planner with the station's parameters, fence limit and workspace.

    Exact parts go to :func:`planning.orienting.planner.plan_orienting`; when some part has a
    ``[part.tolerance]`` table, :func:`planning.orienting.uncertainty.plan_orienting_uncertain`
    plans for the whole variational class. Both plan within ``max_action_deg`` on the
    request's station. The budgets (keyword-only; None: planning's defaults) bound the
    exact planners (``celld plan --max-nodes`` ...); the daemon uses the defaults.
    """
    q = request.planner
    goal = q.goal if all(p.goal_edge is not None for p in request.parts) else "any"
    given: dict[str, Any] = {"max_nodes": max_nodes, "max_seconds": max_seconds,
                             "max_memory_mb": max_memory_mb}
    if q.objective == "time":
        from planning.errors import InvalidParameters
        from planning.mechanics.station import StationGeometry
        from planning.orienting.timeplan import plan_time_optimal

        if request.toleranced:
            raise InvalidParameters(
                "objective 'time' plans nominal shapes only: drop [part.tolerance] "
                "(or plan with --nominal), or use objective 'worst' or 'expected'")
        from planning.orienting.cycle import Controller

        return plan_time_optimal(
            list(request.parts), request.curtain,
            request.station if request.station is not None else StationGeometry(),
            sensorless=q.sensorless, algorithm=q.algorithm, goal=goal,
            min_action_range_deg=q.min_action_range_deg,
            max_action_deg=request.max_action_deg, eject=request.eject,
            controller=Controller(stop_sensors=request.stop_sensors), **given)
    if request.toleranced:
        from planning.orienting.uncertainty import plan_orienting_uncertain

        assert request.tolerances is not None
        plan = plan_orienting_uncertain(
            list(request.parts),
            request.curtain,
            tolerances=list(request.tolerances),
            sensorless=q.sensorless,
            algorithm=q.algorithm,
            goal=goal,
            objective=q.objective,
            min_action_range_deg=q.min_action_range_deg,
            max_action_deg=request.max_action_deg,
            station=request.station,
        )
        # The class planner checks no eject; prepare_plan checks the mode's eject for
        # every part of the class it is given.
        return dataclasses.replace(plan, eject=request.eject)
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
        station=request.station,
        eject=request.eject,
        **{k: v for k, v in given.items() if v is not None},
    )


@functools.cache
def source_version(package: str) -> str:
    """SHA-256 (16 hex digits) of an importable package's Python sources, sorted by path."""
    root = Path(importlib.import_module(package).__file__ or "").parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def planner_version() -> str:
    """SHA-256 of the ``planning`` package's Python sources (sorted by path)."""
    return source_version("planning")


@dataclass(frozen=True, slots=True)
class CachedPlan:
    """A cache entry: a plan, or the reason none exists.

    ``source`` says where it came from: ``disk`` or ``computed``; ``qualification`` is
    the plan's result in the twin (:mod:`celld.qualify`), when it was qualified.
    """

    key: str
    label: str
    plan: Plan | None
    error: str | None
    source: str
    planning_ms: float
    qualification: Qualification | None = None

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


class PlannerCrashed(RuntimeError):
    """The planner raised something that is not a planning result (a bug), or its
    process died; the message carries the error (and, from a worker, its traceback)."""


class PlanTimeout(TimeoutError):
    """The planner did not finish within the budget; its process was killed."""


def _plan_in_child(conn: Connection, planner: Callable[[Any], Any], request: Any) -> None:
    """A worker process's body: plan (or qualify), send back one ``(kind, value)`` tuple.

    Results travel as plain tuples, not exceptions: ``SearchBudgetExceeded`` takes
    keyword arguments, which an unpickled exception does not get back.
    """
    try:
        out: tuple[str, Any] = ("plan", planner(request))
    except NoPlanExists as exc:
        out = ("no_plan", exc.reason)
    except SearchBudgetExceeded as exc:
        out = ("budget", (str(exc), exc.nodes, exc.max_nodes, exc.budget))
    except PlanningError as exc:
        out = ("planning_error", str(exc))
    except BaseException as exc:  # a bug: the daemon reports it, never caches it
        out = ("crash", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
    try:
        conn.send(out)
    except OSError:  # the daemon stopped or abandoned the job: nobody waits for it
        pass
    finally:
        conn.close()


class PlanWorker:
    """Runs planners in child processes the daemon can abandon.

    Each computation gets its own process from a ``forkserver`` (started once, with
    ``planning`` and this module imported, so a computation starts in milliseconds and
    never inherits the daemon's threads, sockets or Zenoh session); the plan comes
    back over a pipe. A computation over its budget, cancelled, or still running at
    :meth:`close` has its process killed: a planner holds nothing that needs cleaning
    up. Requests and plans are frozen dataclasses and pickle as they are.

    Parameters
    ----------
    context : str, keyword-only
        The :mod:`multiprocessing` start method (``"forkserver"``; ``"spawn"`` works
        too, slower to start).
    """

    def __init__(self, *, context: str = "forkserver") -> None:
        self._ctx: Any = multiprocessing.get_context(context)  # BaseContext lacks Process
        if context == "forkserver":
            self._ctx.set_forkserver_preload(["celld.cache"])
        self._procs: set[BaseProcess] = set()

    async def run(self, planner: Planner, request: PlanRequest, *, budget_s: float) -> Plan:
        """``planner(request)`` in a child process, its result or error re-raised here
        (:meth:`call`)."""
        plan: Plan = await self.call(planner, request, budget_s=budget_s)
        return plan

    async def call(self, fn: Callable[[Any], Any], arg: Any, *, budget_s: float) -> Any:
        """``fn(arg)`` in a child process (a planner, or a qualification in the twin:
        :func:`celld.qualify.run_qualification`); ``arg`` has a ``label``.

        Raises
        ------
        NoPlanExists, SearchBudgetExceeded, PlanningError
            As the planner raised them.
        PlanTimeout
            No result within ``budget_s`` (the process was killed).
        PlannerCrashed
            The planner raised anything else, or its process died.
        """
        recv, send = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(target=_plan_in_child, args=(send, fn, arg),
                                 name=f"celld-plan {arg.label}", daemon=True)
        loop = asyncio.get_running_loop()
        readable: asyncio.Future[None] = loop.create_future()
        try:
            await asyncio.to_thread(proc.start)  # the forkserver's first start takes ~1 s
            self._procs.add(proc)
            send.close()  # the child holds the only writer now: EOF when it dies
            def wake() -> None:
                if not readable.done():
                    readable.set_result(None)

            loop.add_reader(recv.fileno(), wake)
            try:
                async with asyncio.timeout(budget_s):
                    await readable
            except TimeoutError:
                raise PlanTimeout(f"no result within {budget_s:g} s") from None
            finally:
                loop.remove_reader(recv.fileno())
            try:
                kind, value = recv.recv()
            except (EOFError, OSError):
                proc.join(1.0)
                raise PlannerCrashed(
                    f"the planner process exited with code {proc.exitcode} without a result "
                    "(killed, e.g. out of memory?)") from None
        finally:
            send.close()
            recv.close()
            self._end(proc)
        if kind == "plan":
            return value
        if kind == "no_plan":
            raise NoPlanExists(value)
        if kind == "budget":
            message, nodes, max_nodes, budget = value
            raise SearchBudgetExceeded(message, nodes=nodes, max_nodes=max_nodes, budget=budget)
        if kind == "planning_error":
            raise PlanningError(value)
        raise PlannerCrashed(value)

    def _end(self, proc: BaseProcess) -> None:
        self._procs.discard(proc)
        if proc.pid is None:  # never started
            return
        if proc.is_alive():
            proc.kill()
        proc.join(2.0)

    def close(self) -> None:
        """Kill every computation still running (SIGTERM of the daemon)."""
        for proc in list(self._procs):
            self._end(proc)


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
    worker : PlanWorker, keyword-only
        Plan in its child processes (the daemon); default None: in a thread. The
        planner must then be picklable (a module-level function).
    budget_s : float, keyword-only
        Wall-time budget per computation with a worker (:data:`PLAN_BUDGET_S`).
    qualifier : callable, keyword-only
        Runs a :class:`celld.qualify.QualifyJob` (default
        :func:`celld.qualify.run_qualification`, the twin); tests inject their own.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        planner: Planner = default_planner,
        version: str | None = None,
        worker: PlanWorker | None = None,
        budget_s: float = PLAN_BUDGET_S,
        qualifier: Callable[[QualifyJob], Qualification] = run_qualification,
    ) -> None:
        self.directory = Path(directory)
        self._planner = planner
        self._qualifier = qualifier
        self.version = version if version is not None else planner_version()
        self.worker = worker
        self.budget_s = budget_s
        self._memory: dict[str, CachedPlan] = {}
        self._pending: dict[str, asyncio.Task[CachedPlan]] = {}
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
        q = doc.get("qualification")
        if q is not None and entry.ok:
            try:
                entry = dataclasses.replace(entry, qualification=Qualification.from_dict(q))
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                log.warning("plan cache entry's qualification invalid, qualifying again",
                            path=str(path), error=str(exc))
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
        if entry.qualification is not None:
            doc["qualification"] = entry.qualification.to_dict()
        try:
            atomic_write_text(self._path(key), json.dumps(doc, indent=1))
        except OSError as exc:  # a full or read-only disk must not stop the station
            log.error("plan cache write failed; keeping the plan in memory only",
                      path=str(self._path(key)), error=str(exc))

    async def _plan(self, request: PlanRequest) -> Plan:
        if self.worker is not None:
            return await self.worker.run(self._planner, request, budget_s=self.budget_s)
        return await asyncio.to_thread(self._planner, request)

    async def _compute(self, key: str, request: PlanRequest) -> CachedPlan:
        """Plan one request; store the entry unless the planning failed for a reason
        that may not hold next time (a bug, the time budget)."""
        t0 = time.perf_counter()

        def entry(plan: Plan | None, error: str | None, source: str) -> CachedPlan:
            return CachedPlan(key, request.label, plan, error, source,
                              (time.perf_counter() - t0) * 1e3)

        try:
            plan = await self._plan(request)
        except NoPlanExists as exc:
            done = entry(None, exc.reason, "computed")
        except SearchBudgetExceeded as exc:
            # nodes and memory are deterministic: cache the verdict; time depends on
            # the machine's load: report it, plan again on the next reload
            done = entry(None, str(exc), "failed" if exc.budget == "max_seconds" else "computed")
        except PlanningError as exc:
            done = entry(None, str(exc), "computed")
        except PlanTimeout:
            done = entry(None, f"planning {request.label} did not finish within the daemon's "
                         f"budget of {self.budget_s:g} s per part type (its process was "
                         "stopped); try it with `celld plan` and --max-seconds, simplify the "
                         "part or raise [planner] min_action_range_deg", "failed")
            log.error("planning over budget; planner process stopped", part=request.label,
                      budget_s=self.budget_s)
        except PlannerCrashed as exc:
            log.error("planner failed", part=request.label, error=str(exc))
            first = str(exc).splitlines()[0] if str(exc) else ""
            done = entry(None, f"planner failed: {first}", "failed")
        except Exception as exc:  # a planner bug: report it, never cache it as "no plan"
            log.exception("planner failed", part=request.label)
            done = entry(None, f"planner failed: {type(exc).__name__}: {exc}", "failed")
        else:
            done = entry(plan, None, "computed")
        if done.source == "computed":
            await asyncio.to_thread(self._store, key, request, done)
            self.computed += 1
            self._memory[key] = done
        return done

    async def get(self, request: PlanRequest) -> CachedPlan:
        """The entry for ``request``, planning off the loop when it is missing.

        Concurrent calls for one key share one computation; a caller that is cancelled
        leaves it running for the others (:meth:`aclose` stops it).
        """
        hit = self.peek(request)
        if hit is not None:
            return hit
        key = self.key(request)
        return await self._shared(key, lambda: self._compute(key, request))

    async def _shared(self, key: str,
                      start: Callable[[], Coroutine[Any, Any, CachedPlan]]) -> CachedPlan:
        """The computation pending under ``key``, or ``start()``'s as a new one; a caller
        that is cancelled leaves it running for the others."""
        task = self._pending.get(key)
        if task is None:
            task = asyncio.ensure_future(start())
            self._pending[key] = task

            def done(t: asyncio.Task[CachedPlan], key: str = key) -> None:
                if self._pending.get(key) is t:
                    del self._pending[key]

            task.add_done_callback(done)
        return await asyncio.shield(task)

    def planning(self, request: PlanRequest) -> bool:
        """True while ``request``'s plan is being computed."""
        return self.key(request) in self._pending

    def qualifying(self, request: PlanRequest) -> bool:
        """True while ``request``'s plan is being qualified in the twin."""
        return f"qualify:{self.key(request)}" in self._pending

    @staticmethod
    def qualified(request: PlanRequest, entry: CachedPlan, spec: QualifySpec | None) -> bool:
        """True when ``entry`` needs no (more) qualification under ``spec``: none is
        asked for, there is no plan, a mixed supply's plan, or it was qualified with
        these settings."""
        if spec is None or entry.plan is None or len(request.parts) != 1:
            return True
        q = entry.qualification
        return q is not None and q.settings == spec.settings()

    async def qualify(self, request: PlanRequest, entry: CachedPlan,
                      spec: QualifySpec | None) -> CachedPlan:
        """``entry`` with its plan's qualification in the twin under ``spec``, run in
        the worker (at most :data:`celld.qualify.QUALIFY_BUDGET_PER_TRIAL_S` per trial)
        unless the entry has one with the same settings; stored in the entry's file.

        A qualification that could not run (no MuJoCo, over its budget, a crash) comes
        back with its ``error`` and is not stored: a later reload tries again.
        Concurrent calls for one key share one run; :meth:`aclose` kills it.
        """
        if self.qualified(request, entry, spec):
            return entry
        assert spec is not None and entry.plan is not None
        return await self._shared(f"qualify:{entry.key}",
                                  lambda: self._qualify(request, entry, spec))

    async def _qualify(self, request: PlanRequest, entry: CachedPlan,
                       spec: QualifySpec) -> CachedPlan:
        assert entry.plan is not None
        job = QualifyJob(spec, request.parts[0], entry.plan)
        settings = spec.settings()
        budget_s = QUALIFY_BUDGET_PER_TRIAL_S * spec.trials
        try:
            if self.worker is not None:
                q: Qualification = await self.worker.call(self._qualifier, job,
                                                          budget_s=budget_s)
            else:
                q = await asyncio.to_thread(self._qualifier, job)
        except PlanTimeout:
            q = Qualification.failed(f"the twin trials did not finish within {budget_s:g} s",
                                     trials=spec.trials, seed=spec.seed, settings=settings)
        except Exception as exc:  # no MuJoCo, a crash: report, never store
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            q = Qualification.failed(f"the twin trials could not run: {first}",
                                     trials=spec.trials, seed=spec.seed, settings=settings)
        done = dataclasses.replace(entry, qualification=q)
        if q.error is None:
            await asyncio.to_thread(self._store, entry.key, request, done)
            self._memory[entry.key] = done
            log.info("plan qualified in the twin", part=request.label, trials=q.trials,
                     succeeded=q.succeeded, failures=dict(q.failures),
                     wall_s=round(q.wall_s, 1))
        else:
            log.error("plan qualification failed", part=request.label, error=q.error)
        return done

    async def aclose(self) -> None:
        """Abandon every computation in progress (their waiters are cancelled)."""
        tasks = list(self._pending.values())
        for t in tasks:
            t.cancel()
        if self.worker is not None:
            self.worker.close()
        for t in tasks:
            with contextlib.suppress(BaseException):
                await t

    async def entries(
        self, requests: Iterable[PlanRequest], *, logger: Any = None,
        qualify: QualifySpec | None = None,
    ) -> AsyncIterator[tuple[PlanRequest, CachedPlan]]:
        """Each request's entry as soon as it is there (with ``qualify``: qualified,
        :meth:`qualify`): the cached ones first, then the others in order, planned one
        after another; progress (``k/n``) is logged."""
        reqs = list(requests)
        lg = logger if logger is not None else log
        cached = [r for r in reqs if self.peek(r) is not None]
        order = cached + [r for r in reqs if not any(r is c for c in cached)]
        for k, r in enumerate(order, start=1):
            entry = await self.qualify(r, await self.get(r), qualify)
            fields = {"part": r.label, "progress": f"{k}/{len(reqs)}", "source": entry.source,
                      "key": entry.key[:12]}
            if entry.ok and entry.plan is not None:
                lg.info("plan ready", worst_case_actions=entry.plan.worst_case_actions,
                        planning_ms=round(entry.planning_ms, 3), **fields)
            else:
                lg.warning("no plan for part", reason=entry.error, **fields)
            yield r, entry

    async def warm(
        self, requests: Iterable[PlanRequest], *, logger: Any = None
    ) -> list[CachedPlan]:
        """Make sure every request has an entry (in the order given), logging progress."""
        reqs = list(requests)
        got = {id(r): e async for r, e in self.entries(reqs, logger=logger)}
        return [got[id(r)] for r in reqs]

    def forget_memory(self) -> None:
        """Drop the in-memory entries (disk entries stay; used by tests and reload)."""
        self._memory.clear()


