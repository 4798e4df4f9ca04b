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
    """Loopback, and a named interface address the cell file allows, are fine to listen on."""
    from celld.endpoints import endpoint_problem

    assert endpoint_problem("tcp/127.0.0.1:7447", listen=True) is None
    assert endpoint_problem("tcp/10.1.2.3:7447", listen=True, allow=("10.1.2.3",)) is None
    assert endpoint_problem("tcp/0.0.0.0:7447", listen=False) is None  # connect: not a bind


EVERY_INTERFACE = [
    "tcp/0.0.0.0:7447", "tcp/0:7447", "tcp/0x0:7447", "tcp/00.0.0.0:7447", "tcp/0.0:7447",
    "tcp/000:7447", "tcp/0x00000000:7447", "tcp/0.0.0:7447", "tcp/[::]:7447",
    "tcp/[0::0]:7447", "tcp/[0:0:0:0:0:0:0:0]:7447", "tcp/[::ffff:0.0.0.0]:7447",
    "tcp/[::ffff:0:0]:7447", "tcp/[::0.0.0.0]:7447", "TCP/0.0.0.0:7447", "Tcp/[::]:7447",
    "udp/0:7447", "UDP/[::]:7447", "tls/0x0:7447", "quic/[::]:7447", "ws/0:7447",
    "tcp/:7447", "tcp/*:7447", "tcp/0.0.0.0:7447#iface=lo", "tcp/0:7447?prio=1",
]


@pytest.mark.parametrize("endpoint", EVERY_INTERFACE)
def test_every_spelling_of_every_interface_is_refused(endpoint: str) -> None:
    """The unspecified address is refused however it is written, even when "allowed"."""
    from celld.endpoints import endpoint_problem

    problem = endpoint_problem(endpoint, listen=True, allow=("0.0.0.0", "::"))
    assert problem is not None and "every interface" in problem


@pytest.mark.parametrize(("endpoint", "words"), [
    ("tcp/10.1.2.3:7447", "not a loopback address"),
    ("tcp/[fd00::5]:7447", "not a loopback address"),
    ("tcp/[::ffff:10.1.2.3]:7447", "not a loopback address"),
    ("udp/224.0.0.224:7447", "not a loopback address"),
    ("tcp/127.1:7447", "non-standard spelling of 127.0.0.1"),
    ("tcp/0x7f.0.0.1:7447", "non-standard spelling of 127.0.0.1"),
    ("tcp/017700000001:7447", "non-standard spelling of 127.0.0.1"),
    ("tcp/2130706433:7447", "non-standard spelling of 127.0.0.1"),
    ("tcp/127.000.000.001:7447", "non-standard spelling of 127.0.0.1"),
    ("tcp/10.66051:7447", "non-standard spelling of 10.1.2.3"),
    ("tcp/cell-router.example:7447", "not the host name"),
    ("tcp/my-host:7447", "not the host name"),
    ("tcp/[localhost]:7447", "not the host name"),
    ("tcp/127.0.0.1 :7447", "white space"),
    ("tcp/::1:7447", "brackets"),
    ("tcp/127.0.0.1", "HOST:PORT"),
    ("tcp/127.0.0.1:99999", "port number"),
    ("tcp/127.0.0.1:-1", "port number"),
    ("serial//dev/ttyUSB0", "listens on"),
    ("TCP/127.0.0.1:7447", "lower case"),
    ("Tcp/localhost:7447", "lower case"),
    ("vsock/VMADDR_CID_ANY:7447", "listens on"),
])
def test_non_loopback_listen_endpoints_are_refused(endpoint: str, words: str) -> None:
    """Non-loopback addresses, odd spellings, host names and non-IP protocols: refused."""
    from celld.endpoints import endpoint_problem

    problem = endpoint_problem(endpoint, listen=True)
    assert problem is not None and words in problem, problem


@pytest.mark.parametrize(("endpoint", "allow"), [
    ("tcp/127.0.0.1:7447", ()), ("tcp/127.0.0.2:7447", ()), ("tcp/[::1]:7447", ()),
    ("tcp/localhost:7447", ()), ("tcp/LocalHost:7447", ()),
    ("tcp/[::ffff:127.0.0.1]:7447", ()), ("tcp/[0:0:0:0:0:0:0:1]:7447", ()),
    ("udp/127.0.0.1:7447", ()), ("unixsock-stream//run/celld/zenoh.sock", ()),
    ("tcp/10.1.2.3:7447", ("10.1.2.3",)), ("tcp/[fd00::5]:7447", ("fd00::5",)),
    ("tcp/[::ffff:10.1.2.3]:7447", ("10.1.2.3",)), ("tcp/127.0.0.1:0", ()),
])
def test_loopback_and_allowed_listen_endpoints_are_accepted(endpoint: str,
                                                            allow: tuple[str, ...]) -> None:
    """Loopback in its standard spellings, and addresses the cell file allows, are fine."""
    from celld.endpoints import endpoint_problem

    assert endpoint_problem(endpoint, listen=True, allow=allow) is None


@pytest.mark.parametrize(("address", "ok"), [
    ("10.1.2.3", True), ("fd00::5", True), ("0.0.0.0", False), ("::", False),
    ("::ffff:0.0.0.0", False), ("0", False), ("eth0", False), ("224.0.0.1", False), (7, False),
])
def test_allow_listen_entries_are_interface_addresses(address: object, ok: bool) -> None:
    """allow_listen lists named interface addresses: never every interface, never a name."""
    from celld.endpoints import allow_problem

    assert (allow_problem(address) is None) is ok


@pytest.mark.parametrize("endpoint", [*EVERY_INTERFACE[:17], "tcp/10.1.2.3:7447",
                                      "tcp/127.1:7447", "tcp/some-host:7447"])
def test_run_refuses_every_interface_before_starting(
        endpoint: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """celld run --listen refuses each such endpoint with exit 1; no daemon starts."""
    import celld.daemon

    class NoDaemon:
        def __init__(self, *args: object, **kwargs: object) -> None:
            raise AssertionError(f"the daemon would start listening on {endpoint}")

    monkeypatch.setattr(celld.daemon, "Daemon", NoDaemon)
    assert main(["run", "--listen", endpoint]) == 1
    err = capsys.readouterr().err
    assert "--listen" in err and endpoint in err


@pytest.mark.parametrize("endpoint", ["localhost", "tcp/", "/127.0.0.1:7447"])
def test_ctl_connect_endpoints_are_checked_by_the_one_check(
        endpoint: str, capsys: pytest.CaptureFixture[str]) -> None:
    """celld ctl --connect is refused with the same words as celld.endpoints gives."""
    from celld.endpoints import endpoint_problem

    problem = endpoint_problem(endpoint, listen=False)
    assert problem is not None
    assert main(["ctl", "--connect", endpoint, "status"]) == 1
    assert f"--connect: {problem}" in capsys.readouterr().err


@pytest.mark.parametrize(("url", "ok"), [
    ("rerun+http://127.0.0.1:9876/proxy", True), ("rerun+http://localhost:9876/proxy", True),
    ("rerun+http://[::1]:9876/proxy", True),
    ("rerun+http://127.0.0.1:9876@elsewhere.example/proxy", False),
    ("rerun+http://user@127.0.0.1:9876/proxy", False),
    ("rerun+http://10.0.0.5:9876/proxy", False), ("rerun+http://0:9876/proxy", False),
    ("rerun+http://127.1:9876/proxy", False), ("rerun+http://127.0.0.1/proxy", False),
    ("http://127.0.0.1:9876/proxy", False), ("rerun+http://127.0.0.1:99999/proxy", False),
    ("rerun+http://[::ffff:127.0.0.1]:9876/proxy", True), (None, False),
])
def test_viewer_url_must_be_loopback_by_its_parsed_host(url: object, ok: bool) -> None:
    """A Rerun viewer URL is judged by its parsed host, not a prefix (userinfo tricks)."""
    from celld.endpoints import viewer_url_problem

    assert (viewer_url_problem(url) is None) is ok, viewer_url_problem(url)


@pytest.mark.parametrize(
    ("targets", "words"),
    [
        (["rerun+http://10.0.0.5:9876/proxy"], "loopback"),
        (["rerun+http://127.0.0.1:9876@elsewhere.example/proxy"], "loopback"),
        (["http://127.0.0.1:9876/proxy"], "loopback"),
        (["cell.txt"], "expected a recording FILE.rrd"),
        (["127.0.0.1:9876"], "expected a recording FILE.rrd"),
        (["/no/such/folder/cell.rrd"], "/no/such/folder does not exist"),
        (["a.rrd", "b.rrd"], "one recording file at most"),
        (["rerun+http://127.0.0.1:1/proxy", "rerun+http://127.0.0.1:2/proxy"],
         "one viewer address at most"),
    ],
)
def test_run_bad_rerun_targets(targets: list[str], words: str,
                               capsys: pytest.CaptureFixture[str]) -> None:
    """celld run --rerun refuses a viewer off loopback, a target that is neither FILE.rrd
    nor a viewer address, a folder that does not exist, and two targets of one kind,
    before anything starts (exit 1, the option named)."""
    args = ["run"] + [x for t in targets for x in ("--rerun", t)]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "--rerun" in err and words in err, err


def test_rerun_targets_stand_for_the_rerun_table(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """A file (made absolute against the working directory) and a viewer address
    together make one [rerun] table."""
    from celld.config import rerun_targets

    monkeypatch.chdir(tmp_path)
    cfg = rerun_targets(["out.rrd", "rerun+http://localhost:9876/proxy"])
    assert cfg.file == str(tmp_path / "out.rrd")
    assert cfg.connect == "rerun+http://localhost:9876/proxy" and cfg.enabled


def test_run_bad_log_format(capsys: pytest.CaptureFixture[str]) -> None:
    """--log-format takes auto, json or console only."""
    with pytest.raises(SystemExit):
        main(["run", "--log-format", "xml"])
    assert "--log-format" in capsys.readouterr().err
