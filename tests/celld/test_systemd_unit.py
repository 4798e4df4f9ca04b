"""configs/celld.service is hardened (issue 13 #12): systemd-analyze rates it 2.5 or lower.

Runs wherever ``systemd-analyze`` is installed (skipped elsewhere); offline, nothing is
started. The drop-in that opens a multi-machine cell's router address keeps the rating.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "configs" / "celld.service"
DROPIN_DIR = ROOT / "configs" / "celld.service.d"

#: The exposure the unit may have at most (systemd-analyze's 0..10 scale).
MAX_EXPOSURE = 2.5

pytestmark = pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                                reason="systemd-analyze is not installed")


def _exposure(unit: str, *extra: str) -> tuple[float, str]:
    out = subprocess.run(["systemd-analyze", "security", "--offline=yes", *extra, unit],
                         capture_output=True, text=True, timeout=60, check=False)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", out.stdout)
    assert m is not None, out.stdout + out.stderr
    problems = [line for line in out.stderr.splitlines()
                if re.search(r"[Uu]nknown|[Ff]ailed to parse|[Ii]nvalid|ignoring", line)]
    assert problems == [], "\n".join(problems)
    return float(m[1]), out.stdout


def test_unit_exposure_is_low() -> None:
    """The shipped unit rates at most MAX_EXPOSURE, and every directive parses."""
    level, report = _exposure(str(UNIT))
    assert level <= MAX_EXPOSURE, report


def test_unit_keeps_what_celld_needs() -> None:
    """Loopback only by default; CAN, netlink, UNIX sockets, serial and CAN devices allowed."""
    text = UNIT.read_text()
    for line in ("IPAddressDeny=any", "IPAddressAllow=localhost", "UMask=0077",
                 "SystemCallFilter=@system-service", "DevicePolicy=closed",
                 "NotifyAccess=main", "Type=notify", "StateDirectory=celld"):
        assert re.search(rf"^{re.escape(line)}\s*$", text, re.M), line
    families = re.search(r"^RestrictAddressFamilies=(.*)$", text, re.M)
    assert families is not None
    assert set(families[1].split()) == {"AF_UNIX", "AF_INET", "AF_INET6", "AF_CAN",
                                        "AF_NETLINK"}
    devices = re.findall(r"^DeviceAllow=(\S+)", text, re.M)
    assert {"char-ttyUSB", "char-ttyACM", "/dev/ptmx"} <= set(devices)
    assert re.search(r"^MemoryMax=\d+[KMG]\s*$", text, re.M)


def test_router_dropin_keeps_exposure_low(tmp_path: Path) -> None:
    """With the documented cell-router drop-in, the unit still rates at most MAX_EXPOSURE."""
    dropins = sorted(DROPIN_DIR.glob("*.conf"))
    assert dropins, "configs/celld.service.d/*.conf is missing"
    system = tmp_path / "etc" / "systemd" / "system"
    (system / "celld.service.d").mkdir(parents=True)
    shutil.copy(UNIT, system / "celld.service")
    for d in dropins:
        shutil.copy(d, system / "celld.service.d" / d.name)
        assert re.search(r"^IPAddressAllow=\S+", d.read_text(), re.M), d
    level, report = _exposure("celld.service", f"--root={tmp_path}")
    assert "allow list with non-localhost entries" in report  # the drop-in was read
    assert level <= MAX_EXPOSURE, report


# --- the cell router's unit (issue 12) ----------------------------------------------

ROUTER_UNIT = ROOT / "configs" / "celld-router.service"


def test_router_unit_exposure_is_low_and_loopback_only() -> None:
    """celld-router.service rates at most MAX_EXPOSURE, every directive parses, it is a
    notify service running `celld router`, IP to loopback only as shipped."""
    level, report = _exposure(str(ROUTER_UNIT))
    assert level <= MAX_EXPOSURE, report
    text = ROUTER_UNIT.read_text()
    for line in ("Type=notify", "NotifyAccess=main", "IPAddressDeny=any",
                 "IPAddressAllow=localhost", "Restart=on-failure"):
        assert re.search(rf"^{re.escape(line)}\s*$", text, re.M), line
    exec_start = re.search(r"^ExecStart=(.*)$", text, re.M)
    assert exec_start is not None and " router --config " in exec_start[1]
