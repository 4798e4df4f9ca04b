"""The eject modes (``[station] eject = "stop" | "release"``): physics, time, twin success.

1. ``--physics``: the release physics in the MuJoCo twin, on the packaged station
   (``configs/station.toml``) for the packaged parts: every stable state placed on the
   fence at 0 deg every ``--step`` mm along it, the fence swung at once to -90 deg and to
   +90 deg at drop speed, the part followed until it leaves; its turn on the way out by
   its clearance from the pivot on the side the fence swings away from (the nearest
   point of its hull along the fence). Then (also alone: ``--tilted``) a release after
   the tilt (the eject's tilt of ``prepare_plan`` for each part, each goal state at the
   right stop) swung from the tilt, and swung after the fence came back to 0 at push
   speed.
2. ``--phases``: the eject phase (the machine's ``ejecting``, from the goal to the part
   clear of the fence's sweep home) in station seconds, per mode and part type, on the
   embedded default station (``celld/data/station.toml``: its geometry, motions and
   imperfections; ``sim`` device backends, 20x), ``--parts`` finished parts per part
   type.
3. ``--twin N``: ``celld twin`` on the packaged library with the packaged station in
   ``release`` mode, N trials per part type (each trial ends with the release judged by
   how the part leaves: ``drivers.twin.experiments.trials.release_failure``).

Run: ``.venv/bin/python benchmarks/bench_eject.py [--physics] [--phases] [--twin 10]``.
Prints Markdown tables for the README.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import math
import statistics
import sys
import tempfile
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.cache import PlanCache, default_planner, plan_request  # noqa: E402
from celld.config import StationInfo, load_station  # noqa: E402
from celld.devices import twin_station_for  # noqa: E402
from celld.logs import configure_logging  # noqa: E402
from celld.station import StationRunner  # noqa: E402
from celld.telemetry import NullTelemetry  # noqa: E402
from planning.mechanics.push import stable_orientations  # noqa: E402
from planning.orienting.execution import prepare_plan  # noqa: E402

PACKAGED = ROOT / "configs" / "station.toml"
EMBEDDED = ROOT / "celld" / "data" / "station.toml"
BINS = ((-math.inf, 0.0, "across or beyond the pivot (< 0)"), (0.0, 10.0, "0-10"),
        (10.0, 20.0, "10-20"), (20.0, 30.0, "20-30"), (30.0, math.inf, ">= 30"))
KEPT_DEG = 2.0


def _wrap(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


def _hull_extent(part: Any, theta_deg: float) -> tuple[float, float]:
    c, s = math.cos(math.radians(theta_deg)), math.sin(math.radians(theta_deg))
    q = part.hull_points - part.com
    x = c * q[:, 0] - s * q[:, 1]
    return float(x.min()), float(x.max())


def _leave(world: Any, uid: int) -> Any:
    world.run_until(lambda w: any(x.uid == uid for x in w.exits()), timeout_s=30.0)
    left = [x for x in world.exits() if x.uid == uid]
    return left[-1] if left else None


def physics(step_mm: float) -> None:
    from drivers import primitives
    from drivers.twin.plant import TwinPlant, _edge_at

    sf = load_station(PACKAGED)
    ts = twin_station_for(sf)
    rows: dict[float, list[tuple[float, float | None]]] = defaultdict(list)
    for pf in sf.station.parts:
        part = pf.part
        for th in stable_orientations(part):
            edge = _edge_at(part, float(th))
            assert edge is not None
            lo, hi = _hull_extent(part, float(th))
            s_lo, s_hi = ts.left_mm - lo + 1.0, ts.right_mm - hi - 1.0
            n = math.floor((s_hi - s_lo) / step_mm)
            for s in [s_lo + k * step_mm for k in range(n + 1)] + [s_hi]:
                for swing in (-90.0, 90.0):
                    w = TwinPlant(ts, None, seed=1)
                    w.place_on_fence(part, edge, s_mm=s)
                    c = primitives.catch(w)
                    st = c.state
                    clear = st.s_mm + lo if swing < 0 else -(st.s_mm + hi)
                    w.command_fence(swing, ts.drop_speed_dps)
                    ex = _leave(w, st.uid)
                    turn = None if ex is None or ex.reason != "downstream" else abs(
                        _wrap(ex.theta_deg - st.world_theta_deg))
                    rows[swing].append((clear, turn))
        print(f"physics: {part.name} done", file=sys.stderr, flush=True)
    print("\n**Release at once (fence at 0, swung at drop speed "
          f"{ts.drop_speed_dps:g} deg/s), by the part's clearance from the pivot on the "
          "side the fence swings away from**\n")
    print("| clearance (mm) | swing | releases | orientation kept (<= 2 deg) | "
          "pinned (never left) | turn (deg) |")
    print("|---|---|---|---|---|---|")
    for lo_b, hi_b, label in BINS:
        for swing in (-90.0, 90.0):
            got = [t for c, t in rows[swing] if lo_b <= c < hi_b]
            turns = [t for t in got if t is not None]
            span = f"{min(turns):.1f}-{max(turns):.1f}" if turns else "-"
            print(f"| {label} | {swing:+.0f} | {len(got)} | "
                  f"{sum(t <= KEPT_DEG for t in turns)} | {sum(t is None for t in got)} | "
                  f"{span} |")



def physics_tilted() -> None:
    from drivers import primitives
    from drivers.primitives import PrimitiveFailed
    from drivers.twin.plant import TwinPlant, _edge_at

    sf = load_station(PACKAGED)
    ts = twin_station_for(sf)
    print("\n**Release after the eject's tilt, each goal state at the right stop**\n")
    print("| part | state (deg) | tilt (deg) | swung from the tilt: turn (deg) | "
          "back to 0 at push speed first: turn (deg) |")
    print("|---|---|---|---|---|")
    for pf in sf.station.parts:
        part = pf.part
        req = plan_request(replace(sf, station=replace(sf.station, eject="release")), [pf])
        plan = default_planner(req)
        ex = prepare_plan(plan, [part], sf.sensor, sf.geometry, eject="release",
                          min_action_range_deg=sf.planner.min_action_range_deg,
                          supports=ts.supports)
        tilt = max(abs(m.tilt_deg) for m in ex.motions.values() if m.action_deg is None)
        goals = {round(g.theta_deg, 6) for g in plan.goals()}
        for th in sorted(goals):
            edge = _edge_at(part, float(th))
            assert edge is not None
            out = []
            for back in (False, True):
                w = TwinPlant(ts, None, seed=1)
                w.place_on_fence(part, edge, s_mm=0.0)
                c = primitives.catch(w)
                try:
                    t = primitives.tilt(w, "right", angle_deg=tilt,
                                        speed_dps=ts.tilt_speed_dps)
                except PrimitiveFailed:
                    out.append("lost in the tilt")
                    continue
                if abs(t.rotated_deg) > KEPT_DEG:
                    out.append(f"tilt turned it {t.rotated_deg:+.1f}")
                    continue
                if back:
                    primitives.move_fence(w, 0.0, ts.push_speed_dps)
                e = primitives.eject(w, swing_deg=-90.0)
                left = _leave(w, c.state.uid)
                out.append("lost" if left is None else
                           f"{_wrap(left.theta_deg - e.world_theta_deg):+.1f}")
            print(f"| {part.name} | {float(th):.1f} | {tilt:.1f} | {out[0]} | {out[1]} |")


class Phases(NullTelemetry):
    """Telemetry sink: station time spent in each phase, and the finished parts."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.spans: dict[str, list[float]] = defaultdict(list)
        self._phase: str | None = None
        self._since = 0.0

    def state(self, station: str, doc: Any) -> None:
        phase, t = doc.get("phase"), float(doc.get("t_s") or 0.0)
        if phase != self._phase:
            if self._phase is not None:
                self.spans[self._phase].append(t - self._since)
            self._phase, self._since = phase, t

    def event(self, station: str, doc: Any) -> None:
        self.events.append(dict(doc))


async def _phases(mode: str, name: str, parts: int, scale: float, tmp: Path) -> Phases:
    sf = load_station(EMBEDDED)
    assert sf.sim is not None
    sf = replace(
        sf,
        station=StationInfo(name=f"eject-{mode}", parts=sf.station.parts, part=name,
                            autostart=True, changeover_every=0, eject=mode),  # type: ignore[arg-type]
        fence_axis=replace(sf.fence_axis, backend="sim"),
        curtain_device=replace(sf.curtain_device, backend="sim"),
    )
    sink = Phases()
    runner = StationRunner(sf, PlanCache(tmp / "plans"),
                           state_dir=tmp / f"state-{mode}-{name}",
                           cell="bench", time_scale=scale, telemetry=[sink])
    await runner.prepare_plans()
    await runner.open()
    runner.start_loop()
    try:
        async with asyncio.timeout(3600):
            while sum(e["result"] != "rejected" for e in sink.events) < parts:
                await asyncio.sleep(0.2)
    finally:
        await runner.shutdown()
    return sink


def phases(parts: int, scale: float) -> None:
    sf = load_station(EMBEDDED)
    print(f"\n**Eject phase (`ejecting`), station seconds, embedded default station, "
          f"{parts} fed parts per part type, {scale:g}x, sim backends**\n")
    print("| part | stop: eject mean (min-max) | release: eject mean (min-max) | "
          "stop: cycle mean | release: cycle mean | rejected stop / release |")
    print("|---|---|---|---|---|---|")
    every: dict[str, list[float]] = defaultdict(list)
    with tempfile.TemporaryDirectory() as d:
        for pf in sf.station.parts:
            cells = []
            cycles = []
            rejected = []
            for mode in ("stop", "release"):
                sink = asyncio.run(_phases(mode, pf.name, parts, scale, Path(d)))
                ej = sink.spans.get("ejecting", [])
                every[mode].extend(ej)
                cells.append(f"{statistics.mean(ej):.1f} ({min(ej):.1f}-{max(ej):.1f})"
                             if ej else "-")
                cyc = [e["cycle_s"] for e in sink.events if e["result"] != "rejected"
                       and e.get("cycle_s") is not None]
                cycles.append(f"{statistics.mean(cyc):.1f}" if cyc else "-")
                rejected.append(str(sum(e["result"] == "rejected"
                                        and e.get("reason") != "daemon stopping"
                                        for e in sink.events)))
                print(f"phases: {pf.name} {mode} done", file=sys.stderr, flush=True)
            print(f"| {pf.name} | {cells[0]} | {cells[1]} | {cycles[0]} | {cycles[1]} | "
                  f"{' / '.join(rejected)} |")
    print(f"| all | {statistics.mean(every['stop']):.1f} | "
          f"{statistics.mean(every['release']):.1f} | | | |")


def twin(trials: int, seed: int) -> None:
    from celld.cli import main

    text = PACKAGED.read_text().replace("[station]\n", '[station]\neject = "release"\n', 1)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "station.toml"
        path.write_text(text)
        (Path(d) / "parts").symlink_to(ROOT / "configs" / "parts")
        parts = [str(ROOT / "configs" / "parts" / f"{n}.toml")
                 for n in ("triangle", "bracket", "tab", "trapezoid")]
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            rc = main(["twin", *parts, "--station", str(path), "--trials", str(trials),
                       "--seed", str(seed), "--no-rrd", "--json", "--min-success", "0"])
    doc = json.loads(out.getvalue())
    print(json.dumps(doc["summary"]), file=sys.stderr)
    print(f"\n**Twin trials, packaged library on the packaged station, eject = "
          f"\"release\" ({trials} per part type, seed {seed}; exit {rc})**\n")
    print("| part | success | failures |")
    print("|---|---|---|")
    for p in doc["parts"]:
        if "no_plan_reason" in p:
            print(f"| {p['part']} | no plan: {p.get('no_plan_reason')} | |")
            continue
        fails = p.get("failures", {})
        print(f"| {p['part']} | {p['succeeded']}/{p['trials']} | "
              f"{', '.join(f'{k} {v}' for k, v in sorted(fails.items())) or '-'} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--physics", action="store_true")
    ap.add_argument("--step", type=float, default=20.0, help="mm along the fence")
    ap.add_argument("--tilted", action="store_true",
                    help="only the release after the tilt (part of --physics)")
    ap.add_argument("--phases", action="store_true")
    ap.add_argument("--parts", type=int, default=6, help="fed parts per part type")
    ap.add_argument("--scale", type=float, default=20.0)
    ap.add_argument("--twin", type=int, default=0, metavar="N", help="trials per part type")
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    configure_logging("error")
    if args.physics:
        physics(args.step)
    if args.physics or args.tilted:
        physics_tilted()
    if args.phases:
        phases(args.parts, args.scale)
    if args.twin:
        twin(args.twin, args.seed)


if __name__ == "__main__":
    main()
