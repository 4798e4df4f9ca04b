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
        (["--listen", "tcp/0.0.0.0:7447"], "every interface"),
        (["--listen", "tcp/[::]:7447"], "every interface"),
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


@pytest.mark.parametrize("endpoint", ["tcp/0.0.0.0:7447", "udp/[::]:7447", "tcp/:7447"])
def test_cell_file_refuses_wildcard_listen_endpoints(tmp_path: Path, endpoint: str) -> None:
    """A cell file may not listen on every interface; the error names file and key."""
    from celld.config import ConfigError, load_cell
    from tests.celld.conftest import write_station

    st = write_station(tmp_path)
    (tmp_path / "cell.toml").write_text(
        f'[cell]\nname = "c1"\nstations = ["{st.name}"]\n[zenoh]\nlisten = ["{endpoint}"]\n'
    )
    with pytest.raises(ConfigError, match=r"\[zenoh\]\.listen.*every interface") as info:
        load_cell(tmp_path / "cell.toml")
    assert "cell.toml" in str(info.value)


def test_explicit_addresses_are_accepted() -> None:
    """Loopback and a named interface address are fine to listen on."""
    from celld.config import endpoint_problem

    assert endpoint_problem("tcp/127.0.0.1:7447", listen=True) is None
    assert endpoint_problem("tcp/10.1.2.3:7447", listen=True) is None
    assert endpoint_problem("tcp/0.0.0.0:7447", listen=False) is None  # connect: not a bind
