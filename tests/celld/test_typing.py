"""celld's CLI entry module type-checks cleanly (no stale ``type: ignore``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_cli_entry_module_is_mypy_clean(tmp_path: Path) -> None:
    """mypy (project settings: warn_unused_ignores) reports nothing in celld/cli/__init__.py."""
    pytest.importorskip("mypy")
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache"),
         "--follow-imports", "silent", "celld/cli/__init__.py"],
        cwd=ROOT, capture_output=True, text=True, timeout=110, check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
