"""The daemon fits configs/celld.service's sandbox (issue 13 #12).

This machine has no running systemd, so the unit itself cannot be started here; instead
the real daemon (simulated station, emulated CAN drive and curtain pty) is checked
against what the sandbox allows: no writable-and-executable memory
(``MemoryDenyWriteExecute=yes``), sockets of the allowed families only
(``RestrictAddressFamilies``), IP on loopback only (``IPAddressAllow=localhost``) and
device nodes in ``DeviceAllow`` only.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from daemon_harness import DaemonProcess

from tests.e2e.test_daemon import start, wait_ready

#: /proc/net tables -> the address family the unit must allow for them.
_TABLES = {"unix": "AF_UNIX", "tcp": "AF_INET", "udp": "AF_INET", "tcp6": "AF_INET6",
           "udp6": "AF_INET6", "raw": "AF_INET", "raw6": "AF_INET6", "netlink": "AF_NETLINK",
           "packet": "AF_PACKET", "can": "AF_CAN"}

#: Loopback as /proc/net/tcp{,6} spells it (127.0.0.1, ::1, ::ffff:127.0.0.1).
_LOOPBACK = ("0100007F", "00000000000000000000000001000000", "0000000000000000FFFF00000100007F")

UNIT = Path(__file__).resolve().parents[2] / "configs" / "celld.service"


@pytest.fixture
def running(tmp_path: Path) -> Iterator[DaemonProcess]:
    d = start(tmp_path)
    try:
        wait_ready(d, subscribe=False)
        time.sleep(2.0)  # a few cycles: the station moves, the curtain streams
        yield d
    finally:
        d.close()


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            m = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(f"/proc/{pid}/fd/{fd}"))
        except OSError:
            continue
        if m:
            out.add(m[1])
    return out


def test_daemon_needs_only_what_the_unit_allows(running: DaemonProcess) -> None:
    """No W+X mappings; sockets of allowed families; IP on loopback; allowed devices."""
    pid = running.proc.pid
    unit = UNIT.read_text()
    maps = Path(f"/proc/{pid}/maps").read_text().splitlines()
    assert [m for m in maps if re.search(r"\srwx[ps]\s", m)] == []

    allowed = set(re.search(r"^RestrictAddressFamilies=(.*)$", unit, re.M)[1].split())  # type: ignore[index]
    inodes = _socket_inodes(pid)
    found: dict[str, list[str]] = {}
    for table, family in _TABLES.items():
        try:
            rows = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            if any(re.search(rf"\b{ino}\b", row) for ino in inodes):
                found.setdefault(family, []).append(row)
    assert found, "the daemon has no sockets at all?"
    assert set(found) <= allowed, found
    for family in ("AF_INET", "AF_INET6"):
        for row in found.get(family, []):
            local, remote = (a.split(":")[0] for a in row.split()[1:3])
            assert local in _LOOPBACK, row  # bound to loopback, never every interface
            assert remote in _LOOPBACK or set(remote) == {"0"}, row  # or listening

    devices = {os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")}
    devices = {d for d in devices if d.startswith("/dev/")}
    for dev in devices:
        assert (dev in ("/dev/null", "/dev/zero", "/dev/urandom", "/dev/random", "/dev/ptmx")
                or re.fullmatch(r"/dev/pts/\d+|/dev/tty(USB|ACM)\d+", dev)), dev
