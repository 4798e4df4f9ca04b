"""celld's CLI entry module type-checks cleanly (no stale ``type: ignore``).

A quick guard inside the suite; ``make lint`` type-checks all of planning, drivers and
celld strictly (the whole of celld takes mypy well over a minute on a cold cache).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_cli_entry_module_is_mypy_clean(tmp_path: Path) -> None:
    """mypy (project settings: strict, warn_unused_ignores) reports nothing in
    celld/cli/__init__.py."""
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache"),
         "--follow-imports", "silent", "celld/cli/__init__.py"],
        cwd=ROOT, capture_output=True, text=True, timeout=110, check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
