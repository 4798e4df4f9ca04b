"""Qualification: a part type's plan tried in the physics twin before the station runs it.

A station with ``[qualify] trials = N`` (N > 0) has every part type's plan run N times
in the MuJoCo twin (:mod:`drivers.twin.experiments.trials`, the trials of
``celld twin``: seeded random initial orientations and positions along the fence) when
it is planned, in a process the daemon can kill (:class:`celld.cache.PlanWorker`). The
result, a :class:`Qualification` (success rate, failure kinds, cycle time), is stored
in the plan's cache entry (same key, with the settings it was run with:
:meth:`QualifySpec.settings`), so a restart does not run it again; it is shown per part
type in the station's ``status`` (``plans.<part>.qualification``), by ``celld twin``
and by ``celld analyze``.

The gating rule (:func:`refusal`): a part type whose success rate lies below
``[qualify] min_success`` is not run -- selecting it, or starting with it, is refused
with the rate and the failure kinds -- unless it is overridden: listed in
``[qualify] override`` or selected with ``cmd/part {"part": NAME, "override": true}``
(until the daemon restarts). A part type still being qualified waits, as one still
being planned does: a station never runs a plan the twin has not judged. A qualification
that could not run (MuJoCo missing, over its time budget) counts as failed, with that
reason. A mixed supply's plan (several parts in one plan) is not qualified.

Qualification document (in the cache entry and ``celld analyze --json``)::

    {"trials": INT, "succeeded": INT, "success_rate": FLOAT, "failures": {KIND: INT},
     "seed": INT, "cycle_s": FLOAT or null, "wall_s": FLOAT, "settings": HEX,
     "error": STR or null}

In ``status`` (:func:`qualification_status`) the same with ``"state": "done"``,
``"min_success"``, ``"passed"`` and ``"override"``, or ``{"state": "qualifying",
"trials", "min_success"}`` while the trials run.

``cycle_s`` is the mean simulated time of a successful trial (the part fed onto the belt
to its eject), s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from celld.config import QualifyConfig, StationFile
    from drivers.twin.station import TwinStation
    from planning.orienting.plan import Plan
    from planning.orienting.sensor import Curtain
    from planning.part import Part

__all__ = [
    "QUALIFY_BUDGET_PER_TRIAL_S",
    "Qualification",
    "QualifyJob",
    "QualifySpec",
    "library_summary",
    "library_table",
    "qualification_of",
    "qualification_status",
    "qualify_spec",
    "refusal",
    "run_qualification",
    "twin_version",
]

#: The daemon's wall-time budget per twin trial of a qualification, s (a trial takes
#: 2-5 s of CPU; shared cores and a first MuJoCo import take longer).
QUALIFY_BUDGET_PER_TRIAL_S = 30.0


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
        :meth:`QualifySpec.settings` of the run ("" when run outside the daemon).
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


def twin_version() -> str:
    """SHA-256 of the ``drivers`` package's Python sources: the twin, its primitives and
    executor (any change to them invalidates stored qualifications)."""
    from celld.cache import source_version  # celld.cache imports this module

    return source_version("drivers")


@dataclass(frozen=True, slots=True)
class QualifySpec:
    """How a station qualifies its plans: the twin, the curtain, the trials."""

    twin: TwinStation
    curtain: Curtain
    trials: int
    seed: int = 0
    min_action_range_deg: float = 5.0

    def settings(self) -> str:
        """A key of everything the result depends on (the twin's sources included)."""
        c = self.curtain
        doc = {"twin": dataclasses.asdict(self.twin), "trials": self.trials, "seed": self.seed,
               "min_action_range_deg": self.min_action_range_deg,
               "sensor": [c.pitch_mm, c.first_beam_mm, c.beams, c.noise_mm],
               "version": twin_version()}
        text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def qualify_spec(sf: StationFile) -> QualifySpec | None:
    """The station's :class:`QualifySpec`, None when ``[qualify]`` is off."""
    q = sf.qualify
    if not q.enabled:
        return None
    from celld.devices import twin_station_for

    return QualifySpec(twin_station_for(sf), sf.sensor, q.trials, q.seed,
                       sf.planner.min_action_range_deg)


@dataclass(frozen=True, slots=True)
class QualifyJob:
    """One qualification for :class:`celld.cache.PlanWorker` (picklable)."""

    spec: QualifySpec
    part: Part
    plan: Plan

    @property
    def label(self) -> str:
        return f"qualify {self.part.name}"


def run_qualification(job: QualifyJob) -> Qualification:
    """Run ``job``'s trials in the twin (CPU-heavy: seconds per trial; imports MuJoCo).

    Raises
    ------
    drivers.twin.errors.TwinUnavailable (ImportError)
        MuJoCo is not installed.
    """
    from drivers.twin.experiments.trials import run_plan_trials, station_motions
    from drivers.twin.world import TwinWorld

    spec = job.spec
    world = TwinWorld(job.part, spec.twin, seed=spec.seed)
    motions = station_motions(job.plan, job.part, spec.curtain, spec.twin,
                              min_action_range_deg=spec.min_action_range_deg)
    summary = run_plan_trials(job.part, job.plan, world, spec.curtain, trials=spec.trials,
                              seed=spec.seed, motions=motions)
    return qualification_of(summary, settings=spec.settings())


def refusal(label: str, q: Qualification | None, config: QualifyConfig, *,
            override: bool = False) -> str | None:
    """Why part type ``label`` may not run after its qualification ``q``; None if it may.

    Qualification off, an override (``override`` or ``[qualify] override``), no
    qualification (a mixed supply), or a success rate at or above ``min_success``:
    it runs.
    """
    if not config.enabled or q is None or override or label in config.override:
        return None
    if q.error is None and q.rate >= config.min_success:
        return None
    return (f"qualification in the twin {q.succeeded}/{q.trials} ({q.rate:.0%}) is below "
            f"[qualify] min_success {config.min_success:g} (failures: {q.failure_text()}); "
            f'to run it anyway: cmd/part {{"part": "{label}", "override": true}} or '
            f'[qualify] override = ["{label}"]')


def qualification_status(label: str, q: Qualification | None, config: QualifyConfig, *,
                         qualifying: bool = False, override: bool = False
                         ) -> dict[str, Any] | None:
    """``status``'s ``plans.<part>.qualification``: None when ``[qualify]`` is off or the
    part type has not reached qualification (planning; a mixed supply)."""
    if not config.enabled:
        return None
    if qualifying:
        return {"state": "qualifying", "trials": config.trials,
                "min_success": config.min_success}
    if q is None:
        return None
    return {"state": "done", **q.to_dict(), "min_success": config.min_success,
            "passed": q.error is None and q.rate >= config.min_success,
            "override": override or label in config.override}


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
