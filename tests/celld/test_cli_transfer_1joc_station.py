"""``celld transfer 1joc``: the station's geometry (exit 2 naming the belt edge) and
``--twin`` (the plan run in the MuJoCo twin)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celld.cli import main

TRIANGLE = """
[part]
name = "triangle"
vertices = [[0, 0], [50, 0], [0, 30]]
"""

STATION = """
[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 40
noise_mm = 0.5

[belt]
speed_mm_s = 20.0
width_mm = {width}

[fence]
length_mm = 250.0
pivot_mm = [{pivot_x}, 0.0]
{along}
push_speed_dps = 30.0
drop_speed_dps = 60.0
friction = 0.5

[onejoc]
min_stable_radius_mm = 40.0
"""


def _files(tmp_path: Path, width: float = 400.0, pivot_x: float = -125.0,
           along: str = "pivot_along_mm = 0.0") -> tuple[str, str]:
    part = tmp_path / "tri.toml"
    part.write_text(TRIANGLE)
    station = tmp_path / "s.toml"
    station.write_text(STATION.format(width=width, pivot_x=pivot_x, along=along))
    return str(part), str(station)


def test_a_start_on_the_fence_but_off_the_belt_exits_2_naming_the_edge(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The 200 mm belt with the pivot at its left edge: r = 180 swings the triangle past
    the belt's right edge; exit 2, the edge and the margin named."""
    part, station = _files(tmp_path, width=200.0, pivot_x=-100.0)
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,180",
                 "--goal", "2,0,80"]) == 2
    err = capsys.readouterr().err
    assert "no plan" in err and "past the belt's right edge (margin 2 mm)" in err


def test_twin_needs_the_1joc(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--twin on a station that is not a 1JOC (pivot not at the fence's end): exit 1
    naming the key. (The twin now builds the station frame, so any [fence].pivot_mm
    runs.)"""
    part, station = _files(tmp_path, pivot_x=-125.0, along="")
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,90",
                 "--goal", "2,0,100", "--twin"]) == 1
    assert "[fence].pivot_along_mm" in capsys.readouterr().err


@pytest.mark.twin
@pytest.mark.timeout(120)
def test_twin_reports_the_final_edge_and_radius_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One twin trial of a jog-turn-jog plan: the goal edge, the radius within 3 mm."""
    pytest.importorskip("mujoco")
    part, station = _files(tmp_path)
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,90",
                 "--goal", "2,0,100", "--twin", "--trials", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "celld.1joc-twin/1" and doc["plan"]["format"] == "celld.1joc-plan/1"
    (t,) = doc["trials"]
    assert t["edge"] == [2, 0] and t["failure"] is None and abs(t["r_error_mm"]) < 3.0
    assert doc["summary"]["on_goal_edge"] == 1
