"""The configuration's one error, raised at the boundary of every loader.

Error tree::

    ValueError
     └── ConfigError          .path (the file), .key (e.g. "[fence].pivot_mm" or None)
"""

from __future__ import annotations

import os

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A configuration file that cannot be used.

    Attributes
    ----------
    path : str
        The file.
    key : str or None
        Key path such as ``"[fence].pivot_mm"``; None when the whole file is at fault
        (missing, unreadable, not TOML).
    message : str
        What was expected (without the file and the key).
    """

    def __init__(self, path: str | os.PathLike[str], key: str | None, message: str) -> None:
        self.path = str(path)
        self.key = key
        self.message = message
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(f"{where}: {message}")
