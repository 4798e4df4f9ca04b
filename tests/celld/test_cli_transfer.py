"""``celld transfer pose`` and ``celld transfer 1joc``: output, execution of the JSON, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celld.cli import main
from planning.part import make_part
from planning.transfer.onejoc.model import OneJocStation
from planning.transfer.onejoc.planner import JogStep, TurnStep
from planning.transfer.onejoc.simulate import execute_onejoc_plan
from planning.transfer.pose.planner import PosePush
from planning.transfer.pose.simulate import simulate_pose_plan

PENTAGON = """
[part]
name = "pentagon"
vertices = [[0, 0], [40, 0], [52, 25], [20, 45], [-12, 25]]
"""

STATION = """
[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 40
noise_mm = 0.5

[belt]
speed_mm_s = 20.0
width_mm = 500.0

[fence]
length_mm = 400.0
pivot_mm = [0.0, 0.0]  # given: celld.config rejects its own default when omitted
push_speed_dps = 30.0
drop_speed_dps = 60.0
friction = 0.5

[onejoc]
min_stable_radius_mm = {msr}
"""


def _write(tmp_path: Path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def _part() -> object:
    return make_part("pentagon", [[0, 0], [40, 0], [52, 25], [20, 45], [-12, 25]])


def test_pose_json_executes_to_the_goal_and_plot_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The printed celld.pose-plan/1 pushes, simulated, reach the goal; the PNG exists."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    png = tmp_path / "plan.png"
    code = main(["transfer", "pose", part, "--start", "0,0,10", "--goal", "150,-80,200",
                 "--objective", "time", "--json", "--plot", str(png)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "celld.pose-plan/1" and doc["part"] == "pentagon"
    assert set(doc) == {"format", "part", "start", "goal", "pushes", "total_distance_mm",
                        "execution_time_s"}
    pushes = [PosePush(p["kind"], tuple(p["edge"]), p["push_dir_deg"], p["distance_mm"],
                       tuple(p["pose_after"])) for p in doc["pushes"]]
    simulate_pose_plan(_part(), tuple(doc["start"]), tuple(doc["goal"]), pushes)  # type: ignore[arg-type]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_pose_text_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without --json the plan is described push by push."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    assert main(["transfer", "pose", part, "--start", "0,0,0", "--goal", "50,50,90"]) == 0
    out = capsys.readouterr().out
    assert "pose plan for 'pentagon'" in out and "reorient" in out


@pytest.mark.parametrize(
    ("argv_tail", "word"),
    [
        (["--start", "0,0", "--goal", "1,1,1"], "--start"),
        (["--start", "0,0,0", "--goal", "a,b,c"], "--goal"),
        (["--start", "0,0,0", "--goal", "1,1,nan"], "--goal"),
        (["--start", "0,0,0", "--goal", "1,1,1", "--safety-factor", "0.5"], "safety_factor"),
    ],
)
def test_pose_bad_flags_exit_1_naming_the_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv_tail: list[str], word: str
) -> None:
    """Malformed poses and options are refused with exit 1 and a message naming them."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    assert main(["transfer", "pose", part, *argv_tail]) == 1
    assert word in capsys.readouterr().err


def test_bad_part_file_exits_1_naming_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A part file without vertices names the file and [part].vertices."""
    part = _write(tmp_path, "bad.toml", '[part]\nname = "x"\nvertices = [[0, 0], [1]]\n')
    assert main(["transfer", "pose", part, "--start", "0,0,0", "--goal", "1,1,1"]) == 1
    err = capsys.readouterr().err
    assert "bad.toml" in err and "[part].vertices" in err


def test_1joc_json_executes_to_the_goal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The printed celld.1joc-plan/1 steps, executed, end at the goal edge and radius."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr=40.0))
    code = main(["transfer", "1joc", part, "--station", station, "--start", "0,1,120",
                 "--goal", "2,3,160", "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["format"] == "celld.1joc-plan/1"
    assert doc["start"] == {"edge": [0, 1], "r_mm": 120.0}
    assert doc["goal"] == {"edge": [2, 3], "r_mm": 160.0}
    assert doc["stages"] >= 1
    steps: list[JogStep | TurnStep] = [
        JogStep(s["angle_deg"], tuple(s["edge_after"]), s["r_after_mm"]) if s["kind"] == "jog"
        else TurnStep(s["raise_deg"], s["drop_deg"], tuple(s["edge_after"]), s["r_after_mm"])
        for s in doc["steps"]
    ]
    st = OneJocStation(20.0, 400.0, 30.0, 60.0, 0.5, 40.0)
    run = execute_onejoc_plan(_part(), st, (0, 1), 120.0, steps)  # type: ignore[arg-type]
    assert run.edge == (2, 3) and abs(run.r_mm - 160.0) < 1e-6
    assert run.time_s == pytest.approx(doc["time_s"])


def test_1joc_bad_station_key_exits_1_naming_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A negative minimum stable radius names the station file and [onejoc] key."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr=-3))
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,120",
                 "--goal", "0,1,150"]) == 1
    err = capsys.readouterr().err
    assert "s.toml" in err and "min_stable_radius_mm" in err


def test_1joc_per_edge_radius_for_a_non_edge_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A per-edge radius keyed by something that is not a hull edge names file and key."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr='{ "0,2" = 40.0 }'))
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,120",
                 "--goal", "0,1,150"]) == 1
    err = capsys.readouterr().err
    assert "s.toml" in err and '[onejoc].min_stable_radius_mm."0,2"' in err


@pytest.mark.parametrize(
    ("start", "goal", "word"),
    [
        ("0,2,120", "0,1,150", "--start"),
        ("0,1,120", "0,1,5000", "--goal"),
        ("0.5,1,120", "0,1,150", "--start"),
    ],
)
def test_1joc_bad_configurations_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], start: str, goal: str, word: str
) -> None:
    """A non-edge, a radius off the fence, a fractional index: exit 1 naming the flag."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr=40.0))
    assert main(["transfer", "1joc", part, "--station", station, "--start", start,
                 "--goal", goal]) == 1
    assert word in capsys.readouterr().err


def test_1joc_no_plan_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A minimum stable radius longer than the fence leaves no turn: exit 2 with the reason."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr=1000.0))
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,120",
                 "--goal", "2,3,150"]) == 2
    err = capsys.readouterr().err
    assert "no plan" in err and "minimum" not in err.split("no plan")[0]
    assert "1000" in err


def test_missing_flags_are_bad_input_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A usage error is exit 1 (bad input), not argparse's 2 (which means "no plan")."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    with pytest.raises(SystemExit) as info:
        main(["transfer", "1joc", part, "--start", "0,1,120", "--goal", "0,1,150"])
    assert info.value.code == 1
    assert "--station" in capsys.readouterr().err


def test_missing_part_file_names_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A part file that does not exist is bad input naming the file."""
    missing = str(tmp_path / "nope.toml")
    assert main(["transfer", "pose", missing, "--start", "0,0,0", "--goal", "1,1,1"]) == 1
    assert "nope.toml" in capsys.readouterr().err


def test_1joc_plot_and_sensitivity_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--plot writes a PNG; --max-sensitivity bounds the reported sensitivities."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr=40.0))
    png = tmp_path / "joc.png"
    assert main(["transfer", "1joc", part, "--station", station, "--start", "0,1,120",
                 "--goal", "2,3,160", "--json", "--max-sensitivity", "5",
                 "--plot", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert all(abs(t["dr_ddrop_mm_per_deg"]) <= 5.0 + 1e-6 for t in doc["sensitivity"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("start", "goal"),
    [
        (["--start", "-12,40,0"], ["--goal", "100,50,90"]),
        (["--start=-12,40,0"], ["--goal=100,50,90"]),
        (["--start", "-12.5,-40,-.5"], ["--goal", "-1e2,5e1,-90"]),
        (["--start", "-0,0,0"], ["--goal", "-.5e1,-50,-270"]),
    ],
)
def test_pose_negative_coordinates_work_as_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], start: list[str], goal: list[str]
) -> None:
    """A coordinate with a leading minus is a value, however it is written (issue 13 #11)."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    assert main(["transfer", "pose", part, *start, *goal, "--json"]) == 0, capsys.readouterr().err
    doc = json.loads(capsys.readouterr().out)
    want = [float(v) for v in (start[-1].split("=")[-1]).split(",")]
    assert doc["start"][:2] == pytest.approx(want[:2])
    assert doc["start"][2] == pytest.approx(want[2] % 360.0)  # theta is reported in [0, 360)


def test_1joc_negative_configuration_is_refused_by_the_planner_not_argparse(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--start -1,0,120 reaches celld's own check (exit 1 naming --start), not argparse's."""
    part = _write(tmp_path, "p.toml", PENTAGON)
    station = _write(tmp_path, "s.toml", STATION.format(msr=40.0))
    assert main(["transfer", "1joc", part, "--station", station, "--start", "-1,0,120",
                 "--goal", "0,1,150"]) == 1
    err = capsys.readouterr().err
    assert "--start" in err and "expected one argument" not in err


@pytest.mark.parametrize(("argv", "dest", "value"), [
    (["transfer", "pose", "p.toml", "--start", "0,0,0", "--goal", "1,1,1", "--kd", "-1e-3"],
     "kd", -1e-3),
    (["transfer", "pose", "p.toml", "--start", "0,0,0", "--goal", "1,1,1", "--margin-deg", "-.5"],
     "margin_deg", -0.5),
    (["transfer", "1joc", "p.toml", "--station", "s.toml", "--start", "-1,0,1", "--goal", "0,1,2"],
     "start", "-1,0,1"),
    (["twin", "p.toml", "--station", "s.toml", "--guard-band", "-1e-1"], "guard_band", -0.1),
    (["twin", "p.toml", "--station", "s.toml", "--seed", "-3"], "seed", -3),
    (["run", "--time-scale", "-1e3"], "time_scale", -1e3),
    (["ctl", "--timeout", "-2.5e0", "status"], "timeout", -2.5),
    (["ctl", "status", "--timeout", "-2."], "timeout", -2.0),
])
def test_every_command_reads_negative_numbers_as_values(argv: list[str], dest: str,
                                                        value: object) -> None:
    """No subcommand mistakes a negative number (any spelling) for an option."""
    from celld.cli import _build_parser

    parser, _ = _build_parser(argv)
    assert getattr(parser.parse_args(argv), dest) == value
