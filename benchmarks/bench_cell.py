"""Benchmark a cell: D daemons x S simulated stations at 20x through one Zenoh router.

Every process is real and separate: one router, D ``celld run`` daemons (Zenoh clients
of the router, listening nowhere; ``--daemon-mode peer``: peers connected to it, each
listening on its own loopback port), and this script's client session (client mode,
connected to the router only), so every query, reply and publication the script sees
crossed the router. Station names are unique in the cell
(``d1-s1`` ... ``dD-sS``); the stations are the embedded default station's geometry with
the ``sim`` device backends (the protocol stack's emulators would only add their own
CPU) and no automatic changeover, their part types cycling through the library.

Measured, once every station has its plans and is orienting:

1. **Watcher** (``--seconds`` quiet): publications per second delivered to one
   subscriber on ``celld/<cell>/*/event``, ``.../state`` and ``.../sensor``; events lost
   (a gap in a station's part numbers ``seq`` among the events delivered); the router's
   and the daemons' CPU over the same window (``utime + stime`` from ``/proc/PID/stat``,
   in cores: 1.0 = one core busy), and the parts the stations finished (their ``status``
   counters).
2. **Command round trip through the router**: ``status`` of one station at a time
   (round robin), a harmless command (``cmd/part`` with the station's own selected part
   type: the whole command path, parse, plan check, state machine, supply, and nothing
   changes) and ``status`` of every station at once (one :class:`celld.client.CellClient`
   call, the queries concurrent); median, p99 and max, with the router's CPU during the
   queries.

The machine has 2 shared cores that run the router, every daemon (the simulators'
stepping threads included) and this script; the figures are what that gives, not a
capacity.

The router is ``celld router`` (:func:`router_command`).

Every process is started in its own session and killed on every path (SIGTERM, then
SIGKILL to its process group). Loopback only, free ports.

Run: ``.venv/bin/python benchmarks/bench_cell.py [--daemons 4] [--stations 8]
[--scale 20] [--seconds 60] [--queries 300]``. Prints Markdown tables for the README.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.client import CellClient, client_session  # noqa: E402

DATA = ROOT / "celld" / "data"
CELL = "bench"
TICK = os.sysconf("SC_CLK_TCK")



def router_command(endpoint: str) -> list[str]:
    """How the cell's router is started (listening on ``endpoint`` only)."""
    return [sys.executable, "-m", "celld", "router", "--listen", endpoint]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_s(pid: int) -> float:
    """utime + stime of one process (its threads included), seconds."""
    text = Path(f"/proc/{pid}/stat").read_text()
    fields = text[text.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # fields 14 and 15 of stat(5)


def quantile(xs: Sequence[float], q: float) -> float:
    """The q-quantile (0..1) of ``xs``, nearest rank."""
    ys = sorted(xs)
    return ys[min(len(ys) - 1, max(0, round(q * len(ys)) - 1))]


# -- the cell's files -------------------------------------------------------------------


def station_file(directory: Path, name: str, part: str, seed: int) -> Path:
    """The embedded default station under ``name``: sim backends, no changeover."""
    text = (DATA / "station.toml").read_text()
    subs = [
        (r'(?m)^name = "station-1"$', f'name = "{name}"'),
        (r'(?m)^part = "bracket"$', f'part = "{part}"'),
        (r"(?m)^changeover_every = \d+$", "changeover_every = 0"),
        (r'(?m)^backend = "canopen"$', 'backend = "sim"'),
        (r'(?m)^backend = "serial"$', 'backend = "sim"'),
        (r'(?m)^channel = "celld-station-1"$', f'channel = "bench-{os.getpid()}-{name}"'),
        (r"(?m)^seed = 1$", f"seed = {seed}"),
        (r'"parts/', f'"{DATA / "parts"}/'),
    ]
    for pattern, repl in subs:
        text, n = re.subn(pattern, repl, text)
        assert n >= 1, f"the embedded station.toml changed: no {pattern!r}"
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


def part_names() -> list[str]:
    import tomllib

    doc = tomllib.loads((DATA / "station.toml").read_text())
    return [Path(p).stem for p in doc["station"]["parts"]]


def cell_file(directory: Path, k: int, stations: list[Path], router: str,
              mode: str) -> Path:
    """Daemon ``k``'s cell file: a ``client`` of the router (listening nowhere) or a
    ``peer`` connected to it (listening on its own loopback port)."""
    files = ", ".join(f'"{p.name}"' for p in stations)
    listen = f'"tcp/127.0.0.1:{free_port()}"' if mode == "peer" else ""
    path = directory / f"cell-d{k}.toml"
    path.write_text(
        f'[cell]\nname = "{CELL}"\nstate_dir = "state-d{k}"\nstations = [{files}]\n\n'
        f'[zenoh]\nmode = "{mode}"\nlisten = [{listen}]\n'
        f'connect = ["{router}"]\n\n[log]\nlevel = "warning"\nformat = "json"\n')
    return path


# -- processes --------------------------------------------------------------------------


class Processes:
    """Every process this benchmark started; :meth:`close` ends them all."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.procs: list[tuple[str, subprocess.Popen[bytes], IO[bytes]]] = []

    def start(self, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        log = (self.logs / f"{name}.log").open("wb")
        proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        self.procs.append((name, proc, log))
        return proc

    def check(self) -> None:
        for name, proc, _ in self.procs:
            if proc.poll() is not None:
                tail = (self.logs / f"{name}.log").read_text(errors="replace")[-2000:]
                raise RuntimeError(f"{name} exited with {proc.returncode}:\n{tail}")

    def close(self) -> None:
        for _, proc, _ in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 15
        for _, proc, log in reversed(self.procs):
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(max(0.1, deadline - time.monotonic()))
            # the process and whatever it left in its group (planner processes)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
            if proc.poll() is None:
                proc.wait(5)
            log.close()


def wait_until(what: Callable[[], bool], timeout_s: float, procs: Processes,
               label: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not what():
        procs.check()
        if time.monotonic() > deadline:
            raise TimeoutError(f"{label}: not within {timeout_s:g} s")
        time.sleep(0.5)


def port_open(endpoint: str) -> bool:
    host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex((host, int(port))) == 0


# -- the watcher ------------------------------------------------------------------------


class Watcher:
    """Counts the publications one subscriber gets, per topic, and each station's
    event part numbers."""

    def __init__(self, session: Any) -> None:
        self.lock = threading.Lock()
        self.counts: dict[str, int] = {"event": 0, "state": 0, "sensor": 0}
        self.seqs: dict[str, list[int]] = {}
        self.counting = False
        self.subs = [session.declare_subscriber(f"celld/{CELL}/*/{topic}", self._on)
                     for topic in self.counts]

    def _on(self, sample: Any) -> None:
        key = str(sample.key_expr).split("/")
        station, topic = key[2], key[3]
        with self.lock:
            if not self.counting:
                return
            self.counts[topic] += 1
            if topic == "event":
                doc = json.loads(sample.payload.to_bytes())
                self.seqs.setdefault(station, []).append(int(doc["seq"]))

    @contextlib.contextmanager
    def window(self) -> Iterator[None]:
        with self.lock:
            self.counting = True
        try:
            yield
        finally:
            with self.lock:
                self.counting = False

    def lost(self) -> int:
        """Events missing between the first and last part number seen per station."""
        with self.lock:
            return sum((max(s) - min(s) + 1) - len(set(s)) for s in self.seqs.values() if s)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


# -- the benchmark ----------------------------------------------------------------------


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def run(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    router = f"tcp/127.0.0.1:{free_port()}"
    parts = part_names()
    cells: list[Path] = []
    names: list[str] = []
    selected: dict[str, str] = {}  # no changeover: a station's part type stays this one
    for d in range(1, args.daemons + 1):
        files = []
        for s in range(1, args.stations + 1):
            name = f"d{d}-s{s}"
            k = (d - 1) * args.stations + s - 1
            selected[name] = parts[k % len(parts)]
            files.append(station_file(tmp, name, selected[name], seed=100 + k))
            names.append(name)
        cells.append(cell_file(tmp, d, files, router, args.daemon_mode))

    procs = Processes(tmp)
    session = None
    watcher = None
    try:
        rproc = procs.start("router", router_command(router))
        wait_until(lambda: port_open(router), 30, procs, "the router listening")
        daemons = []
        # The first daemon plans every part type; the others start from a copy of its
        # plan cache (content-keyed files), so that 2 cores are not spent planning the
        # same plans four times before the measurement.
        daemons.append(procs.start("d1", [sys.executable, "-m", "celld", "run", "--config",
                                          str(cells[0]), "--time-scale", str(args.scale)]))
        session = client_session([router])
        cell = CellClient(session, CELL, timeout=10.0)
        first = names[:args.stations]

        def planned(stations: list[str]) -> bool:
            replies = cell.query(stations, "status")
            return all(r.get("ok") and all(p.get("ok") is not None
                                           for p in r.get("plans", {}).values())
                       for r in replies.values())

        wait_until(lambda: set(first) <= set(cell.alive()) and planned(first),
                   args.warmup, procs, "daemon d1 planned")
        for d in range(2, args.daemons + 1):
            shutil.copytree(tmp / "state-d1" / "plans", tmp / f"state-d{d}" / "plans")
            daemons.append(procs.start(f"d{d}", [
                sys.executable, "-m", "celld", "run", "--config", str(cells[d - 1]),
                "--time-scale", str(args.scale)]))
        wait_until(lambda: len(cell.alive()) == len(names) and planned(names),
                   args.warmup, procs, f"all {len(names)} stations alive and planned")
        time.sleep(args.settle)  # resets done, first parts arriving everywhere
        watcher = Watcher(session)
        time.sleep(0.5)

        def tally() -> dict[str, dict[str, int]]:
            """Each answering station's finished parts, rejects and device faults."""
            out = {}
            for n, r in cell.query(names, "status").items():
                c = r.get("counters")
                if not r.get("ok") or not isinstance(c, dict):
                    continue  # no reply within the timeout: left out of both ends
                out[n] = {"finished": c["oriented"] + sum(c["recognized"].values())
                          + c["recovered"] + c["rejected"],
                          "rejected": c["rejected"], "faults": c["faults"]}
            return out

        def delta(a: dict[str, dict[str, int]], b: dict[str, dict[str, int]]
                  ) -> dict[str, int]:
            both = set(a) & set(b)
            return {k: sum(b[n][k] - a[n][k] for n in both)
                    for k in ("finished", "rejected", "faults")} | {"answered": len(both)}

        tally0 = tally()
        # -- 1. the watcher's window: nothing else asks anything ---------------------
        pids = [p.pid for p in daemons]
        r0, d0 = cpu_s(rproc.pid), [cpu_s(p) for p in pids]
        t0 = time.perf_counter()
        with watcher.window():
            time.sleep(args.seconds)
        wall = time.perf_counter() - t0
        r1, d1 = cpu_s(rproc.pid), [cpu_s(p) for p in pids]
        load = os.getloadavg()
        counted = delta(tally0, tally())
        procs.check()
        quiet = {
            "wall_s": wall, "counts": dict(watcher.counts), "lost": watcher.lost(),
            "stations_heard": len(watcher.seqs), "counted": counted,
            "router_cores": (r1 - r0) / wall,
            "daemon_cores": [(b - a) / wall for a, b in zip(d0, d1, strict=True)],
            "load": load,
        }

        report_quiet(quiet, len(names), args)
        # -- 2. round trips through the router ----------------------------------------
        # A shorter timeout: a station that does not answer is counted, not waited on.
        cell = CellClient(session, CELL, timeout=args.timeout)
        rtt: dict[str, list[float]] = {"status": [], "part": [], "all": []}
        bad: list[Any] = []
        rq0 = cpu_s(rproc.pid)
        tq0 = time.perf_counter()
        for k in range(args.queries):
            n = names[k % len(names)]
            dt, rep = timed(lambda n=n: cell.query([n], "status"))
            if rep[n].get("ok"):
                rtt["status"].append(dt)
            else:
                bad.append(rep)
            dt, rep = timed(lambda n=n: cell.query(
                [n], "cmd/part", {"part": selected[n]}))
            if rep[n].get("ok") and rep[n].get("pending_part") is None:
                rtt["part"].append(dt)
            else:
                bad.append(rep)
        for _ in range(max(10, args.queries // 10)):
            dt, rep = timed(lambda: cell.query(names, "status"))
            if all(r.get("ok") for r in rep.values()):
                rtt["all"].append(dt)
            else:
                bad.append({k: v for k, v in rep.items() if not v.get("ok")})
        wq = time.perf_counter() - tq0
        router_q = (cpu_s(rproc.pid) - rq0) / wq
        procs.check()
        return {"quiet": quiet, "rtt": rtt, "bad": bad, "router_cores_queries": router_q,
                "stations": len(names), "daemons": args.daemons, "scale": args.scale,
                "timeout": args.timeout}
    finally:
        if watcher is not None:
            watcher.close()
        if session is not None:
            session.close()
        procs.close()


def report_quiet(q: dict[str, Any], stations: int, args: argparse.Namespace) -> None:
    """The watcher window's tables (printed at once: the queries may still fail)."""
    wall = q["wall_s"]
    total = sum(q["counts"].values())
    c = q["counted"]
    print(f"Cell: {args.daemons} daemons x {args.stations} simulated stations at "
          f"{args.scale:g}x through one router; load average {q['load'][0]:.1f} / "
          f"{q['load'][1]:.1f} / {q['load'][2]:.1f} (1 / 5 / 15 min) at the window's end\n")
    print("| watcher (one subscriber, via the router) | per second | in the window |")
    print("|---|---|---|")
    for topic in ("event", "state", "sensor"):
        n = q["counts"][topic]
        print(f"| `{topic}` publications | {n / wall:.1f} | {n} |")
    print(f"| all three | {total / wall:.1f} | {total} in {wall:.0f} s |")
    print(f"| parts finished (status counters of {c['answered']} stations) | "
          f"{c['finished'] / wall:.2f} | {c['finished']} ({c['rejected']} rejected, "
          f"{c['faults']} device faults) |")
    print(f"| events lost (gaps in part numbers), stations heard | - | {q['lost']}, "
          f"{q['stations_heard']} of {stations} |")
    print()
    dc = q["daemon_cores"]
    print("| CPU in the window (cores, 1.0 = one core) | |")
    print("|---|---|")
    print(f"| router | {q['router_cores']:.3f} |")
    print(f"| each daemon ({len(dc)}; its simulators included) | {min(dc):.3f} .. "
          f"{max(dc):.3f} (sum {sum(dc):.3f}) |")
    print(flush=True)


def report(r: dict[str, Any]) -> None:
    print("| round trip through the router | n | median | p99 | max |")
    print("|---|---|---|---|---|")
    labels = {"status": "`status`, one station", "part": "`cmd/part` (its own part "
              "type), one station", "all": f"`status` of all {r['stations']} at once"}
    for k, label in labels.items():
        xs = [x * 1e3 for x in r["rtt"][k]]
        if not xs:
            print(f"| {label} | 0 | - | - | - |")
            continue
        print(f"| {label} | {len(xs)} | {statistics.median(xs):.2f} ms | "
              f"{quantile(xs, 0.99):.2f} ms | {max(xs):.2f} ms |")
    print(f"\nRouter CPU during the queries: {r['router_cores_queries']:.3f} cores.")
    if r["bad"]:
        silent: dict[str, int] = {}
        for rep in r["bad"]:
            for n, v in rep.items():
                if not v.get("ok"):
                    silent[n.split("-")[0]] = silent.get(n.split("-")[0], 0) + 1
        print(f"\n{len(r['bad'])} calls had a reply that was not ok or none within "
              f"{r['timeout']:g} s (left out of the table); unanswered by daemon: {silent}; "
              f"e.g. {r['bad'][:2]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--daemons", type=int, default=4)
    ap.add_argument("--stations", type=int, default=8, help="per daemon")
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--seconds", type=float, default=60.0, help="the watcher's window")
    ap.add_argument("--queries", type=int, default=300, help="of each single-station kind")
    ap.add_argument("--warmup", type=float, default=600.0,
                    help="longest wait for plans and stations (s)")
    ap.add_argument("--settle", type=float, default=10.0)
    ap.add_argument("--timeout", type=float, default=3.0,
                    help="reply timeout of the round-trip queries (s)")
    ap.add_argument("--daemon-mode", choices=("client", "peer"), default="client",
                    help="the daemons' Zenoh mode: clients of the router (default) or "
                         "peers connected to it")
    ap.add_argument("--keep", metavar="DIR", help="keep the processes' logs in DIR")
    args = ap.parse_args()
    # SIGTERM ends the benchmark through the finally blocks (every process killed).
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(143))
    with tempfile.TemporaryDirectory(prefix="bench-cell-") as tmp:
        try:
            r = run(args, Path(tmp))
        finally:
            if args.keep:
                Path(args.keep).mkdir(parents=True, exist_ok=True)
                for f in Path(tmp).glob("*.log"):
                    shutil.copy(f, args.keep)
    report(r)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
