"""The cycle model against the daemon: simulated cycles predicted within 10 % per part type.

The station runner executes each part type's plan on the kinematic simulator (``sim``
backends, perfect station, 20x); every arrival's orientation and position come from the
simulator's ground truth, and the model predicts that arrival's cycle (release to eject
done) with the controller's timing of this station (a curtain read is one scan of the
emulated curtain, a fence move is seen done half a poll interval plus half a simulator
tick late). The first part of each station is left out (it arrives while the stations
start), and so is a part the simulator reports doing what the plan's model does not
(``celld.cyclemodel.UNPLANNED``). A part the daemon did not orient as planned for
another reason (CI once rejected a triangle after one action on a loaded machine, where
20x turns a 50 ms wall hiccup into a station second) is not a cycle the model predicts
either: at most one per station is allowed, and the assertion shows its reason and the
simulator's events. The harness (ground truth per arrival, the controller's timing) is
``celld.cyclemodel``'s, which ``benchmarks/bench_cycle_model.py`` uses too.
"""

from __future__ import annotations

import asyncio
import statistics
from pathlib import Path
from typing import Any

import pytest

from celld.cache import PlanCache
from celld.config import load_station
from celld.cyclemodel import ArrivalLog, arrival_for, sim_controller_for
from celld.station import StationRunner
from planning.orienting.cycle import cycle_estimates
from tests.celld.conftest import write_station
from tests.celld.scripted_station import Recorder

SCALE = 20.0
#: The simulator's stepping period (wall seconds): the world is seen this late at most.
TICK_WALL_S = 0.002
#: Parts per station compared (the model predicts plans that run as planned:
#: celld.cyclemodel.UNPLANNED parts are left out; at least 2 of PARTS must be compared).
PARTS = 4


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


async def _measure(runner: StationRunner, rec: Recorder) -> dict[str, Any]:
    """Run until PARTS + 1 parts are done; the first (it arrives while the station and
    its neighbours start) is left out."""
    await runner.open()
    log = ArrivalLog(runner.devices.sim)
    runner.start_loop()
    try:
        async with asyncio.timeout(120):
            while len(rec.events) < PARTS + 1:
                await asyncio.sleep(0.05)
        status = runner.status()
    finally:
        await runner.shutdown()
    seen = [d["t_s"] for d in rec.states if d["event"] == "part_arrived"]
    return {"sf": runner.sf, "ex": runner.plan_for(runner.state.part), "log": log,
            "events": rec.events[1:PARTS + 1], "seen": seen[1:], "status": status,
            "all_events": list(rec.events), "states": list(rec.states)}


@pytest.mark.parametrize("eyes", [False, True], ids=["blind", "stop-sensors"])
async def test_model_predicts_simulated_cycles_within_10_percent(tmp_path: Path,
                                                                 eyes: bool) -> None:
    """For every part type, the mean error of the predicted cycle of each simulated
    arrival (that ran as planned) is under 10 %, and the measured mean lies between
    the model's physical bound and its worst case; the runner's status reports the
    parts/min and mean cycle the events show."""
    names = ("bracket", "triangle", "tab")
    ready = [await _prepared(tmp_path / n, n, eyes) for n in names]  # planning first: CPU-heavy
    runs = await asyncio.gather(*(_measure(r, rec) for r, rec in ready))
    for name, run in zip(names, runs, strict=True):
        sf, ex, log = run["sf"], run["ex"], run["log"]
        assert ex is not None
        ctl = sim_controller_for(sf, time_scale=SCALE)
        assert ctl.stop_sensors is eyes
        errors, measured, off_plan = [], [], []
        for ev, seen in zip(run["events"], run["seen"], strict=False):
            if log.disturbed(ev["seq"]):
                continue
            if ev["result"] != "oriented":
                off_plan.append((ev, log.kinds.get(ev["seq"])))
                continue
            cycle, predicted = log.cycles(sf, ex, ev, seen, ctl)
            errors.append(abs(predicted / cycle - 1.0))
            measured.append(cycle)
        assert len(off_plan) <= 1, (name, off_plan)
        assert len(errors) >= 2, (name, log.kinds, off_plan)
        assert statistics.mean(errors) < 0.10, (name, errors)
        est = cycle_estimates(ex, sf.sensor, sf.geometry, controller=ctl,
                              arrival=arrival_for(sf), grid_deg=4.0, positions=3)[name]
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
