"""Soak the daemon: the embedded default station for simulated hours, under faults and
a storm of hostile queries; every part accounted for once, memory flat.

Starts ``celld run`` (the embedded default: one simulated station, the full protocol
stack, every imperfection of the simulator on) as a process on a free loopback port,
then for ``--hours`` simulated hours at ``--scale``:

* injects a fault every ``--fault-every-min`` simulated minutes, cycling through every
  kind a station recovers from by itself or by a reset (``sim/fault``: drive_fault,
  heartbeat, freeze, refuse_target, dead_eye_once, curtain_garbage, curtain_vanish,
  foreign_part; ``dead_eye``, a cut cable, needs a technician and is left out);
* polls the status every few wall seconds; a station found Aborted is reset and started
  again through ``cmd/reset`` / ``cmd/start``, as a line's control system would, and
  counted;
* from a second session, sends hostile queries at ``--storm`` per wall second (wildcard
  queries over every key, payloads nested 100,000 deep, 5,000-digit numbers, 10 kB names,
  16 KiB + 1 payloads, bad UTF-8, unknown keys) and checks that none is obeyed;
* samples the daemon's resident memory (``/proc/PID/status`` VmRSS).

At the end (SIGTERM: exit 0 within 10 s) it checks every part was accounted for exactly
once (the published events' part numbers are 1..N without a gap or a repeat, and the
counters the daemon persisted when it stopped agree with the events by result, the
stop's reject of the part in hand included) and reports the memory at the start of
the second quarter and at the end, and its slope over the second half (MiB per
simulated hour).

Run: ``.venv/bin/python benchmarks/bench_soak.py [--hours 24] [--scale 20]
[--fault-every-min 15] [--storm 20] [--json]``: 24 simulated hours at 20x take 72 wall
minutes. Prints a Markdown table for the README; exit 1 when a check fails.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from celld.bus import open_session, session_config  # noqa: E402
from celld.config import ZenohConfig  # noqa: E402

CELL, STATION = "demo", "station-1"

#: Every fault a station gets back from (by itself, by its recovery or by a reset).
FAULTS = ("drive_fault", "heartbeat", "freeze", "refuse_target", "dead_eye_once",
          "curtain_garbage", "curtain_vanish", "foreign_part")

#: Hostile queries: (key relative to the cell, payload or None). None must be obeyed.
HOSTILE: tuple[tuple[str, bytes | None], ...] = (
    ("**", None),
    (f"{STATION}/cmd/*", None),
    (f"{STATION}/**", b"{}"),
    (f"{STATION}/cmd/part", b"[" * 100_000 + b"]" * 100_000),
    (f"{STATION}/cmd/part", b'{"part": ' + b"9" * 5000 + b"}"),
    (f"{STATION}/cmd/part", json.dumps({"part": "x" * 10_000}).encode()),
    (f"{STATION}/cmd/part", b"{" + b" " * (16 * 1024) + b"}"),
    (f"{STATION}/cmd/stop", b"\xff\xfe\xfd"),
    (f"{STATION}/cmd/hold", b'{"now": true}'),
    (f"{STATION}/sim/fault", b'{"fault": "dead_eye", "x": 1}'),
    ("cmd/reload", b'{"all": true}'),
)


#: Queryables that answer wildcard queries: reading them changes nothing.
READ_ONLY = ("/status", "/alarms")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


def client(endpoint: str) -> zenoh.Session:
    return open_session(session_config(ZenohConfig(mode="client", listen=(),
                                                   connect=(endpoint,))))


def query(session: zenoh.Session, key: str, payload: bytes | None = None,
          timeout: float = 3.0) -> list[dict[str, Any]]:
    kw: dict[str, Any] = {"timeout": timeout}
    if payload is not None:
        kw["payload"] = payload
    out = []
    for r in session.get(key, **kw):
        if r.ok is not None:
            try:
                out.append(json.loads(r.ok.payload.to_bytes()))
            except ValueError:
                out.append({"ok": False, "error": "reply is not JSON"})
    return out


class Storm(threading.Thread):
    """Hostile queries at a fixed rate from their own session; counts what was obeyed."""

    def __init__(self, endpoint: str, rate: float) -> None:
        super().__init__(name="storm", daemon=True)
        self.session = client(endpoint)
        self.period = 1.0 / rate if rate > 0 else 0.0
        self.sent = 0
        self.replies = 0
        self.obeyed: list[str] = []  # a command that answered ok: a defect
        self.stop = threading.Event()

    def run(self) -> None:
        for key, payload in itertools.cycle(HOSTILE):
            if self.stop.is_set() or not self.period:
                return
            t0 = time.monotonic()
            kw: dict[str, Any] = {"timeout": 1.0}
            if payload is not None:
                kw["payload"] = payload
            for reply in self.session.get(f"celld/{CELL}/{key}", **kw):
                if reply.ok is None:
                    continue
                self.replies += 1
                answered = str(reply.ok.key_expr)
                try:
                    ok = json.loads(reply.ok.payload.to_bytes()).get("ok") is True
                except ValueError:
                    ok = False
                # status and alarms answer wildcards (read-only); any other ok is obeyed
                if ok and not answered.endswith(READ_ONLY):
                    self.obeyed.append(f"{key} -> {answered}")
            self.sent += 1
            self.stop.wait(max(0.0, self.period - (time.monotonic() - t0)))


def soak(hours: float, scale: float, fault_every_min: float, storm_rate: float
         ) -> dict[str, Any]:
    wall_s = hours * 3600.0 / scale
    with tempfile.TemporaryDirectory() as tmp:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        log = Path(tmp) / "stderr.log"
        with log.open("w") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "celld", "run", "--time-scale", str(scale),
                 "--listen", endpoint, "--state-dir", str(Path(tmp) / "state")],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)
            try:
                return _drive(proc, endpoint, wall_s, scale, fault_every_min, storm_rate,
                              log)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()


def _drive(proc: subprocess.Popen[bytes], endpoint: str, wall_s: float, scale: float,
           fault_every_min: float, storm_rate: float, log: Path) -> dict[str, Any]:
    deadline = time.monotonic() + 120.0
    while True:  # the daemon listens once its devices are open
        try:
            session = client(endpoint)
            break
        except OSError:
            if time.monotonic() > deadline or proc.poll() is not None:
                raise
            time.sleep(0.5)
    events: list[dict[str, Any]] = []
    lock = threading.Lock()

    def on_event(sample: Any) -> None:
        with lock:
            events.append(json.loads(sample.payload.to_bytes()))

    sub = session.declare_subscriber(f"celld/{CELL}/{STATION}/event", on_event)
    prefix = f"celld/{CELL}/{STATION}"
    while not any(r.get("state") == "Execute" for r in query(session, f"{prefix}/status")):
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError(f"the daemon did not start; log:\n{log.read_text()[-3000:]}")
        time.sleep(0.5)
    storm = Storm(endpoint, storm_rate)
    storm.start()
    t0 = time.monotonic()
    fault_period = fault_every_min * 60.0 / scale
    faults = itertools.cycle(FAULTS)
    injected: Counter[str] = Counter()
    refused_faults: list[str] = []
    resets = 0
    unanswered = 0
    memory: list[tuple[float, float]] = [(0.0, rss_mib(proc.pid))]
    next_fault = t0 + fault_period
    next_mem = t0 + 30.0
    try:
        while (now := time.monotonic()) - t0 < wall_s:
            if proc.poll() is not None:
                raise RuntimeError(f"the daemon exited with {proc.returncode}; log:\n"
                                   f"{log.read_text()[-3000:]}")
            if now >= next_fault:
                kind = next(faults)
                r = query(session, f"{prefix}/sim/fault", json.dumps({"fault": kind}).encode())
                injected[kind] += 1
                if not r or r[0].get("ok") is not True:
                    refused_faults.append(f"{kind}: {r}")
                next_fault += fault_period
            if now >= next_mem:
                memory.append(((now - t0) * scale / 3600.0, rss_mib(proc.pid)))
                next_mem += 30.0
            status = query(session, f"{prefix}/status")
            if not status:
                unanswered += 1
            elif status[0].get("state") == "Aborted":
                resets += 1
                query(session, f"{prefix}/cmd/reset")
                for _ in range(60):
                    st = query(session, f"{prefix}/status")
                    if st and st[0].get("state") in ("Idle", "Aborted"):
                        break
                    time.sleep(0.5)
                query(session, f"{prefix}/cmd/start")
            time.sleep(5.0)
        final = query(session, f"{prefix}/status", timeout=5.0)
    finally:
        storm.stop.set()
        storm.join(timeout=10.0)
    time.sleep(2.0)  # the last events
    t_term = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code = proc.wait(timeout=30.0)
    exit_s = time.monotonic() - t_term
    time.sleep(1.0)  # samples still on their way
    # The daemon's own final counters, persisted at its stop (the status read above is
    # older: parts go on finishing until SIGTERM, and the stop rejects the part in hand).
    state = log.parent / "state" / "stations" / f"{STATION}.json"
    persisted = json.loads(state.read_text())["counters"]
    sub.undeclare()
    session.close()
    storm.session.close()
    with lock:
        evs = [e for e in events if e.get("reason") != "daemon stopping"]
        seqs = [e["seq"] for e in events]
    if not final:
        raise RuntimeError("no final status")
    c = persisted
    by_result = Counter(e["result"] for e in events)
    reasons = Counter((e.get("reason") or "?").split(" (")[0].split(":")[0][:60]
                      for e in evs if e["result"] == "rejected")
    repeated = [s for s, n in Counter(seqs).items() if n > 1]
    missing = sorted(set(range(1, max(seqs, default=0) + 1)) - set(seqs))
    half = [m for m in memory if m[0] >= memory[-1][0] / 2.0]
    slope = (statistics.linear_regression([h for h, _ in half], [m for _, m in half]).slope
             if len(half) >= 3 else float("nan"))
    quarter = next((m for h, m in memory if h >= memory[-1][0] / 4.0), memory[0][1])
    checks = {
        "every part once": not repeated and not missing,
        # every event, the stop's reject of the part in hand ("daemon stopping")
        # included, against the counters the daemon persisted when it stopped
        "counters agree with events": (
            c["parts_in"] == len(seqs) == (c["oriented"] + sum(c["recognized"].values())
                                          + c["recovered"] + c["rejected"])
            and sum(c["recognized"].values()) == by_result["recognized"]
            and c["oriented"] == by_result["oriented"]
            and c["recovered"] == by_result["recovered"]
            and c["rejected"] == by_result["rejected"]),
        "no hostile query obeyed": not storm.obeyed,
        "every fault accepted": not refused_faults,
        "exit 0 within 10 s of SIGTERM": code == 0 and exit_s <= 10.0,
        "memory flat (< 1 MiB per simulated hour over the second half)": abs(slope) < 1.0,
    }
    return {
        "hours": wall_s * scale / 3600.0, "scale": scale, "fault_every_min": fault_every_min,
        "parts": len(evs), "results": dict(by_result), "counters": c,
        "reject_reasons": dict(reasons.most_common()),
        "faults_injected": dict(injected), "faults_refused": refused_faults,
        "aborted_and_reset": resets, "status_unanswered": unanswered,
        "hostile_sent": storm.sent, "hostile_replies": storm.replies,
        "hostile_obeyed": storm.obeyed[:5],
        "repeated_seqs": repeated[:10], "missing_seqs": missing[:10],
        "rss_mib_start": memory[0][1], "rss_mib_quarter": quarter,
        "rss_mib_end": memory[-1][1], "rss_slope_mib_per_h": slope,
        "exit_code": code, "exit_s": exit_s, "checks": checks,
    }


def markdown(r: dict[str, Any]) -> str:
    res = r["results"]
    lines = [
        f"{r['hours']:g} simulated hours at {r['scale']:g}x, a fault every "
        f"{r['fault_every_min']:g} simulated minutes, {r['hostile_sent']} hostile queries:",
        "",
        "| parts | oriented | recovered | rejected | faults injected | aborted, reset | "
        "RSS quarter / end (MiB) | RSS slope (MiB/h) | exit |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {r['parts']} | {res.get('oriented', 0)} | {res.get('recovered', 0)} | "
        f"{res.get('rejected', 0)} | {sum(r['faults_injected'].values())} | "
        f"{r['aborted_and_reset']} | {r['rss_mib_quarter']:.0f} / {r['rss_mib_end']:.0f} | "
        f"{r['rss_slope_mib_per_h']:+.2f} | {r['exit_code']} in {r['exit_s']:.1f} s |",
        "",
        "Rejects by reason: " + "; ".join(f"{k} ({v})" for k, v in
                                          r["reject_reasons"].items()),
        "",
        "Checks: " + "; ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in r["checks"].items()),
    ]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=24.0, help="simulated hours")
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--fault-every-min", type=float, default=15.0,
                    help="simulated minutes between injected faults")
    ap.add_argument("--storm", type=float, default=20.0,
                    help="hostile queries per wall second (0: none)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    r = soak(args.hours, args.scale, args.fault_every_min, args.storm)
    print(json.dumps(r, indent=2, default=str) if args.json else markdown(r))
    return 0 if all(r["checks"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
