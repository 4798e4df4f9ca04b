"""celld design station: the written station file, the report, the twin confirmation."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest

from celld.cli import main as celld_main
from celld.cli.plan import plan_for_station
from celld.config import PartFile, StationFile, load_station
from celld.config.toml import dump_toml
from drivers.executor import run_plan
from drivers.primitives import eject, tilt
from drivers.sim import SimParams, StationSimulator, Supply
from planning.orienting.execution import prepare_plan

ROOT = Path(__file__).resolve().parents[2]
STATION = ROOT / "configs" / "station.toml"
TRIANGLE = ROOT / "configs" / "parts" / "triangle.toml"
SMALL = ["--belt-speeds", "20,60", "--lengths", "250", "--push-per-belt", "1.5",
         "--accels", "300"]


def _arrivals_reach_the_goal(sf: StationFile, pf: PartFile, *, arrivals: int,
                             seed: int) -> None:
    """The daemon's plan for ``pf`` on ``sf``, run with its station motions on the
    kinematic simulator of that station: every one of ``arrivals`` parts from the supply
    ends on the plan's goal edge (tilted to the right stop, then ejected)."""
    plan = plan_for_station(sf, [pf])
    ex = prepare_plan(plan, [pf.part], sf.sensor, sf.geometry,
                      min_action_range_deg=sf.planner.min_action_range_deg)
    sim = StationSimulator(sf.geometry,
                           SimParams(step_s=0.01, supply_interval_s=0.0, seed=seed),
                           curtain=sf.sensor, supply=Supply([pf.part]))
    for _ in range(arrivals):
        run = run_plan(sim, plan, motions=ex)
        assert run.failure is None and run.goal is not None, run
        assert run.final.edge == run.goal.edge
        tilt(sim, "right")
        eject(sim)


def test_dump_toml_round_trips_a_station_file_and_refuses_nan() -> None:
    """The packaged station file read, written and read again is the same document; a
    NaN is refused naming its key."""
    doc = tomllib.loads(STATION.read_text())
    assert tomllib.loads(dump_toml(doc, header="a\nb")) == doc
    with pytest.raises(ValueError, match=r"\[belt\]\.speed_mm_s"):
        dump_toml({"belt": {"speed_mm_s": math.nan}})


def test_designed_station_loads_and_its_plan_runs_in_the_kinematic_simulator(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without the twin: exit 0; station.toml loads with its library, carries the chosen
    belt and fence (the faster belt, speeds scaled with it), and the plan made for it
    brings six arrivals to the goal edge on the kinematic simulator of that station."""
    out = tmp_path / "out"
    rc = celld_main(["design", "station", str(TRIANGLE), "--station", str(STATION),
                     "--out", str(out), "--no-twin", *SMALL])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "recommended: belt 60 mm/s" in text
    doc = json.loads((out / "design.json").read_text())
    assert doc["format"] == "celld.design/1" and doc["confirmation"] is None
    assert (out / "design.png").stat().st_size > 1000
    sf = load_station(out / "station.toml")
    assert [p.name for p in sf.station.parts] == ["triangle"]
    assert sf.belt.speed_mm_s == 60.0 and sf.fence.length_mm == 250.0
    assert sf.fence.tilt_speed_dps == pytest.approx(18.0)
    assert sf.fence.push_speed_dps == pytest.approx(90.0)
    assert sf.twin is not None and sf.twin.accel_dps2 == 300.0
    assert sf.sensor == load_station(STATION, with_parts=False).sensor  # the rest kept
    _arrivals_reach_the_goal(sf, sf.station.parts[0], arrivals=6, seed=3)


def test_no_design_exits_2_naming_the_binding_limit(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A belt so fast that no acceleration offered keeps the drop's drag in bounds: exit
    2, nothing recommended, the report names the drop limit."""
    out = tmp_path / "out"
    rc = celld_main(["design", "station", str(TRIANGLE), "--station", str(STATION),
                     "--out", str(out), "--no-twin", "--belt-speeds", "400",
                     "--lengths", "250", "--push-per-belt", "1.5", "--accels", "300"])
    text = capsys.readouterr().out
    assert rc == 2
    assert "no design" in text and "drop" in text
    assert not (out / "station.toml").exists()
    assert json.loads((out / "design.json").read_text())["chosen"] is None


@pytest.mark.parametrize(("args", "word"), [
    (["--belt-speeds", "-5"], "--belt-speeds"),
    (["--pivots", "2"], "--pivots"),
    (["--trials", "0"], "--trials"),
    (["--min-success", "1.5"], "--min-success"),
])
def test_bad_options_exit_1_naming_the_option(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str],
                                              args: list[str], word: str) -> None:
    """A bad grid or trial option exits 1 with the option named."""
    rc = celld_main(["design", "station", str(TRIANGLE), "--station", str(STATION),
                     "--out", str(tmp_path / "o"), "--no-twin", *args])
    assert rc == 1
    assert word in capsys.readouterr().err


def test_bad_station_file_exits_1_naming_file_and_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A station file with a bad key exits 1 naming the file and the key."""
    bad = tmp_path / "station.toml"
    bad.write_text(STATION.read_text().replace("speed_mm_s = 20.0", "speed_mm_s = -1.0"))
    rc = celld_main(["design", "station", str(TRIANGLE), "--station", str(bad),
                     "--out", str(tmp_path / "o"), "--no-twin"])
    err = capsys.readouterr().err
    assert rc == 1
    assert str(bad) in err and "[belt].speed_mm_s" in err


@pytest.mark.twin
def test_twin_confirms_the_design_of_one_part(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """With the twin: the chosen station is screened, then confirmed with 3 trials of the
    triangle; the report has its success rate, cycle and failures, and exit 0 needs
    every trial's success and the twin's parts/min above the (low) target."""
    out = tmp_path / "out"
    rc = celld_main(["design", "station", str(TRIANGLE), "--station", str(STATION),
                     "--out", str(out), *SMALL, "--screen-trials", "1", "--trials", "3",
                     "--min-success", "1", "--target", "1", "--json"])
    doc = json.loads(capsys.readouterr().out)
    conf = doc["confirmation"]
    assert conf is not None and conf["belt_speed_mm_s"] == 60.0
    (p,) = conf["parts"]
    assert p["part"] == "triangle" and p["trials"] == 3
    assert rc == (0 if p["succeeded"] == 3 and conf["parts_per_min"] >= 1 else 3)
    assert p["succeeded"] == 3, p["failures"]
    assert 0.0 < p["cycle_s"] < 60.0


#: Fail in the kinematic simulator on the packaged configs/station.toml too (not a
#: design defect; issue 11 report): the bracket resting at 270 deg slides off the left
#: stop during its -74.5 deg push to 6 mm from the pivot and the drop carries it back;
#: the trapezoid's +122.3 deg push from 237.5 deg ends at 122.5 deg, not 0 (the
#: simulator's sticking catch on the 0.15-friction fence). The twin feeds both 20/20.
_KINEMATIC_DISAGREES = pytest.mark.xfail(
    strict=True, reason="the kinematic simulator disagrees with the plan on the packaged "
    "station as well (bracket: slide to the pivot, drop drag; trapezoid: sticking catch)")


@pytest.mark.parametrize("name", [pytest.param("bracket", marks=_KINEMATIC_DISAGREES), "tab",
                                  pytest.param("trapezoid", marks=_KINEMATIC_DISAGREES),
                                  "triangle"])
def test_packaged_designed_station_plans_run_in_the_kinematic_simulator(name: str) -> None:
    """configs/station-designed.toml (the benchmark's design): each part type's plan for
    it brings four arrivals to the goal edge on the kinematic simulator of that station."""
    sf = load_station(ROOT / "configs" / "station-designed.toml")
    _arrivals_reach_the_goal(sf, sf.part_file(name), arrivals=4, seed=7)


class _ScriptedTwin:
    """Twin trials from a script: per (belt speed, trials) the successes of every part
    type (the runs it was asked for are kept)."""

    def __init__(self, script: dict[tuple[float, int], int]) -> None:
        self.script = script
        self.asked: list[tuple[float, int]] = []

    def __call__(self, sf, files, c, *, trials, seed, min_success):  # type: ignore[no-untyped-def]
        from celld.design import TwinRun
        from celld.qualify import Qualification

        v = c.belt_speed_mm_s
        self.asked.append((v, trials))
        ok = self.script[(v, trials)]
        q = Qualification(trials, ok, (("tilt-turned", trials - ok),) if ok < trials else (),
                          seed, 10.0 if ok else None)
        return TwinRun(c, trials, tuple((p.part, q) for p in c.parts), min_success)


def _design(script: dict[tuple[float, int], int]):  # type: ignore[no-untyped-def]
    from celld.config import load_part
    from celld.design import design_station
    from planning.orienting.design import DesignSpace

    sf = load_station(STATION, with_parts=False)
    twin = _ScriptedTwin(script)
    space = DesignSpace(belt_speeds_mm_s=(20.0, 40.0, 60.0), push_per_belt=(1.5,),
                        lengths_mm=(250.0,), fence_accels_dps2=(300.0,))
    d = design_station(sf, [load_part(TRIANGLE)], space, screen_trials=2, trials=5,
                       run_trials=twin)
    return d, twin


def test_twin_failures_move_the_design_to_the_next_candidate() -> None:
    """60 mm/s fails its screen, 40 mm/s passes it but fails its confirmation, 20 mm/s
    passes both: 20 mm/s is recommended with its confirmation, the others are kept as
    failed runs, and the binding limit is the twin's failure at 60 mm/s (the first
    failed run faster than the choice)."""
    d, twin = _design({(60.0, 2): 1, (40.0, 2): 2, (40.0, 5): 4, (20.0, 2): 2, (20.0, 5): 5})
    assert twin.asked == [(60.0, 2), (40.0, 2), (40.0, 5), (20.0, 2), (20.0, 5)]
    assert d.chosen is not None and d.chosen.belt_speed_mm_s == 20.0
    assert d.confirmation is not None and d.confirmation.passed
    assert [(r.candidate.belt_speed_mm_s, r.trials, r.passed) for r in d.screened] == [
        (60.0, 2, False), (40.0, 2, True), (40.0, 5, False), (20.0, 2, True)]
    assert d.binding is not None and d.binding.limit == "twin"
    assert (d.binding.reason or "").startswith("belt 60 mm/s"), d.binding.reason


def test_no_confirmed_candidate_recommends_the_best_screened_one_below_target() -> None:
    """Every confirmation fails: the best candidate that passed its screen is recommended
    with its failed confirmation (the command exits 3); none passing a screen is no
    design."""
    d, _ = _design({(60.0, 2): 2, (60.0, 5): 3, (40.0, 2): 2, (40.0, 5): 4, (20.0, 2): 2,
                    (20.0, 5): 4})
    assert d.chosen is not None and d.chosen.belt_speed_mm_s == 60.0
    assert d.confirmation is not None and not d.confirmation.passed
    d, _ = _design({(60.0, 2): 0, (40.0, 2): 1, (20.0, 2): 1})
    assert d.chosen is None and d.confirmation is None
    assert d.binding is not None and d.binding.limit == "twin"
