"""The deployment router config (configs/zenohd.json5): it loads, and its TLS and access
control rules hold on a real router session on loopback.

The certificates are made by the test (a CA, the router's certificate for 127.0.0.1,
a station's ``celld-station``, a client's ``celld-client`` and a stranger's) with
``openssl`` (the ``cryptography`` package is not installed here). The router is
:func:`celld.router.router_config` over the file, as ``celld router`` with ``[router]
config_file`` opens it; the daemon's side uses configs/zenoh-station-tls.json5. Only
the certificate paths and the endpoints are replaced (free 127.0.0.1 ports).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from daemon_harness import ROOT, free_port

from celld.bus import session_config
from celld.config import ZenohConfig, load_router
from celld.router import router_config

ZENOHD = ROOT / "configs" / "zenohd.json5"
STATION_TLS = ROOT / "configs" / "zenoh-station-tls.json5"


def test_the_file_loads_as_zenoh_reads_it() -> None:
    """zenoh.Config.from_file reads it: router mode, deny by default, TLS with mTLS."""
    conf = zenoh.Config.from_file(str(ZENOHD))
    assert json.loads(conf.get_json("mode")) == "router"
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert all(k == ["celld/**"] for k in (r["key_exprs"] for r in acl["rules"]))
    tls = json.loads(conf.get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False
    zenoh.Config.from_file(str(STATION_TLS))


def test_a_cell_file_may_name_it_as_the_routers_config_file(tmp_path: Path) -> None:
    """[router] config_file = zenohd.json5 and a tls listen endpoint are accepted."""
    shutil.copy(ZENOHD, tmp_path / "zenohd.json5")
    (tmp_path / "cell.toml").write_text(
        '[router]\nlisten = ["tls/127.0.0.1:7447"]\nconfig_file = "zenohd.json5"\n')
    rf = load_router(tmp_path / "cell.toml")
    assert rf.router.listen == ("tls/127.0.0.1:7447",)
    assert rf.router.config_file == str(tmp_path / "zenohd.json5")


def _certs(d: Path) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("neither the cryptography package nor openssl is available")

    def run(*args: str) -> None:
        subprocess.run(args, check=True, capture_output=True, cwd=d, timeout=30)

    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    run("openssl", "req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=celld-test-ca")
    for name, cn, ext in (("router", "celld-router", "subjectAltName=IP:127.0.0.1"),
                          ("station", "celld-station", "basicConstraints=CA:FALSE"),
                          ("client", "celld-client", "basicConstraints=CA:FALSE"),
                          ("stranger", "stranger", "basicConstraints=CA:FALSE")):
        run("openssl", "req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr",
            "-subj", f"/CN={cn}")
        (d / f"{name}.ext").write_text(ext + "\n")
        run("openssl", "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey",
            "ca.key", "-CAcreateserial", "-out", f"{name}.pem", "-days", "1",
            "-extfile", f"{name}.ext")


class TlsCell:
    def __init__(self, d: Path) -> None:
        self.dir = d
        self.tls = f"tls/127.0.0.1:{free_port()}"
        self.tcp = f"tcp/127.0.0.1:{free_port()}"
        conf = router_config([self.tls, self.tcp], config_file=str(ZENOHD))
        for key, name in (("root_ca_certificate", "ca.pem"),
                          ("listen_certificate", "router.pem"),
                          ("listen_private_key", "router.key")):
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(d / name)))
        self.router = zenoh.open(conf)
        self.sessions: list[zenoh.Session] = []

    def tls_client(self, who: str) -> zenoh.Session:
        """A client session over TLS showing ``who``'s certificate (the daemons' file)."""
        conf = session_config(ZenohConfig(mode="client", listen=(), connect=(self.tls,)),
                              config_file=str(STATION_TLS))
        for key, name in (("root_ca_certificate", "ca.pem"),
                          ("connect_certificate", f"{who}.pem"),
                          ("connect_private_key", f"{who}.key")):
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(str(self.dir / name)))
        s = zenoh.open(conf)
        self.sessions.append(s)
        return s

    def tcp_client(self) -> zenoh.Session:
        s = zenoh.open(session_config(ZenohConfig(mode="client", listen=(),
                                                  connect=(self.tcp,))))
        self.sessions.append(s)
        return s

    def close(self) -> None:
        for s in self.sessions:
            s.close()
        self.router.close()


@pytest.fixture
def cell(tmp_path: Path) -> Iterator[TlsCell]:
    _certs(tmp_path)
    c = TlsCell(tmp_path)
    try:
        yield c
    finally:
        c.close()


def _tokens(s: zenoh.Session) -> list[str]:
    return sorted(str(r.ok.key_expr) for r in s.liveliness().get("celld/**", timeout=1)
                  if r.ok is not None)


def _answers(s: zenoh.Session, key: str) -> list[str]:
    return sorted(r.ok.payload.to_string() for r in s.get(key, timeout=1) if r.ok is not None)


def test_stations_declare_clients_only_read_strangers_get_nothing(cell: TlsCell) -> None:
    """Over TLS with the cell's CA: a celld-station session's token, queryable and
    publications reach a celld-client session; the client's own token, queryable and
    publication are dropped; a certificate of another name sees nothing; plain TCP on
    loopback reads like a client."""
    station = cell.tls_client("station")
    client = cell.tls_client("client")
    watcher = cell.tls_client("client")
    keep: list[Any] = [
        station.liveliness().declare_token("celld/c1/s1/alive"),
        station.declare_queryable("celld/c1/s1/status",
                                  lambda q: q.reply(q.key_expr, "station")),
        client.liveliness().declare_token("celld/c1/fake/alive"),
        client.declare_queryable("celld/c1/fake/status",
                                 lambda q: q.reply(q.key_expr, "impostor")),
    ]
    got: list[tuple[str, str]] = []
    keep.append(watcher.declare_subscriber(
        "celld/**", lambda s: got.append((str(s.key_expr), s.payload.to_string()))))
    time.sleep(0.5)  # declarations reach the router
    station.put("celld/c1/s1/event", "from the station")
    client.put("celld/c1/s1/event", "forged")
    deadline = time.monotonic() + 3
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # anything that was going to be forwarded has been
    assert got == [("celld/c1/s1/event", "from the station")]
    assert _tokens(watcher) == ["celld/c1/s1/alive"]
    assert _answers(watcher, "celld/c1/*/status") == ["station"]

    stranger = cell.tls_client("stranger")
    assert _tokens(stranger) == []
    assert _answers(stranger, "celld/c1/*/status") == []

    local = cell.tcp_client()
    assert _tokens(local) == ["celld/c1/s1/alive"]
    assert _answers(local, "celld/c1/s1/status") == ["station"]
    del keep
