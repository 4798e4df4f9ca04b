"""Benchmark the daemon's settle rule: how often it senses a part that is still turning,
and how long it waits beyond the physics.

For each packaged part, random arrivals (orientation uniform on the circle, place along
the fence uniform over the supply's window) are caught by the kinematic station
simulator (imperfections off: its contact law, Peshkin's sticking-slowest rate) and the
curtain's true reading is followed every ``--step`` station seconds. The daemon's rule
(:meth:`celld.station.cycle.Cycle.settle`) is applied to that reading: contact when beam
0 is blocked; a reading trusted once unchanged since contact for ``SETTLE_S``, or for a
reading the catch can hold while still turning, its hold
(:func:`planning.mechanics.timing.turning_holds`, at the root over every orientation).

Reported per part: arrivals sensed mid-catch (the part still turning when the rule
trusts the reading) and among those the ones whose trusted reading is not the one the
part rests with (a wrong sensing: the plan's own checks may still catch it), and the
mean and largest wait from the part at rest to the reading trusted.

Run: ``.venv/bin/python benchmarks/bench_settle.py [--arrivals 500] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from celld.config import load_station  # noqa: E402
from celld.devices import _kinematic_world  # noqa: E402
from drivers.sim.clock import ManualClock  # noqa: E402
from drivers.sim.params import Imperfections  # noqa: E402
from planning.mechanics.timing import SETTLE_S, turning_holds  # noqa: E402

DATA = ROOT / "celld" / "data"


def measure(name: str, arrivals: int, seed: int, step_s: float) -> dict[str, float]:
    sf = load_station(DATA / "station.toml")
    assert sf.sim is not None
    sim = _kinematic_world(replace(sf, sim=replace(sf.sim, imperfections=Imperfections())),
                           ManualClock())
    sim.set_supply(None)
    part = sf.part_file(name).part
    holds = turning_holds([part], sf.sensor, sf.belt.speed_mm_s)
    rng = np.random.default_rng(seed)
    mid = wrong = 0
    waits: list[float] = []
    for _ in range(arrivals):
        sim.feed(part, theta_deg=float(rng.uniform(0.0, 360.0)))
        contact = last = since = trusted = rest = None
        t0 = sim.time_s
        while sim.time_s - t0 < 300.0:
            sim.advance(step_s)
            t = sim.time_s
            count = bin(sim.true_curtain_mask()).count("1")
            if sim.true_curtain_mask() & 1 and contact is None:
                contact = since = t
            if count != last:
                last, since = count, t
            state = sim.part_state()
            resting = state is not None and state.mode == "resting"
            if resting and rest is None:
                rest = t
            if (trusted is None and contact is not None and since is not None and last
                    and t - since >= max(SETTLE_S, holds.get(last, 0.0))):
                trusted = (t, last, resting)
            if trusted is not None and rest is not None:
                break
        if trusted is not None and rest is not None:
            t_trust, reading, at_rest = trusted
            final = bin(sim.true_curtain_mask()).count("1")
            if not at_rest:
                mid += 1
                wrong += reading != final
            waits.append(max(0.0, t_trust - rest))
        sim.remove_part()
    return {"arrivals": arrivals, "mid_catch": mid, "wrong": wrong,
            "mean_wait_s": statistics.mean(waits), "max_wait_s": max(waits)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arrivals", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--step", type=float, default=0.1, help="station s between reads")
    args = ap.parse_args()
    print("| part | arrivals | sensed mid-catch | of which a wrong reading | wait at rest, "
          "mean / max (s) |")
    print("|---|---|---|---|---|")
    for name in ("bracket", "triangle", "tab", "trapezoid"):
        r = measure(name, args.arrivals, args.seed, args.step)
        print(f"| {name} | {r['arrivals']} | {r['mid_catch']} | {r['wrong']} | "
              f"{r['mean_wait_s']:.1f} / {r['max_wait_s']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
