"""The Zenoh command handlers of a station (``celld/<cell>/<station>/cmd/*``, ``sim/fault``).

Each handler feeds the machine and replies with the state it reached; a command the
machine refuses (:class:`~celld.machine.MachineError`) or that names an unknown part,
a part without a plan or an unknown fault is refused with
:class:`~celld.bus.CommandError` and changes nothing. ``cmd/ack`` acknowledges alarms
(:class:`~celld.station.alarms.AlarmList`) and replies once the acknowledgement is on
disk; an id not in the history, or acknowledged already, is refused.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from celld.bus import CommandError
from celld.machine import EventType, IllegalTransition, MachineError, Phase, packml_state
from celld.station.alarms import AlarmError

if TYPE_CHECKING:
    from celld.station.runner import StationRunner

__all__ = ["Commands"]

E = EventType


class Commands:
    """The command handlers of one station's runner."""

    def __init__(self, runner: StationRunner) -> None:
        self.r = runner

    async def handle(self, cmd: str, args: Mapping[str, Any]) -> dict[str, Any]:
        """Run a command from Zenoh (on the loop); :class:`CommandError` refuses it."""
        r = self.r
        try:
            if cmd == "part":
                override = args.get("override", False)
                if not isinstance(override, bool):
                    raise CommandError(f"part: 'override' must be true or false, got "
                                       f"{override!r}")
                return self.part(str(args["part"]), override=override)
            if cmd == "fault":
                return await self.fault(str(args["fault"]))
            if cmd == "ack":
                return await self.ack(args.get("id"))
            if cmd == "start":
                r.check_plan(r.state.part)
                r.feed(E.START)
            elif cmd == "stop":
                r.feed(E.STOP)
                r.cancel_work()
            elif cmd == "hold":
                waiting = r.state.phase is Phase.WAITING
                r.feed(E.HOLD)
                if waiting:
                    r.cancel_work()
            elif cmd == "reset":
                r.feed(E.RESET)
            else:
                raise CommandError(f"unknown command {cmd!r}")
        except IllegalTransition as exc:
            raise CommandError(f"{cmd}: {exc}") from None
        return {"state": packml_state(r.state), "phase": r.state.phase.value,
                "part": r.state.part}

    def part(self, name: str, *, override: bool = False) -> dict[str, Any]:
        """Select a part type (after the part in hand, if any); ``override`` runs it
        even when its qualification in the twin is below ``[qualify] min_success``."""
        r = self.r
        if r.mixed:
            raise CommandError(
                f"station {r.name!r} has a mixed supply ({', '.join(r.supply or ())}) "
                "oriented with one multi-part plan; there is no part type to select")
        if name in r.state.library:
            if override:
                r.override_qualification(name)
            r.check_plan(name)
        try:
            r.feed(E.SELECT_PART, part=name)
        except MachineError as exc:  # UnknownPart: names the library
            raise CommandError(str(exc)) from None
        r.apply_supply(name)
        st = r.state
        return {"part": st.part, "pending_part": st.pending_part,
                "state": packml_state(st), "planned": r.has_plan(name)}

    async def ack(self, ident: int | None) -> dict[str, Any]:
        """Acknowledge alarm ``ident`` (None: every active one), persisted before the
        reply."""
        alarms = self.r.alarms
        try:
            acked = alarms.acknowledge(ident)
        except AlarmError as exc:
            raise CommandError(f"ack: {exc}") from None
        await alarms.persisted()
        return {"acknowledged": acked, "alarms_active": len(alarms.active)}

    async def fault(self, kind: str) -> dict[str, Any]:
        """Inject a fault into the simulated devices."""
        r = self.r
        if r.devices is None:
            raise CommandError("devices are not open yet")
        try:
            what = await r.devices.inject(kind)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        r.log.warning("fault injected", fault=kind, what=what)
        return {"fault": kind, "injected": what}
