"""``celld ctl top``: a live terminal view of every station alive in a cell (textual).

It is a Zenoh client like any other (no server of its own): a liveliness subscriber on
``celld/<cell>/*/alive`` (history on, so the stations already alive appear at once),
subscribers on the publications ``state`` and ``alarm``, a ``zenoh.ext`` advanced
subscriber on ``event`` with history (the last :data:`LAST_EVENTS` finished parts of
each station from its publisher's cache, also of a station that appears later), and
queries through
:class:`celld.client.CellClient`: ``status`` and ``alarms`` every ``poll_s`` seconds for
the counters, ``status`` again at once after each finished part (the counters in
``status`` are authoritative: the view never counts parts itself), and the commands.

What it shows per station (one row; the selected one's last events and active alarms
below the table):

==============  ================================================================
column          source
==============  ================================================================
state, phase    ``state`` publications, else ``status``; ``gone`` when the
                station's liveliness token disappears (a daemon killed or stopped)
part            ``part`` (``pending_part`` after an arrow when a switch waits)
parts/min       ``status`` ``throughput[part].parts_per_min``
in, oriented,   ``status`` ``counters``
recovered,
rejected,
faults
alarms          the number of active alarms (query ``alarms``, then ``alarm``
                publications; ``status`` ``alarms_active`` otherwise); ``-`` when
                the station answers neither (a daemon without alarms)
last event      the last ``event`` publication: ``seq``, part, result
==============  ================================================================

Keys on the selected station: ``h`` hold, ``s`` start, ``p`` switch the part type (a
choice from the station's ``parts``), ``r`` reset, ``q`` quit; each command's reply is
shown in the message line (ok with the state reached, refused with the station's error,
or no reply).

Threading (STYLE.md example 5): Zenoh calls the subscriber callbacks on its own
threads; they only :meth:`~textual.message_pump.MessagePump.post_message` (thread safe)
a :class:`Publication` or :class:`Liveliness` message, handled on the app's loop.
Blocking queries run in worker threads (``asyncio.to_thread``); their results are
applied on the loop. Widgets are only ever touched from the loop.

The model (:class:`StationView` and the ``apply_*`` functions) is pure: what the app
draws is a function of what it heard.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
import time
from collections.abc import Callable, Coroutine, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, ClassVar

import zenoh
import zenoh.ext
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.message import Message
from textual.screen import ModalScreen
from textual.widgets import DataTable, Footer, Header, OptionList, Static
from textual.widgets.option_list import Option
from textual.worker import Worker

from celld.bus import undeclare_all
from celld.client import CellClient, station_name_problem

__all__ = [
    "COLUMNS",
    "GONE",
    "LAST_EVENTS",
    "CellTop",
    "Liveliness",
    "PartChoice",
    "Publication",
    "StationView",
    "apply_alarm",
    "apply_alarms",
    "apply_event",
    "apply_state",
    "apply_status",
    "command_text",
    "detail_text",
    "row_cells",
    "run_top",
]

#: The table's columns: (key, title).
COLUMNS: tuple[tuple[str, str], ...] = (
    ("station", "station"), ("state", "state"), ("phase", "phase"), ("part", "part"),
    ("rate", "parts/min"), ("in", "in"), ("oriented", "oriented"),
    ("recovered", "recovered"), ("rejected", "rejected"), ("faults", "faults"),
    ("alarms", "alarms"), ("last", "last event"),
)

#: Finished parts kept per station for the detail pane.
LAST_EVENTS = 8

#: The state shown for a station whose liveliness token disappeared.
GONE = "gone"


# ---------------------------------------------------------------------- the model


@dataclass(frozen=True, slots=True)
class StationView:
    """What the view knows of one station.

    Attributes
    ----------
    name : str
    alive : bool
        Its liveliness token is present; ``gone_at`` (Unix s) says since when it is not.
    status : mapping or None
        The last ``status`` reply (``ok`` true).
    state, phase, part : str or None
        The latest of the last ``state`` publication and the last status.
    state_t_s : float or None
        Station time (``t_s``) of the last ``state`` publication: a status reply older
        than it (sent before that transition) does not set state, phase and part.
    events : tuple of mapping
        The last finished parts (``event`` publications), newest first.
    alarms : tuple of mapping or None
        The active alarms (newest first), None while the station never answered
        ``alarms`` nor published an ``alarm``.
    """

    name: str
    alive: bool = True
    gone_at: float | None = None
    status: Mapping[str, Any] | None = None
    state: str | None = None
    phase: str | None = None
    part: str | None = None
    state_t_s: float | None = None
    events: tuple[Mapping[str, Any], ...] = ()
    alarms: tuple[Mapping[str, Any], ...] | None = None

    @property
    def parts(self) -> list[str]:
        """The station's part types (from its status)."""
        got = self.status.get("parts") if self.status else None
        return [str(p) for p in got] if isinstance(got, list) else []


def apply_status(v: StationView, doc: Mapping[str, Any]) -> StationView:
    """A status reply (ignored unless ``ok`` is true)."""
    if doc.get("ok") is not True:
        return v
    t_s = doc.get("t_s")
    if (v.state_t_s is not None and isinstance(t_s, int | float)
            and not isinstance(t_s, bool) and t_s < v.state_t_s):
        return replace(v, status=doc)  # asked before the last transition: keep its state
    return replace(v, status=doc, state=_str(doc.get("state")), phase=_str(doc.get("phase")),
                   part=_str(doc.get("part")))


def apply_state(v: StationView, doc: Mapping[str, Any]) -> StationView:
    """A ``state`` publication."""
    t_s = doc.get("t_s")
    return replace(v, state=_str(doc.get("state")), phase=_str(doc.get("phase")),
                   part=_str(doc.get("part")) or v.part,
                   state_t_s=float(t_s) if isinstance(t_s, int | float)
                   and not isinstance(t_s, bool) else None)


def apply_event(v: StationView, doc: Mapping[str, Any]) -> StationView:
    """An ``event`` publication (a finished part)."""
    return replace(v, events=(doc, *v.events)[:LAST_EVENTS])


def apply_alarms(v: StationView, doc: Mapping[str, Any]) -> StationView:
    """An ``alarms`` query reply (ignored unless ``ok`` is true)."""
    active = doc.get("active")
    if doc.get("ok") is not True or not isinstance(active, list):
        return v
    return replace(v, alarms=tuple(a for a in active if isinstance(a, Mapping)))


def apply_alarm(v: StationView, doc: Mapping[str, Any]) -> StationView:
    """An ``alarm`` publication: a raise adds it, an acknowledgement removes it."""
    others = tuple(a for a in v.alarms or () if a.get("id") != doc.get("id"))
    if doc.get("ack_time") is None:
        return replace(v, alarms=(doc, *others))
    return replace(v, alarms=others)


def _str(x: Any) -> str | None:
    return None if x is None else str(x)


def _num(x: Any) -> str:
    return "-" if x is None or isinstance(x, bool) else str(x)


def _alarm_count(v: StationView) -> str:
    if v.alarms is not None:
        return str(len(v.alarms))
    if v.status is not None and isinstance(v.status.get("alarms_active"), int):
        return str(v.status["alarms_active"])
    return "-"


def _rate(v: StationView) -> str:
    tp = v.status.get("throughput") if v.status else None
    part = tp.get(v.part) if isinstance(tp, Mapping) and v.part else None
    rate = part.get("parts_per_min") if isinstance(part, Mapping) else None
    return f"{rate:.1f}" if isinstance(rate, int | float) else "-"


def _event_text(ev: Mapping[str, Any]) -> str:
    return f"#{ev.get('seq')} {ev.get('part')} {ev.get('result')}"


def row_cells(v: StationView) -> dict[str, str]:
    """The table row of a station: column key -> text."""
    counters = v.status.get("counters") if v.status else None
    c: Mapping[str, Any] = counters if isinstance(counters, Mapping) else {}
    part = v.part or "-"
    pending = v.status.get("pending_part") if v.status else None
    if pending:
        part = f"{part} -> {pending}"
    return {
        "station": v.name,
        "state": (v.state or "?") if v.alive else GONE,
        "phase": v.phase or "-",
        "part": part,
        "rate": _rate(v),
        "in": _num(c.get("parts_in")),
        "oriented": _num(c.get("oriented")),
        "recovered": _num(c.get("recovered")),
        "rejected": _num(c.get("rejected")),
        "faults": _num(c.get("faults")),
        "alarms": _alarm_count(v),
        "last": _event_text(v.events[0]) if v.events else "-",
    }


def detail_text(v: StationView) -> str:
    """The detail pane of the selected station: its last events and active alarms."""
    lines = [f"{v.name}: " + (f"gone since {time.strftime('%H:%M:%S', time.localtime(v.gone_at))}"
                              if not v.alive and v.gone_at else
                              f"{v.state or '?'} / {v.phase or '-'}")]
    if v.status:
        for key in ("stop_reason", "last_reason"):
            if v.status.get(key):
                lines.append(f"  {key}: {v.status[key]}")
    lines.append("last events:" if v.events else "last events: -")
    for ev in v.events:
        cycle = ev.get("cycle_s")
        n = ev.get("actions")
        lines.append(f"  {_event_text(ev)}, {n} action{'' if n == 1 else 's'}"
                     + (f", {cycle:.1f} s" if isinstance(cycle, int | float) else "")
                     + (f" ({ev['reason']})" if ev.get("reason") else ""))
    if v.alarms is None:
        lines.append("active alarms: -")
    else:
        lines.append("active alarms:" if v.alarms else "active alarms: none")
        for a in v.alarms:
            at = a.get("time")
            when = (time.strftime("%H:%M:%S", time.localtime(at))
                    if isinstance(at, int | float) else "?")
            count = a.get("count")  # an alarm raised again while active is counted on it
            again = (f" (x{count}, last: {a.get('last_message')})"
                     if isinstance(count, int) and count > 1 else "")
            lines.append(f"  [{a.get('id')}] {when} {a.get('category')} {a.get('kind')}: "
                         f"{a.get('message')}{again}")
    return "\n".join(lines)


def command_text(station: str, command: str, reply: Mapping[str, Any]) -> str:
    """The message line for a command's reply."""
    if reply.get("ok") is True:
        got = ", ".join(f"{k} {reply[k]}" for k in ("state", "phase", "part")
                        if reply.get(k) is not None)
        return f"{station}: {command}: ok" + (f" ({got})" if got else "")
    if reply.get("timeout"):  # the error says "no reply within T s"
        return f"{station}: {command}: {reply.get('error')}"
    return f"{station}: {command}: refused: {reply.get('error')}"


# ---------------------------------------------------------------------- messages


class Publication(Message):
    """A sample on ``celld/<cell>/<station>/<topic>`` (posted from a Zenoh thread)."""

    def __init__(self, station: str, topic: str, doc: Mapping[str, Any]) -> None:
        super().__init__()
        self.station, self.topic, self.doc = station, topic, doc


class Liveliness(Message):
    """A station's liveliness token appeared (``alive``) or disappeared."""

    def __init__(self, station: str, alive: bool) -> None:
        super().__init__()
        self.station, self.alive = station, alive


# ---------------------------------------------------------------------- the app


class PartChoice(ModalScreen[str | None]):
    """Choose one of the selected station's part types (Enter), or cancel (Escape)."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]
    DEFAULT_CSS = """
    PartChoice { align: center middle; }
    PartChoice > OptionList { width: 40; height: auto; max-height: 16; border: round $accent; }
    """

    def __init__(self, station: str, parts: Sequence[str], current: str | None) -> None:
        super().__init__()
        self._station, self._parts, self._current = station, list(parts), current

    def compose(self) -> ComposeResult:
        ol = OptionList(*[Option(p, id=p) for p in self._parts], id="parts")
        ol.border_title = f"part type of {self._station}"
        yield ol

    def on_mount(self) -> None:
        ol = self.query_one(OptionList)
        if self._current in self._parts:
            ol.highlighted = self._parts.index(self._current)
        ol.focus()

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(event.option.id)

    def action_cancel(self) -> None:
        self.dismiss(None)


class CellTop(App[None]):
    """The live cell view.

    Parameters
    ----------
    session : zenoh.Session
        An open client session (the caller closes it after the app exits).
    cell : str
    timeout : float
        Seconds to wait for a station's reply to a query.
    poll_s : float
        Seconds between status (and alarms) polls of every station alive.
    """

    TITLE = "celld top"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("h", "command('hold')", "Hold"),
        Binding("s", "command('start')", "Start"),
        Binding("p", "part", "Part type"),
        Binding("r", "command('reset')", "Reset"),
        Binding("q", "quit", "Quit"),
    ]
    DEFAULT_CSS = """
    #stations { height: 1fr; }
    #detail { height: auto; max-height: 14; border-top: solid $accent; padding: 0 1; }
    #message { height: 1; padding: 0 1; background: $boost; }
    """

    def __init__(self, session: zenoh.Session, cell: str, *, timeout: float = 3.0,
                 poll_s: float = 2.0) -> None:
        super().__init__()
        self.session = session
        self.cell = cell
        self.client = CellClient(session, cell, timeout=timeout)
        self.poll_s = poll_s
        self.views: dict[str, StationView] = {}
        self.sub_title = f"cell {cell}"
        self._decls: list[Any] = []
        self._refreshing: set[str] = set()
        self._again: dict[str, bool] = {}  # station -> alarms too, after the one in flight
        self._polling = False
        self._shown: dict[str, tuple[str, dict[str, str]]] = {}  # row -> (style, cells)

    # -- layout

    def compose(self) -> ComposeResult:
        yield Header()
        # Kept: a reply that comes in while the app exits is dropped (is_attached).
        self._table: DataTable[str | Text] = DataTable(id="stations", cursor_type="row",
                                                       zebra_stripes=True)
        for key, title in COLUMNS:
            self._table.add_column(title, key=key)
        self._detail = Static("", id="detail")
        self._message = Static("waiting for stations ...", id="message")
        with Vertical():
            yield self._table
            yield self._detail
            yield self._message
        yield Footer()

    def on_mount(self) -> None:
        prefix = f"celld/{self.cell}"

        def on_sample(sample: zenoh.Sample) -> None:  # a Zenoh thread
            parts = str(sample.key_expr).split("/")
            try:
                doc = json.loads(sample.payload.to_bytes())
            except (ValueError, RecursionError):  # not JSON, or nested too deeply
                return
            if isinstance(doc, dict) and station_name_problem(parts[-2]) is None:
                self._post(Publication(parts[-2], parts[-1], doc))

        def on_token(sample: zenoh.Sample) -> None:  # a Zenoh thread
            station = str(sample.key_expr).split("/")[-2]
            # A token on a wildcard key names no station (a query on it would reach all).
            if station_name_problem(station) is None:
                self._post(Liveliness(station, sample.kind == zenoh.SampleKind.PUT))

        for topic in ("state", "alarm"):
            self._decls.append(self.session.declare_subscriber(f"{prefix}/*/{topic}",
                                                               on_sample))
        # The stations' advanced publishers keep a cache (celld.bus): the last events of
        # a station already running, or appearing later, are shown from it at once.
        self._decls.append(zenoh.ext.declare_advanced_subscriber(
            self.session, f"{prefix}/*/event", on_sample,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True,
                                            max_samples=LAST_EVENTS)))
        self._decls.append(self.session.liveliness().declare_subscriber(
            f"{prefix}/*/alive", on_token, history=True))
        self.set_interval(self.poll_s, self._poll)
        self.call_later(self._poll)

    def on_unmount(self) -> None:
        undeclare_all(self._decls)
        self._decls.clear()

    def _post(self, message: Message) -> None:
        """From a Zenoh thread: hand a message to the app's loop (never raises)."""
        with contextlib.suppress(RuntimeError):  # the loop closed: the app is exiting
            self.post_message(message)

    # -- what the view hears

    def on_liveliness(self, msg: Liveliness) -> None:
        v = self.views.get(msg.station, StationView(msg.station))
        if msg.alive:
            # A new token may be a restarted daemon: its station clock starts again.
            self._update(replace(v, alive=True, gone_at=None, state_t_s=None))
            self.message(f"{msg.station}: alive")
            self._refresh(msg.station, alarms=True)
        else:
            self._update(replace(v, alive=False, gone_at=time.time()))
            self.message(f"{msg.station}: gone (its liveliness token disappeared)")

    def on_publication(self, msg: Publication) -> None:
        v = self.views.get(msg.station)
        if v is None:  # a publication before the token: the token follows
            v = StationView(msg.station)
        apply = {"state": apply_state, "event": apply_event, "alarm": apply_alarm}
        self._update(apply[msg.topic](v, msg.doc))
        if msg.topic == "event":  # the counters changed: status is their authority
            self._refresh(msg.station)

    def _update(self, v: StationView) -> None:
        self.views[v.name] = v
        table = self._table
        if not table.is_attached:  # the app is exiting (a reply came in late)
            return
        cells = row_cells(v)
        style = "dim" if not v.alive else ""
        shown = self._shown.get(v.name)
        if v.name not in table.rows:
            table.add_row(*(Text(cells[k], style=style) for k, _ in COLUMNS), key=v.name)
            table.sort("station", key=str)  # the cells are rich Text
        else:  # only the cells that changed (a transition changes one or two)
            for k, _ in COLUMNS:
                if shown is None or shown[0] != style or shown[1].get(k) != cells[k]:
                    table.update_cell(v.name, k, Text(cells[k], style=style),
                                      update_width=True)
        self._shown[v.name] = (style, cells)
        if self.selected() == v.name:
            self._show_detail()

    def _show_detail(self) -> None:
        name = self.selected()
        self._detail.update(detail_text(self.views[name]) if name in self.views else "")

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self._show_detail()

    def message(self, text: str) -> None:
        """Show ``text`` in the message line."""
        if self._message.is_attached:
            self._message.update(Text(f"{time.strftime('%H:%M:%S')} {text}"))

    def selected(self) -> str | None:
        """The selected station's name (None while the table is empty)."""
        table = self._table
        if table.row_count == 0:
            return None
        key = table.coordinate_to_cell_key(table.cursor_coordinate).row_key
        return None if key.value is None else str(key.value)

    # -- queries (blocking: in worker threads, results applied on the loop)

    def _spawn(self, work: Callable[[], Coroutine[Any, Any, None]], group: str) -> None:
        """Run ``work`` in a worker; its coroutine is made when the worker starts, so an
        app that exits first leaves none un-awaited."""
        # The annotation picks run_worker's result type (mypy infers Never from the union).
        worker: Worker[None] = self.run_worker(work, group=group)
        worker.name = group

    def _alive_names(self) -> list[str]:
        return sorted(n for n, v in self.views.items() if v.alive)

    async def _ask(self, names: Sequence[str], key: str,
                   payload: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
        """``CellClient.query`` in a worker thread; a Zenoh error (the session closing)
        becomes each station's refusal instead of ending the app."""
        try:
            return await asyncio.to_thread(self.client.query, names, key, payload)
        except zenoh.ZError as exc:
            return {name: {"ok": False, "error": f"zenoh: {exc}"} for name in names}

    async def _poll(self) -> None:
        if self._polling:  # the previous poll still waits for a reply
            return
        names = self._alive_names()
        if not names:
            return
        self._polling = True
        try:
            status, alarms = await asyncio.gather(self._ask(names, "status"),
                                                  self._ask(names, "alarms"))
        finally:
            self._polling = False
        for name in names:
            v = self.views.get(name)
            if v is None:
                continue
            v = apply_status(v, status.get(name, {}))
            self._update(apply_alarms(v, alarms.get(name, {})))

    def _refresh(self, name: str, *, alarms: bool = False) -> None:
        """Query ``name``'s status (and its alarms) now: one refresh in flight per
        station; a request while one is in flight makes one more follow it."""
        if name in self._refreshing:
            self._again[name] = self._again.get(name, False) or alarms
            return
        self._refreshing.add(name)
        self._spawn(partial(self._refresh_of, name, alarms), "refresh")

    async def _refresh_of(self, name: str, alarms: bool) -> None:
        try:
            while True:
                if alarms:
                    got, listed = await asyncio.gather(self._ask([name], "status"),
                                                       self._ask([name], "alarms"))
                else:
                    got, listed = await self._ask([name], "status"), {}
                v = self.views.get(name)
                if v is not None and v.alive:
                    v = apply_status(v, got.get(name, {}))
                    self._update(apply_alarms(v, listed.get(name, {})))
                if name not in self._again:
                    return
                alarms = self._again.pop(name)
        finally:
            self._refreshing.discard(name)

    # -- commands

    def _target(self, command: str) -> StationView | None:
        """The selected station, if a command can go to it (else say why)."""
        name = self.selected()
        v = self.views.get(name) if name is not None else None
        if v is None:
            self.message(f"{command}: no station selected")
        elif not v.alive:
            self.message(f"{v.name}: gone: {command} not sent")
            return None
        return v

    def action_command(self, command: str) -> None:
        v = self._target(command)
        if v is None:
            return
        name = v.name
        self.message(f"{name}: {command} ...")
        self._spawn(partial(self._command, name, command), "command")

    def action_part(self) -> None:
        v = self._target("part")
        if v is None:
            return
        name = v.name
        if not v.parts:
            self.message(f"{name}: part: its part types are not known yet (no status)")
            return

        def chosen(part: str | None) -> None:
            if part is not None:
                self.message(f"{name}: part {part} ...")
                self._spawn(partial(self._command, name, "part", {"part": part}), "command")

        self.push_screen(PartChoice(name, v.parts, v.part), chosen)

    async def _command(self, name: str, command: str,
                       payload: Mapping[str, Any] | None = None) -> None:
        reply = (await self._ask([name], f"cmd/{command}", payload)).get(name, {})
        label = f"part {payload['part']}" if payload and "part" in payload else command
        self.message(command_text(name, label, reply))
        self._refresh(name)


def run_top(session: zenoh.Session, cell: str, *, timeout: float = 3.0,
            poll_s: float = 2.0) -> int:
    """Run the view until ``q`` (``celld ctl top``): exit code 0; 1 (a line on stderr)
    without a terminal on stdin and stdout, or for a ``poll_s`` that is not positive."""
    if not poll_s > 0:
        print(f"celld ctl top: --poll must be a positive number of seconds, got {poll_s}",
              file=sys.stderr)
        return 1
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        print("celld ctl top: needs a terminal on stdin and stdout (for scripts: celld ctl "
              "status, celld ctl watch)", file=sys.stderr)
        return 1
    CellTop(session, cell, timeout=timeout, poll_s=poll_s).run()
    return 0
