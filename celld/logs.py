"""Logging: structlog, configured once; lines a person reads on a terminal, JSON otherwise.

Two renderings of the same records (``[log] format``, ``celld run --log-format``):

* ``json``: one JSON object per line with ``timestamp`` (UTC ISO-8601), ``level``,
  ``logger``, ``event`` and the bound context (``station``, ``cycle``, ``part`` from
  ``structlog.contextvars.bound_contextvars``): for journald, files and pipes;
* ``console``: structlog's :class:`~structlog.dev.ConsoleRenderer`, aligned
  ``timestamp [level] event key=value`` lines; coloured only when the stream is a
  terminal (and ``NO_COLOR`` is unset);
* ``auto`` (the default): ``console`` when the stream is a terminal that is not the
  systemd journal, ``json`` otherwise (:func:`resolve_format`).

Under systemd, stderr is connected to the journal and ``JOURNAL_STREAM`` holds its
``DEVICE:INODE``; systemd.exec(5) asks a program to compare that with its own stderr
rather than trust the variable alone (a shell started from a systemd-managed session
inherits the variable with a terminal on stderr): a match is the journal, so ``json``.

Records of the stdlib loggers that ``planning`` and ``drivers`` use go through the same
renderer.
"""

from __future__ import annotations

import logging
import os
import sys
import typing
from collections.abc import Mapping
from typing import Any, Literal, TextIO

import structlog

__all__ = ["LOG_FORMATS", "LogFormat", "configure_logging", "on_journal", "resolve_format"]

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING,
           "error": logging.ERROR}

#: The type of ``[log] format`` (:class:`celld.config.LogConfig`) and ``--log-format``.
LogFormat = Literal["auto", "json", "console"]

#: Its values, in the order help texts list them.
LOG_FORMATS: tuple[str, ...] = typing.get_args(LogFormat)


def _fileno(stream: TextIO) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, OSError, ValueError):  # StringIO, a closed or detached stream
        return None


def on_journal(stream: TextIO, environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``stream`` is the systemd journal stream ``JOURNAL_STREAM`` names
    (``DEVICE:INODE`` of the stream's file, as systemd.exec(5) says to check)."""
    env = os.environ if environ is None else environ
    value = env.get("JOURNAL_STREAM", "")
    fd = _fileno(stream)
    if not value or fd is None:
        return False
    dev, _, ino = value.partition(":")
    try:
        st = os.fstat(fd)
        return (int(dev), int(ino)) == (st.st_dev, st.st_ino)
    except (OSError, ValueError):
        return False


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, OSError, ValueError):
        return False


def resolve_format(fmt: str, stream: TextIO,
                   environ: Mapping[str, str] | None = None) -> Literal["json", "console"]:
    """``json`` or ``console`` for ``fmt`` (one of :data:`LOG_FORMATS`) on ``stream``:
    ``auto`` is ``console`` on a terminal that is not the journal, ``json`` otherwise."""
    if fmt not in LOG_FORMATS:
        raise ValueError(f"log format: expected one of {', '.join(LOG_FORMATS)}, got {fmt!r}")
    if fmt == "auto":
        return "console" if _isatty(stream) and not on_journal(stream, environ) else "json"
    return "json" if fmt == "json" else "console"


def configure_logging(level: str = "info", *, format: str = "auto",
                      stream: TextIO | None = None,
                      environ: Mapping[str, str] | None = None) -> Literal["json", "console"]:
    """Route structlog and stdlib logging to ``stream`` (stderr); return the rendering
    chosen (:func:`resolve_format`). ``environ`` (default ``os.environ``) is read for
    ``JOURNAL_STREAM`` and ``NO_COLOR``."""
    lvl = _LEVELS[level]
    out = stream or sys.stderr
    env = os.environ if environ is None else environ
    chosen = resolve_format(format, out, env)
    shared: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.stdlib.add_log_level,
        structlog.stdlib.add_logger_name,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
    ]
    renderer: Any
    if chosen == "json":
        shared.append(structlog.processors.format_exc_info)
        renderer = structlog.processors.JSONRenderer(default=str)
    else:
        # Colours (ANSI escapes) only for a terminal: a forced console rendering into a
        # file or pipe stays plain text. https://no-color.org: NO_COLOR set turns them off.
        colors = _isatty(out) and not env.get("NO_COLOR")
        renderer = structlog.dev.ConsoleRenderer(colors=colors)
    structlog.configure(
        processors=[*shared, structlog.stdlib.ProcessorFormatter.wrap_for_formatter],
        logger_factory=structlog.stdlib.LoggerFactory(),
        wrapper_class=structlog.make_filtering_bound_logger(lvl),
        cache_logger_on_first_use=True,
    )
    handler = logging.StreamHandler(out)
    handler.setFormatter(structlog.stdlib.ProcessorFormatter(
        foreign_pre_chain=shared,
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, renderer],
    ))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(lvl)
    # Chatty third-party loggers stay at warning unless debugging.
    for name in ("can", "canopen"):
        logging.getLogger(name).setLevel(logging.DEBUG if lvl == logging.DEBUG
                                         else logging.WARNING)
    return chosen
