"""A station's measured throughput per part type: parts per minute and mean cycle.

From what the runner already sees, every transition and every finished part
(:class:`celld.machine.PartResult`), in station seconds:

* ``mean_cycle_s``: the mean ``cycle_s`` (arrival to done) of the fed parts of the type
  (oriented, recognized, recovered; rejects are not fed), as ``Counters.mean_cycle_s``
  is for the whole station;
* ``parts_per_min``: fed parts per minute of station time spent on the type: each
  finished part (rejects included) is charged the time from the previous part's finish,
  or from when the station began waiting for parts, to its own; only while the station
  runs (PackML Execute: waiting for a part or handling one), so that a hold, a stop or
  a fault does not count as production time.

The runner persists it beside the counters (:mod:`celld.station.persistence`, key
``throughput``) and publishes it in its status (``throughput``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

from celld.machine import CYCLE_PHASES, Phase, StationState

__all__ = ["PartThroughput", "Throughput"]

_RUNNING = frozenset({Phase.WAITING, *CYCLE_PHASES})


@dataclass(frozen=True, slots=True)
class PartThroughput:
    """The measured throughput of one part type.

    Attributes
    ----------
    fed, rejected : int
        Parts of the type fed and rejected.
    cycle_s : float
        Sum of the fed parts' ``cycle_s``.
    timed : int
        Finished parts (fed or rejected) whose time since the previous finish is in
        ``period_s``; ``timed_fed`` of them were fed.
    period_s : float
        Station seconds charged to the type.
    """

    fed: int = 0
    rejected: int = 0
    cycle_s: float = 0.0
    timed: int = 0
    timed_fed: int = 0
    period_s: float = 0.0

    @property
    def mean_cycle_s(self) -> float | None:
        return self.cycle_s / self.fed if self.fed else None

    @property
    def parts_per_min(self) -> float | None:
        return 60.0 * self.timed_fed / self.period_s if self.period_s > 0 else None

    def to_dict(self) -> dict[str, object]:
        mean, rate = self.mean_cycle_s, self.parts_per_min
        return {"fed": self.fed, "rejected": self.rejected,
                "mean_cycle_s": None if mean is None else round(mean, 6),
                "parts_per_min": None if rate is None else round(rate, 6),
                "timed": self.timed, "timed_fed": self.timed_fed,
                "period_s": round(self.period_s, 6), "cycle_s": round(self.cycle_s, 6)}

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> PartThroughput:
        def num(key: str, kind: type) -> float:
            v = d.get(key, 0)
            if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
                raise ValueError(f"{key}: expected a number >= 0, got {v!r}")
            if kind is int and not isinstance(v, int):
                raise ValueError(f"{key}: expected an integer, got {v!r}")
            return v

        return cls(fed=int(num("fed", int)), rejected=int(num("rejected", int)),
                   cycle_s=float(num("cycle_s", float)), timed=int(num("timed", int)),
                   timed_fed=int(num("timed_fed", int)),
                   period_s=float(num("period_s", float)))


class Throughput:
    """Measured throughput per part type of one station (fed by the runner)."""

    def __init__(self, parts: Mapping[str, PartThroughput] | None = None) -> None:
        self._parts: dict[str, PartThroughput] = dict(parts or {})
        self._since: float | None = None  # the start of the running period being timed

    @property
    def parts(self) -> Mapping[str, PartThroughput]:
        return MappingProxyType(self._parts)

    def observe(self, state: StationState, t_s: float) -> None:
        """After each machine step (``state`` is the step's result, whose
        ``last_result`` is the part it finished, if any): a finished part is charged to
        its type; the timing stops while the station does not run."""
        res = state.last_result
        if res is not None:
            name = res.part or state.part or "?"
            p = self._parts.get(name, PartThroughput())
            fed = res.result != "rejected"
            p = replace(p, fed=p.fed + fed, rejected=p.rejected + (not fed),
                        cycle_s=p.cycle_s + (res.cycle_s if fed else 0.0))
            if self._since is not None:
                p = replace(p, timed=p.timed + 1, timed_fed=p.timed_fed + fed,
                            period_s=p.period_s + max(0.0, t_s - self._since))
            self._parts[name] = p
            self._since = t_s if state.phase in _RUNNING else None
        elif state.phase not in _RUNNING or state.hold_requested:
            self._since = None
        elif self._since is None and state.phase is Phase.WAITING:
            self._since = t_s

    def to_dict(self) -> dict[str, object]:
        return {name: p.to_dict() for name, p in sorted(self._parts.items())}

    @classmethod
    def from_dict(cls, d: object) -> Throughput:
        """The persisted document (``to_dict``); raises ValueError naming what is wrong."""
        if not isinstance(d, Mapping):
            raise ValueError(f"throughput: expected an object, got {d!r}")
        out = {}
        for name, v in d.items():
            if not isinstance(name, str) or not isinstance(v, Mapping):
                raise ValueError(f"throughput.{name}: expected an object, got {v!r}")
            try:
                out[name] = PartThroughput.from_dict(v)
            except ValueError as exc:
                raise ValueError(f"throughput.{name}.{exc}") from exc
        return cls(out)
