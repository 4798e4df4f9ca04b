"""Reading one TOML file: the only place celld opens a configuration file."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from celld.config.errors import ConfigError

__all__ = ["read_toml"]


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file into its top-level table.

    Raises
    ------
    ConfigError
        The file is missing, unreadable or not valid TOML (with the parser's line).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(p, None, "no such file") from None
    except IsADirectoryError:
        raise ConfigError(p, None, "is a directory, expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(p, None, f"cannot read: {exc.strerror or exc}") from exc
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(p, None, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(p, None, f"invalid TOML: {exc}") from exc
