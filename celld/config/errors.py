"""The configuration's one error, raised at the boundary of every loader.

Error tree::

    ValueError
     └── ConfigError          .path (the file), .key (e.g. "[fence].pivot_mm" or None)
"""

from __future__ import annotations

import os

__all__ = ["ConfigError"]

_KEY_CHARS = 120
_MESSAGE_CHARS = 2000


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
        # A key or a message may quote what the file holds: echo at most a few lines.
        shown_key = key if key is None or len(key) <= _KEY_CHARS else key[:_KEY_CHARS] + "..."
        where = f"{self.path}: {shown_key}" if key else self.path
        text = message if len(message) <= _MESSAGE_CHARS else message[:_MESSAGE_CHARS] + "..."
        super().__init__(f"{where}: {text}")
