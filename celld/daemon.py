"""The daemon: one cell, its stations, the plan cache, Zenoh, Rerun, systemd.

Start-up (structured concurrency, STYLE.md example 6):

0. lock the state directory (:mod:`celld.statedir`): a second daemon on the same
   directory exits 1 naming it and the holder's pid;
1. open the Zenoh session (explicit loopback listen endpoint, scouting off) and claim
   the station names (:mod:`celld.claims`): a station already alive in the cell (or
   claimed at the same moment by a daemon with a lower session id) is refused, exit 1
   naming the station, the cell and the endpoint;
2. open every station's devices concurrently; if any fails, the others are closed
   and the daemon exits 1 with the error;
3. declare each station's keys (liveliness token, status, commands, publications:
   ``zenoh.ext`` advanced publishers numbered by the station's persisted ``pub_seq``,
   :mod:`celld.bus`);
4. ``READY=1`` to systemd once every station has opened its devices;
5. plan every part type in the background, in planner processes the daemon can kill
   (:class:`celld.cache.PlanWorker`; cache first, the selected part type first;
   progress in the log and in each station's ``plans`` status): a station starts as
   soon as its selected part type has a plan, switching to a cached part never waits
   on planning, and a part type that is not planned within
   :data:`celld.cache.PLAN_BUDGET_S` fails with that reason while the station runs
   the others;
6. with ``[qualify] trials > 0``, qualify each part type's plan in the physics twin as
   soon as it is planned, in the same killable processes (:mod:`celld.qualify`; stored
   with the plan, so a restart does not run it again): a part type being qualified
   waits, one below ``[qualify] min_success`` is refused unless overridden.

Signals: SIGTERM / SIGINT stop (planning in progress is abandoned, its processes
killed; each station stops its motion, homes the fence, persists counters; exit 0
within 10 s whatever is being computed); SIGHUP re-reads the part libraries and
replans what changed (as does ``celld/<cell>/cmd/reload`` on Zenoh, which answers at
once with what is being replanned: ``{"ok": true, "replanning": [...], "stations":
{...}}``). The loop pings the systemd watchdog at half of ``WatchdogSec``.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from collections.abc import Coroutine, Mapping, Sequence
from pathlib import Path
from typing import Any

import structlog

from celld.bus import CellBus, open_session, session_config
from celld.cache import PlanCache, PlanWorker
from celld.claims import DuplicateStation, StationClaims
from celld.config import CellFile, ConfigError, load_station
from celld.qualify import qualify_spec
from celld.statedir import lock_state_dir
from celld.station import StationRunner, Telemetry
from celld.systemd import Notifier, watchdog_period_s
from celld.telemetry import NullTelemetry, RerunTelemetry

__all__ = ["Daemon", "ZenohTelemetry"]

log = structlog.get_logger("celld.daemon")

#: SIGTERM to exit: the stations get this long to stop safely (systemd's default
#: TimeoutStopSec is 90 s; the contract is 10 s).
STOP_BUDGET_S = 8.0


class ZenohTelemetry(NullTelemetry):
    """Publishes a station's state, events and readings on its Zenoh keys."""

    def __init__(self, bus: CellBus) -> None:
        self.bus = bus

    def _pub(self, station: str, topic: str, doc: Mapping[str, Any]) -> None:
        b = self.bus.stations.get(station)
        if b is not None:
            b.publish(topic, doc)

    def state(self, station: str, doc: Mapping[str, Any]) -> None:
        self._pub(station, "state", doc)

    def event(self, station: str, doc: Mapping[str, Any]) -> None:
        self._pub(station, "event", doc)

    def sensor(self, station: str, doc: Mapping[str, Any]) -> None:
        self._pub(station, "sensor", doc)

    def alarm(self, station: str, doc: Mapping[str, Any]) -> None:
        self._pub(station, "alarm", doc)


class Daemon:
    """A running cell.

    Parameters
    ----------
    cell : CellFile
    time_scale : float, optional
        Simulated stations' time scale (refused when a station is not simulated).
    listen : sequence of str, optional
        Zenoh listen endpoints overriding the cell file.
    notifier : Notifier, optional
    """

    def __init__(
        self,
        cell: CellFile,
        *,
        time_scale: float | None = None,
        listen: Sequence[str] | None = None,
        notifier: Notifier | None = None,
    ) -> None:
        if time_scale is not None and not cell.simulated:
            hw = [s.station.name for s in cell.stations if not s.simulated]
            raise ConfigError(cell.path, None,
                              f"--time-scale applies to simulated stations only; "
                              f"{', '.join(hw)} {'is' if len(hw) == 1 else 'are'} not simulated")
        self.cell = cell
        self.time_scale = time_scale
        self.listen = list(listen) if listen is not None else None
        self.notifier = notifier or Notifier()
        self.cache = PlanCache(Path(cell.state_dir) / "plans", worker=PlanWorker())
        self.runners: list[StationRunner] = []
        self.bus: CellBus | None = None
        self._stop = asyncio.Event()
        self._reload_lock = asyncio.Lock()
        self._background: set[asyncio.Task[Any]] = set()
        self._planning: dict[str, asyncio.Task[Any]] = {}
        self.rerun: RerunTelemetry | None = None
        #: The Rerun SDK could not close its sinks: the process must end with os._exit
        #: (the SDK's exit hook would wait on them forever), see RerunTelemetry.close.
        self.rerun_stuck = False
        self.claims: StationClaims | None = None
        self._duplicate: str | None = None

    def request_stop(self) -> None:
        self._stop.set()

    def _spawn(self, coro: Coroutine[Any, Any, object]) -> asyncio.Task[Any]:
        task: asyncio.Task[Any] = asyncio.ensure_future(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)
        return task

    async def run(self) -> int:
        """Run until SIGTERM / SIGINT or :meth:`request_stop`; return the exit code.

        Raises ``StateDirBusy`` (an ``OSError``) when another daemon holds the state
        directory, :class:`~celld.claims.DuplicateStation` (an ``OSError``) when a
        station is alive elsewhere in the cell (at start, or claimed at the same moment
        by a daemon that keeps it: then after stopping).
        """
        with lock_state_dir(self.cell.state_dir):
            code = await self._run()
        if self._duplicate is not None:
            raise DuplicateStation(self._duplicate)
        return code

    def _station_lost(self, station: str, message: str) -> None:
        log.error("station claimed by another daemon; stopping", station=station,
                  error=message)
        self._duplicate = message
        self.request_stop()

    async def _claim(self, session: Any) -> None:
        """Claim every station's name (:mod:`celld.claims`) or raise DuplicateStation."""
        loop = asyncio.get_running_loop()
        z = self.cell.zenoh
        if z.mode == "peer" and z.connect:
            # zenoh 1.10 with gossip off: peers behind one router do not see each other's
            # tokens, so this check cannot see another peer daemon's stations
            log.warning("a peer daemon joined to a router cannot see the station names of "
                        "other peer daemons; set [zenoh] mode = \"client\" in a routed cell",
                        connect=list(z.connect))

        def on_lost(station: str, message: str) -> None:  # a Zenoh thread
            with contextlib.suppress(RuntimeError):  # the loop is closed: exiting anyway
                loop.call_soon_threadsafe(self._station_lost, station, message)

        self.claims = StationClaims(
            session, self.cell.name, [s.station.name for s in self.cell.stations],
            endpoints=z.connect or tuple(self.listen or z.listen),
            on_lost=on_lost)
        try:
            await asyncio.to_thread(self.claims.check)
        except DuplicateStation as exc:
            log.error("station already alive in the cell", error=str(exc))
            with contextlib.suppress(Exception):
                session.close()
            raise

    async def _run(self) -> int:
        loop = asyncio.get_running_loop()
        cell = self.cell
        conf = session_config(cell.zenoh, listen=self.listen, config_file=cell.zenoh.config_file)
        session = await asyncio.to_thread(open_session, conf)
        await self._claim(session)
        self.bus = CellBus(session, cell.name, reload=self.reload)
        telemetry: list[Telemetry] = [ZenohTelemetry(self.bus)]
        if cell.rerun.enabled:  # RerunTelemetry imports the Rerun SDK only when made
            # in a thread: the SDK waits up to 5 s for a viewer address nobody serves
            self.rerun = await asyncio.to_thread(RerunTelemetry, cell.rerun, cell.name,
                                                 [sf.station.name for sf in cell.stations])
            telemetry.append(self.rerun)
        self.runners = [
            StationRunner(sf, self.cache, state_dir=Path(cell.state_dir), cell=cell.name,
                          time_scale=self.time_scale if sf.simulated else None,
                          telemetry=telemetry)
            for sf in cell.stations
        ]
        for sig, fn in ((signal.SIGTERM, self.request_stop), (signal.SIGINT, self.request_stop),
                        (signal.SIGHUP, lambda: self._spawn(self.reload()))):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, fn)
        log.info("starting", cell=cell.name, stations=[r.name for r in self.runners],
                 listen=self.listen or list(cell.zenoh.listen),
                 connect=list(cell.zenoh.connect), mode=cell.zenoh.mode, state_dir=cell.state_dir,
                 time_scale=self.time_scale)
        code = 0
        try:
            try:
                await self._open_all()
            except Exception as exc:
                log.error("a station could not open its devices", error=str(exc))
                return 1
            for r in self.runners:
                self.bus.station(r.name, status=r.status, handler=r.command,
                                 simulated=r.sf.simulated, alarms=r.alarms.document,
                                 pub_seq=r.store.next_pub_seq)
            self.notifier.ready(f"{len(self.runners)} station(s) running")
            log.info("ready", stations=len(self.runners))
            for r in self.runners:
                r.start_loop()
            self._spawn(self._plan_all())
            wd = watchdog_period_s()
            if wd is not None:
                self._spawn(self._watchdog(wd))
            if not await self._supervise():
                code = 1
        finally:
            self.notifier.stopping("stopping")
            await self._shutdown()
        return code

    async def _open_all(self) -> None:
        results = await asyncio.gather(*(r.open() for r in self.runners),
                                       return_exceptions=True)
        errors = [(r, e) for r, e in zip(self.runners, results, strict=True)
                  if isinstance(e, BaseException)]
        if errors:
            for r, e in errors:
                log.error("station failed to open", station=r.name,
                          error=f"{type(e).__name__}: {e}")
            raise errors[0][1]

    async def _supervise(self) -> bool:
        """Wait for a stop request; False when every station loop died instead."""
        stop = asyncio.ensure_future(self._stop.wait())
        loops = {r.start_loop() if r._loop_task is None else r._loop_task for r in self.runners}
        try:
            while not self._stop.is_set():
                done, _ = await asyncio.wait({stop, *loops}, return_when=asyncio.FIRST_COMPLETED)
                for t in done & loops:
                    # A station loop must never end by itself: log it; the others go on.
                    loops.discard(t)
                    exc = None if t.cancelled() else t.exception()
                    log.error("station loop ended", error=repr(exc))
                if not loops:
                    return False
        finally:
            stop.cancel()
        return True

    async def _plan_all(self) -> None:
        t0 = time.perf_counter()
        for r in self.runners:
            self._replan(r)
        while True:  # until each station's latest planning is done (a reload replaces it)
            tasks = [self._planning[r.name] for r in self.runners]
            await asyncio.wait(tasks)
            if all(self._planning[r.name] is t for r, t in zip(self.runners, tasks,
                                                                strict=True)):
                break
        log.info("all plans ready", seconds=round(time.perf_counter() - t0, 3),
                 computed=self.cache.computed, from_disk=self.cache.loaded)

    def _replan(self, r: StationRunner) -> asyncio.Task[Any]:
        """Plan a station's part types in the background, in place of any planning
        still running for its previous library (whose computations other requests
        may still share: the cache keeps them)."""
        old = self._planning.get(r.name)
        if old is not None:
            old.cancel()

        async def plan() -> None:
            try:
                result = await r.prepare_plans()
            except Exception:
                log.exception("planning failed", station=r.name)
                return
            log.info("plans ready", station=r.name, ready=result["ready"],
                     failed=result["failed"])

        task = self._spawn(plan())
        self._planning[r.name] = task
        return task

    async def _watchdog(self, period_s: float) -> None:
        while True:
            self.notifier.watchdog()
            await asyncio.sleep(period_s)

    async def reload(self) -> dict[str, Any]:
        """Re-read every station's part library and replan what changed, in the
        background: the answer comes at once, saying per station which part types have
        a plan already (``ready``, ``failed``) and which are being planned
        (``replanning``; their progress is in the station's ``plans`` status)."""
        async with self._reload_lock:
            log.info("reloading part libraries")
            out: dict[str, Any] = {}
            replanning: list[str] = []
            for r in self.runners:
                try:
                    sf = await asyncio.to_thread(load_station, r.sf.path)
                except ConfigError as exc:
                    log.error("reload refused: bad station or part file", station=r.name,
                              error=str(exc))
                    out[r.name] = {"ok": False, "error": str(exc)}
                    continue
                if sf.station.name != r.name:
                    out[r.name] = {"ok": False, "error": "the station name changed; restart "
                                   "the daemon to rename a station"}
                    continue
                r.replace_station_file(sf)
                ready, todo, failed = [], [], {}
                spec = qualify_spec(sf)
                for req in r.requests():
                    entry = self.cache.peek(req)  # memory, or one small file
                    if entry is None or not self.cache.qualified(req, entry, spec):
                        todo.append(req.label)
                    elif entry.ok:
                        ready.append(req.label)
                    else:
                        failed[req.label] = entry.error
                self._replan(r)
                replanning += [x for x in todo if x not in replanning]
                out[r.name] = {"ok": True, "ready": ready, "replanning": todo,
                               "failed": failed}
            log.info("replanning in the background", parts=replanning)
            return {"ok": all(v["ok"] for v in out.values()), "replanning": replanning,
                    "stations": out}

    async def _shutdown(self) -> None:
        t0 = time.monotonic()
        for t in list(self._background):
            t.cancel()
        # planning in progress is abandoned: its processes are killed, nothing waits
        await self.cache.aclose()
        try:
            async with asyncio.timeout(STOP_BUDGET_S):
                await asyncio.gather(*(r.shutdown() for r in self.runners),
                                     return_exceptions=True)
        except TimeoutError:
            log.error("stations did not stop within the budget; persisting and exiting",
                      budget_s=STOP_BUDGET_S)
            for r in self.runners:
                r.persist(final=True)
        if self.bus is not None:
            await asyncio.to_thread(self.bus.close)
        if self.rerun is not None and not await asyncio.to_thread(self.rerun.close):
            self.rerun_stuck = True
        log.info("stopped", seconds=round(time.monotonic() - t0, 3))
