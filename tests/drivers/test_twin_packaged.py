"""The packaged library on the packaged station, where physics decides (issue 14).

The daemon's own plans (one planning request for the CLI, the twin and the daemon) and
its own motions (each tilt's angle and speed from ``prepare_plan``) run in the MuJoCo
twin through ``celld twin``'s library mode. Two trials per part type here, from seeds
that start on different edges; ``benchmarks/bench_worlds.py`` runs the full 24 per part
(figures in the README). Before issue 14 the same command ended 4/12, 6/12, 0/12 and
3/12 trials on the goal (triangle, bracket, tab, trapezoid)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celld.cli import main

pytest.importorskip("mujoco")  # the optional twin dependency, not our code
pytestmark = pytest.mark.twin

ROOT = Path(__file__).resolve().parents[2]
PARTS = [str(ROOT / "configs" / "parts" / f"{n}.toml")
         for n in ("triangle", "bracket", "tab", "trapezoid")]


@pytest.mark.timeout(600)  # eight twin trials: 1-2 min of CPU
def test_every_packaged_part_type_succeeds_in_the_twin(capsys) -> None:  # type: ignore[no-untyped-def]
    rc = main(["twin", *PARTS, "--station", str(ROOT / "configs" / "station.toml"),
               "--trials", "2", "--seed", "5", "--no-rrd", "--json", "--min-success", "1"])
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "celld.twin-library/1"
    rates = {p["part"]: p["success_rate"] for p in doc["parts"]}
    assert rates == {"triangle": 1.0, "bracket": 1.0, "tab": 1.0, "trapezoid": 1.0}, doc["summary"]
    assert doc["summary"]["no_plan"] == [] and doc["summary"]["below"] == []
    assert rc == 0
