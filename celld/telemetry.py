"""Rerun telemetry: fence angle, belt, curtain beams, part outlines, the plan tree, events.

Off unless the cell file's ``[rerun]`` table (or ``celld run --rerun TARGET``, which
stands for it) names a ``file`` (an ``.rrd`` recording) or a ``connect`` address (a
viewer's gRPC proxy on loopback, e.g. ``rerun+http://127.0.0.1:9876/proxy``; validation
refuses other hosts). The SDK's own gRPC and web-viewer servers bind every interface and
are never used; the viewer is never spawned.

The recording opens with a blueprint (:func:`blueprint`), so a viewer shows one tab per
station: the fence and part view (part outlines on the fence, the curtain's beams), the
curtain readings, the plan tree, the counters, fence and belt, and the events.

Entity paths, per station ``<s>``, on the ``station_time`` timeline (station seconds):

* ``<s>/fence/angle_deg`` (Scalars): every commanded fence angle;
* ``<s>/fence/line`` (LineStrips2D, static): the fence, y = 0 in the part view;
* ``<s>/belt/speed_mm_s`` (Scalars): when the belt starts and stops;
* ``<s>/curtain/reading`` (Scalars) and ``<s>/curtain/beams`` (LineStrips2D, blocked
  beams red): every sensing;
* ``<s>/part/candidates`` (LineStrips2D): outlines of every state the plan says the
  part may be in at the current node, resting on the fence (y = 0);
* ``<s>/plan`` (GraphNodes / GraphEdges): the plan tree, the current node highlighted;
* ``<s>/events`` (TextLog): transitions and finished parts;
* ``<s>/cycle_s`` (Scalars): each finished part's cycle time;
* ``<s>/counters/parts`` (Scalars): the part's number (``seq``, persisted across
  restarts) at each finished part; ``<s>/counters/<result>`` (``oriented``,
  ``recognized``, ``recovered``, ``rejected``): parts of that result since the recording
  began (the ``status`` counters stay authoritative).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import structlog

from celld.config import RerunConfig
from planning.orienting.execution import ExecutablePlan
from planning.orienting.plan import Act, Goal, Node

if TYPE_CHECKING:
    import rerun.blueprint as rrb

__all__ = ["NullTelemetry", "RerunTelemetry", "blueprint"]

log = structlog.get_logger("celld.telemetry")

#: How long closing the recording may take (s): part of the daemon's 10 s stop budget.
CLOSE_BUDGET_S = 1.5

_RED = (220, 50, 50)
_GREY = (150, 150, 150)
_BLUE = (60, 120, 220)
_CURRENT = (255, 170, 0)
_FENCE = (230, 230, 230)
#: Half the length of the fence and the beams in the part view (mm).
_HALF_WIDTH_MM = 60.0


def blueprint(stations: Sequence[str]) -> rrb.Blueprint:
    """The viewer layout: one tab per station (entity paths in the module docstring).

    Left, the fence and part view (``<s>/part/**``, ``<s>/curtain/beams``,
    ``<s>/fence/line``) above the curtain readings; right, the plan tree above the
    counters, the fence angle and belt speed, and the event log.
    """
    import rerun.blueprint as rrb

    def tab(s: str) -> rrb.Container:
        return rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name=f"{s}: fence and part", origin=s,
                                  contents=[f"{s}/part/**", f"{s}/curtain/beams",
                                            f"{s}/fence/line"]),
                rrb.TimeSeriesView(name=f"{s}: curtain reading",
                                   origin=f"{s}/curtain/reading"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.GraphView(name=f"{s}: plan", origin=f"{s}/plan"),
                rrb.Horizontal(
                    rrb.TimeSeriesView(name=f"{s}: counters", origin=f"{s}/counters"),
                    rrb.TimeSeriesView(name=f"{s}: fence and belt", origin=s,
                                       contents=[f"{s}/fence/angle_deg",
                                                 f"{s}/belt/speed_mm_s", f"{s}/cycle_s"]),
                ),
                rrb.TextLogView(name=f"{s}: events", origin=f"{s}/events"),
            ),
            name=s,
        )

    tabs = [tab(s) for s in stations]
    root: rrb.Container = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs)
    return rrb.Blueprint(root, rrb.TimePanel(state="collapsed"))


def _outline_on_fence(vertices: np.ndarray, com: np.ndarray, theta_deg: float) -> np.ndarray:
    """The outline at ``theta_deg`` about its com, shifted to rest on y = 0, closed."""
    t = math.radians(theta_deg)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    p = (vertices - com) @ rot.T
    p[:, 1] -= p[:, 1].min()
    return np.vstack([p, p[:1]])


class NullTelemetry:
    """A telemetry sink that ignores everything: subclasses override what they keep
    (the daemon's Zenoh publisher, the tests' recorders, the benchmarks' counters)."""

    def state(self, station: str, doc: Mapping[str, Any]) -> None:
        return None

    def event(self, station: str, doc: Mapping[str, Any]) -> None:
        return None

    def sensor(self, station: str, doc: Mapping[str, Any]) -> None:
        return None

    def motion(self, station: str, fence_deg: float, t_s: float) -> None:
        return None

    def belt(self, station: str, speed_mm_s: float, t_s: float) -> None:
        return None

    def plan(self, station: str, ex: ExecutablePlan, node: Any) -> None:
        return None


class RerunTelemetry:
    """One Rerun recording for the cell (thread: the event loop).

    ``stations``: the cell's station names; when given, the recording starts with the
    :func:`blueprint` of their views and each station's fence line.
    """

    def __init__(self, cfg: RerunConfig, cell: str, stations: Sequence[str] = ()) -> None:
        import rerun as rr  # only when configured: the SDK is large

        self._rr = rr
        self.stream = rr.RecordingStream("celld", recording_id=f"celld-{cell}",
                                         send_properties=False)
        sinks: list[Any] = []
        if cfg.file:
            sinks.append(rr.FileSink(cfg.file))
        if cfg.connect:
            sinks.append(rr.GrpcSink(cfg.connect))
        self.stream.set_sinks(*sinks)
        self._plan_logged: dict[str, int] = {}
        self._node_ids: dict[str, dict[int, str]] = {}
        self._results: dict[str, dict[str, int]] = {}
        if stations:
            self.stream.send_blueprint(blueprint(stations))
            for s in stations:
                self.stream.log(f"{s}/fence/line", rr.LineStrips2D(
                    [[[-_HALF_WIDTH_MM, 0.0], [_HALF_WIDTH_MM, 0.0]]], colors=[_FENCE],
                    radii=0.8, labels=["fence"]), static=True)

    def _time(self, t_s: float) -> None:
        self.stream.set_time("station_time", duration=float(t_s))

    def state(self, station: str, doc: Mapping[str, Any]) -> None:
        self._time(float(doc.get("t_s", 0.0)))
        text = f"{doc.get('previous')} -> {doc.get('state')} ({doc.get('phase')}) on " \
               f"{doc.get('event')}" + (f": {doc['reason']}" if doc.get("reason") else "")
        level = "WARN" if doc.get("phase") in ("recovering", "faulted") else "INFO"
        self.stream.log(f"{station}/events", self._rr.TextLog(text, level=level))

    def event(self, station: str, doc: Mapping[str, Any]) -> None:
        rr = self._rr
        text = (f"part {doc.get('seq')} {doc.get('part')}: {doc.get('result')} after "
                f"{doc.get('actions')} action(s), {doc.get('cycle_s')} s, edge "
                f"{doc.get('final_edge')}")
        level = "WARN" if doc.get("result") == "rejected" else "INFO"
        self.stream.log(f"{station}/events", rr.TextLog(text, level=level))
        if doc.get("cycle_s") is not None and doc.get("result") != "rejected":
            self.stream.log(f"{station}/cycle_s", rr.Scalars(float(doc["cycle_s"])))
        if isinstance(doc.get("seq"), int):
            self.stream.log(f"{station}/counters/parts", rr.Scalars(float(doc["seq"])))
        result = doc.get("result")
        if isinstance(result, str):
            tally = self._results.setdefault(station, {})
            tally[result] = tally.get(result, 0) + 1
            self.stream.log(f"{station}/counters/{result}", rr.Scalars(float(tally[result])))

    def sensor(self, station: str, doc: Mapping[str, Any]) -> None:
        rr = self._rr
        self._time(float(doc.get("t_s", 0.0)))
        self.stream.log(f"{station}/curtain/reading", rr.Scalars(float(doc["reading"])))
        beams = int(doc["beams"])
        mask = int(doc["mask"])
        strips = [[[-_HALF_WIDTH_MM, 1.0 + 2.0 * k], [_HALF_WIDTH_MM, 1.0 + 2.0 * k]]
                  for k in range(beams)]
        colors = [_RED if (mask >> k) & 1 else _GREY for k in range(beams)]
        self.stream.log(f"{station}/curtain/beams",
                        rr.LineStrips2D(strips, colors=colors, radii=0.3))

    def motion(self, station: str, fence_deg: float, t_s: float) -> None:
        self._time(t_s)
        self.stream.log(f"{station}/fence/angle_deg", self._rr.Scalars(float(fence_deg)))

    def belt(self, station: str, speed_mm_s: float, t_s: float) -> None:
        self._time(t_s)
        self.stream.log(f"{station}/belt/speed_mm_s", self._rr.Scalars(float(speed_mm_s)))

    def plan(self, station: str, ex: ExecutablePlan, node: Any) -> None:
        rr = self._rr
        if self._plan_logged.get(station) != id(ex):
            self._log_tree(station, ex)
        ids = self._node_ids[station]
        current = ids.get(id(node))
        names = list(dict.fromkeys(ids.values()))
        colors = [_CURRENT if nid == current else _BLUE for nid in names]
        self.stream.log(f"{station}/plan", rr.GraphNodes(names, colors=colors))
        states = ex.states.get(id(node), frozenset())
        strips, labels = [], []
        for s in sorted(states):
            st = ex.model.states[s]
            part = ex.part(st.part)
            strips.append(_outline_on_fence(part.vertices, part.com, st.theta_deg))
            labels.append(f"{st.part} {st.edge}")
        self.stream.log(f"{station}/part/candidates",
                        rr.LineStrips2D(strips, labels=labels, radii=0.4))

    def _log_tree(self, station: str, ex: ExecutablePlan) -> None:
        rr = self._rr
        ids: dict[int, str] = {}
        labels: dict[str, str] = {}
        edges: list[tuple[str, str]] = []

        def walk(node: Node, name: str, label: str) -> None:
            ids[id(node)] = name
            labels[name] = label
            for k, b in enumerate(node.branches):
                child = f"{name}.{k}"
                reading = "any" if b.reading is None else f"{b.reading[0]}..{b.reading[1]}"
                edges.append((name, child))
                if isinstance(b.then, Goal):
                    ids[id(b.then)] = child
                    labels[child] = f"{reading}: goal {b.then.part} {list(b.then.edge)}"
                else:
                    assert isinstance(b.then, Act)
                    walk(b.then.next, child, f"{reading}: turn {b.then.action_deg:+.1f} deg")

        walk(ex.plan.root, "root", "catch, read")
        self._node_ids[station] = ids
        self.stream.log(f"{station}/plan",
                        rr.GraphNodes(list(labels), labels=list(labels.values())),
                        rr.GraphEdges(edges, graph_type="directed"))
        self._plan_logged[station] = id(ex)

    def close(self, timeout_s: float = CLOSE_BUDGET_S) -> bool:
        """Flush and close the sinks within about ``timeout_s``; False when the SDK
        could not close them in time (a viewer address that accepts the connection but
        never answers: rerun-sdk 0.41's ``disconnect`` then waits forever, and so would
        its exit hook; the caller must then leave with ``os._exit``)."""
        try:
            self.stream.flush(timeout_sec=timeout_s / 2)
        except Exception as exc:  # the SDK raises a bare error when a viewer is unreachable
            log.warning("rerun: flush failed", error=str(exc))
        closer = threading.Thread(target=self.stream.disconnect, name="rerun-close",
                                  daemon=True)
        closer.start()
        closer.join(timeout_s / 2)
        if closer.is_alive():
            log.error("rerun: the sinks did not close in time; the recording may be cut "
                      "short", seconds=timeout_s)
            return False
        return True

