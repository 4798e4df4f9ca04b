"""Qualification: how a part type's plan does in the physics twin.

A :class:`Qualification` (success rate, failure kinds, cycle time) is made from the
trials of ``celld twin`` (:mod:`drivers.twin.experiments.trials`: seeded random initial
orientations and positions along the fence); a library run of ``celld twin`` tabulates
one per part type (:func:`library_table`, :func:`library_summary`).

Qualification document (``celld twin --json``: the library summary)::

    {"trials": INT, "succeeded": INT, "success_rate": FLOAT, "failures": {KIND: INT},
     "seed": INT, "cycle_s": FLOAT or null, "wall_s": FLOAT, "settings": HEX,
     "error": STR or null}

``cycle_s`` is the mean simulated time of a successful trial (the part fed onto the belt
to its eject), s.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["Qualification", "library_summary", "library_table", "qualification_of"]

@dataclass(frozen=True, slots=True)
class Qualification:
    """How a plan did in the twin.

    Attributes
    ----------
    trials, succeeded : int
    failures : tuple of (str, int)
        Failure kind (``lost``, ``push-turned``, ... :mod:`drivers.twin.experiments.trials`)
        and count, sorted by kind.
    seed : int
    cycle_s : float or None
        Mean simulated time of a successful trial, s (None: none succeeded).
    wall_s : float
        Wall time of all trials, s.
    settings : str
        what the run depended on ("" when run outside the daemon).
    error : str or None
        Why the trials could not run (they then count as failed).
    """

    trials: int
    succeeded: int
    failures: tuple[tuple[str, int], ...] = ()
    seed: int = 0
    cycle_s: float | None = None
    wall_s: float = 0.0
    settings: str = ""
    error: str | None = None

    @property
    def rate(self) -> float:
        """Success rate in [0, 1] (0 when no trial ran)."""
        return self.succeeded / self.trials if self.trials else 0.0

    def failure_text(self) -> str:
        """``lost 3, push-turned 1`` (or the error, or ``none``)."""
        if self.error is not None:
            return self.error
        return ", ".join(f"{k} {n}" for k, n in self.failures) or "none"

    def to_dict(self) -> dict[str, Any]:
        return {"trials": self.trials, "succeeded": self.succeeded,
                "success_rate": round(self.rate, 4), "failures": dict(self.failures),
                "seed": self.seed, "cycle_s": self.cycle_s, "wall_s": round(self.wall_s, 3),
                "settings": self.settings, "error": self.error}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> Qualification:
        """The inverse of :meth:`to_dict`; raises KeyError, TypeError or ValueError."""
        trials, succeeded = doc["trials"], doc["succeeded"]
        if not (isinstance(trials, int) and isinstance(succeeded, int)
                and 0 <= succeeded <= trials):
            raise ValueError(f"trials/succeeded: expected 0 <= succeeded <= trials, got "
                             f"{succeeded!r}/{trials!r}")
        failures = tuple(sorted((str(k), int(v)) for k, v in dict(doc["failures"]).items()))
        cycle = doc.get("cycle_s")
        error = doc.get("error")
        return cls(trials, succeeded, failures, int(doc.get("seed", 0)),
                   None if cycle is None else float(cycle), float(doc.get("wall_s", 0.0)),
                   str(doc.get("settings", "")), None if error is None else str(error))

    @classmethod
    def failed(cls, error: str, *, trials: int, seed: int, settings: str = "") -> Qualification:
        """A qualification that could not run: no trial succeeded, ``error`` says why."""
        return cls(trials, 0, (), seed, None, 0.0, settings, error)


def qualification_of(summary: Any, *, settings: str = "") -> Qualification:
    """The :class:`Qualification` of a :class:`drivers.twin.experiments.trials.TrialSummary`."""
    ok = [r.sim_s for r in summary.results if r.success]
    return Qualification(
        trials=len(summary.results), succeeded=len(ok),
        failures=tuple(sorted(summary.failures().items())), seed=summary.seed,
        cycle_s=round(sum(ok) / len(ok), 2) if ok else None,
        wall_s=sum(r.wall_s for r in summary.results), settings=settings)


# --------------------------------------------------------------------------- a library


def library_summary(rows: Sequence[tuple[str, Qualification | str]], *,
                    min_success: float) -> dict[str, Any]:
    """The ``summary`` of a ``celld twin`` library run (``celld.twin-library/1``): rows
    are (part, qualification or why it has no plan)."""
    done = [q for _, q in rows if isinstance(q, Qualification)]
    trials = sum(q.trials for q in done)
    succeeded = sum(q.succeeded for q in done)
    failures: dict[str, int] = {}
    for q in done:
        for k, n in q.failures:
            failures[k] = failures.get(k, 0) + n
    cycles = [q.cycle_s for q in done if q.cycle_s is not None]
    return {
        "part_types": len(rows), "trials": trials, "succeeded": succeeded,
        "success_rate": round(succeeded / trials, 4) if trials else None,
        "failures": dict(sorted(failures.items())),
        "cycle_s": round(sum(cycles) / len(cycles), 2) if cycles else None,
        "min_success": min_success,
        "below": [n for n, q in rows if isinstance(q, Qualification) and q.rate < min_success],
        "no_plan": [n for n, q in rows if not isinstance(q, Qualification)],
    }


def library_table(rows: Iterable[tuple[str, Qualification | str]], *,
                  min_success: float) -> str:
    """The per-part-type table and summary of a ``celld twin`` library run."""
    rows = list(rows)
    width = max([len("part")] + [len(n) for n, _ in rows])
    lines = ["", f"library: {len(rows)} part type(s), --min-success {min_success:g}",
             f"  {'part':<{width}}  {'succeeded':>9}  {'rate':>6}  {'cycle s':>7}  failures"]
    for name, q in rows:
        if isinstance(q, Qualification):
            cycle = f"{q.cycle_s:.1f}" if q.cycle_s is not None else "-"
            mark = "" if q.rate >= min_success else "   BELOW"
            lines.append(f"  {name:<{width}}  {f'{q.succeeded}/{q.trials}':>9}  "
                         f"{q.rate:>6.0%}  {cycle:>7}  {q.failure_text()}{mark}")
        else:
            lines.append(f"  {name:<{width}}  {'-':>9}  {'-':>6}  {'-':>7}  {q}")
    s = library_summary(rows, min_success=min_success)
    rate = "-" if s["success_rate"] is None else f"{s['success_rate']:.1%}"
    fails = ", ".join(f"{k} {n}" for k, n in s["failures"].items()) or "none"
    cycle = "-" if s["cycle_s"] is None else f"{s['cycle_s']:.1f} s"
    lines.append(f"  overall {s['succeeded']}/{s['trials']} ({rate}); failures: {fails}; "
                 f"mean cycle {cycle}")
    if s["below"]:
        lines.append(f"  below --min-success: {', '.join(s['below'])}")
    if s["no_plan"]:
        lines.append(f"  no plan: {', '.join(s['no_plan'])}")
    return "\n".join(lines)
