"""celld router: its arguments and [router] table, and the process's life cycle
(READY=1, a client reaches it, SIGTERM exits 0 with STOPPING=1)."""

from __future__ import annotations

import socket
import textwrap
from pathlib import Path

import pytest
from daemon_harness import DaemonProcess, free_port

from celld.cli import main
from celld.config import ConfigError, load_cell, load_router
from tests.celld.conftest import write_station


def _file(tmp: Path, text: str) -> Path:
    p = tmp / "cell.toml"
    p.write_text(textwrap.dedent(text))
    return p


def test_router_table_is_read_with_allow_listen_and_no_stations(tmp_path: Path) -> None:
    """A router machine's file: [router] and [zenoh] allow_listen, no [cell] at all."""
    rf = load_router(_file(tmp_path, """
        [router]
        listen = ["tcp/127.0.0.1:7500", "tcp/10.20.0.1:7447"]
        [zenoh]
        allow_listen = ["10.20.0.1"]
        [log]
        level = "debug"
    """))
    assert rf.router.listen == ("tcp/127.0.0.1:7500", "tcp/10.20.0.1:7447")
    assert rf.allow_listen == ("10.20.0.1",) and rf.log.level == "debug"
    assert load_router(_file(tmp_path, "")).router.listen == ("tcp/127.0.0.1:7447",)


@pytest.mark.parametrize(("text", "key", "words"), [
    ('[router]\nlisten = ["tcp/10.20.0.1:7447"]\n', "[router].listen", "allow_listen"),
    ('[router]\nlisten = ["tcp/0.0.0.0:7447"]\n', "[router].listen", "every interface"),
    ('[router]\nlisten = []\n', "[router].listen", "at least one"),
    ('[router]\nconfig_file = "nope.json5"\n', "[router].config_file", "existing file"),
    ('[router]\nlisen = ["tcp/127.0.0.1:1"]\n', "[router]", "lisen"),
    ('[routr]\n', None, "routr"),
])
def test_bad_router_tables_name_the_file_and_the_key(tmp_path: Path, text: str,
                                                     key: str | None, words: str) -> None:
    """Each mistake is a ConfigError naming the file, the key and what was expected."""
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_router(path)
    assert err.value.path == str(path)
    if key is not None:
        assert err.value.key is not None and err.value.key.startswith(key), err.value
    assert words in str(err.value)


def test_celld_run_validates_the_router_table_of_its_cell_file(tmp_path: Path) -> None:
    """The daemon's loader checks [router] too (one file for the cell and its router)."""
    write_station(tmp_path, name="st")
    path = _file(tmp_path, """
        [cell]
        name = "c1"
        stations = ["st.toml"]
        [router]
        listen = ["tcp/0.0.0.0:7447"]
    """)
    with pytest.raises(ConfigError) as err:
        load_cell(path)
    assert err.value.key == "[router].listen", err.value
    path.write_text(path.read_text().replace("0.0.0.0", "127.0.0.1"))
    assert load_cell(path).router.listen == ("tcp/127.0.0.1:7447",)


def test_cli_refuses_bad_listen_and_bad_config(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """--listen on every interface and a bad file exit 1 with one line naming them."""
    assert main(["router", "--listen", "tcp/0.0.0.0:7447"]) == 1
    assert "--listen" in capsys.readouterr().err
    path = _file(tmp_path, '[router]\nlisten = ["tcp/0.0.0.0:7447"]\n')
    assert main(["router", "--config", str(path)]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and "[router].listen" in err


def test_a_port_in_use_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    """Another socket on the port: the session cannot open, exit 1 with the reason."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["router", "--listen", f"tcp/127.0.0.1:{port}"]) == 1
    assert "cannot open the Zenoh session" in capsys.readouterr().err


def test_router_process_ready_serves_and_stops_on_sigterm(tmp_path: Path) -> None:
    """READY=1 and a `router ready` log line naming the endpoint; a client session
    reaches it; SIGTERM: STOPPING=1 and exit 0."""
    d = DaemonProcess(tmp_path, ["router"], port=free_port(), notify=True)
    try:
        d.wait_notify("READY=1", 20)
        assert '"router ready"' in d.log() and d.endpoint in d.log()
        d.connect()
        token = d.session.liveliness().declare_token("celld/c1/s9/alive")
        assert d.wait_for(lambda: '"station alive"' in d.log(), 5), d.log_tail()
        token.undeclare()
        assert d.wait_for(lambda: '"station gone"' in d.log(), 5), d.log_tail()
        d.session.close()
        d.session = None
        code, _ = d.terminate()
        assert code == 0, d.log_tail()
        d.wait_notify("STOPPING=1", 2)
    finally:
        d.close()


def test_run_connect_overrides_and_a_client_needs_an_endpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """celld run: mode = "client" without connect is refused naming [zenoh].connect
    (and --connect); a malformed --connect is refused before anything starts."""
    write_station(tmp_path, name="st")
    path = _file(tmp_path, """
        [cell]
        name = "c1"
        state_dir = "state"
        stations = ["st.toml"]
        [zenoh]
        mode = "client"
        listen = []
    """)
    assert main(["run", "--config", str(path)]) == 1
    err = capsys.readouterr().err
    assert "[zenoh].connect" in err and "--connect" in err
    assert main(["run", "--config", str(path), "--connect", "nowhere"]) == 1
    assert "--connect" in capsys.readouterr().err
