"""``celld analyze``: the report, the plots and the exit codes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from celld.cli import main

STATION = """
[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 40
noise_mm = 0.5

[planner]
min_action_range_deg = 5.0
algorithm = "andor"
goal = "any"
"""

RECT = """
[part]
name = "rect"
vertices = [[0, 0], [40, 0], [40, 20], [0, 20]]
"""

# L bracket; hull edge (4, 5) (the short top) is unstable.
BRACKET_UNSTABLE_GOAL = """
[part]
name = "bracket"
vertices = [[0, 0], [60, 0], [60, 12], [14, 12], [14, 35], [0, 35]]
goal_edge = [4, 5]
"""

META = """
[part]
name = "meta"
vertices = [[0, 0], [2, 0], [3, 1], [3, 2], [0, 2]]
com = [2, 1]
"""

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _files(tmp_path: Path, part: str) -> tuple[Path, Path]:
    s = tmp_path / "station.toml"
    s.write_text(STATION)
    p = tmp_path / "part.toml"
    p.write_text(part)
    return p, s


def test_rectangle_report_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Four states with their numbers, case 4, symmetry, a plan, and five PNG files."""
    p, s = _files(tmp_path, RECT)
    out = tmp_path / "plots"
    assert main(["analyze", str(p), "--station", str(s), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    rows = re.findall(r"^\s+(\d)\s+(\(\d,\d\))\s+([\d.]+)\s+([\d.]+)\s+(\S+)", text, re.M)
    assert [(r[1], float(r[2]), float(r[3]), r[4]) for r in rows] == [
        ("(0,1)", 0.0, 20.0, "10"),
        ("(3,0)", 90.0, 40.0, "20"),
        ("(2,3)", 180.0, 20.0, "10"),
        ("(1,2)", 270.0, 40.0, "20"),
    ]
    assert re.search(r"\(\s*-63.435,\s+63.435\)", text)  # bounded by the diagonals
    assert "Table 5.1 case 4" in text and "m/p = 1" in text
    assert "orientable only up to symmetry" in text and "180 deg" in text
    assert "worst case 0 actions" in text
    for name in ("part", "radius", "push", "push-diameter", "plan"):
        f = out / f"rect-{name}.png"
        data = f.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5_000, name


def test_metastable_edges_are_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A com projecting onto vertices makes two metastable edges, named in the report."""
    p, s = _files(tmp_path, META)
    rc = main(["analyze", str(p), "--station", str(s), "--no-plots", "--out", str(tmp_path / "x")])
    text = capsys.readouterr().out
    assert rc in (0, 2)
    line = next(ln for ln in text.splitlines() if ln.startswith("metastable edges"))
    assert "(2,3)" in line and "(0,1)" in line
    assert not (tmp_path / "x").exists()


def test_sensorless_analysis_is_case_6_for_the_rectangle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without the curtain the rectangle is Table 5.1 case 6 with bound 2n/p - 1 = 3."""
    p, s = _files(tmp_path, RECT)
    assert main(["analyze", str(p), "--station", str(s), "--sensorless", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "case 6" in text and "2n/p - 1 = 3" in text
    assert "plan (sensorless" in text


def test_no_plan_exits_2_with_the_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A goal edge the part never rests on: the report is printed, exit 2, reason on stderr."""
    p, s = _files(tmp_path, BRACKET_UNSTABLE_GOAL)
    rc = main(["analyze", str(p), "--station", str(s), "--goal", "edge", "--no-plots"])
    cap = capsys.readouterr()
    assert rc == 2
    assert "goal edge (4,5): NOT a stable edge" in cap.out
    assert cap.err.startswith("celld analyze: no plan:") and "(4, 5)" in cap.err.replace(
        "[4, 5]", "(4, 5)"
    )
    assert len(cap.err.strip().splitlines()) == 1


def test_bad_part_file_exits_1_naming_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A part with two vertices is refused with the file and [part].vertices named."""
    p, s = _files(tmp_path, '[part]\nname = "x"\nvertices = [[0, 0], [1, 0]]\n')
    assert main(["analyze", str(p), "--station", str(s)]) == 1
    err = capsys.readouterr().err
    assert str(p) in err and "vertices" in err


def test_bad_station_file_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A station whose curtain has no beams is refused, naming the key."""
    p, s = _files(tmp_path, RECT)
    s.write_text(STATION.replace("beams = 40", "beams = 0"))
    assert main(["analyze", str(p), "--station", str(s), "--no-plots"]) == 1
    err = capsys.readouterr().err
    assert str(s) in err and "beams" in err


def test_missing_goal_edge_with_goal_edge_flag_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--goal edge on a part without goal_edge is bad input, not 'no plan'."""
    p, s = _files(tmp_path, RECT)
    assert main(["analyze", str(p), "--station", str(s), "--goal", "edge", "--no-plots"]) == 1
    assert "goal_edge" in capsys.readouterr().err


def test_json_document_has_states_and_an_executable_plan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--json: the triangle's states, Table 5.1 case 2, and a plan that orients it."""
    import json

    import numpy as np

    from planning.orienting.plan import Plan
    from planning.orienting.sensor import Curtain
    from planning.orienting.simulate import simulate
    from planning.part import make_part

    p, s = _files(tmp_path, '[part]\nname = "tri"\nvertices = [[0, 0], [30, 0], [0, 30]]\n')
    assert main(["analyze", str(p), "--station", str(s), "--no-plots", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "celld.analysis/1"
    assert [st["edge"] for st in doc["states"]] == [[0, 1], [2, 0], [1, 2]]
    assert [round(st["diameter_mm"], 6) for st in doc["states"]] == [30, 30, 21.213203]
    assert doc["table_5_1"]["case"] == 2 and doc["table_5_1"]["bound_actions"] == 1
    assert doc["symmetry"]["up_to_symmetry"] is False
    plan = Plan.from_dict(doc["plan"])
    part = make_part("tri", [[0, 0], [30, 0], [0, 30]])
    curtain = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=40, noise_mm=0.5)
    for theta0 in np.arange(0.0, 360.0, 2.0):
        for err in (-1.0, 1.0):
            tr = simulate(plan, part, curtain, theta0_deg=theta0, action_error_deg=err)
            assert tr.reached()
            assert tr.actions <= doc["table_5_1"]["bound_actions"]


def test_no_plan_flag_skips_planning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--no-plan: the analysis and the function plots, no plan and no plan tree."""
    p, s = _files(tmp_path, RECT)
    out = tmp_path / "o"
    assert main(["analyze", str(p), "--station", str(s), "--no-plan", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "plan: not computed (--no-plan)" in text and "Table 5.1 case 4" in text
    assert (out / "rect-radius.png").exists() and not (out / "rect-plan.png").exists()


TOLERANCED_TRIANGLE = """
[part]
name = "tri"
vertices = [[0, 0], [50, 0], [0, 30]]
goal_edge = [0, 1]

[part.tolerance]
vertex_mm = 0.3
com_mm = 0.2
"""


def test_toleranced_part_reports_its_class(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A part with [part.tolerance]: the class's edge classification and reading ranges,
    the class plan checked on instances, and the largest vertex_mm that still plans."""
    p, s = _files(tmp_path, TOLERANCED_TRIANGLE)
    assert main(["analyze", str(p), "--station", str(s), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "its class ([part.tolerance])" in out
    assert out.count("always stable") == 3  # every edge of this triangle, any instance
    m = re.search(r"largest vertex_mm with a plan: ([0-9.]+) mm", out)
    assert m is not None and float(m.group(1)) > 0.3  # the class at 0.3 mm has a plan
    assert re.search(r"on the goal edge", out)
    assert "nominal-shape plan" in out


ISO_TOLERANCED = """
[part]
name = "iso"
vertices = [[0, 0], [22.63, 0], [11.315, 11.315]]
goal_edge = [0, 1]

[part.tolerance]
vertex_mm = 0.3
com_mm = 0.1
"""

FINE_CURTAIN = """
[sensor]
pitch_mm = 1.0
first_beam_mm = 0.5
beams = 80
noise_mm = 0.2

[planner]
min_action_range_deg = 5.0
goal = "edge"
"""


def test_tolerance_limit_honours_the_fence_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The largest vertex_mm is searched with the station's [fence].max_action_deg: a
    fence that pushes at most 120 deg orients a smaller class of the triangle."""
    limits = {}
    for name, fence in (("free", ""), ("short", "[fence]\nmax_action_deg = 120.0\n")):
        s = tmp_path / f"{name}.toml"
        s.write_text(FINE_CURTAIN + fence)
        p = tmp_path / "iso.toml"
        p.write_text(ISO_TOLERANCED)
        assert main(["analyze", str(p), "--station", str(s), "--no-plots"]) == 0
        out = capsys.readouterr().out
        m = re.search(r"largest vertex_mm with a plan: ([0-9.]+) mm", out)
        assert m is not None, out
        limits[name] = float(m.group(1))
    assert 0.3 < limits["short"] < limits["free"] - 0.1, limits


def test_json_and_text_report_the_plan_cycle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """On the packaged station, analyze reports the plan's cycle: expected, worst and
    physical bound by phase (summing to the cycle), bound < expected <= worst, and the
    parts/min each implies; the text says the same."""
    import json

    import numpy as np

    from celld.config import load_part, load_station
    from planning.orienting.plan import Plan
    from planning.orienting.simulate import simulate_many

    data = Path(__file__).resolve().parents[2] / "celld" / "data"
    args = ["analyze", str(data / "parts" / "triangle.toml"), "--station",
            str(data / "station.toml"), "--no-plots", "--qualify", "0"]
    assert main([*args, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    station = load_station(data / "station.toml")
    part = load_part(data / "parts" / "triangle.toml").part
    runs = simulate_many(Plan.from_dict(doc["plan"]), [part], station.sensor,
                         theta0_deg=np.arange(0.5, 360.0, 4.0))
    assert runs.reached(doc["plan"].get("symmetry_period_deg")).all()
    cyc = doc["cycle"]
    assert cyc["stop_sensors"] is True and cyc["eject"] == "stop"  # the packaged station
    for key in ("expected", "worst", "bound"):
        c = cyc[key]
        assert sum(c["phases_s"].values()) == pytest.approx(c["cycle_s"], abs=0.02)
        assert c["parts_per_min"] == pytest.approx(60.0 / c["cycle_s"], rel=1e-3)
    assert cyc["bound"]["cycle_s"] < cyc["expected"]["cycle_s"] <= cyc["worst"]["cycle_s"]
    assert cyc["bound"]["phases_s"]["settle"] == 0.0 < cyc["expected"]["phases_s"]["settle"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert f"expected {cyc['expected']['cycle_s']:.1f} s" in text
    assert re.search(r"physical bound [\d.]+ s \([\d.]+ parts/min\)", text)
