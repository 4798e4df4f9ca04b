"""``celld plan`` on part files with ``[part.tolerance]`` (the issue's CLI contract).

The printed JSON is parsed back into a plan and executed on sampled instances.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_uncertainty_support import sample

from celld.cli import main
from planning.orienting.plan import Plan
from planning.orienting.simulate import simulate
from planning.part import make_part

REPO = Path(__file__).resolve().parents[2]
STATION = REPO / "configs" / "station.toml"


def _station_curtain() -> object:
    from celld.config import load_station

    return load_station(STATION, with_parts=False).sensor


def _part_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "part.toml"
    path.write_text(body)
    return path


TRI = """
[part]
name = "tri63"
vertices = [[0, 0], [63.2, 0], [40, 30]]
goal_edge = [0, 1]

[part.tolerance]
vertex_mm = 2.0
com_mm = 2.0
"""


@pytest.mark.parametrize("flags", [[], ["--sensorless"]], ids=["sensor", "sensorless"])
def test_celld_plan_plans_the_whole_class(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str]
) -> None:
    """The JSON plan for a toleranced part orients sampled instances on the station's curtain."""
    path = _part_file(tmp_path, TRI)
    code = main(["plan", str(path), "--station", str(STATION), "--goal", "edge", "--json", *flags])
    assert code == 0
    plan = Plan.from_json(capsys.readouterr().out)
    assert plan.mode == ("sensorless" if flags else "sensor")
    curtain = _station_curtain()
    nominal = make_part("tri63", [[0, 0], [63.2, 0], [40, 30]], goal_edge=[0, 1])
    rng = np.random.default_rng(31)
    for inst in sample(nominal, 2.0, 2.0, 10, seed=31):
        for theta0 in np.arange(0.0, 360.0, 15.0) + 0.2:
            traj = simulate(
                plan,
                inst.part,
                curtain,
                theta0_deg=float(theta0),  # type: ignore[arg-type]
                diameter_error_mm=rng.uniform(-0.1, 0.1, 8).tolist(),
            )
            assert traj.final_edge == (0, 1), traj


def test_celld_plan_nominal_flag_ignores_the_tolerance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--nominal`` plans the nominal shape (fewer or equal actions than the class)."""
    path = _part_file(tmp_path, TRI)
    assert main(["plan", str(path), "--station", str(STATION), "--json", "--nominal"]) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert main(["plan", str(path), "--station", str(STATION), "--json"]) == 0
    whole = json.loads(capsys.readouterr().out)
    assert nominal["worst_case_actions"] <= whole["worst_case_actions"]


def test_celld_plan_refuses_a_symmetric_class_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A square's class holds a symmetric instance: no plan (exit 2), the reason on stderr."""
    path = _part_file(
        tmp_path,
        '[part]\nname = "sq"\nvertices = [[0, 0], [10, 0], [10, 10], [0, 10]]\n'
        "[part.tolerance]\nvertex_mm = 0.1\ncom_mm = 0.1\n",
    )
    assert main(["plan", str(path), "--station", str(STATION)]) == 2
    err = capsys.readouterr().err
    assert "symmetric" in err and err.count("\n") == 1


def test_celld_plan_rejects_a_tolerance_outside_the_model_with_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Intersecting vertex discs are bad input (exit 1), named in the message."""
    path = _part_file(tmp_path, TRI.replace("vertex_mm = 2.0", "vertex_mm = 20.0"))
    assert main(["plan", str(path), "--station", str(STATION)]) == 1
    assert "intersect" in capsys.readouterr().err
