"""celld twin: the station file, [twin] included, is validated by celld.config."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celld.cli import main as celld_main

STATION = """[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 48

[fence]
length_mm = 250.0

[twin]
tilt_deg = 40.0
{extra}
"""
PART = '[part]\nname = "tri"\nvertices = [[0, 0], [50, 0], [0, 30]]\n'


@pytest.mark.parametrize(("extra", "key", "word"), [
    ("thickness = 3.0", "[twin].thickness", "unknown key"),
    ("supports = 2.5", "[twin].supports", "expected an integer"),
    ("stop_height_mm = -1.0", "[twin].stop_height_mm", "> 0"),
])
def test_bad_twin_key_exits_1_naming_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: str, key: str, word: str
) -> None:
    """A bad [twin] key exits 1 with the station file given, the key and the reason."""
    station = tmp_path / "station.toml"
    station.write_text(STATION.format(extra=extra))
    part = tmp_path / "tri.toml"
    part.write_text(PART)
    rc = celld_main(["twin", str(part), "--station", str(station), "--trials", "1"])
    err = capsys.readouterr().err
    assert rc == 1
    assert str(station) in err and key in err and word in err, err


LIBRARY_STATION = """[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 48
noise_mm = 0.2

[fence]
length_mm = 250.0
"""
SLIVER = ('[part]\nname = "sliver"\nvertices = [[0, 0], [100, 0], [90, 10]]\n'
          'goal_edge = [1, 2]\n')


def _library(tmp_path: Path) -> tuple[Path, Path, Path]:
    station = tmp_path / "station.toml"
    station.write_text(LIBRARY_STATION)
    tri = tmp_path / "tri.toml"
    tri.write_text(PART)
    sliver = tmp_path / "sliver.toml"
    sliver.write_text(SLIVER)
    return station, tri, sliver


@pytest.mark.twin
def test_library_run_reports_each_part_type_and_a_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Several parts: each is tried, a part without a plan is reported (exit 2) while
    the others still run, and --json gives the celld.twin-library/1 document with a
    per-part celld.twin/1 and the summary (rate, failure kinds, cycle time)."""
    pytest.importorskip("mujoco")
    station, tri, sliver = _library(tmp_path)
    rc = celld_main(["twin", str(tri), str(sliver), "--station", str(station), "--trials", "1",
                     "--no-rrd", "--min-success", "0", "--json"])
    cap = capsys.readouterr()
    assert rc == 2, cap.err
    doc = json.loads(cap.out)
    assert doc["format"] == "celld.twin-library/1" and doc["min_success"] == 0.0
    tri_doc, sliver_doc = doc["parts"]
    assert tri_doc["format"] == "celld.twin/1" and tri_doc["part"] == "tri"
    assert tri_doc["trials"] == 1 and tri_doc["success_rate"] in (0.0, 1.0)
    assert sliver_doc["plan"] is None and "not a stable edge" in sliver_doc["no_plan_reason"]
    s = doc["summary"]
    assert s["part_types"] == 2 and s["trials"] == 1 and s["no_plan"] == ["sliver"]
    assert s["succeeded"] == tri_doc["succeeded"] and s["below"] == []
    assert sum(s["failures"].values()) == 1 - s["succeeded"]
    assert (s["cycle_s"] is None) == (s["succeeded"] == 0)
    assert "sliver: no plan" in cap.err


@pytest.mark.twin
def test_library_text_table_and_min_success_exit_code(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Text output ends with the per-part-type table; a rate below --min-success exits
    3, at or above it 0 (one trial: the rate is 0 or 1, so 0.0 always passes)."""
    pytest.importorskip("mujoco")
    station, tri, _ = _library(tmp_path)
    copy = tmp_path / "tri2.toml"
    copy.write_text(PART.replace('"tri"', '"tri2"'))
    rc = celld_main(["twin", str(tri), str(copy), "--station", str(station), "--trials", "1",
                     "--no-rrd", "--min-success", "0"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "library: 2 part type(s)" in out and "overall" in out and "mean cycle" in out
    assert out.count("part tri:") == 1 and out.count("part tri2:") == 1


@pytest.mark.parametrize(("extra", "word"), [
    (["--min-success", "1.5"], "--min-success"),
    (["--plan", "p.json"], "--plan runs one plan"),
    (["--rrd", "x.rrd"], "--rrd names one file"),
])
def test_library_bad_options_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    extra: list[str], word: str) -> None:
    """A threshold outside [0, 1], or --plan / --rrd with several parts, exit 1."""
    station, tri, sliver = _library(tmp_path)
    rc = celld_main(["twin", str(tri), str(sliver), "--station", str(station), *extra])
    assert rc == 1
    assert word in capsys.readouterr().err
