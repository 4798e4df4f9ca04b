"""The schema machinery: TOML tables validated by pydantic, errors in celld's words.

A table's schema is a tuple of :class:`Key`, most of them read off the consumer's own
dataclass (:func:`keys_of`): the field's type gives the key's shape, its default the
default, and its :func:`planning.mechanics.station.quantity` metadata the bounds and
the unit. So a field is declared once, where it is used, and the file is validated
against that declaration. :class:`Schema` builds a pydantic model from the keys
(strict scalars, unknown keys forbidden) and :func:`_message` is the one place that
turns pydantic's error kinds (missing, wrong type, bounds, extra key) into the phrases
celld's errors have always had::

    station.toml: [fence].length_mm: expected a number > 0 mm, got -1

Checks that involve more than one key (``max_deg > min_deg``, a part name that must be
in the library) stay with the loaders, which raise through :meth:`Schema.error`.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import reprlib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
from pydantic import ConfigDict, Field, Strict, ValidationError

from celld.config.errors import ConfigError
from celld.config.toml import path_problem

__all__ = ["Key", "Schema", "default_of", "keys_of", "kind", "shown", "sub_table", "table_key"]

#: The shapes a key can have, each with its own phrasing of what was expected.
Shape = Literal["number", "integer", "string", "choice", "boolean", "point", "strings", "raw"]

_WORDS = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}


def kind(value: object) -> str:
    """A TOML-flavoured name for a value's type, for error messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


_SHOWN = reprlib.Repr()
_SHOWN.maxstring = _SHOWN.maxother = 80
_SHOWN.maxlist = _SHOWN.maxdict = 8
_SHOWN.maxlevel = 3


def shown(value: object) -> str:
    """``repr(value)`` for an error message, shortened: a file's value may be 10 MB long
    or nested deep, and a message echoes at most a line of it."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 256:
        return f"an integer of {value.bit_length()} bits"
    return _SHOWN.repr(value)


@dataclass(frozen=True, slots=True)
class Key:
    """One key of a table.

    Attributes
    ----------
    name : str
        The key as written in the file.
    shape : Shape
        ``number`` (int or float, finite, as float), ``integer``, ``string`` (non-empty),
        ``choice`` (one of ``choices``), ``boolean``, ``point`` (``[x, y]``), ``strings``
        (array of non-empty strings, as a tuple) or ``raw`` (any value; the loader
        checks it).
    required : bool
    bounds : mapping
        ``gt``, ``ge``, ``lt``, ``le`` (numbers and integers).
    unit : str
        Written after the bound in messages (``"mm"``).
    choices : tuple of str
    min_items : int
        Least number of entries of a ``strings`` key.
    """

    name: str
    shape: Shape
    required: bool = False
    bounds: Mapping[str, float] = dataclasses.field(default_factory=dict)
    unit: str = ""
    choices: tuple[str, ...] = ()
    min_items: int = 0

    def annotation(self) -> Any:
        """The pydantic type of the key's value."""
        finite = Field(allow_inf_nan=False)
        b = self.bounds
        bounds = Field(gt=b.get("gt"), ge=b.get("ge"), lt=b.get("lt"), le=b.get("le"))
        if self.shape == "number":
            return Annotated[float, Strict(), finite, bounds]
        if self.shape == "integer":
            return Annotated[int, Strict(), bounds]
        if self.shape == "string":
            return Annotated[str, Strict(), Field(pattern=r"\S")]
        if self.shape == "choice":
            return Literal[self.choices]
        if self.shape == "boolean":
            return Annotated[bool, Strict()]
        if self.shape == "point":
            x = Annotated[float, Strict(), finite]
            return tuple[x, x]
        if self.shape == "strings":
            item = Annotated[str, Strict(), Field(min_length=1)]
            return Annotated[tuple[item, ...], Field(min_length=self.min_items)]
        return Any


def _shape_of(hint: Any) -> tuple[Shape, tuple[str, ...]]:
    """The shape (and choices) of a dataclass field's type; ``X | None`` is X's."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [h for h in typing.get_args(hint) if h is not type(None)]
        if len(options) == 1:
            return _shape_of(options[0])
        return "raw", ()
    if typing.get_origin(hint) is Literal:
        return "choice", tuple(typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if args == (str, ...):
            return "strings", ()
        if args == (float, float):
            return "point", ()
    simple: dict[Any, Shape] = {bool: "boolean", int: "integer", float: "number", str: "string"}
    if hint in simple:
        return simple[hint], ()
    return "raw", ()


def keys_of(cls: type, *, only: Iterable[str] | None = None, exclude: Iterable[str] = (),
            **overrides: Any) -> tuple[Key, ...]:
    """The keys of a dataclass's fields, in declaration order.

    ``only`` / ``exclude`` select fields; ``overrides`` maps a field name to a dict of
    :class:`Key` attributes to set (e.g. ``supply={"min_items": 1}``). A field without
    a default is required.
    """
    hints = typing.get_type_hints(cls, include_extras=False)
    chosen = set(only) if only is not None else None
    skip = set(exclude)
    out: list[Key] = []
    for f in dataclasses.fields(cls):
        if (chosen is not None and f.name not in chosen) or f.name in skip:
            continue
        shape, choices = _shape_of(hints[f.name])
        meta = f.metadata
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        key = Key(name=f.name, shape=shape, required=required,
                  bounds={k: meta[k] for k in _WORDS if k in meta},
                  unit=meta.get("unit", ""), choices=choices)
        if f.name in overrides:
            key = dataclasses.replace(key, **overrides[f.name])
        out.append(key)
    return tuple(out)


def default_of(cls: type, name: str) -> Any:
    """The declared default of the dataclass field ``cls.name``."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.default


def table_key(name: str) -> str:
    """The key path of a whole table, e.g. ``[fence]``, ``[part.tolerance]``."""
    return f"[{name}]"


def sub_table(parent: Mapping[str, Any], key: str, path: str | os.PathLike[str], name: str,
              *, required: bool = False) -> dict[str, Any] | None:
    """The sub-table ``parent[key]`` (whose dotted name is ``name``); None when optional
    and absent.

    Raises
    ------
    ConfigError
        ``[name]: missing (required)`` or ``[name]: expected a table, got ...``.
    """
    if key not in parent:
        if required:
            raise ConfigError(path, table_key(name), "missing (required)")
        return None
    value = parent[key]
    if not isinstance(value, dict):
        raise ConfigError(path, table_key(name), f"expected a table, got {kind(value)}")
    return value


def _bound(key: Key, bound: object) -> str:
    if key.shape == "integer":
        return str(int(bound))  # type: ignore[call-overload]  # a declared bound
    return f"{bound:g}"


def _message(key: Key, error: Mapping[str, Any], value: object) -> str:
    """What ``key`` expected, in celld's words, for one pydantic error on ``value``."""
    kind_ = error["type"]
    if kind_ == "missing" and len(error["loc"]) == 1:  # not an item missing in a point
        return "missing (required)"
    unit = key.unit
    if key.shape == "number":
        if kind_ == "finite_number":
            return f"expected a finite number, got {shown(value)}"
        for bound, word in _WORDS.items():
            if bound in (error.get("ctx") or {}):
                return (f"expected a number {word} {_bound(key, error['ctx'][bound])}"
                        f"{unit and ' ' + unit}, got {shown(value)}")
        return f"expected a number{unit and ' in ' + unit}, got {kind(value)} {shown(value)}"
    if key.shape == "integer":
        for bound, word in _WORDS.items():
            if bound in (error.get("ctx") or {}):
                return f"expected an integer {word} {_bound(key, error['ctx'][bound])}, got {value}"
        return f"expected an integer, got {kind(value)} {shown(value)}"
    if key.shape == "string" or (key.shape == "choice" and not isinstance(value, str)):
        if kind_ == "string_pattern_mismatch":
            return "expected a non-empty string"
        return f"expected a string, got {kind(value)} {shown(value)}"
    if key.shape == "choice":
        return f"expected one of {', '.join(map(repr, key.choices))}, got {shown(value)}"
    if key.shape == "boolean":
        return f"expected true or false, got {kind(value)} {shown(value)}"
    if key.shape == "point":
        if kind_ == "finite_number":
            return f"expected finite numbers, got {shown(value)}"
        return f"expected [x, y] (two numbers), got {shown(value)}"
    if key.shape == "strings":
        if kind_ == "too_short" and len(error["loc"]) == 1 and isinstance(value, list):
            return "expected at least one entry"
        return f"expected an array of non-empty strings, got {shown(value)}"
    return f"unexpected value {shown(value)}"  # pragma: no cover - raw keys are not validated


class Schema:
    """A table's keys and the pydantic model that validates them.

    Parameters
    ----------
    name : str
        Dotted table name without brackets (``"fence"``, ``"part.tolerance"``), or
        ``""`` for a file's top level.
    keys : sequence of Key
    """

    def __init__(self, name: str, keys: Sequence[Key]) -> None:
        self.name = name
        self.keys = tuple(keys)
        self._by_name = {k.name: k for k in self.keys}

    def key_path(self, key: str, value: object = None) -> str:
        """The key path of ``key`` in this table, e.g. ``[fence].pivot_mm``."""
        if self.name:
            return f"[{self.name}].{key}"
        # Top level: tables (and missing ones, which are tables in every schema here)
        # are written as in the file, "[fence]"; a stray top-level value stays bare.
        return f"[{key}]" if value is None or isinstance(value, dict) else key

    def error(self, path: str | os.PathLike[str], key: str | None, message: str,
              table: Mapping[str, Any] | None = None) -> ConfigError:
        """A ConfigError for ``key`` of this table (None: the table itself)."""
        if key is None:
            return ConfigError(path, table_key(self.name) if self.name else None, message)
        value = table.get(key) if table is not None else None
        return ConfigError(path, self.key_path(key, value), message)

    def file_path(self, path: str | os.PathLike[str], key: str, value: str) -> Path:
        """The file ``value`` of ``key`` names, relative to the folder of ``path``.

        Raises
        ------
        ConfigError
            ``value`` cannot name a file (:func:`celld.config.toml.path_problem`).
        """
        problem = path_problem(value)
        if problem is not None:
            raise self.error(path, key, f"{problem}: {shown(value)}")
        q = Path(value)
        return q if q.is_absolute() else Path(path).parent / q

    def named_file(self, path: str | os.PathLike[str], key: str, value: str) -> Path:
        """:meth:`file_path`, which must also be an existing regular file (the file it
        names is then read and its own errors name it).

        Raises
        ------
        ConfigError
            Against ``path`` and ``key``: the named file is missing or not a file.
        """
        q = self.file_path(path, key, value)
        if not q.is_file():
            what = "is a directory" if q.is_dir() else ("not a regular file" if q.exists()
                                                        else "no such file")
            raise self.error(path, key, f"{shown(str(q))}: {what}")
        return q

    @functools.cached_property
    def _model(self) -> type[pydantic.BaseModel]:
        # Fields are named f0, f1, ... and aliased to the keys, so that no key can
        # shadow an attribute of BaseModel.
        fields: dict[str, Any] = {
            f"f{i}": (k.annotation(), Field(... if k.required else None, alias=k.name))
            for i, k in enumerate(self.keys)
        }
        model: type[pydantic.BaseModel] = pydantic.create_model(
            f"Table_{self.name or 'top'}".replace(".", "_"),
            __config__=ConfigDict(extra="forbid", populate_by_name=False),
            **fields,
        )
        return model

    def validate(self, path: str | os.PathLike[str], table: Mapping[str, Any]
                 ) -> dict[str, Any]:
        """The keys given in ``table``, validated and converted (floats, tuples); the
        ``raw`` keys as given. Absent keys are left out: their consumer's defaults
        apply.

        Raises
        ------
        ConfigError
            For the first key in schema order that is wrong, then the first unknown key.
        """
        try:
            validated = self._model.model_validate(dict(table))
        except ValidationError as exc:
            raise self._translate(path, table, exc) from None
        out: dict[str, Any] = {}
        for i, k in enumerate(self.keys):
            if k.name in table:
                out[k.name] = getattr(validated, f"f{i}")
        return out

    def _translate(self, path: str | os.PathLike[str], table: Mapping[str, Any],
                   exc: ValidationError) -> ConfigError:
        order = {k.name: i for i, k in enumerate(self.keys)}
        given = list(table)
        errors = sorted(exc.errors(), key=lambda e: (
            order.get(str(e["loc"][0]), len(order)),
            given.index(e["loc"][0]) if e["loc"][0] in given else 0,
        ))
        first = errors[0]
        name = str(first["loc"][0])
        if first["type"] == "extra_forbidden":
            known = sorted(self._by_name)
            hint = f"; known keys: {', '.join(known)}" if known else ""
            return self.error(path, name, f"unknown key{hint}", table)
        key = self._by_name[name]
        return self.error(path, name, _message(key, first, table.get(name)), table)
