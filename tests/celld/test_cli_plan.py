"""``celld plan``: text and JSON output, station defaults, exit codes 0 / 1 / 2 / 3."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from celld.cli import main
from planning.orienting.plan import Plan
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import simulate_many
from planning.part import make_part

STATION = """
[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 48
noise_mm = 0.2

[planner]
min_action_range_deg = 5.0
algorithm = "andor"
goal = "any"
objective = "worst"

[belt]
speed_mm_s = 20.0
width_mm = 300.0

[fence]
length_mm = 250.0
pivot_mm = [0.0, 0.0]
push_speed_dps = 30.0
tilt_speed_dps = 6.0
drop_speed_dps = 180.0
friction = 0.15
max_action_deg = {max_action}
"""

TRIANGLE = """
[part]
name = "triangle"
vertices = [[0, 0], [50, 0], [0, 30]]
goal_edge = [0, 1]
"""

OCTAGON = """
[part]
name = "octagon"
vertices = [[0, 0], [30, -4], [46, 6], [52, 22], [44, 36], [24, 42], [6, 34], [-4, 16]]
"""


@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    out = {}
    for name, text in {
        "station": STATION.format(max_action=150.0),
        "narrow": STATION.format(max_action=150.0).replace(
            "min_action_range_deg = 5.0", "min_action_range_deg = 179.0"
        ),
        "triangle": TRIANGLE,
        "octagon": OCTAGON,
        "copy": TRIANGLE.replace('"triangle"', '"triangle-copy"'),
        "badpart": TRIANGLE.replace("[[0, 0], [50, 0], [0, 30]]", "[[0, 0], [1, 1], [2, 2]]"),
        "toleranced": TRIANGLE + "\n[part.tolerance]\nvertex_mm = 0.1\n",
    }.items():
        p = tmp_path / f"{name}.toml"
        p.write_text(text)
        out[name] = str(p)
    return out


def _curtain() -> Curtain:
    return Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.2)


def test_json_plan_is_valid_and_executes(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """--json prints a celld.plan/1 document that validates and orients the part."""
    rc = main(["plan", files["triangle"], "--station", files["station"], "--goal", "edge",
               "--json"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    assert doc["format"] == "celld.plan/1" and doc["mode"] == "sensor"
    assert doc["algorithm"] == "andor" and doc["part"] == "triangle"
    plan = Plan.from_dict(doc)
    part = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=[0, 1])
    runs = simulate_many(plan, [part], _curtain(), theta0_deg=np.arange(0.3, 360.0, 1.0))
    assert runs.reached().all()
    assert {g.edge for g in plan.goals()} == {(0, 1)}


def test_text_plan_by_default(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """Without --json the readable tree is printed."""
    assert main(["plan", files["octagon"], "--station", files["station"]]) == 0
    out = capsys.readouterr().out
    assert "Sensor-based orienting plan for octagon (andor)" in out
    assert "read the curtain" in out and "GOAL:" in out


@pytest.mark.parametrize("algorithm", ["bfs", "backchain", "andor", "bottom-up", "greedy"])
def test_every_algorithm_from_the_command_line(
    files: dict[str, str], capsys, algorithm: str  # type: ignore[no-untyped-def]
) -> None:
    """--algorithm selects the planner; bfs and backchain imply a sensorless plan."""
    rc = main(["plan", files["octagon"], "--station", files["station"], "--algorithm",
               algorithm, "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["algorithm"] == algorithm
    assert doc["mode"] == ("sensorless" if algorithm in ("bfs", "backchain") else "sensor")


def test_sensorless_flag_and_expected_objective(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """--sensorless gives one null branch per node; --objective expected is accepted."""
    assert main(["plan", files["triangle"], "--station", files["station"], "--sensorless",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["mode"] == "sensorless"
    assert doc["root"]["branches"][0]["reading"] is None
    assert main(["plan", files["octagon"], "--station", files["station"], "--objective",
                 "expected", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["expected_actions"] <= doc["worst_case_actions"]


def test_several_parts(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """Several part files give one plan naming all the parts."""
    assert main(["plan", files["triangle"], files["octagon"], "--station", files["station"],
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["part"] == ["triangle", "octagon"]


def test_no_plan_exits_2_with_one_line(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """Unrecognisable parts: exit 2 and a one-line reason on stderr, nothing on stdout."""
    rc = main(["plan", files["triangle"], files["copy"], "--station", files["station"]])
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""
    assert cap.err.count("\n") == 1
    assert "same push-diameter function" in cap.err


def test_no_plan_for_a_huge_minimum_action_range(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """A station whose minimum action range no plan can honour: exit 2, reason says so."""
    rc = main(["plan", files["octagon"], "--station", files["narrow"], "--sensorless"])
    cap = capsys.readouterr()
    assert rc == 2
    assert "179" in cap.err


@pytest.mark.parametrize(
    ("which", "needle"),
    [("badpart", "badpart.toml"), ("missing", "missing.toml")],
)
def test_bad_part_file_exits_1(files: dict[str, str], capsys, which: str, needle: str) -> None:  # type: ignore[no-untyped-def]
    """A broken or missing part file: exit 1 with a message naming the file."""
    path = files.get(which, str(Path(files["station"]).with_name("missing.toml")))
    rc = main(["plan", path, "--station", files["station"]])
    err = capsys.readouterr().err
    assert rc == 1
    assert needle in err


def test_goal_edge_without_goal_edge_exits_1(files: dict[str, str], capsys) -> None:  # type: ignore[no-untyped-def]
    """--goal edge for a part without goal_edge names the file and key."""
    rc = main(["plan", files["octagon"], "--station", files["station"], "--goal", "edge"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "octagon.toml" in err and "goal_edge" in err


def test_tolerance_table_needs_the_uncertainty_planner_or_nominal(
    files: dict[str, str], capsys  # type: ignore[no-untyped-def]
) -> None:
    """A toleranced part is planned for its class (or refused clearly); --nominal plans
    the nominal shape."""
    rc = main(["plan", files["toleranced"], "--station", files["station"], "--json"])
    cap = capsys.readouterr()
    if rc == 1:
        assert "[part.tolerance]" in cap.err and "--nominal" in cap.err
    else:
        assert rc in (0, 2)
    assert main(["plan", files["toleranced"], "--station", files["station"], "--nominal",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["part"] == "triangle"


def test_fence_limit_is_honoured(files: dict[str, str], tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """Every action of the printed plan is inside the station's [fence].max_action_deg."""
    st = tmp_path / "tight.toml"
    st.write_text(STATION.format(max_action=60.0))
    assert main(["plan", files["octagon"], "--station", str(st), "--json"]) == 0
    plan = Plan.from_json(capsys.readouterr().out)
    stack, actions = [plan.root], []
    while stack:
        for b in stack.pop().branches:
            if hasattr(b.then, "action_deg"):
                actions.append(b.then.action_deg)
                stack.append(b.then.next)
    assert all(abs(a) < 60.0 for a in actions)


def test_search_budget_exhausted_exits_3_saying_what_to_try(
    files: dict[str, str], tmp_path: Path, capsys  # type: ignore[no-untyped-def]
) -> None:
    """An exact search over many indistinguishable states that runs out of --max-nodes
    is not a "no plan" verdict: exit 3, one line naming the budget and what to try."""
    rng = np.random.default_rng(0)
    a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False) + rng.uniform(-0.02, 0.02, 24)
    r = 30.0 + rng.uniform(-0.3, 0.3, 24)
    part = tmp_path / "ngon.toml"
    part.write_text('[part]\nname = "24-gon"\nvertices = '
                    + json.dumps(np.round(np.c_[r * np.cos(a), r * np.sin(a)], 4).tolist()))
    rc = main(["plan", str(part), "--station", files["station"], "--algorithm", "andor",
               "--max-nodes", "2000"])
    cap = capsys.readouterr()
    assert rc == 3
    assert cap.out == ""
    assert cap.err.count("\n") == 1
    assert "max_nodes=2000" in cap.err and "--algorithm greedy" in cap.err


@pytest.mark.parametrize("algorithm", ["andor", "bottom-up", "greedy", "bfs", "backchain"])
def test_fence_narrower_than_the_minimum_action_range_exits_2(
    files: dict[str, str], tmp_path: Path, capsys, algorithm: str  # type: ignore[no-untyped-def]
) -> None:
    """2 * [fence].max_action_deg below [planner].min_action_range_deg: no action fits,
    so no plan exists (exit 2, one line naming both keys), never a traceback."""
    st = tmp_path / "cramped.toml"
    st.write_text(STATION.format(max_action=2.0))
    rc = main(["plan", files["octagon"], "--station", str(st), "--algorithm", algorithm])
    cap = capsys.readouterr()
    assert rc == 2, cap.err
    assert cap.err.count("\n") == 1
    if algorithm != "backchain":  # backchaining has its own (older) wording
        assert "max_action_deg" in cap.err and "min_action_range_deg" in cap.err


def test_tolerance_broken_by_the_estimated_com_disc_names_file_and_key(
    tmp_path: Path, files: dict[str, str], capsys  # type: ignore[no-untyped-def]
) -> None:
    """A vertex_mm that the loader accepts but the estimated centre-of-mass disc (App. C)
    makes invalid: exit 1 naming the part file and [part.tolerance].vertex_mm."""
    part = tmp_path / "fat.toml"
    part.write_text('[part]\nname = "fat"\nvertices = [[0, 0], [10, 0], [0, 10]]\n'
                    "[part.tolerance]\nvertex_mm = 2.0\n")
    rc = main(["plan", str(part), "--station", files["station"]])
    err = capsys.readouterr().err
    assert rc == 1
    assert err.startswith(f"celld plan: {part}: [part.tolerance].vertex_mm: ")


def test_time_budget_exhausted_exits_3_naming_it(
    files: dict[str, str], tmp_path: Path, capsys  # type: ignore[no-untyped-def]
) -> None:
    """A random convex 200-gon ran past 150 s in the AND/OR search (issue 13 #3): with
    --max-seconds 1 it exits 3 soon after, one line naming the time budget and what to
    try; a budget that is not > 0 is bad input (exit 1)."""
    rng = np.random.default_rng(0)
    a = np.sort(rng.uniform(0.0, 2 * np.pi, 200))
    part = tmp_path / "gon200.toml"
    part.write_text('[part]\nname = "200-gon"\nvertices = '
                    + json.dumps(np.round(np.c_[40 * np.cos(a), 40 * np.sin(a)], 6).tolist()))
    t0 = time.monotonic()
    rc = main(["plan", str(part), "--station", files["station"], "--max-seconds", "1"])
    elapsed = time.monotonic() - t0
    cap = capsys.readouterr()
    assert rc == 3 and elapsed < 4.0, (rc, elapsed)
    assert cap.out == "" and cap.err.count("\n") == 1
    assert "ran out of time" in cap.err and "max_seconds" in cap.err
    # the search's budget suggests greedy; the station's workspace (computed per stable
    # state before any search, issue 14) suggests a simpler outline
    assert "--max-seconds" in cap.err
    assert "--algorithm greedy" in cap.err or "simplify the outline" in cap.err
    for option in ("--max-seconds", "--max-memory-mb"):
        assert main(["plan", files["triangle"], "--station", files["station"], option,
                     "0"]) == 1
        assert option[2:].replace("-", "_") in capsys.readouterr().err


def test_memory_budget_exhausted_exits_3_naming_it(
    files: dict[str, str], tmp_path: Path, capsys  # type: ignore[no-untyped-def]
) -> None:
    """A part whose model is larger than --max-memory-mb exits 3 before the model is
    built, naming the memory budget."""
    a = np.linspace(0.0, 2 * np.pi, 1000, endpoint=False)
    part = tmp_path / "gon1000.toml"
    part.write_text('[part]\nname = "1000-gon"\nvertices = '
                    + json.dumps(np.round(np.c_[40 * np.cos(a), 40 * np.sin(a)], 6).tolist()))
    rc = main(["plan", str(part), "--station", files["station"], "--max-memory-mb", "10"])
    cap = capsys.readouterr()
    assert rc == 3 and cap.err.count("\n") == 1
    assert "max_memory_mb=10" in cap.err and "--max-memory-mb" in cap.err


def test_plan_twin_and_daemon_make_the_same_plan(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """For the packaged station file, `celld plan`, `celld twin` and the daemon's runner
    plan every packaged part type alike (one request, one planner): the trapezoid within
    [fence].max_action_deg (issue 14: the twin used to try a -173.4 deg push), the
    toleranced tab and trapezoid for their class."""
    import argparse

    from celld.cache import PlanCache, default_planner
    from celld.cli import twin as twin_cli
    from celld.config import load_station
    from celld.station import StationRunner
    from tests.celld.test_cache import _actions

    station_path = Path(__file__).resolve().parents[2] / "configs" / "station.toml"
    sf = load_station(station_path)
    runner = StationRunner(sf, PlanCache(tmp_path / "plans", version="t"), state_dir=tmp_path)
    daemon = {r.label: default_planner(r) for r in runner.requests()}
    assert set(daemon) == set(sf.station.part_names)
    parser = argparse.ArgumentParser()
    twin_cli.add_arguments(parser)
    for pf in sf.station.parts:
        assert main(["plan", str(pf.path), "--station", str(station_path), "--json"]) == 0
        cli = Plan.from_dict(json.loads(capsys.readouterr().out))
        twin = twin_cli._plan_of(parser.parse_args([str(pf.path), "--station",
                                                    str(station_path)]), pf, sf)
        assert cli.root == daemon[pf.name].root == twin.root, pf.name
        assert all(abs(a) < sf.fence.max_action_deg for a in _actions(twin)), pf.name



def test_time_objective_writes_the_cycle_and_executes(capsys: pytest.CaptureFixture[str],
                                                      tmp_path: Path) -> None:
    """--objective time on the packaged station: the plan carries its expected and worst
    cycle (expected <= worst), executes on the exact mechanics, and a toleranced part is
    refused (exit 1) naming the objective."""
    data = Path(__file__).resolve().parents[2] / "celld" / "data"
    station = str(data / "station.toml")
    tri = data / "parts" / "triangle.toml"
    assert main(["plan", str(tri), "--station", station, "--objective", "time", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert 0 < doc["expected_cycle_s"] <= doc["worst_cycle_s"]
    plan = Plan.from_dict(doc)
    part = make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=(0, 1))
    curtain = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)
    runs = simulate_many(plan, [part], curtain, theta0_deg=np.arange(0.5, 360.0, 2.0),
                         action_error_deg=1.0)
    assert runs.reached(plan.symmetry_period_deg).all()
    tol = tmp_path / "tri.toml"
    tol.write_text(tri.read_text() + "\n[part.tolerance]\nvertex_mm = 0.2\n")
    assert main(["plan", str(tol), "--station", station, "--objective", "time"]) == 1
    assert "objective 'time'" in capsys.readouterr().err


def test_cli_algorithm_names_are_the_planners() -> None:
    """The commands' --algorithm choices (written out so the parser imports no planner)
    are exactly the names planning accepts, in its order, sensorless ones included."""
    from celld.cli import plan as cli_plan
    from planning.orienting import planner

    assert cli_plan.ALGORITHMS == planner.ALGORITHMS
    assert cli_plan.SENSORLESS_ALGORITHMS == planner.SENSORLESS_ALGORITHMS
