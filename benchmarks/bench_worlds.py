"""One world, two fidelities: the daemon's plans in the twin and in the kinematic simulator.

Run: ``.venv/bin/python benchmarks/bench_worlds.py --station S PART.toml... [--trials 8]
[--seed 3]``. For every part: the daemon's plan (``celld plan PART --station S --json``),
run in the twin exactly as ``celld twin PART --station S --plan p.json --trials N --seed
S`` does, then in the kinematic simulator from the same starts (the twin's seeded initial
orientation and position) with the same motions (the daemon's tilt angles and speeds,
``prepare_plan`` on the station), each step judged as the twin's
trials judge it (``drivers.twin.experiments.trials``). Prints per part type both success
rates and failure kinds, and the trials where the two worlds disagree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

from celld.config import load_part, load_station
from celld.devices import twin_station_for
from drivers.executor import PlanStep, run_plan
from drivers.primitives import TiltResult
from drivers.sim import SimParams, StationSimulator
from drivers.twin.experiments.trials import (
    TURN_TOL_DEG,
    _goal_reached,
    _state_of,
    station_motions,
)
from drivers.world import PartState
from planning.mechanics import push as mechanics
from planning.orienting.execution import ExecutablePlan
from planning.orienting.plan import Goal, Plan
from planning.part import Part


def _celld(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "celld", *args], capture_output=True,
                          text=True, env=env, check=False)


def sim_trial(part: Part, plan: Plan, sf: object, theta0: float, x0: float,
              motions: ExecutablePlan) -> str | None:
    """The failure kind of one trial in the kinematic simulator (None: success)."""
    geo = sf.geometry  # type: ignore[attr-defined]
    sim = StationSimulator(geo, SimParams(seed=0), curtain=sf.sensor)  # type: ignore[attr-defined]
    sim.feed(part, theta_deg=theta0, x_mm=x0)

    def judge(step: PlanStep) -> str | None:
        c = step.catch
        if step.action is None:
            return None if c.settled else "no-settle"
        a = step.action
        assert step.from_theta_deg is not None
        expected = float(mechanics.catch(part, step.from_theta_deg + a.alpha_deg))
        if abs(a.tilt.rotated_deg) > TURN_TOL_DEG:
            return "tilt-turned"
        if a.push.max_slip_deg > TURN_TOL_DEG:
            return "push-turned"
        if not c.settled:
            return "no-settle"
        got = _state_of(part, c.theta_deg)
        if got is None or got != _state_of(part, expected):
            return "wrong-edge"
        return None

    def judge_goal(goal: Goal, state: PartState, t: TiltResult | None) -> str | None:
        assert t is not None
        if not _goal_reached(part, plan, goal, state.theta_deg):
            return "wrong-goal"
        return "tilt-turned" if abs(t.rotated_deg) > TURN_TOL_DEG else None

    run = run_plan(sim, plan, judge=judge, judge_goal=judge_goal, motions=motions,
                   final_tilt=True)
    return run.failure


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("parts", nargs="+", metavar="PART.toml")
    ap.add_argument("--station", required=True)
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--cache", metavar="DIR", default=None,
                    help="keep the plans and the twin's results here and reuse them "
                         "(the twin takes minutes per part; the simulator seconds)")
    a = ap.parse_args()
    sf = load_station(a.station, with_parts=False)
    ts = twin_station_for(sf)
    tmp = Path(a.cache) if a.cache else Path(tempfile.mkdtemp(prefix="bench-worlds-"))
    tmp.mkdir(parents=True, exist_ok=True)
    print(f"{'part':<10} {'twin':>6} {'sim':>6}  twin failures / sim failures")
    for path in a.parts:
        part = load_part(path).part
        plan_path = tmp / f"{part.name}.json"
        twin_path = tmp / f"{part.name}.twin-{a.trials}-{a.seed}.json"
        if not plan_path.exists():
            p = _celld("plan", path, "--station", a.station, "--json")
            if p.returncode != 0:
                print(f"{part.name:<10} no plan: {p.stderr.strip()}")
                continue
            plan_path.write_text(p.stdout)
            twin_path.unlink(missing_ok=True)
        plan = Plan.from_json(plan_path.read_bytes())
        if not twin_path.exists():
            t = _celld("twin", path, "--station", a.station, "--plan", str(plan_path),
                       "--trials", str(a.trials), "--seed", str(a.seed), "--json", "--no-rrd")
            twin_path.write_text(t.stdout)
        doc = json.loads(twin_path.read_text())
        # the daemon's motions, as the twin runs them (celld twin)
        motions = station_motions(plan, part, sf.sensor, ts,
                                  min_action_range_deg=sf.planner.min_action_range_deg)
        twin_fail = Counter(r["failure"] for r in doc["results"] if not r["success"])
        sim_fail: Counter[str] = Counter()
        differ = []
        for r in doc["results"]:
            f = sim_trial(part, plan, sf, r["theta0_deg"], r["x0_mm"], motions)
            if f is not None:
                sim_fail[f] += 1
            if f != r["failure"]:
                differ.append((r["theta0_deg"], r["x0_mm"], r["failure"], f))
        n = len(doc["results"])
        ok_t, ok_s = n - sum(twin_fail.values()), n - sum(sim_fail.values())
        print(f"{part.name:<10} {ok_t:>3}/{n:<2} {ok_s:>3}/{n:<2}  {dict(twin_fail)} / "
              f"{dict(sim_fail)}")
        for th, x, ft, fs in differ:
            print(f"    differ: theta0 {th:.1f} deg x0 {x:.1f} mm: twin {ft}, sim {fs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
