"""Black-box contract tests of ``celld plan`` (issue 2): JSON format, execution, exits.

Every plan is produced by the command line and executed by this folder's own
push-align simulator (``contract_sim``), written from the contract alone, from a grid
of initial orientations with +-1 deg errors on every action.
"""

from __future__ import annotations

import itertools
import json
import math
import random
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from contract_sim import (
    Curtain,
    Part,
    PlanViolation,
    angle_diff_deg,
    check_plan_schema,
    execute_plan,
    run_celld,
    write_part,
    write_station,
)

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=48, noise_mm=0.4)

PARTS: dict[str, Part] = {
    "rect": Part("rect", [[0, 0], [40, 0], [40, 20], [0, 20]], (0, 1)),
    "isotri": Part("isotri", [[0, 0], [40, 0], [0, 40]], (0, 1)),
    "quad": Part("quad", [[0, 0], [52, 0], [44, 26], [9, 33]], (0, 1)),
    "ell": Part("ell", [[0, 0], [50, 0], [50, 10], [12, 10], [12, 40], [0, 40]], (0, 1)),
    "penta": Part("penta", [[0, 0], [40, 0], [52, 22], [25, 42], [-6, 24]], (0, 1)),
}

SENSORLESS = ("bfs", "backchain")
SENSOR = ("andor", "bottom-up", "greedy")
ALGORITHMS = SENSORLESS + SENSOR
GOALS = ("any", "edge")
MULTI = ("rect", "quad")
EXPECTED_PARTS = ("quad", "penta")

#: initial orientations: a 1 deg grid offset so it never sits on a symmetric point
THETA0 = [0.37 + k for k in range(360)]
MAX_MARGIN_DEG = 0.3


def _cmd(files: list[Path], station: Path, algorithm: str, goal: str,
         objective: str = "worst") -> list[str]:
    args = ["plan", *map(str, files), "--station", str(station), "--algorithm", algorithm,
            "--goal", goal, "--objective", objective, "--json"]
    if algorithm in SENSORLESS:
        args.append("--sensorless")
    return args


class PlanRuns:
    """The CLI's plans, computed per part on first use (two processes at a time)."""

    def __init__(self, d: Path) -> None:
        self.dir = d
        self.station = write_station(d / "station.toml")
        self.files = {n: write_part(d / f"{n}.toml", p.name, p.vertices, p.goal_edge)
                      for n, p in PARTS.items()}
        self.done: dict[tuple[Any, ...], Any] = {}

    def _jobs(self, name: Any) -> dict[tuple[Any, ...], list[str]]:
        jobs: dict[tuple[Any, ...], list[str]] = {}
        if name == MULTI:
            for alg, goal in itertools.product(SENSOR, GOALS):
                jobs[(MULTI, alg, goal, "worst")] = _cmd(
                    [self.files[n] for n in MULTI], self.station, alg, goal)
            return jobs
        for alg, goal in itertools.product(ALGORITHMS, GOALS):
            jobs[(name, alg, goal, "worst")] = _cmd([self.files[name]], self.station,
                                                    alg, goal)
        if name in EXPECTED_PARTS:
            for alg in ("andor", "bfs"):
                jobs[(name, alg, "edge", "expected")] = _cmd(
                    [self.files[name]], self.station, alg, "edge", "expected")
        return jobs

    def __getitem__(self, key: tuple[Any, ...]) -> Any:
        if key not in self.done:
            jobs = self._jobs(key[0])
            with ThreadPoolExecutor(max_workers=2) as pool:
                self.done.update(zip(jobs, pool.map(lambda a: run_celld(*a),
                                                    jobs.values()), strict=True))
        return self.done[key]


@pytest.fixture(scope="module")
def plan_runs(tmp_path_factory: pytest.TempPathFactory) -> PlanRuns:
    """Every plan of this module, each computed once by the CLI."""
    return PlanRuns(tmp_path_factory.mktemp("plans"))


def _doc(plan_runs: PlanRuns, key: tuple[Any, ...]) -> dict[str, Any]:
    proc = plan_runs[key]
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _execute_all(doc: dict[str, Any], parts: list[Part], sensor: bool,
                 goal: str) -> tuple[int, list[tuple[float, float]]]:
    """Execute ``doc`` for every part from the grid; check every final state.

    Returns the largest number of actions used and, per part, the grid means of the
    least and most actions an initial orientation needed (over readings).
    """
    period = doc.get("symmetry_period_deg")
    curtain = CURTAIN if sensor else None
    rng = random.Random(1234)
    worst = 0
    means: list[tuple[float, float]] = []
    for part in parts:
        lo_sum = hi_sum = 0.0
        count = 0
        for n, theta0 in enumerate(THETA0):
            if part.near_maximum(theta0, MAX_MARGIN_DEG):
                continue
            # exact actions on the 1 deg grid; +-1 deg and mixed errors on a 2 deg grid
            patterns: list[list[float]] = [[0.0]]
            if n % 2 == 0:
                patterns += [[-1.0], [1.0], [rng.uniform(-1, 1) for _ in range(8)]]
            for k, errs in enumerate(patterns):
                outcomes = execute_plan(doc["root"], part, curtain, theta0, errs)
                for o in outcomes:
                    _check_final(o, part, goal, period)
                    worst = max(worst, o.actions)
                if k == 0:
                    lo_sum += min(o.actions for o in outcomes)
                    hi_sum += max(o.actions for o in outcomes)
                    count += 1
        means.append((lo_sum / count, hi_sum / count))
    return worst, means


def _check_final(o: Any, part: Part, goal: str, period: float | None) -> None:
    where = f"{part.name}: ended on {o.edge} at {o.theta_deg:.2f} deg, plan said {o.goal}"
    assert o.goal["part"] == part.name, where
    if period is None:
        assert tuple(o.goal["edge"]) == o.edge, where
        assert angle_diff_deg(o.goal["theta_deg"], o.theta_deg) < 0.05, where
    else:
        assert angle_diff_deg(o.goal["theta_deg"], o.theta_deg, period) < 0.05, where
        assert angle_diff_deg(part.flush_theta_deg(tuple(o.goal["edge"])),
                              o.theta_deg, period) < 0.05, where
    if goal == "edge":
        assert part.goal_edge is not None
        assert angle_diff_deg(part.flush_theta_deg(part.goal_edge), o.theta_deg,
                              period or 360.0) < 0.05, where


CASES = list(itertools.product(PARTS, ALGORITHMS, GOALS))


@pytest.mark.parametrize(("name", "algorithm", "goal"), CASES,
                         ids=[f"{n}-{a}-{g}" for n, a, g in CASES])
def test_plan_json_executes_to_goal(plan_runs: PlanRuns, name: str,
                                    algorithm: str, goal: str) -> None:
    """Each plan is celld.plan/1 and, executed with +-1 deg errors, ends as it says."""
    proc = plan_runs[(name, algorithm, goal, "worst")]
    if algorithm == "backchain" and proc.returncode == 2:
        # documented station limit: default [fence].max_action_deg = 150 deg; the
        # refusal must still be a one-line reason (bfs covers the part below)
        assert "150" in _one_line(proc.stderr)
        return
    doc = _doc(plan_runs, (name, algorithm, goal, "worst"))
    sensor = algorithm in SENSOR
    check_plan_schema(doc, mode="sensor" if sensor else "sensorless",
                      algorithm=algorithm, part_names=[name])
    part = PARTS[name]
    worst, ((lo, hi),) = _execute_all(doc, [part], sensor, goal)
    assert doc["worst_case_actions"] == worst
    assert lo - 0.02 <= doc["expected_actions"] <= hi + 0.02


@pytest.mark.parametrize("name", list(PARTS))
def test_symmetry_period_only_for_symmetric_parts(plan_runs: PlanRuns,
                                                  name: str) -> None:
    """symmetry_period_deg is present exactly for periodic push functions."""
    expected = PARTS[name].push_period_deg()
    for alg, goal in itertools.product(ALGORITHMS, GOALS):
        if plan_runs[(name, alg, goal, "worst")].returncode == 2 and alg == "backchain":
            continue
        doc = _doc(plan_runs, (name, alg, goal, "worst"))
        if expected is None:
            assert "symmetry_period_deg" not in doc, (alg, goal)
        else:
            assert doc.get("symmetry_period_deg") == pytest.approx(expected, abs=0.01)


def test_own_simulator_reproduces_thesis_examples() -> None:
    """The checker's simulator finds the rectangle's four stable states and the triangle's three."""
    assert len(PARTS["rect"].stable_edges()) == 4
    assert PARTS["rect"].push_period_deg() == pytest.approx(180.0)
    assert len(PARTS["isotri"].stable_edges()) == 3
    assert PARTS["isotri"].push_period_deg() is None
    # the L part rests on its hull edge (2, 4) across the notch, never on (2, 3) or (3, 4)
    assert (2, 4) in PARTS["ell"].hull_edges()


@pytest.mark.parametrize("name", list(PARTS))
def test_optimal_planners_agree(plan_runs: PlanRuns, name: str) -> None:
    """andor = bottom-up <= greedy; andor <= bfs <= backchain (worst case)."""
    for goal in GOALS:
        w = {a: _doc(plan_runs, (name, a, goal, "worst"))["worst_case_actions"]
             for a in ALGORITHMS
             if plan_runs[(name, a, goal, "worst")].returncode == 0 or a != "backchain"}
        assert w["andor"] == w["bottom-up"], (goal, w)
        assert w["greedy"] >= w["andor"], (goal, w)
        assert w["bfs"] <= w.get("backchain", w["bfs"]), (goal, w)
        assert w["andor"] <= w["bfs"], (goal, w)


@pytest.mark.parametrize(("algorithm", "goal"), list(itertools.product(SENSOR, GOALS)))
def test_multi_part_plan_recognises_each_part(plan_runs: PlanRuns,
                                              algorithm: str, goal: str) -> None:
    """One plan for several parts names [NAMES] and ends every part on its own goal, naming it."""
    doc = _doc(plan_runs, (MULTI, algorithm, goal, "worst"))
    check_plan_schema(doc, mode="sensor", algorithm=algorithm, part_names=list(MULTI))
    worst, _ = _execute_all(doc, [PARTS[n] for n in MULTI], True, goal)
    assert doc["worst_case_actions"] == worst


@pytest.mark.parametrize(("name", "algorithm"),
                         list(itertools.product(("quad", "penta"), ("andor", "bfs"))))
def test_expected_objective(plan_runs: PlanRuns, name: str,
                            algorithm: str) -> None:
    """--objective expected executes correctly and is no longer on average."""
    doc = _doc(plan_runs, (name, algorithm, "edge", "expected"))
    sensor = algorithm in SENSOR
    check_plan_schema(doc, mode="sensor" if sensor else "sensorless",
                      algorithm=algorithm, part_names=[name])
    worst, ((lo, hi),) = _execute_all(doc, [PARTS[name]], sensor, "edge")
    assert doc["worst_case_actions"] == worst
    assert lo - 0.02 <= doc["expected_actions"] <= hi + 0.02
    base = _doc(plan_runs, (name, algorithm, "edge", "worst"))
    assert doc["expected_actions"] <= base["expected_actions"] + 1e-9
    assert doc["worst_case_actions"] >= base["worst_case_actions"]


def test_simulator_catches_a_wrong_plan() -> None:
    """The checker's executor rejects a plan whose goal claims the wrong edge (it can fail)."""
    part = PARTS["quad"]
    root = {"branches": [{"reading": None,
                          "then": {"goal": {"part": "quad", "edge": [0, 1],
                                            "theta_deg": 0.0}}}]}
    with pytest.raises(AssertionError):
        for theta0 in THETA0:
            for o in execute_plan(root, part, None, theta0, []):
                _check_final(o, part, "edge", None)
    ambiguous = {"branches": [{"reading": [0, 48], "then": root["branches"][0]["then"]},
                              {"reading": [0, 48], "then": root["branches"][0]["then"]}]}
    with pytest.raises(PlanViolation):
        execute_plan(ambiguous, part, CURTAIN, 10.0, [])


# ------------------------------------------------------------------------ exit codes


def _one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def test_no_plan_exit_2_wide_action_range(tmp_path: Path) -> None:
    """A huge min_action_range_deg leaves no plan: exit 2, one line on stderr, nothing on stdout."""
    station = write_station(tmp_path / "s.toml", min_action_range_deg=170.0)
    p = PARTS["quad"]
    part = write_part(tmp_path / "q.toml", p.name, p.vertices, p.goal_edge)
    proc = run_celld("plan", str(part), "--station", str(station), "--json")
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "170" in _one_line(proc.stderr)


def test_no_plan_exit_2_identical_shapes(tmp_path: Path) -> None:
    """Two same-shaped parts cannot be recognised: exit 2, one line naming both."""
    station = write_station(tmp_path / "s.toml")
    p = PARTS["quad"]
    a = write_part(tmp_path / "a.toml", "alpha", p.vertices, p.goal_edge)
    b = write_part(tmp_path / "b.toml", "beta", p.vertices, p.goal_edge)
    proc = run_celld("plan", str(a), str(b), "--station", str(station), "--json")
    assert proc.returncode == 2
    line = _one_line(proc.stderr)
    assert "alpha" in line and "beta" in line


BAD_PARTS = {
    "missing_key": ('[part]\nname = "x"\n', "vertices"),
    "wrong_type": ('[part]\nname = 3\nvertices = [[0,0],[10,0],[0,10]]\n', "name"),
    "unknown_key": ('[part]\nname = "x"\nvertices = [[0,0],[10,0],[0,10]]\ncolour = 1\n',
                    "colour"),
    "self_intersecting": ('[part]\nname = "x"\nvertices = [[0,0],[10,0],[0,10],[10,10]]\n',
                          "vertices"),
    "com_outside": ('[part]\nname = "x"\nvertices = [[0,0],[10,0],[0,10]]\ncom = [20, 20]\n',
                    "com"),
    "bad_goal_edge": ('[part]\nname = "x"\nvertices = [[0,0],[10,0],[0,10]]\n'
                      'goal_edge = [1, 0]\n', "goal_edge"),
    "not_finite": ('[part]\nname = "x"\nvertices = [[0,0],[10,0],[0,nan]]\n', "vertices"),
}


@pytest.mark.parametrize("case", list(BAD_PARTS))
def test_bad_part_file_exit_1(tmp_path: Path, case: str) -> None:
    """A bad part file exits 1 with one message naming the file and the key."""
    text, key = BAD_PARTS[case]
    part = tmp_path / f"bad_{case}.toml"
    part.write_text(text)
    station = write_station(tmp_path / "s.toml")
    proc = run_celld("plan", str(part), "--station", str(station), "--json")
    assert proc.returncode == 1
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    assert f"bad_{case}.toml" in proc.stderr and key in proc.stderr, proc.stderr


BAD_STATIONS = {
    "negative_pitch": ({"pitch_mm": -2.0}, "", "pitch_mm"),
    "zero_beams": ({"beams": 0}, "", "beams"),
    "negative_noise": ({"noise_mm": -0.1}, "", "noise_mm"),
    "negative_first_beam": ({"first_beam_mm": -1.0}, "", "first_beam_mm"),
    "negative_min_range": ({"min_action_range_deg": -5.0}, "", "min_action_range_deg"),
    "string_beams": ({"beams": '"many"'}, "", "beams"),
    "unknown_table": ({}, "[bogus]\nx = 1\n", "bogus"),
}


@pytest.mark.parametrize("case", list(BAD_STATIONS))
def test_bad_station_file_exit_1(tmp_path: Path, case: str) -> None:
    """A bad station file exits 1 with one message naming the file and the key."""
    values, extra, key = BAD_STATIONS[case]
    station = write_station(tmp_path / f"st_{case}.toml", extra=extra, **values)
    p = PARTS["rect"]
    part = write_part(tmp_path / "r.toml", p.name, p.vertices, p.goal_edge)
    proc = run_celld("plan", str(part), "--station", str(station), "--json")
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert f"st_{case}.toml" in proc.stderr and key in proc.stderr, proc.stderr


def test_missing_station_key_exit_1(tmp_path: Path) -> None:
    """A station file without [sensor].beams exits 1 naming the file and the key."""
    station = tmp_path / "st_missing.toml"
    station.write_text("[sensor]\npitch_mm = 2.0\nfirst_beam_mm = 1.0\nnoise_mm = 0.4\n"
                       "[planner]\nmin_action_range_deg = 5.0\n")
    p = PARTS["rect"]
    part = write_part(tmp_path / "r.toml", p.name, p.vertices, p.goal_edge)
    proc = run_celld("plan", str(part), "--station", str(station))
    assert proc.returncode == 1
    assert "st_missing.toml" in proc.stderr and "beams" in proc.stderr


def test_optional_fence_table_keeps_defaults(tmp_path: Path) -> None:
    """An optional [fence] table with one key keeps the other keys' defaults."""
    station = write_station(tmp_path / "s.toml", extra="[fence]\nmax_action_deg = 180.0\n")
    p = PARTS["penta"]
    part = write_part(tmp_path / "p.toml", p.name, p.vertices, p.goal_edge)
    proc = run_celld("plan", str(part), "--station", str(station), "--sensorless",
                     "--algorithm", "backchain", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    check_plan_schema(doc, mode="sensorless", algorithm="backchain", part_names=["penta"])
    worst, _ = _execute_all(doc, [p], False, "any")
    assert worst == doc["worst_case_actions"]


def _regular_polygon(n: int, radius_mm: float, decimals: int) -> list[list[float]]:
    return [[round(radius_mm * math.cos(math.radians(-126.0 + 360.0 * k / n)), decimals),
             round(radius_mm * math.sin(math.radians(-126.0 + 360.0 * k / n)), decimals)]
            for k in range(n)]


@pytest.mark.parametrize("decimals", [6, 12])
def test_regular_pentagon_oriented_up_to_symmetry(tmp_path: Path, decimals: int) -> None:
    """A regular pentagon with vertices rounded to 1e-6 mm (as a CAD export gives them)
    or to 1e-12 mm gets a plan up to its 72 deg symmetry that executes to its goal."""
    part = Part(f"pent{decimals}", _regular_polygon(5, 25.0, decimals), (0, 1))
    assert part.push_period_deg() == pytest.approx(72.0)
    station = write_station(tmp_path / "s.toml")
    f = write_part(tmp_path / "p.toml", part.name, part.vertices, part.goal_edge)
    proc = run_celld("plan", str(f), "--station", str(station), "--goal", "edge", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    check_plan_schema(doc, mode="sensor", algorithm="andor", part_names=[part.name])
    assert doc["symmetry_period_deg"] == pytest.approx(72.0)
    worst, _ = _execute_all(doc, [part], True, "edge")
    assert worst == doc["worst_case_actions"]


def test_no_plan_exit_2_sensorless_multi_part(tmp_path: Path) -> None:
    """A sensorless plan for two different parts cannot recognise them: exit 2, one line."""
    station = write_station(tmp_path / "s.toml")
    files = [write_part(tmp_path / f"{n}.toml", PARTS[n].name, PARTS[n].vertices,
                        PARTS[n].goal_edge) for n in MULTI]
    proc = run_celld("plan", *map(str, files), "--station", str(station), "--sensorless",
                     "--algorithm", "bfs", "--json")
    assert proc.returncode == 2
    _one_line(proc.stderr)


TAB = Part("tab", [[0, 0], [50, 0], [50, 20], [30, 20], [30, 28], [0, 28]], (0, 1))


def test_toleranced_part_expected_actions_matches_execution(tmp_path: Path) -> None:
    """A toleranced part's plan reports the expected length its nominal shape executes."""
    station = write_station(tmp_path / "s.toml")
    f = write_part(tmp_path / "tab.toml", TAB.name, TAB.vertices, TAB.goal_edge)
    f.write_text(f.read_text() + "[part.tolerance]\nvertex_mm = 0.2\ncom_mm = 0.5\n")
    proc = run_celld("plan", str(f), "--station", str(station), "--algorithm", "greedy",
                     "--goal", "any", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    check_plan_schema(doc, mode="sensor", algorithm="greedy", part_names=["tab"])
    worst, ((lo, hi),) = _execute_all(doc, [TAB], True, "any")
    assert worst == doc["worst_case_actions"]
    assert lo - 0.05 <= doc["expected_actions"] <= hi + 0.05, (lo, hi, doc["expected_actions"])


DEGENERATE_CURTAINS = {
    "huge_noise": Curtain(2.0, 1.0, 48, 50.0),
    "beams_above_part": Curtain(2.0, 100.0, 4, 0.4),
    "saturated": Curtain(2.0, 1.0, 12, 0.4),
}


@pytest.mark.parametrize("case", list(DEGENERATE_CURTAINS))
def test_sensor_plan_with_degenerate_curtain(tmp_path: Path, case: str) -> None:
    """A curtain that cannot tell states apart still gives a sensor plan that executes."""
    cur = DEGENERATE_CURTAINS[case]
    station = write_station(tmp_path / "s.toml", pitch_mm=cur.pitch_mm,
                            first_beam_mm=cur.first_beam_mm, beams=cur.beams,
                            noise_mm=cur.noise_mm)
    part = PARTS["quad"]
    f = write_part(tmp_path / "q.toml", part.name, part.vertices, part.goal_edge)
    proc = run_celld("plan", str(f), "--station", str(station), "--goal", "edge", "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    check_plan_schema(doc, mode="sensor", algorithm="andor", part_names=["quad"])
    worst = 0
    for theta0 in THETA0[::3]:
        if part.near_maximum(theta0, MAX_MARGIN_DEG):
            continue
        for errs in ([-1.0], [1.0]):
            for o in execute_plan(doc["root"], part, cur, theta0, errs):
                _check_final(o, part, "edge", None)
                worst = max(worst, o.actions)
    assert worst == doc["worst_case_actions"]
