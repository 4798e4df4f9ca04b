"""Rerun telemetry: fence angle, belt, curtain beams, part outlines, the plan tree, events.

Off unless the cell file's ``[rerun]`` table names a ``file`` (an ``.rrd`` recording)
or a ``connect`` address (a viewer's gRPC proxy on loopback, e.g.
``rerun+http://127.0.0.1:9876/proxy``; config validation refuses other hosts). The
SDK's own gRPC and web-viewer servers bind every interface and are
never used; the viewer is never spawned.

Entity paths, per station ``<s>``, on the ``station_time`` timeline (station seconds):

* ``<s>/fence/angle_deg`` (Scalars): every commanded fence angle;
* ``<s>/belt/speed_mm_s`` (Scalars): when the belt starts and stops;
* ``<s>/curtain/reading`` (Scalars) and ``<s>/curtain/beams`` (LineStrips2D, blocked
  beams red): every sensing;
* ``<s>/part/candidates`` (LineStrips2D): outlines of every state the plan says the
  part may be in at the current node, resting on the fence (y = 0);
* ``<s>/plan`` (GraphNodes / GraphEdges): the plan tree, the current node highlighted;
* ``<s>/events`` (TextLog): transitions and finished parts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from celld.config import RerunConfig
from planning.orienting.execution import ExecutablePlan
from planning.orienting.plan import Act, Goal, Node

__all__ = ["NullTelemetry", "RerunTelemetry"]

_RED = (220, 50, 50)
_GREY = (150, 150, 150)
_BLUE = (60, 120, 220)
_CURRENT = (255, 170, 0)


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
    """One Rerun recording for the cell (thread: the event loop)."""

    def __init__(self, cfg: RerunConfig, cell: str) -> None:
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

    def sensor(self, station: str, doc: Mapping[str, Any]) -> None:
        rr = self._rr
        self._time(float(doc.get("t_s", 0.0)))
        self.stream.log(f"{station}/curtain/reading", rr.Scalars(float(doc["reading"])))
        beams = int(doc["beams"])
        mask = int(doc["mask"])
        strips = [[[-60.0, 1.0 + 2.0 * k], [60.0, 1.0 + 2.0 * k]] for k in range(beams)]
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

    def close(self) -> None:
        try:
            self.stream.flush(timeout_sec=2.0)
        finally:
            self.stream.disconnect()

