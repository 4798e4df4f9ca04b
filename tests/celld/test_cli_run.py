"""celld run / celld ctl argument handling (no daemon needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from celld.cli import main


def test_run_bad_config_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A missing cell file is exit 1 with the file named."""
    missing = tmp_path / "nope.toml"
    assert main(["run", "--config", str(missing)]) == 1
    err = capsys.readouterr().err
    assert str(missing) in err and "no such file" in err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--time-scale", "0"], "--time-scale"),
        (["--time-scale", "nan"], "--time-scale"),
        (["--listen", "127.0.0.1:7447"], "--listen"),
    ],
)
def test_run_bad_arguments(args: list[str], words: str,
                           capsys: pytest.CaptureFixture[str]) -> None:
    """Bad --time-scale and --listen values are refused before anything starts."""
    assert main(["run", *args]) == 1
    assert words in capsys.readouterr().err


def test_ctl_bad_endpoint(capsys: pytest.CaptureFixture[str]) -> None:
    """celld ctl refuses an endpoint without a protocol."""
    assert main(["ctl", "--connect", "localhost", "status"]) == 1
    assert "--connect" in capsys.readouterr().err
