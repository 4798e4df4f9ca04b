"""celld.statedir: one owner per state directory (issue 13 #6)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from celld.statedir import LOCK_NAME, StateDirBusy, lock_state_dir


def test_second_lock_is_refused_naming_directory_and_pid(tmp_path: Path) -> None:
    """While one lock is held, another (even in this process) fails, naming dir and pid."""
    d = tmp_path / "state" / "deep"
    with lock_state_dir(d) as held:
        assert held.held and (d / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        with pytest.raises(StateDirBusy) as info:
            lock_state_dir(d)
        assert str(d) in str(info.value) and f"pid {os.getpid()}" in str(info.value)
        assert isinstance(info.value, OSError)
    assert not held.held
    lock_state_dir(d).release()  # free again once released


def test_lock_of_a_killed_process_is_free(tmp_path: Path) -> None:
    """A holder killed with SIGKILL leaves its pid in the file but no lock."""
    code = ("import sys, time; from celld.statedir import lock_state_dir; "
            f"lock_state_dir({str(tmp_path)!r}); print('held', flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(Path(__file__).parents[2])))
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "held\n"
        with pytest.raises(StateDirBusy, match=f"pid {proc.pid}"):
            lock_state_dir(tmp_path)
    finally:
        proc.kill()
        proc.communicate()
    with lock_state_dir(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"


def test_lock_file_is_private(tmp_path: Path) -> None:
    """The lock file is created 0600 (the pid is nobody else's business)."""
    with lock_state_dir(tmp_path):
        assert (tmp_path / LOCK_NAME).stat().st_mode & 0o077 == 0
