"""The plan cache: content keys, atomic persistence, reuse after restart, negative entries,
planning in a worker process that can be abandoned."""

from __future__ import annotations

import asyncio
import json
import os
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from celld.cache import (
    CACHE_FORMAT,
    PlanCache,
    PlanRequest,
    PlanWorker,
    default_planner,
    plan_request,
)
from celld.config import PlannerConfig, load_part, load_station
from planning.errors import NoPlanExists, SearchBudgetExceeded
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.orienting.execution import prepare_plan
from planning.orienting.plan import Plan, UnexpectedReading
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import simulate
from planning.part import make_part

DATA = Path(__file__).resolve().parents[2] / "celld" / "data"
CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
TRI = make_part("tri", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))


DEFAULT_PLANNER = PlannerConfig()


def req(part=TRI, curtain=CURTAIN, planner=DEFAULT_PLANNER) -> PlanRequest:
    return PlanRequest((part,), curtain, planner)


class CountingPlanner:
    """The real planner, counting its calls."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, request: PlanRequest) -> Plan:
        self.calls += 1
        return default_planner(request)


def test_key_depends_on_content_only() -> None:
    """Same content -> same key; any change of part, curtain, planner or version -> new key."""
    v = "v1"
    k = req().key(v)
    assert req(make_part("tri", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))).key(v) == k
    assert req(make_part("tri", [[0, 0], [50, 0], [0, 31]], goal_edge=(0, 1))).key(v) != k
    assert req(make_part("tri2", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))).key(v) != k
    assert req(curtain=Curtain(2.0, 1.0, 48, 0.5)).key(v) != k
    assert req(planner=PlannerConfig(min_action_range_deg=4.0)).key(v) != k
    assert req(planner=PlannerConfig(algorithm="greedy")).key(v) != k
    assert req().key("v2") != k


async def test_plan_computed_once_persisted_and_reused(tmp_path: Path) -> None:
    """A plan is computed once, written atomically, and reused by a new cache (restart)."""
    planner = CountingPlanner()
    cache = PlanCache(tmp_path, planner=planner, version="t")
    entry = await cache.get(req())
    assert entry.ok and entry.source == "computed" and planner.calls == 1
    again = await cache.get(req())
    assert again is entry and planner.calls == 1
    files = list(tmp_path.iterdir())
    assert [f.name for f in files] == [f"{entry.key}.json"], "no temporary files left"
    doc = json.loads(files[0].read_text())
    assert doc["format"] == CACHE_FORMAT and doc["ok"] is True and doc["parts"] == ["tri"]

    restarted = PlanCache(tmp_path, planner=planner, version="t")
    hit = restarted.peek(req())
    assert hit is not None and hit.source == "disk" and planner.calls == 1
    assert hit.plan == entry.plan
    # The cached plan is executed by the simulator from a grid of orientations.
    assert hit.plan is not None
    for theta in range(0, 360, 7):
        traj = simulate(hit.plan, TRI, CURTAIN, theta0_deg=theta + 0.5, action_error_deg=1.0)
        assert traj.reached(hit.plan.symmetry_period_deg), theta


async def test_concurrent_gets_share_one_computation(tmp_path: Path) -> None:
    """Several stations asking for one part at once plan it once."""
    planner = CountingPlanner()
    cache = PlanCache(tmp_path, planner=planner, version="t")
    entries = await asyncio.gather(*(cache.get(req()) for _ in range(5)))
    assert planner.calls == 1
    assert len({e.key for e in entries}) == 1 and all(e.ok for e in entries)


async def test_no_plan_is_cached_with_reason(tmp_path: Path) -> None:
    """NoPlanExists is stored as a negative entry with its reason and not recomputed."""
    calls = []

    def refuse(request: PlanRequest) -> Plan:
        calls.append(request.label)
        raise NoPlanExists("no action range of at least 5 deg separates edges (0,1) and (1,2)")

    cache = PlanCache(tmp_path, planner=refuse, version="t")
    entry = await cache.get(req())
    assert not entry.ok and "separates edges" in (entry.error or "")
    assert PlanCache(tmp_path, planner=refuse, version="t").peek(req()) is not None
    assert calls == ["tri"]


async def test_corrupt_entry_is_recomputed(tmp_path: Path) -> None:
    """A damaged entry on disk is ignored (logged) and replaced by a fresh plan."""
    planner = CountingPlanner()
    cache = PlanCache(tmp_path, planner=planner, version="t")
    key = cache.key(req())
    (tmp_path / f"{key}.json").write_text('{"format": "celld.plan-cache/1", "key": "')
    entry = await cache.get(req())
    assert entry.ok and entry.source == "computed" and planner.calls == 1
    doc = json.loads((tmp_path / f"{key}.json").read_text())
    assert doc["ok"] is True
    # An entry whose plan is not a valid celld.plan/1 document is recomputed too.
    doc["plan"]["worst_case_actions"] = 99
    (tmp_path / f"{key}.json").write_text(json.dumps(doc))
    assert PlanCache(tmp_path, planner=planner, version="t").peek(req()) is None


async def test_unwritable_directory_keeps_plan_in_memory(tmp_path: Path) -> None:
    """A cache directory that cannot be written is logged; the plan is still served."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    cache = PlanCache(blocker / "plans", version="t")
    entry = await cache.get(req())
    assert entry.ok
    assert cache.peek(req()) is entry


async def test_packaged_library_plans(tmp_path: Path) -> None:
    """Every part of the embedded default library has a plan that the simulator confirms."""
    st = load_station(DATA / "station.toml")
    cache = PlanCache(tmp_path, version="t")
    entries = await cache.warm(plan_request(st, [pf]) for pf in st.station.parts)
    assert len(entries) >= 3
    assert "trapezoid" in st.station.part_names
    for pf, e in zip(st.station.parts, entries, strict=True):
        assert e.ok, e.error
        assert e.plan is not None
        geometry = StationGeometry(Belt(**asdict(st.belt)), Fence(**asdict(st.fence)))
        prepare_plan(e.plan, [pf.part], st.sensor, geometry,
                     min_action_range_deg=st.planner.min_action_range_deg)  # executable here
        for theta in range(0, 360, 11):
            traj = simulate(e.plan, pf.part, st.sensor, theta0_deg=theta + 0.3,
                            action_error_deg=1.0)
            assert traj.reached(e.plan.symmetry_period_deg), (pf.name, theta)


@pytest.mark.parametrize("bad", ["", "[1, 2]", '{"format": "other"}'])
async def test_wrong_documents_ignored(tmp_path: Path, bad: str) -> None:
    """Entries that are not cache documents are not trusted."""
    cache = PlanCache(tmp_path, version="t")
    (tmp_path / f"{cache.key(req())}.json").write_text(bad)
    assert cache.peek(req()) is None


async def test_planner_bug_is_reported_not_cached(tmp_path: Path) -> None:
    """An exception that is not a planning result is reported and retried next time."""
    calls = []

    def broken(request: PlanRequest) -> Plan:
        calls.append(1)
        raise RuntimeError("boom")

    cache = PlanCache(tmp_path, planner=broken, version="t")
    entry = await cache.get(req())
    assert not entry.ok and "planner failed: RuntimeError: boom" in (entry.error or "")
    assert list(tmp_path.iterdir()) == []
    await cache.get(req())
    assert len(calls) == 2


CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _actions(plan: Plan) -> list[float]:
    out: list[float] = []

    def walk(node) -> None:  # type: ignore[no-untyped-def]
        for b in node.branches:
            if hasattr(b.then, "action_deg"):
                out.append(b.then.action_deg)
                walk(b.then.next)

    walk(plan.root)
    return out


def test_key_depends_on_fence_limit_and_tolerance() -> None:
    """The station's fence limit and the part's tolerance are part of the cache key."""
    v = "v1"
    k = req().key(v)
    assert PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, max_action_deg=150.0).key(v) != k
    tol = PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, tolerances=((0.2, 0.5),)).key(v)
    assert tol != k
    assert PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, tolerances=((0.2, None),)).key(v) != tol
    # an exact part keeps its key whether or not the tolerance slot is filled
    assert PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, tolerances=(None,)).key(v) == k


def test_key_depends_on_the_station_workspace() -> None:
    """A plan made for one belt or fence is never found for another: the station's
    geometry (every [belt] and [fence] field) is part of the key."""
    v = "v1"
    base = StationGeometry()
    keys = {PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, station=g).key(v)
            for g in (None, base, StationGeometry(Belt(width_mm=400.0), Fence()),
                      StationGeometry(Belt(), Fence(pivot_mm=(20.0, 0.0))),
                      StationGeometry(Belt(), Fence(pivot_along_mm=10.0)),
                      StationGeometry(Belt(speed_mm_s=25.0), Fence()))}
    assert len(keys) == 6
    again = PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, station=StationGeometry())
    assert again.key(v) == PlanRequest((TRI,), CURTAIN, DEFAULT_PLANNER, station=base).key(v)


def test_plan_request_of_a_station_file() -> None:
    """plan_request takes the station's curtain, [planner], fence limit, workspace and
    the parts' tolerances (nominal=True drops them); a file without [fence] plans
    within the contract's 180 deg."""
    st = load_station(DATA / "station.toml")
    pf = load_part(CONFIGS / "parts" / "trapezoid.toml")
    r = plan_request(st, [pf])
    assert r.parts == (pf.part,) and r.curtain == st.sensor and r.planner == st.planner
    assert r.max_action_deg == st.fence.max_action_deg and r.station == st.geometry
    assert r.tolerances == (pf.tolerance,) and r.toleranced
    assert not plan_request(st, [pf], nominal=True).toleranced
    assert plan_request(replace(st, fence_given=False), [pf]).max_action_deg == 180.0


def test_planner_plans_on_the_station_workspace() -> None:
    """The request's workspace reaches the planner: a part wider than the belt has no
    plan on it, though it has one without a workspace."""
    st = load_station(DATA / "station.toml")
    wide = make_part("wide", [[0, 0], [120, 0], [0, 40]], goal_edge=(0, 1))
    assert default_planner(PlanRequest((wide,), st.sensor, st.planner)) is not None
    narrow = StationGeometry(Belt(width_mm=60.0), replace(st.fence, length_mm=60.0))
    with pytest.raises(NoPlanExists, match=r"past the belt's (left|right) edge"):
        default_planner(PlanRequest((wide,), st.sensor, st.planner,
                                    max_action_deg=150.0, station=narrow))


def test_planner_plans_within_the_fence_limit() -> None:
    """The trapezoid, whose best plan pushes about 173 deg, is planned within 150 deg."""
    st = load_station(DATA / "station.toml")
    pf = load_part(CONFIGS / "parts" / "trapezoid.toml")
    free = default_planner(PlanRequest((pf.part,), st.sensor, st.planner))
    assert max(abs(a) for a in _actions(free)) > 150.0  # the limit binds for this part
    plan = default_planner(PlanRequest((pf.part,), st.sensor, st.planner, max_action_deg=150.0))
    assert max(abs(a) for a in _actions(plan)) <= 150.0
    for theta in range(0, 360, 7):
        traj = simulate(plan, pf.part, st.sensor, theta0_deg=theta + 0.3, action_error_deg=1.0)
        assert traj.reached(plan.symmetry_period_deg), theta


def _instance(part, vertex_mm: float, com_mm: float, rng) -> object:  # type: ignore[no-untyped-def]
    def disc(r: float):  # type: ignore[no-untyped-def]
        a, u = rng.uniform(0, 2 * np.pi), r * np.sqrt(rng.uniform())
        return np.array([u * np.cos(a), u * np.sin(a)])

    verts = [np.asarray(v, float) + disc(vertex_mm) for v in part.vertices]
    return make_part(part.name, verts, com=np.asarray(part.com, float) + disc(com_mm),
                     goal_edge=part.goal_edge)


def _oriented(plan: Plan, instances, curtain: Curtain) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    ok = n = 0
    for inst in instances:
        for theta in range(0, 360, 13):
            n += 1
            try:
                traj = simulate(plan, inst, curtain, theta0_deg=theta + 0.3)
            except UnexpectedReading:  # the daemon's fault path: not oriented
                continue
            ok += traj.reached(plan.symmetry_period_deg)
    return ok, n


def test_toleranced_part_planned_for_its_class() -> None:
    """A part with [part.tolerance] gets a plan within the fence limit that orients
    random instances of its variational class (executed by the simulator), where the
    nominal part's plan fails on some of them."""
    st = load_station(DATA / "station.toml")
    part = load_part(CONFIGS / "parts" / "trapezoid.toml").part
    tol = (1.0, 1.0)  # vertex_mm, com_mm: wide enough that the nominal plan fails
    rng = np.random.default_rng(7)
    instances = [_instance(part, tol[0], tol[1], rng) for _ in range(16)]
    nominal = default_planner(PlanRequest((part,), st.sensor, st.planner,
                                          max_action_deg=150.0, tolerances=(None,)))
    ok, n = _oriented(nominal, instances, st.sensor)
    assert ok < n  # the class matters for this tolerance
    plan = default_planner(PlanRequest((part,), st.sensor, st.planner, max_action_deg=150.0,
                                       tolerances=(tol,)))
    assert max(abs(a) for a in _actions(plan)) <= 150.0
    ok, n = _oriented(plan, instances, st.sensor)
    assert ok == n


def _pid_file(request: PlanRequest) -> Path:
    return Path(tempfile.gettempdir()) / f"celld-test-planner-{request.label}.pid"


def endless_planner(request: PlanRequest) -> Plan:
    """A planner that never returns (a module-level function: the worker pickles it)."""
    _pid_file(request).write_text(str(os.getpid()))
    while True:
        time.sleep(0.05)


def failing_planner(request: PlanRequest) -> Plan:
    if request.label.endswith("budget"):
        raise SearchBudgetExceeded("andor: ran out of time (time budget max_seconds)",
                                   nodes=7, max_nodes=10, budget="max_seconds")
    if request.label.endswith("none"):
        raise NoPlanExists("no action range of at least 5 deg separates edges (0,1)")
    raise RuntimeError("boom")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(
        f"/proc/{pid}/status").read_text().lower()


async def _pid_of(request: PlanRequest) -> int:
    for _ in range(200):
        if _pid_file(request).exists() and _pid_file(request).read_text():
            return int(_pid_file(request).read_text())
        await asyncio.sleep(0.05)
    raise AssertionError("the planner never started")


async def test_worker_plans_in_a_child_process(tmp_path: Path) -> None:
    """With a PlanWorker the plan is computed in a child process: the same plan as in
    a thread, persisted the same way (same key, same format)."""
    cache = PlanCache(tmp_path / "w", worker=PlanWorker(), version="t")
    entry = await cache.get(req())
    assert entry.ok and entry.source == "computed"
    assert entry.plan is not None and entry.plan.root == default_planner(req()).root
    doc = json.loads((tmp_path / "w" / f"{entry.key}.json").read_text())
    assert doc["format"] == CACHE_FORMAT and doc["key"] == cache.key(req())


async def test_worker_over_budget_is_killed_and_not_cached(tmp_path: Path) -> None:
    """A planner over the daemon's budget has its process killed; the part type fails
    with that reason, in memory only (the next get tries again)."""
    cache = PlanCache(tmp_path, planner=endless_planner, worker=PlanWorker(),
                      version="t", budget_s=1.5)
    request = req(part=make_part(f"endless{os.getpid()}", [[0, 0], [50, 0], [0, 30]]))
    _pid_file(request).unlink(missing_ok=True)
    t0 = time.monotonic()
    entry = await cache.get(request)
    assert time.monotonic() - t0 < 1.5 + 5.0
    assert not entry.ok and entry.source == "failed"
    assert "did not finish within the daemon's budget of 1.5 s" in (entry.error or "")
    assert not _alive(int(_pid_file(request).read_text()))
    assert list(tmp_path.iterdir()) == [] and cache.peek(request) is None


async def test_aclose_kills_planning_in_progress(tmp_path: Path) -> None:
    """aclose (SIGTERM) abandons a computation at once: its waiters are cancelled and
    its process is killed."""
    cache = PlanCache(tmp_path, planner=endless_planner, worker=PlanWorker(), version="t")
    request = req(part=make_part(f"closed{os.getpid()}", [[0, 0], [50, 0], [0, 30]]))
    _pid_file(request).unlink(missing_ok=True)
    waiter = asyncio.ensure_future(cache.get(request))
    pid = await _pid_of(request)
    assert cache.planning(request) and _alive(pid)
    t0 = time.monotonic()
    await cache.aclose()
    assert time.monotonic() - t0 < 3.0
    with pytest.raises(asyncio.CancelledError):
        await waiter
    assert not _alive(pid) and not cache.planning(request)


async def test_worker_carries_planning_results_back(tmp_path: Path) -> None:
    """No plan and node budgets come back as cached verdicts; the time budget and a
    planner bug come back as failures that are not cached."""
    cache = PlanCache(tmp_path, planner=failing_planner, worker=PlanWorker(), version="t")
    shape = [[0, 0], [50, 0], [0, 30]]
    none = await cache.get(req(part=make_part("p-none", shape)))
    assert not none.ok and none.source == "computed" and "separates edges" in (none.error or "")
    budget = await cache.get(req(part=make_part("p-budget", shape)))
    assert not budget.ok and budget.source == "failed" and "max_seconds" in (budget.error or "")
    bug = await cache.get(req(part=make_part("p-bug", shape)))
    assert bug.source == "failed" and "planner failed: RuntimeError: boom" in (bug.error or "")
    assert [p.name for p in tmp_path.iterdir()] == [f"{none.key}.json"]


def test_a_planner_whose_daemon_went_away_exits_quietly() -> None:
    """The daemon stopped (or abandoned the job) while a planner process finished: its
    result has nowhere to go, and the child ends without a traceback on the daemon's
    stderr (a BrokenPipeError's traceback was printed at stop, seen under load)."""
    import multiprocessing

    from celld.cache import _plan_in_child

    parent, child = multiprocessing.Pipe(duplex=False)
    parent.close()
    _plan_in_child(child, lambda request: request, "a plan")  # must not raise
    assert child.closed
