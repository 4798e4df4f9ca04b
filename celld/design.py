"""Station design for a part library: the search, its twin confirmation, its files.

The pure search is :mod:`planning.orienting.design`; this module gives it the plans the
daemon would run (:func:`library_planner`: :func:`celld.cache.plan_request` and
:func:`celld.cache.default_planner` on each candidate station, ``[part.tolerance]``
included), screens the best candidates in the MuJoCo twin, confirms the chosen one
with more trials (:func:`celld.qualify.run_qualification`, the trials of ``celld
twin``), and writes the result (:func:`write_design`):

``station.toml``
    the recommended station: the input station file with ``[station].parts`` (the
    library, relative to the new file), ``[belt].speed_mm_s`` and ``width_mm``, ``[fence]``'s
    ``length_mm``, ``pivot_along_mm``, ``tilt_speed_dps``, ``push_speed_dps``,
    ``drop_speed_dps`` and ``[twin].accel_dps2`` replaced (everything else kept; a
    ``[sim].supply`` keeps only the library's parts); loadable by ``celld run``,
    ``celld plan`` and ``celld twin``.
``design.json``
    ``celld.design/1`` (:func:`design_document`).
``design.txt``
    the same as a text report (:func:`design_text`).
``design.png``
    parts/min against belt speed (:func:`celld.plots.plot_design`).

The twin
--------
Candidates are tried best first (estimated parts/min) with ``screen_trials`` trials per
part type; one whose every part type reaches ``min_success`` is confirmed with
``trials`` trials per part type, and the first confirmed is recommended. A candidate
the twin fails (screen or confirmation) is skipped, and the reason (part type, rate,
failure kinds) is kept in the report: the search respects what the twin shows, not only
the analytic limits. When no screened candidate is confirmed, the best that passed its
screen is recommended with its failed confirmation (``celld design`` exits 3).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from celld.cache import atomic_write_text, default_planner, plan_request
from celld.config import PartFile, StationFile
from celld.config.toml import dump_toml
from celld.qualify import Qualification, QualifyJob, QualifySpec, run_qualification
from planning.mechanics.station import StationGeometry
from planning.orienting.design import (
    Candidate,
    CycleFn,
    DesignSpace,
    PartOutcome,
    PlanFn,
    binding_limit,
    expected_cycle_s,
    search_stations,
)
from planning.part import Part

__all__ = [
    "DESIGN_FORMAT",
    "Design",
    "TwinRun",
    "design_document",
    "design_station",
    "design_text",
    "library_planner",
    "station_toml",
    "twin_trials",
    "write_design",
]

DESIGN_FORMAT = "celld.design/1"

log = logging.getLogger(__name__)


def library_planner(sf: StationFile, files: Sequence[PartFile]) -> PlanFn:
    """``plan_for(part, station)``: the plan the daemon runs for that part file on ``sf``
    with ``station``'s belt and fence (:func:`celld.cache.plan_request`,
    :func:`celld.cache.default_planner`)."""
    by_name = {f.name: f for f in files}

    def plan_for(part: Part, station: StationGeometry) -> Any:
        at = dataclasses.replace(sf, belt=station.belt, fence=station.fence, fence_given=True)
        return default_planner(plan_request(at, [by_name[part.name]]))

    return plan_for


@dataclass(frozen=True, slots=True)
class TwinRun:
    """A candidate's trials in the twin: per part type its qualification."""

    candidate: Candidate
    trials: int
    results: tuple[tuple[str, Qualification], ...]
    min_success: float

    @property
    def passed(self) -> bool:
        return all(q.rate >= self.min_success for _, q in self.results)

    @property
    def cycle_s(self) -> float | None:
        """Mean over the part types of the mean cycle of a successful trial, s."""
        cycles = [q.cycle_s for _, q in self.results]
        if not cycles or any(c is None for c in cycles):
            return None
        return sum(c for c in cycles if c is not None) / len(cycles)

    @property
    def parts_per_min(self) -> float | None:
        c = self.cycle_s
        return None if c is None or c <= 0 else 60.0 / c

    def below(self) -> list[str]:
        return [f"{n} {q.succeeded}/{q.trials} ({q.failure_text()})"
                for n, q in self.results if q.rate < self.min_success]


def _twin_of(sf: StationFile, c: Candidate) -> Any:
    from celld.devices import twin_station_from_config

    twin = twin_station_from_config(c.station.fence, c.station.belt, sf.twin)
    if c.fence_accel_dps2 is not None:
        twin = twin.with_(accel_dps2=c.fence_accel_dps2)
    return twin


def twin_trials(sf: StationFile, files: Sequence[PartFile], c: Candidate, *, trials: int,
                seed: int = 0, min_success: float = 0.95) -> TwinRun:
    """Run each part type's plan on candidate ``c`` ``trials`` times in the twin (the
    station's ``[twin]`` extras, the candidate's belt, fence and acceleration).

    Raises
    ------
    drivers.twin.errors.TwinUnavailable (ImportError)
        MuJoCo is not installed.
    """
    twin = _twin_of(sf, c)
    spec = QualifySpec(twin, sf.sensor, trials, seed, sf.planner.min_action_range_deg)
    by_name = {f.name: f for f in files}
    out: list[tuple[str, Qualification]] = []
    for p in c.parts:
        assert p.plan is not None, "only feasible candidates go to the twin"
        out.append((p.part, run_qualification(QualifyJob(spec, by_name[p.part].part, p.plan))))
    return TwinRun(c, trials, tuple(out), min_success)


@dataclass(frozen=True, slots=True)
class Design:
    """The search and its twin runs.

    Attributes
    ----------
    candidates : tuple of Candidate
        Every candidate, best first.
    chosen : Candidate or None
        The recommended station (None: no feasible candidate, or the twin failed them
        all).
    screened : tuple of TwinRun
        The screens, in the order tried.
    confirmation : TwinRun or None
        The chosen candidate's confirmation (None: the twin was not run).
    binding : PartOutcome or None
        Why the search cannot go faster than ``chosen`` (:func:`binding_limit`).
    cycle_model : str
        Which cycle estimate ranked the candidates.
    """

    candidates: tuple[Candidate, ...]
    chosen: Candidate | None
    screened: tuple[TwinRun, ...] = ()
    confirmation: TwinRun | None = None
    binding: PartOutcome | None = None
    cycle_model: str = "expected"
    space: DesignSpace = field(default_factory=DesignSpace)


def design_station(sf: StationFile, files: Sequence[PartFile], space: DesignSpace, *,
                   cycle_s: CycleFn | None = None, cycle_model: str = "expected",
                   twin: bool = True, screen_trials: int = 4, screen_top: int = 6,
                   trials: int = 20, seed: int = 0, min_success: float = 0.95,
                   progress: Callable[[str], None] | None = None,
                   run_trials: Callable[..., TwinRun] | None = None) -> Design:
    """Search ``space`` on ``sf``'s station for ``files``, screen and confirm in the
    twin (unless ``twin`` is False). See the module docstring. ``run_trials`` (default
    :func:`twin_trials`, same signature) runs a candidate's trials."""
    run_trials = twin_trials if run_trials is None else run_trials
    if cycle_s is None:  # the cycle model's expected cycle with this station's controller
        from celld.cyclemodel import controller_for

        cycle_s = expected_cycle_s(controller_for(sf))
    say = progress or (lambda _msg: None)

    def each(c: Candidate) -> None:
        ppm = c.parts_per_min
        f = c.station.fence
        what = f"{ppm:.2f} parts/min (estimated)" if ppm is not None else \
            f"infeasible: {c.limit.part if c.limit else '?'}: {c.limit.limit if c.limit else ''}"
        say(f"belt {c.belt_speed_mm_s:g} mm/s, fence {f.length_mm:g} mm, tilt "
            f"{f.tilt_speed_dps:g} push {f.push_speed_dps:g} deg/s: {what}")

    cands = search_stations([f.part for f in files], sf.sensor, sf.geometry, space,
                            plan_for=library_planner(sf, files), cycle_s=cycle_s,
                            min_action_range_deg=sf.planner.min_action_range_deg,
                            progress=each)
    feasible = [c for c in cands if c.feasible]
    if not feasible:
        return Design(tuple(cands), None, cycle_model=cycle_model, space=space)
    if not twin:
        best = feasible[0]
        return Design(tuple(cands), best, binding=binding_limit(cands, best),
                      cycle_model=cycle_model, space=space)
    screened: list[TwinRun] = []
    failed_confirmations: list[TwinRun] = []
    chosen: Candidate | None = None
    confirmation: TwinRun | None = None
    for c in feasible[:screen_top]:
        say(f"twin screen: belt {c.belt_speed_mm_s:g} mm/s, fence "
            f"{c.station.fence.length_mm:g} mm, {screen_trials} trial(s) per part type")
        run = run_trials(sf, files, c, trials=screen_trials, seed=seed,
                         min_success=min_success)
        screened.append(run)
        if not run.passed:
            say(f"twin screen failed: {'; '.join(run.below())}")
            continue
        say(f"twin confirmation: {trials} trial(s) per part type")
        conf = run_trials(sf, files, c, trials=trials, seed=seed + 1,
                          min_success=min_success)
        if conf.passed:
            chosen, confirmation = c, conf
            break
        say(f"twin confirmation failed: {'; '.join(conf.below())}")
        failed_confirmations.append(conf)
        screened.append(conf)  # a failed confirmation is a (longer) screen
    if chosen is None and failed_confirmations:
        # None confirmed: recommend the best that passed its screen, with its failed
        # confirmation (the command then exits "below target").
        confirmation = failed_confirmations[0]
        chosen = confirmation.candidate
        screened.remove(confirmation)
    if chosen is None:
        return Design(tuple(cands), None, tuple(screened), binding=_twin_limit(screened[0]),
                      cycle_model=cycle_model, space=space)
    # The binding limit: beyond the analytic limits, the candidates the twin failed.
    binding = binding_limit(cands, chosen)
    for run in screened:
        if not run.passed and _rate(run) < 1.0 and \
                run.candidate.belt_speed_mm_s > chosen.belt_speed_mm_s:
            binding = _twin_limit(run)
            break
    return Design(tuple(cands), chosen, tuple(screened), confirmation, binding,
                  cycle_model=cycle_model, space=space)


def _rate(run: TwinRun) -> float:
    return min(q.rate for _, q in run.results)


def _twin_limit(run: TwinRun) -> PartOutcome:
    """A failed screen as a limit: its worst part type, with the candidate's knobs."""
    name, q = min(run.results, key=lambda r: r[1].rate)
    f = run.candidate.station.fence
    return PartOutcome(name, None, "twin",
                       f"belt {run.candidate.belt_speed_mm_s:g} mm/s, push "
                       f"{f.push_speed_dps:g} deg/s, {run.candidate.fence_accel_dps2:g} "
                       f"deg/s^2: the twin fed {name} {q.succeeded}/{q.trials} "
                       f"({q.failure_text()})")


# --------------------------------------------------------------------------- files

def station_toml(sf: StationFile, files: Sequence[PartFile], c: Candidate, out_path: Path,
                 *, header: str = "") -> str:
    """The station file of candidate ``c``: ``sf``'s file with the designed keys
    replaced (see the module docstring), part paths relative to ``out_path``'s folder."""
    with open(sf.path, "rb") as fh:
        doc: dict[str, Any] = tomllib.load(fh)
    base = out_path.resolve().parent
    station = dict(doc.get("station", {}))
    station["parts"] = [os.path.relpath(Path(f.path).resolve(), base) for f in files]
    names = [f.name for f in files]
    if station.get("part") not in names:
        station["part"] = names[0]
    doc["station"] = station
    belt = dict(doc.get("belt", {}))
    belt["speed_mm_s"] = float(c.station.belt.speed_mm_s)
    belt["width_mm"] = float(c.station.belt.width_mm)
    doc["belt"] = belt
    fence = dict(doc.get("fence", {}))
    f = c.station.fence
    fence["length_mm"] = float(f.length_mm)
    if f.pivot_along_mm is None:
        fence.pop("pivot_along_mm", None)
    else:
        fence["pivot_along_mm"] = float(f.pivot_along_mm)
    fence["tilt_speed_dps"] = float(f.tilt_speed_dps)
    fence["push_speed_dps"] = float(f.push_speed_dps)
    fence["drop_speed_dps"] = float(f.drop_speed_dps)
    doc["fence"] = fence
    if c.fence_accel_dps2 is not None:
        twin = dict(doc.get("twin", {}))
        twin["accel_dps2"] = float(c.fence_accel_dps2)
        doc["twin"] = twin
    sim = doc.get("sim")
    if isinstance(sim, dict) and "supply" in sim:
        kept = [n for n in sim["supply"] if n in names]
        sim = dict(sim)
        if kept:
            sim["supply"] = kept
        else:
            sim.pop("supply")
        doc["sim"] = sim
    return dump_toml(doc, header=header)


def _r(x: float | None, nd: int = 3) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def _candidate_doc(c: Candidate) -> dict[str, Any]:
    f = c.station.fence
    return {
        "belt_speed_mm_s": c.belt_speed_mm_s, "belt_width_mm": c.station.belt.width_mm,
        "length_mm": f.length_mm,
        "pivot_along_mm": f.pivot_along_mm, "pivot_fraction": c.pivot_fraction,
        "tilt_speed_dps": f.tilt_speed_dps, "push_speed_dps": f.push_speed_dps,
        "drop_speed_dps": f.drop_speed_dps, "fence_accel_dps2": c.fence_accel_dps2,
        "drop_drag_deg": _r(c.drop_drag_deg, 2), "feasible": c.feasible,
        "parts_per_min": _r(c.parts_per_min), "cycle_s": _r(c.cycle_s),
        "parts": [{"part": p.part, "cycle_s": _r(p.cycle_s), "limit": p.limit,
                   "reason": p.reason, "worst_case_actions": p.worst_case_actions}
                  for p in c.parts],
    }


def _run_doc(run: TwinRun) -> dict[str, Any]:
    return {"belt_speed_mm_s": run.candidate.belt_speed_mm_s,
            "length_mm": run.candidate.station.fence.length_mm,
            "push_speed_dps": run.candidate.station.fence.push_speed_dps,
            "fence_accel_dps2": run.candidate.fence_accel_dps2,
            "trials": run.trials, "passed": run.passed, "cycle_s": _r(run.cycle_s, 2),
            "parts_per_min": _r(run.parts_per_min),
            "parts": [{"part": n, **q.to_dict()} for n, q in run.results]}


def design_document(d: Design, *, station_path: str, parts: Sequence[str],
                    target_parts_per_min: float, out_station: str | None) -> dict[str, Any]:
    """``celld.design/1``::

        {"format", "station" (input file), "parts" (files), "cycle_model",
         "target_parts_per_min", "space": {DesignSpace fields},
         "chosen": CANDIDATE or null, "station_file" (written, or null),
         "binding_limit": {"part", "limit", "reason"} or null,
         "screened": [TWIN-RUN...], "confirmation": TWIN-RUN or null,
         "candidates": [CANDIDATE...] (best first)}

    CANDIDATE: ``belt_speed_mm_s``, ``belt_width_mm``, ``length_mm``, ``pivot_along_mm`` (null: the
    middle), ``pivot_fraction``, ``tilt_speed_dps``, ``push_speed_dps``,
    ``drop_speed_dps``, ``fence_accel_dps2``, ``drop_drag_deg``, ``feasible``,
    ``parts_per_min`` and ``cycle_s`` (estimated; null when infeasible), ``parts``:
    ``[{"part", "cycle_s", "limit", "reason", "worst_case_actions"}]``. TWIN-RUN:
    ``belt_speed_mm_s``, ``length_mm``, ``trials`` (per part type), ``passed``,
    ``cycle_s`` and ``parts_per_min`` (measured in the twin), ``parts``: per part type
    the qualification document of :mod:`celld.qualify` with ``"part"``."""
    b = d.binding
    return {
        "format": DESIGN_FORMAT, "station": station_path, "parts": list(parts),
        "cycle_model": d.cycle_model, "target_parts_per_min": target_parts_per_min,
        "space": dataclasses.asdict(d.space),
        "chosen": None if d.chosen is None else _candidate_doc(d.chosen),
        "station_file": out_station,
        "binding_limit": None if b is None else {"part": b.part, "limit": b.limit,
                                                  "reason": b.reason},
        "screened": [_run_doc(r) for r in d.screened],
        "confirmation": None if d.confirmation is None else _run_doc(d.confirmation),
        "candidates": [_candidate_doc(c) for c in d.candidates],
    }


def design_text(doc: dict[str, Any]) -> str:
    """The text report of a ``celld.design/1`` document."""
    lines = [f"station design for {len(doc['parts'])} part type(s) on {doc['station']} "
             f"(cycle estimate: {doc['cycle_model']})"]
    n_ok = sum(c["feasible"] for c in doc["candidates"])
    lines.append(f"  {len(doc['candidates'])} candidate(s), {n_ok} feasible")
    c = doc["chosen"]
    if c is None and doc["screened"]:
        lines.append(f"  no design: the twin failed every screened candidate "
                     f"({len(doc['screened'])}, best first)")
    elif c is None:
        lines.append("  no design: no candidate feeds every part type")
        seen: set[tuple[str, str]] = set()
        for cand in doc["candidates"]:
            for p in cand["parts"]:
                if p["limit"] and (p["part"], p["limit"]) not in seen:
                    seen.add((p["part"], p["limit"]))
                    lines.append(f"    {p['part']}: {p['limit']}: {p['reason']}")
    else:
        pivot = "middle" if c["pivot_along_mm"] is None else f"{c['pivot_along_mm']:g} mm"
        lines += [
            f"  recommended: belt {c['belt_speed_mm_s']:g} mm/s ({c['belt_width_mm']:g} mm wide), "
            f"fence {c['length_mm']:g} mm "
            f"(pivot {pivot}), tilt {c['tilt_speed_dps']:g} / push {c['push_speed_dps']:g} / "
            f"drop {c['drop_speed_dps']:g} deg/s, acceleration {c['fence_accel_dps2']:g} "
            f"deg/s^2 (drop drag {c['drop_drag_deg']:g} deg)",
            f"  estimated: {c['parts_per_min']:.2f} parts/min (mean cycle {c['cycle_s']:.1f} s)",
        ]
        for p in c["parts"]:
            lines.append(f"    {p['part']:<12} {p['cycle_s']:7.1f} s  "
                         f"{p['worst_case_actions']} action(s) worst case")
    b = doc["binding_limit"]
    if b is not None:
        lines.append(f"  binding limit ({b['limit']}): {b['part']}: {b['reason']}")
    elif c is not None:
        lines.append("  binding limit: the design space's edge (every faster candidate is "
                     "feasible or was not tried)")
    for run in doc["screened"]:
        verdict = "passed" if run["passed"] else "failed"
        below = [f"{p['part']} {p['succeeded']}/{p['trials']} ("
                 + (", ".join(f"{k} {v}" for k, v in p["failures"].items()) or "none") + ")"
                 for p in run["parts"] if p["succeeded"] < p["trials"]]
        lines.append(f"  twin screen, belt {run['belt_speed_mm_s']:g} mm/s, fence "
                     f"{run['length_mm']:g} mm, push {run['push_speed_dps']:g} deg/s, "
                     f"{run['fence_accel_dps2']:g} deg/s^2, {run['trials']} trial(s): "
                     f"{verdict}" + (f": {'; '.join(below)}" if below else ""))
    conf = doc["confirmation"]
    if conf is not None:
        ppm = conf["parts_per_min"]
        lines.append(f"  twin confirmation ({conf['trials']} trials per part type): "
                     f"{'-' if ppm is None else f'{ppm:.2f}'} parts/min measured "
                     f"(target {doc['target_parts_per_min']:g})")
        lines.append(f"    {'part':<12} {'succeeded':>9} {'rate':>6} {'cycle s':>8}  failures")
        for p in conf["parts"]:
            cyc = "-" if p["cycle_s"] is None else f"{p['cycle_s']:.1f}"
            fails = ", ".join(f"{k} {v}" for k, v in p["failures"].items()) or "none"
            lines.append(f"    {p['part']:<12} {p['succeeded']:>4}/{p['trials']:<4} "
                         f"{p['success_rate']:>6.0%} {cyc:>8}  {fails}")
    if doc["station_file"]:
        lines.append(f"  station file: {doc['station_file']}")
    return "\n".join(lines)


def write_design(d: Design, sf: StationFile, files: Sequence[PartFile], out_dir: Path, *,
                 target_parts_per_min: float) -> dict[str, Any]:
    """Write ``station.toml`` (when a design was chosen), ``design.json``,
    ``design.txt`` and ``design.png`` into ``out_dir``; the design document."""
    import json

    from celld.plots import plot_design

    out_dir.mkdir(parents=True, exist_ok=True)
    station_out: str | None = None
    if d.chosen is not None:
        path = out_dir / "station.toml"
        c = d.chosen
        meas = "" if d.confirmation is None or d.confirmation.parts_per_min is None else \
            f"; twin {d.confirmation.parts_per_min:.2f} parts/min"
        header = (f"Designed by `celld design station` ({DESIGN_FORMAT}) from {sf.path}:\n"
                  f"belt, [fence] speeds, length and pivot, [twin].accel_dps2 chosen for "
                  f"{', '.join(f.name for f in files)}\n"
                  f"(estimated {c.parts_per_min:.2f} parts/min{meas}; see design.txt).")
        atomic_write_text(path, station_toml(sf, files, c, path, header=header))
        station_out = str(path)
    doc = design_document(d, station_path=sf.path, parts=[f.path for f in files],
                          target_parts_per_min=target_parts_per_min, out_station=station_out)
    atomic_write_text(out_dir / "design.json", json.dumps(doc, indent=2) + "\n")
    atomic_write_text(out_dir / "design.txt", design_text(doc) + "\n")
    plot_design(doc, out_dir / "design.png")
    return doc
