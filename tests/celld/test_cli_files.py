"""Every ``celld`` command that takes a file refuses an unusable one with exit 1 and a
message naming it (issue 13, defect 8): a NUL byte in the path, a file nested too deep,
an integer beyond 64 bits. Never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from celld.cli import main

ROOT = Path(__file__).resolve().parents[2]
STATION = str(ROOT / "configs" / "station.toml")
PART = str(ROOT / "configs" / "parts" / "triangle.toml")
NUL = "/tmp/celld-test-a\0b.toml"

#: name -> argv, with {bad} where the unusable path goes
COMMANDS = {
    "plan-part": ["plan", "{bad}", "--station", STATION],
    "plan-station": ["plan", PART, "--station", "{bad}"],
    "analyze-part": ["analyze", "{bad}", "--station", STATION, "--no-plots", "--no-plan"],
    "analyze-station": ["analyze", PART, "--station", "{bad}", "--no-plots", "--no-plan"],
    "pose-part": ["transfer", "pose", "{bad}", "--start", "0,0,0", "--goal", "10,10,0"],
    "1joc-part": ["transfer", "1joc", "{bad}", "--station", STATION, "--start", "0,1,1",
                  "--goal", "1,2,1"],
    "1joc-station": ["transfer", "1joc", PART, "--station", "{bad}", "--start", "0,1,1",
                     "--goal", "1,2,1"],
    "twin-part": ["twin", "{bad}", "--station", STATION],
    "twin-station": ["twin", PART, "--station", "{bad}"],
    "run-config": ["run", "--config", "{bad}"],
}


def _hostile(tmp_path: Path, kind: str) -> str:
    if kind == "nul":
        return NUL
    p = tmp_path / f"{kind}.toml"
    if kind == "deep":
        p.write_text("[sensor]\nx = " + "[" * 600 + "]" * 600 + "\n")
    else:  # a 5000-digit integer, beyond Python's int-str limit
        p.write_text("[part]\nname = 1" + "0" * 5000 + "\n")
    return str(p)


@pytest.mark.parametrize("kind", ["nul", "deep", "digits"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_unusable_file_exits_1_naming_it(tmp_path: Path, capsys, command: str,  # type: ignore[no-untyped-def]
                                         kind: str) -> None:
    """The file's path (NUL shown as \\x00) leads the one-line message, exit 1."""
    bad = _hostile(tmp_path, kind)
    rc = main([a.replace("{bad}", bad) for a in COMMANDS[command]])
    err = capsys.readouterr().err
    assert rc == 1, err
    assert err.count("\n") == 1, err
    assert repr(bad)[1:-1] in err


@pytest.mark.parametrize(
    "argv",
    [
        ["analyze", PART, "--station", STATION, "--no-plan", "--out", "/tmp/x\0y"],
        ["transfer", "pose", PART, "--start", "0,0,0", "--goal", "100,50,90", "--plot",
         "/tmp/x\0y.png"],
        ["transfer", "1joc", PART, "--station", STATION, "--start", "0,1,1", "--goal", "1,2,1",
         "--plot", "/tmp/x\0y.png"],
        ["twin", PART, "--station", STATION, "--plan", "/tmp/x\0y.json"],
    ],
    ids=["analyze-out", "pose-plot", "1joc-plot", "twin-plan"],
)
def test_unusable_output_or_plan_path_exits_1(capsys, argv: list[str]) -> None:  # type: ignore[no-untyped-def]
    """--out, --plot and --plan paths open() cannot use: exit 1 naming the option's path."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 1, err
    assert "x\\x00y" in err


def test_twin_plan_nested_too_deep(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """A --plan JSON nested deeper than the parser's recursion: exit 1 naming the file."""
    plan = tmp_path / "deep.json"
    plan.write_text("[" * 100_000 + "]" * 100_000)
    rc = main(["twin", PART, "--station", STATION, "--plan", str(plan)])
    err = capsys.readouterr().err
    assert rc == 1 and str(plan) in err


@pytest.mark.parametrize("argv", [["plan"], ["twin", "--no-rrd"], ["design", "station"]],
                         ids=["plan", "twin", "design"])
def test_two_part_files_naming_one_part_exit_1_naming_the_first(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    """plan, twin and design refuse a library whose part files name one part twice
    (plans name parts): exit 1, the first such file and its [part].name in the one
    message they share."""
    copy = tmp_path / "copy.toml"
    copy.write_text(Path(PART).read_text())
    assert main([*argv, PART, str(copy), "--station", STATION]) == 1
    assert capsys.readouterr().err == (
        f"celld {argv[0]}: {PART}: [part].name 'triangle' is used by more than one part "
        "file; part names must be unique\n")
