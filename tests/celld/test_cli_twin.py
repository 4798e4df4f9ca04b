"""celld twin: the station file, [twin] included, is validated by celld.config."""

from __future__ import annotations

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
