"""Two daemons on one state directory: the second refuses to start (issue 13 #6).

Real processes (``python -m celld run``) on a simulated station, each on its own free
127.0.0.1 port, sharing the cell file's state directory.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from daemon_harness import ROOT, DaemonProcess, free_port

from tests.e2e.test_daemon import start, wait_ready


def _second(cell: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "celld", "run", "--config", str(cell), "--time-scale", "40",
         "--listen", f"tcp/127.0.0.1:{free_port()}", *extra],
        cwd=ROOT, env={k: v for k, v in os.environ.items() if k != "NOTIFY_SOCKET"},
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )


def _alive(d: DaemonProcess) -> bool:
    """The daemon runs and its station's liveliness token is up (answered by Zenoh itself,
    so not delayed while start-up planning keeps the daemon's loop busy)."""
    tokens = [str(r.ok.key_expr) for r in d.session.liveliness().get("celld/c1/*/alive",
                                                                       timeout=3)
              if r.ok is not None]
    return d.proc.poll() is None and tokens == ["celld/c1/s1/alive"]


def test_second_daemon_on_the_same_state_dir_refuses(tmp_path: Path) -> None:
    """The second daemon exits 1 naming the directory and the first one's pid; the first
    keeps running, and once it has stopped the directory is free again."""
    first = start(tmp_path)
    try:
        wait_ready(first, subscribe=False)
        state = tmp_path / "state"
        second = _second(tmp_path / "cell.toml")
        try:
            _, err = second.communicate(timeout=30)
        finally:
            if second.poll() is None:
                second.kill()
                second.wait()
        assert second.returncode == 1, err
        assert str(state) in err and f"pid {first.proc.pid}" in err, err
        assert (state / "celld.lock").read_text().strip() == str(first.proc.pid)
        assert _alive(first), first.log()
        code, _ = first.terminate(timeout=30)  # start-up planning may delay the signal
        assert code == 0, first.log()
    finally:
        first.close()
    # The lock file stays, its holder is gone: a new daemon starts.
    (tmp_path / "notify.sock").unlink()
    again = start(tmp_path)
    try:
        wait_ready(again, subscribe=False)
        assert (tmp_path / "state" / "celld.lock").read_text().strip() == str(again.proc.pid)
        assert again.terminate(timeout=30)[0] == 0, again.log()
    finally:
        again.close()


@pytest.mark.parametrize("how", ["--state-dir"])
def test_state_dir_override_is_locked_too(tmp_path: Path, how: str) -> None:
    """--state-dir pointing at a running daemon's directory is refused the same way."""
    first = start(tmp_path)
    try:
        wait_ready(first, subscribe=False)
        other = tmp_path / "other"
        other.mkdir()
        (other / "cell.toml").write_text((tmp_path / "cell.toml").read_text().replace(
            'state_dir = "state"', 'state_dir = "elsewhere"'))
        for f in tmp_path.rglob("*.toml"):
            if f != (tmp_path / "cell.toml") and tmp_path / "other" not in f.parents:
                dest = other / f.relative_to(tmp_path)
                dest.parent.mkdir(parents=True, exist_ok=True)
                dest.write_text(f.read_text())
        second = _second(other / "cell.toml", how, str(tmp_path / "state"))
        _, err = second.communicate(timeout=30)
        assert second.returncode == 1 and f"pid {first.proc.pid}" in err, err
    finally:
        first.close()
