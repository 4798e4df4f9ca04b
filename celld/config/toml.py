"""Reading one TOML file: the only place celld opens a configuration file; and writing
one (:func:`dump_toml`, for the station files ``celld design`` recommends).

Only a regular file of at most :data:`MAX_BYTES` is read (``/dev/zero`` or a FIFO would
never end). Besides TOML's own grammar, a file is held to two bounds before any table is
validated, so that no consumer (pydantic, numpy, an error message's ``repr``) meets a
value it cannot handle:

* arrays and tables nest at most :data:`MAX_DEPTH` deep (celld's files nest 3 deep:
  ``[part].vertices`` is an array of pairs);
* integers are TOML's, 64-bit signed (the TOML spec: an integer that cannot be
  represented losslessly is an error); a longer one would overflow ``float()`` beyond
  309 digits and Python's int-string limit beyond 4300.

Either is refused naming the key path where it is (``[part].vertices``), also when it
breaks the parser itself (deep nesting, 4300-digit integers: then the key path is
found by :func:`_locate` in the text).
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from celld.config.errors import ConfigError

__all__ = ["MAX_BYTES", "MAX_DEPTH", "dump_toml", "path_problem", "read_toml"]

#: Deepest nesting of arrays and tables (the file's top level is depth 0).
MAX_DEPTH = 32
#: Largest file read (bytes).
MAX_BYTES = 4 * 2**20
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1
#: Digits (underscores included) of the longest integer TOML can hold.
_INT_DIGITS = 20
_INT_RANGE = "TOML integers are 64-bit (-2^63 .. 2^63-1)"
_PATH_CHARS = 120


def path_problem(value: str) -> str | None:
    """Why ``value`` cannot name a file (None when it can): a NUL byte, or longer than
    Linux's limits (4096 bytes in all, 255 per name), which ``open()`` would refuse with a
    ValueError or an OSError that names no key."""
    if "\0" in value:
        return "not a usable path: it contains a NUL byte"
    raw = value.encode("utf-8", "surrogateescape")
    if len(raw) >= 4096 or any(len(c) > 255 for c in raw.split(b"/")):
        return "not a usable path: longer than the system allows (4096 bytes, 255 per name)"
    return None


def _clip(text: str, limit: int = _PATH_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _key_path(names: list[str]) -> str:
    """``[a.b].c`` for the key ``c`` of table ``a.b`` (at most two table levels, as in
    celld's schemas; ``[a]`` for a top-level table, ``c`` for a top-level value)."""
    if len(names) == 1:
        return _clip(names[0])
    tables = names[:-1][:2]
    key = names[len(tables)]
    return _clip(f"[{'.'.join(tables)}].{key}")


def _check_tree(path: Path, doc: dict[str, Any]) -> None:
    """Refuse nesting deeper than MAX_DEPTH and integers beyond 64 bits (iteratively:
    the tree may be deeper than Python's recursion limit)."""
    stack: list[tuple[Any, list[str], int]] = [(doc, [], 0)]
    while stack:
        value, names, depth = stack.pop()
        if isinstance(value, dict | list):
            if depth >= MAX_DEPTH:
                raise ConfigError(path, _key_path(names) if names else None,
                                  f"arrays and tables nested more than {MAX_DEPTH} deep")
            items = value.items() if isinstance(value, dict) else ((None, v) for v in value)
            for k, v in items:
                # A table entry adds a name; an array item stays at its key's path.
                inner = names if k is None or len(names) >= 3 else [*names, str(k)]
                stack.append((v, inner, depth + 1))
        elif isinstance(value, int) and not isinstance(value, bool) and not (
            _INT_MIN <= value <= _INT_MAX
        ):
            # str() only below Python's int-str limit (4300 digits, about 14,000 bits)
            digits = (str(len(str(abs(value)))) if value.bit_length() < 14_000
                      else f"about {value.bit_length() * 30103 // 100000 + 1}")
            raise ConfigError(path, _key_path(names) if names else None,
                              f"integer out of range: {_INT_RANGE}, got one of {digits} "
                              "digits")


def _locate(text: str) -> tuple[str | None, str] | None:
    """Where in ``text`` nesting passes MAX_DEPTH or an integer passes 64 bits.

    A small scanner of TOML's lexical structure (strings, comments, table headers,
    keys), used only when the parser itself gave up; returns ``(key path, problem)``
    or None when it finds neither.
    """
    table: list[str] = []
    key: str | None = None
    depth = 0
    i, n = 0, len(text)
    at_statement = True

    def here() -> str | None:
        if key is None:
            return f"[{_clip('.'.join(table))}]" if table else None
        return _key_path([*table, key])

    while i < n:
        c = text[i]
        if c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        if c == "\n":
            if depth == 0:
                at_statement, key = True, None
            i += 1
            continue
        if c in " \t\r":
            i += 1
            continue
        if at_statement and depth == 0:
            at_statement = False
            if c == "[":  # a table header: [a.b] or [[a.b]]
                j = text.find("\n", i)
                header = text[i: n if j < 0 else j].split("#", 1)[0].strip().strip("[]")
                table = [part.strip().strip("\"'") for part in header.split(".")]
                i = n if j < 0 else j
                continue
            j = text.find("=", i)
            if j < 0:
                return None
            key = text[i:j].split(".", 1)[0].strip().strip("\"'")
            i = j + 1
            continue
        if c in "\"'":
            quote = text[i: i + 3] if text[i: i + 3] in ('"""', "'''") else c
            j = i + len(quote)
            while j < n and text.startswith(quote, j) is False:
                j += 2 if c == '"' and text[j] == "\\" else 1
            i = j + len(quote)
            continue
        if c in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return here(), f"arrays and tables nested more than {MAX_DEPTH} deep"
            i += 1
            continue
        if c in "]}":
            depth -= 1
            i += 1
            continue
        if c.isdigit():
            j = i
            while j < n and (text[j].isdigit() or text[j] == "_"):
                j += 1
            if j - i > _INT_DIGITS:
                return here(), f"integer out of range: {_INT_RANGE}, got one of {j - i} digits"
            i = max(j, i + 1)
            continue
        i += 1
    return None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file into its top-level table.

    Raises
    ------
    ConfigError
        The file is missing, unreadable, not valid TOML (with the parser's line), or
        breaks a bound of this module (naming the key path).
    """
    p = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO would wait for a writer; then only a regular file
        # is read (/dev/zero or a FIFO has no end).
        with os.fdopen(os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC), "rb") as fh:
            regular = stat.S_ISREG(os.fstat(fh.fileno()).st_mode)
            data = fh.read(MAX_BYTES + 1) if regular else b""
    except FileNotFoundError:
        raise ConfigError(p, None, "no such file") from None
    except IsADirectoryError:
        raise ConfigError(p, None, "is a directory, expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(p, None, f"cannot read: {exc.strerror or exc}") from exc
    except ValueError:  # the only ValueError of open(): "embedded null byte"
        raise ConfigError(repr(str(p))[1:-1], None, path_problem(str(p)) or "not a usable "
                          "path") from None
    if not regular:
        raise ConfigError(p, None, "not a regular file, expected a TOML file")
    if len(data) > MAX_BYTES:
        raise ConfigError(p, None, f"larger than {MAX_BYTES // 2**20} MiB; a configuration "
                          "file is a few kB")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(p, None, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(p, None, f"invalid TOML: {exc}") from exc
    except (RecursionError, ValueError) as exc:  # nesting, or Python's int-str limit
        where = _locate(text)
        if where is None:  # pragma: no cover - the scanner finds what broke the parser
            raise ConfigError(p, None, f"cannot be parsed: {type(exc).__name__}") from None
        raise ConfigError(p, where[0], where[1]) from None
    _check_tree(p, doc)
    return doc


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where}: TOML here takes finite numbers, got {value!r}")
        return repr(value)  # always has a '.' or an exponent: read back as a float
    if isinstance(value, str):
        # A JSON string is a TOML basic string: the same escapes (\" \\ \n \uXXXX);
        # json.dumps never writes JSON's one extra, "\/".
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(str(k))} = {_toml_value(v, where)}"
                               for k, v in value.items()) + "}"
    raise ValueError(f"{where}: cannot write a {type(value).__name__} to TOML")


def dump_toml(doc: dict[str, Any], *, header: str = "") -> str:
    """A TOML document of ``doc``: top-level values, then one ``[table]`` per dict of
    scalars, arrays and inline tables (celld's files are that shape), ``header`` as
    ``#`` comment lines first. The text is read back with :mod:`tomllib` and must give
    ``doc`` again.

    Written by hand: the standard library reads TOML but does not write it, and
    celld's station files are flat enough that a writer is a page (a TOML writer
    package would be a new dependency for this one use).

    Raises
    ------
    ValueError
        A value TOML cannot hold (NaN, a type other than bool, int, float, str, list,
        dict), or a table nested in a table.
    """
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict)}
    for k, v in scalars.items():
        lines.append(f"{_toml_key(k)} = {_toml_value(v, k)}")
    for name, table in doc.items():
        if not isinstance(table, dict):
            continue
        if lines:
            lines.append("")
        lines.append(f"[{_toml_key(name)}]")
        for k, v in table.items():
            if isinstance(v, dict) and any(isinstance(x, dict) for x in v.values()):
                raise ValueError(f"[{name}].{k}: tables nest one level deep here")
            lines.append(f"{_toml_key(k)} = {_toml_value(v, f'[{name}].{k}')}")
    text = "\n".join(lines) + "\n"
    if tomllib.loads(text) != _plain(doc):
        raise ValueError("dump_toml: the text does not read back as the document")  # a bug
    return text


def _plain(value: Any) -> Any:
    """``value`` with tuples as lists (what tomllib gives back)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
