"""The cycle model against the daemon: simulated cycles predicted within 10 % per part type.

The station runner executes each part type's plan on the kinematic simulator (``sim``
backends, perfect station, 20x); every arrival's orientation and position come from the
simulator's ground truth, and the model predicts that arrival's cycle (release to eject
done) with the controller's timing of this station (a curtain read is one scan of the
emulated curtain, a fence move is seen done half a poll interval plus half a simulator
tick late). The first part of each station is left out (it arrives while the stations
start), and so is a part the simulator reports doing what the plan's model does not
(see UNPLANNED). A part the daemon did not orient as planned for another reason (CI once
rejected a triangle after one action on a loaded machine, where 20x turns a 50 ms wall
hiccup into a station second) is not a cycle the model predicts either: at most one per
station is allowed, and the assertion shows its reason and the simulator's events.
"""

from __future__ import annotations

import asyncio
import statistics
from pathlib import Path
from typing import Any

import pytest

from celld.cache import PlanCache
from celld.config import load_station
from celld.cyclemodel import controller_for
from celld.station import StationRunner
from drivers.simdev import SimFenceConfig
from planning.orienting.cycle import Arrival, cycle_estimates, cycle_of_arrival
from tests.celld.conftest import write_station
from tests.celld.scripted_station import Recorder

SCALE = 20.0
#: The simulator's stepping period (wall seconds): the world is seen this late at most.
TICK_WALL_S = 0.002
PARTS = 4
#: Simulator events of a part that did not do what the plan's model says (it tipped at
#: a stop, turned at the stop mid-push ...): the model predicts plans that run as
#: planned, so those cycles are not compared (at least 2 of PARTS must be).
UNPLANNED = ("tipped_at_stop", "turned_at_stop", "turned_away", "short_catch")


#: Photo-eyes at the stops (the daemon pushes and ejects when they see the part).
EYES = "\n[stop_sensors]\nleft_input = 16\nright_input = 17\n"


async def _prepared(tmp: Path, part: str, eyes: bool) -> tuple[StationRunner, Recorder]:
    sf = load_station(write_station(tmp, name=f"s-{part}", part=part, seed=3,
                                    extra=f"tick_wall_s = {TICK_WALL_S}\n"
                                    + (EYES if eyes else "")))
    rec = Recorder()
    runner = StationRunner(sf, PlanCache(tmp / "plans"), state_dir=tmp / "state",
                           cell="c1", time_scale=SCALE, telemetry=[rec])
    await runner.prepare_plans()
    return runner, rec


async def _measure(runner: StationRunner, rec: Recorder, part: str) -> dict[str, Any]:
    """Run until PARTS + 1 parts are done; the first (it arrives while the station and
    its neighbours start) is left out."""
    await runner.open()
    sim = runner.devices.sim
    spawns: list[tuple[float, float, float]] = []
    disturbed: set[int] = set()
    kinds: dict[int, list[str]] = {}

    def arrived(ev: Any) -> None:
        kinds.setdefault(ev.uid, []).append(ev.kind)
        if ev.kind == "arrived":
            st = sim.part_state()
            spawns.append((ev.time_s, ev.theta_deg, st.com_mm[0]))
        elif ev.kind in UNPLANNED:
            disturbed.add(ev.uid - 1)

    sim.add_listener(arrived)
    runner.start_loop()
    try:
        async with asyncio.timeout(120):
            while len(rec.events) < PARTS + 1:
                await asyncio.sleep(0.05)
        status = runner.status()
    finally:
        await runner.shutdown()
    ex = runner.plan_for(part)
    assert ex is not None
    seen = [d["t_s"] for d in rec.states if d["event"] == "part_arrived"]
    return {"sf": runner.sf, "ex": ex, "events": rec.events[1:PARTS + 1], "status": status,
            "all_events": list(rec.events), "states": list(rec.states),
            "spawns": spawns[1:], "seen": seen[1:], "kinds": kinds,
            "disturbed": {k - 1 for k in disturbed if k > 0}}


@pytest.mark.parametrize("eyes", [False, True], ids=["blind", "stop-sensors"])
async def test_model_predicts_simulated_cycles_within_10_percent(tmp_path: Path,
                                                                 eyes: bool) -> None:
    """For every part type, the mean error of the predicted cycle of each simulated
    arrival (that ran as planned) is under 10 %, and the measured mean lies between
    the model's physical bound and its worst case; the runner's status reports the
    parts/min and mean cycle the events show."""
    names = ("bracket", "triangle", "tab")
    ready = [await _prepared(tmp_path / n, n, eyes) for n in names]  # planning first: CPU-heavy
    runs = await asyncio.gather(*(_measure(r, rec, n)
                                  for (r, rec), n in zip(ready, names, strict=True)))
    for name, run in zip(names, runs, strict=True):
        sf, ex = run["sf"], run["ex"]
        assert sf.sim is not None
        ctl = controller_for(sf, time_scale=SCALE, move_s=0.5 * (
            SimFenceConfig().poll_interval_s + TICK_WALL_S) * SCALE)
        assert ctl.stop_sensors is eyes
        arrival = Arrival(distance_mm=sf.sim.spawn_distance_mm,
                          margin_mm=sf.sim.lateral_margin_mm)
        px = sf.geometry.fence.pivot_mm[0]
        errors, measured, off_plan = [], [], []
        for k, ev in enumerate(run["events"]):
            if k in run["disturbed"]:
                continue
            if ev["result"] != "oriented":
                off_plan.append((ev, run["kinds"].get(ev["seq"])))
                continue
            t_release, theta, x = run["spawns"][k]
            cycle = ev["cycle_s"] + run["seen"][k] - t_release
            pred = cycle_of_arrival(ex, sf.sensor, sf.geometry, part=name, theta_deg=theta,
                                    x_mm=x - px, controller=ctl, arrival=arrival)
            errors.append(abs(pred.total_s / cycle - 1.0))
            measured.append(cycle)
        assert len(off_plan) <= 1, (name, off_plan)
        assert len(errors) >= 2, (name, run["disturbed"], off_plan)
        assert statistics.mean(errors) < 0.10, (name, errors)
        est = cycle_estimates(ex, sf.sensor, sf.geometry, controller=ctl, arrival=arrival,
                              grid_deg=4.0, positions=3)[name]
        assert est.bound.total_s < statistics.mean(measured) <= est.worst.total_s * 1.1, name
        # The status's measured throughput agrees with the published events and states.
        tp = run["status"]["throughput"][name]
        done = [e for e in run["all_events"] if e["result"] != "rejected"][:tp["fed"]]
        assert tp["fed"] == len(done) >= PARTS + 1 - len(off_plan)
        assert tp["mean_cycle_s"] == pytest.approx(statistics.mean(e["cycle_s"] for e in done))
        waiting = next(d["t_s"] for d in run["states"] if d["phase"] == "waiting")
        finished = [d["t_s"] for d in run["states"]
                    if d["event"] in ("ejected", "rejected", "lost")][:tp["timed"]]
        assert tp["timed"] == tp["fed"] + tp["rejected"]
        assert tp["parts_per_min"] == pytest.approx(
            60.0 * tp["fed"] / (finished[-1] - waiting), rel=1e-3)
