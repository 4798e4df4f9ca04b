"""Part files: ``[part]`` (name, vertices, com, goal_edge) and ``[part.tolerance]``.

Part file::

    [part]
    name = "bracket"
    vertices = [[0, 0], [40, 0], [40, 10], [0, 30]]   # mm, any order
    com = [15, 10]                  # optional, default: area centroid
    goal_edge = [0, 1]              # optional, hull edge i -> j counter-clockwise
    [part.tolerance]                # optional (shape-uncertainty planner)
    vertex_mm = 0.2
    com_mm = 0.5                    # optional
"""

from __future__ import annotations

import os
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from celld.config.errors import ConfigError
from celld.config.schema import Key, Schema, shown, sub_table
from celld.config.toml import read_toml
from planning.errors import InvalidPart, ToleranceModelInvalid
from planning.part import Part, make_part

__all__ = ["PartFile", "load_part", "load_parts", "repeated_part_name", "tolerance_error"]


@dataclass(frozen=True, slots=True)
class PartFile:
    """A validated part file.

    Attributes
    ----------
    path : str
    part : planning.part.Part
    tolerance : (float, float or None) or None
        ``(vertex_mm, com_mm)`` from ``[part.tolerance]``; None when absent.
    """

    path: str
    part: Part
    tolerance: tuple[float, float | None] | None = None

    @property
    def name(self) -> str:
        return self.part.name


_TOP = Schema("", [Key("part", "raw", required=True)])
_PART = Schema("part", [
    Key("name", "string", required=True),
    Key("vertices", "raw", required=True),
    Key("com", "point"),
    Key("goal_edge", "raw"),
    Key("tolerance", "raw"),
])
_TOLERANCE = Schema("part.tolerance", [
    Key("vertex_mm", "number", required=True, bounds={"ge": 0.0}, unit="mm"),
    Key("com_mm", "number", bounds={"ge": 0.0}, unit="mm"),
])


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _invalid_part_key(message: str) -> str:
    """The ``[part]`` key an InvalidPart message is about (its text names it)."""
    head = message.split(":", 1)[0]
    for key in ("goal_edge", "com", "vertices", "name"):
        if head == key or f"{key}:" in message or f"{key} [" in message:
            return f"[part].{key}"
    if "centre of mass" in message:
        return "[part].com"
    return "[part].vertices"


def load_part(path: str | os.PathLike[str]) -> PartFile:
    """Read and validate a part file.

    Raises
    ------
    ConfigError
        Naming the file and the key (``[part].vertices``, ``[part.tolerance].vertex_mm``...),
        including every :class:`planning.errors.InvalidPart` the part model raises.
    """
    doc = read_toml(path)
    t = sub_table(doc, "part", path, "part", required=True)
    assert t is not None
    values = _PART.validate(path, t)
    if any(unicodedata.category(c) == "Cc" for c in values["name"]):
        raise _PART.error(path, "name", "expected a name without control characters (NUL, "
                          f"newline, tab...), got {shown(values['name'])}")
    vertices = values["vertices"]
    if not isinstance(vertices, list) or not all(
        isinstance(v, list) and len(v) == 2 and all(_is_number(c) for c in v) for v in vertices
    ):
        raise _PART.error(path, "vertices", "expected an array of [x, y] pairs of numbers (mm)")
    goal = values.get("goal_edge")
    if goal is not None and (
        not isinstance(goal, list)
        or len(goal) != 2
        or not all(isinstance(g, int) and not isinstance(g, bool) for g in goal)
    ):
        raise _PART.error(path, "goal_edge",
                          f"expected [i, j] (two vertex indices), got {shown(goal)}")
    tol: tuple[float, float | None] | None = None
    tt = sub_table(t, "tolerance", path, "part.tolerance")
    if tt is not None:
        tv = _TOLERANCE.validate(path, tt)
        tol = (tv["vertex_mm"], tv.get("com_mm"))
    _TOP.validate(path, doc)
    try:
        part = make_part(values["name"], vertices, com=values.get("com"), goal_edge=goal)
    except InvalidPart as exc:
        raise ConfigError(path, _invalid_part_key(str(exc)), str(exc)) from exc
    if tol is not None:
        _check_tolerance(path, part, *tol)
    return PartFile(path=str(path), part=part, tolerance=tol)


def _check_tolerance(path: str | os.PathLike[str], part: Part, vertex_mm: float,
                     com_mm: float | None) -> None:
    """The assumptions of thesis §6.1, checked when the file is read (the planner would
    find them later, without the file and the key)."""
    from planning.orienting.uncertainty.tolerance import check_tolerance

    try:
        check_tolerance(part, vertex_mm=vertex_mm, com_mm=com_mm)
    except ToleranceModelInvalid as exc:
        raise tolerance_error(path, com_mm, exc) from exc


def tolerance_error(path: str | os.PathLike[str], com_mm: float | None,
                    exc: ToleranceModelInvalid) -> ConfigError:
    """The ConfigError of a part file whose ``[part.tolerance]`` breaks an assumption of
    §6.1 (``exc``, from the loader's check or from the planner's, which also knows the
    estimated ``com_mm``): the key is ``com_mm`` when the file gives it and the message
    is about the centre-of-mass disc, else ``vertex_mm``."""
    text = str(exc)
    about_com = "com_mm is required" in text or (
        com_mm is not None and ("centre-of-mass disc" in text or "centre of mass" in text))
    return _TOLERANCE.error(path, "com_mm" if about_com else "vertex_mm", text)


def repeated_part_name(paths: Sequence[str | os.PathLike[str]],
                       files: Sequence[PartFile]) -> str | None:
    """What is wrong with part files given together (``files``, loaded from ``paths``)
    that name one part twice (plans name parts): the first such file, of the
    alphabetically first repeated name; None when every name is unique."""
    names = [f.name for f in files]
    dup = sorted({n for n in names if names.count(n) > 1})
    if not dup:
        return None
    return (f"{os.fspath(paths[names.index(dup[0])])}: [part].name {dup[0]!r} is used by "
            "more than one part file; part names must be unique")


def load_parts(
    paths: Sequence[str | os.PathLike[str]], *, relative_to: Path | None = None
) -> tuple[PartFile, ...]:
    """Load several part files (relative paths relative to ``relative_to``)."""
    out: list[PartFile] = []
    for p in paths:
        q = Path(p)
        if relative_to is not None and not q.is_absolute():
            q = relative_to / q
        out.append(load_part(q))
    return tuple(out)

