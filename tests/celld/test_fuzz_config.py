"""Fuzzing the loaders and the command parser (issue 13: "0 crashes and 0 hangs").

Part, station and cell files are made by mutating the packaged ones (a key deleted, a
value replaced by one of another type, huge, deep, NaN, infinite, negative, unicode, a
NUL byte, an unknown key) and by raw text (the packaged file with characters inserted or
cut, or any text at all). The property: the loader returns its typed object, or raises
:class:`ConfigError` whose message starts with a file's path and names a key or the
file; never another exception, never a hang (a per-example deadline). The Zenoh command
parser (:func:`celld.bus.parse_command`) gets any bytes and any JSON: it returns the
arguments or raises :class:`CommandError`.

``make test`` runs the ``ci`` profile (60 examples per test, derandomized, about 20 s in
all); ``HYPOTHESIS_PROFILE=thorough`` (tests/conftest.py) runs 2000 per test, randomized,
for CI nights.
"""

from __future__ import annotations

import json
import math
import shutil
import tomllib
from collections.abc import Callable
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from celld.bus import CommandError, parse_command
from celld.config import (
    CellFile,
    ConfigError,
    PartFile,
    StationFile,
    load_cell,
    load_part,
    load_station,
)

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"

#: Per example: a hang shows as a deadline error (a slow 2-core CI box stays well inside).
FUZZ = settings(deadline=timedelta(seconds=10),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of configs/ (cell, station, parts, zenoh.json5) to mutate files in."""
    d = tmp_path_factory.mktemp("fuzz")
    shutil.copytree(CONFIGS, d / "configs")
    return d / "configs"


# ----------------------------------------------------------------- writing TOML


class Raw(str):
    """A TOML value written verbatim (what Python cannot hold or print: a 5000-digit
    integer, 500 nested arrays)."""


def _key(k: str) -> str:
    return json.dumps(k, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON's escapes are TOML's
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    return str(v)  # dates and times: TOML's own spelling is Python's isoformat()


def dumps(doc: dict[str, Any]) -> str:
    """A TOML document: every top-level entry as ``key = value`` (tables inline)."""
    return "".join(f"{_key(k)} = {_value(v)}\n" for k, v in doc.items())


# ----------------------------------------------------------------- hostile values

# Sizes at the edges that matter: TOML's 64 bits (19-20 digits), float()'s 309 digits,
# Python's int-str limit (4300), the parsers' and repr()'s recursion (about 400, 1000).
_DIGITS = st.sampled_from([18, 19, 20, 308, 309, 310, 4300, 4301, 6000]).map(
    lambda n: Raw(("-" if n % 2 else "") + "1" + "0" * n))
_DEEP = st.sampled_from([31, 32, 33, 350, 400, 1000, 3000]).map(
    lambda n: Raw("[" * n + "]" * n))
_DEEP_TABLE = st.sampled_from([31, 32, 33, 340, 600]).map(
    lambda n: Raw("{a = " * n + "1" + "}" * n))

HOSTILE: st.SearchStrategy[Any] = st.one_of(
    st.none().map(lambda _: Raw('""')),
    st.booleans(),
    st.integers(),
    st.sampled_from([0, -1, 2**63 - 1, -(2**63), 10**308]).map(
        lambda v: Raw(str(v)) if v > 2**63 - 1 else v),
    _DIGITS,
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, -1e-308, 5e-324]),
    st.text(max_size=40),
    st.sampled_from(["", "a\0b", "\0", "..", "/", "/dev/zero", "parts/../../etc/passwd",
                     "x" * 5000, "émoji 🤖", "\u202e", "NaN", "inf"]),
    st.lists(st.integers(-5, 5), max_size=4),
    st.lists(st.lists(st.floats(allow_nan=True), max_size=3), max_size=5),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
    _DEEP,
    _DEEP_TABLE,
    st.datetimes().map(lambda d: Raw(d.isoformat())),
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path (keys and array indices) into ``doc``."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _mutate(doc: dict[str, Any], data: st.DataObject) -> dict[str, Any]:
    """One to three mutations of a (deep-copied) document."""
    doc = json.loads(json.dumps(doc, default=str))  # dates become strings: fine
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        paths = _paths(doc)
        where = data.draw(st.sampled_from(paths), label="at") if paths else ()
        parent: Any = doc
        for step in where[:-1]:
            parent = parent[step]
        op = data.draw(st.sampled_from(["delete", "replace", "unknown", "wrap"]), label="op")
        last = where[-1] if where else None
        if op == "delete" and last is not None:
            del parent[last]
        elif op == "replace" and last is not None:
            parent[last] = data.draw(HOSTILE, label="value")
        elif op == "wrap" and last is not None:  # the right value one level deeper
            parent[last] = [parent[last]]
        else:  # an unknown key, in a table along the path
            table = parent if isinstance(parent, dict) else doc
            table[data.draw(st.text(min_size=1, max_size=12), label="key")] = data.draw(
                HOSTILE, label="value")
    return doc


def _raw_edit(text: str, data: st.DataObject) -> str:
    """The packaged text with a slice cut or characters inserted."""
    i = data.draw(st.integers(0, len(text)), label="pos")
    if data.draw(st.booleans(), label="cut"):
        j = data.draw(st.integers(i, min(len(text), i + 40)), label="end")
        return text[:i] + text[j:]
    junk = data.draw(st.one_of(st.text(max_size=20),
                               st.sampled_from(["[", "]", "{", "\"", "'''", "=", "\n[x]\n",
                                                "\0", "\\u0000", "9" * 400, "#", "."])),
                     label="insert")
    return text[:i] + junk + text[i:]


# ----------------------------------------------------------------- the property


def check(load: Callable[[Path], Any], path: Path, ok: type) -> None:
    """``load(path)`` returns an ``ok`` or raises a ConfigError naming a file (and key)."""
    try:
        got = load(path)
    except ConfigError as exc:
        text = str(exc)
        assert text.startswith(exc.path + ": "), text
        assert Path(exc.path).is_file(), text  # the loaded file, or a file it names
        if exc.key is not None:
            assert text.startswith(f"{exc.path}: {exc.key[:100]}"), text
        assert exc.message and len(text) < 2600, text
    else:
        assert isinstance(got, ok)


def _doc(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text())


PARTS = sorted(f"parts/{p.name}" for p in (CONFIGS / "parts").glob("*.toml"))
#: kind -> (loader, what it returns, the packaged files to mutate)
KINDS: dict[str, tuple[Callable[[Path], Any], type, list[str]]] = {
    "part": (load_part, PartFile, PARTS),
    "station": (load_station, StationFile, ["station.toml"]),  # with its part library
    "cell": (load_cell, CellFile, ["cell.toml"]),  # with its stations and parts
}


@pytest.mark.parametrize("kind", sorted(KINDS))
@FUZZ
@given(data=st.data())
def test_mutated_files(workdir: Path, kind: str, data: st.DataObject) -> None:
    """A packaged file with keys deleted, retyped, hostile or unknown: loaded or refused."""
    load, ok, sources = KINDS[kind]
    src = workdir / data.draw(st.sampled_from(sources), label="file")
    p = src.with_name(f"fuzz-{kind}.toml")
    p.write_text(dumps(_mutate(_doc(src), data)))
    check(load, p, ok)


@FUZZ
@given(data=st.data(), which=st.sampled_from(["parts/tab.toml", "station.toml", "cell.toml"]))
def test_edited_text(workdir: Path, data: st.DataObject, which: str) -> None:
    """The packaged text with a slice cut or junk inserted: loaded or refused."""
    src = workdir / which
    p = src.with_name("fuzz-text.toml")
    p.write_text(_raw_edit(src.read_text(), data), encoding="utf-8", errors="surrogatepass")
    load, ok, _ = KINDS[{"parts/tab.toml": "part"}.get(which, which.removesuffix(".toml"))]
    check(load, p, ok)


@FUZZ
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode)))
def test_any_bytes(workdir: Path, raw: bytes) -> None:
    """Any bytes at all, as each kind of file: refused (or, rarely, loaded)."""
    p = workdir / "fuzz-bytes.toml"
    p.write_bytes(raw)
    check(load_part, p, PartFile)
    check(load_station, p, StationFile)
    check(load_cell, p, CellFile)


# ----------------------------------------------------------------- Zenoh commands

def _containers(inner: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    return st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=30),
    _containers,
    max_leaves=20,
)
_COMMANDS = st.sampled_from(["part", "start", "stop", "hold", "reset", "fault", "reload",
                             "ack"])


def _command_check(command: str, payload: bytes | None) -> None:
    try:
        got = parse_command(command, payload)
    except CommandError as exc:
        assert str(exc) and len(str(exc)) < 1000
    else:
        assert isinstance(got, dict)


@FUZZ
@given(command=_COMMANDS, doc=_JSON)
def test_command_parser_any_json(command: str, doc: Any) -> None:
    """Any JSON document: the arguments or a CommandError."""
    _command_check(command, json.dumps(doc).encode())


@FUZZ
@given(command=_COMMANDS, name=_JSON | st.text(max_size=300), key=st.sampled_from(
    ["part", "fault", "id", "all"]))
def test_command_parser_named_arguments(command: str, name: Any, key: str) -> None:
    """``{"part": X}``, ``{"fault": X}``, ``{"id": X}``, ``{"all": X}`` with any X, for
    every command."""
    _command_check(command, json.dumps({key: name}).encode())


@FUZZ
@given(command=_COMMANDS, payload=st.one_of(
    st.none(), st.binary(max_size=400),
    st.integers(1, 50_000).map(lambda n: b"[" * n + b"]" * n),
    st.integers(1, 20_000).map(lambda n: b'{"part": ' + b"9" * n + b"}"),
    st.integers(1, 20_000).map(lambda n: b'{"a":' * n + b"1" + b"}" * n),
))
def test_command_parser_any_bytes(command: str, payload: bytes | None) -> None:
    """Any bytes, deep nesting, 20,000-digit numbers: the arguments or a CommandError."""
    _command_check(command, payload)
