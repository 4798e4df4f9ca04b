"""PNG plots a part designer reads at a glance: the part, its radius, push and
push-diameter functions with the resting ranges, and an orienting plan's tree.

Matplotlib is used through :class:`matplotlib.figure.Figure` and the Agg canvas only (no
``pyplot``, no global state, no GUI), so plotting is safe in any thread and never opens
a window. Every function writes one PNG and returns its path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from planning.mechanics.push import EdgeClass, PushAlign
from planning.orienting.build import readings
from planning.orienting.plan import Act, Goal, Node, Plan
from planning.orienting.sensor import Curtain

__all__ = [
    "plot_design",
    "plot_part",
    "plot_plan_tree",
    "plot_push_diameter_function",
    "plot_push_function",
    "plot_radius_function",
    "reading_labels",
]

_DPI = 110
#: Outlines with more vertices than this get no vertex numbers and only stable edges
#: labelled (the labels would hide the part).
_MAX_LABELS = 40
#: Plan trees with more steps than this are drawn as dots and lines only (the text
#: rendering of ``celld plan`` has the details).
_MAX_TREE_BOXES = 250
_STATE_COLOURS = (
    "#4e79a7",
    "#f28e2b",
    "#59a14f",
    "#e15759",
    "#76b7b2",
    "#edc948",
    "#b07aa1",
    "#ff9da7",
    "#9c755f",
    "#bab0ac",
)


def _colour(k: int) -> str:
    return _STATE_COLOURS[k % len(_STATE_COLOURS)]


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
    return path


def _edge_label(edge: tuple[int, int]) -> str:
    return f"({edge[0]},{edge[1]})"


def _shade_resting_ranges(ax: Axes, pa: PushAlign, *, labels: bool) -> None:
    """Colour each resting range (wrapped into [0, 360)) and mark its boundaries."""
    for k in range(pa.n_states):
        lo, hi = float(pa.resting_lo_deg[k]), float(pa.resting_hi_deg[k])
        for shift in (-360.0, 0.0, 360.0):
            a, b = max(lo + shift, 0.0), min(hi + shift, 360.0)
            if b > a:
                ax.axvspan(a, b, color=_colour(k), alpha=0.13, lw=0)
    for m in pa.maxima_deg:
        ax.axvline(float(m), color="0.35", lw=0.8, ls="-")
    for m in pa.metastable_deg:
        ax.axvline(float(m), color="#e15759", lw=0.8, ls=":")
    if labels:
        for k, e in enumerate(pa.edges):
            ax.annotate(
                _edge_label(e),
                (float(pa.theta_deg[k]), 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(0, -12),
                textcoords="offset points",
                ha="center",
                fontsize=8,
                color=_colour(k),
            )


def _theta_axis(ax: Axes) -> None:
    ax.set_xlim(0.0, 360.0)
    ax.set_xticks(np.arange(0, 361, 45))
    ax.set_xlabel("initial orientation theta (deg)")
    ax.grid(True, alpha=0.25)


def plot_radius_function(pa: PushAlign, path: Path) -> Path:
    """Radius (com height above the fence) against orientation, with resting ranges.

    Minima (x) are the stable orientations, the solid bars the radius maxima that bound
    the resting ranges, dotted red bars metastable edges.
    """
    fig = Figure(figsize=(8.0, 3.6))
    ax = fig.add_subplot()
    th = np.linspace(0.0, 360.0, 3601)
    ax.plot(th, pa.radius(th), color="k", lw=1.2)
    ax.plot(pa.theta_deg, pa.radius_mm, "x", color="k", ms=8, mew=2, label="stable")
    mx = pa.maxima_deg
    ax.plot(mx, pa.radius(mx), "|", color="0.35", ms=12, mew=2, label="radius maximum")
    _shade_resting_ranges(ax, pa, labels=True)
    _theta_axis(ax)
    ax.set_ylabel("radius (mm)")
    ax.set_title(f"{pa.part.name}: radius function and resting ranges")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_push_function(pa: PushAlign, path: Path) -> Path:
    """Resting orientation after a catch against the initial orientation (§5.2.2)."""
    fig = Figure(figsize=(8.0, 3.6))
    ax = fig.add_subplot()
    th = np.linspace(0.0, 360.0, 7201)
    ax.plot(th, np.mod(pa.push(th), 360.0), ".", ms=1.5, color="k")
    ax.plot(pa.theta_deg, pa.theta_deg, "x", color="k", ms=8, mew=2)
    _shade_resting_ranges(ax, pa, labels=True)
    _theta_axis(ax)
    ax.set_ylim(0.0, 360.0)
    ax.set_yticks(np.arange(0, 361, 90))
    ax.set_ylabel("resting orientation (deg)")
    ax.set_title(f"{pa.part.name}: push function")
    fig.tight_layout()
    return _save(fig, path)


def reading_labels(pa: PushAlign, curtain: Curtain) -> list[str]:
    """Each state's reading range as the plot labels it (``"12"``, ``"12..13"``): the
    model's own ranges (:func:`planning.orienting.build.readings`: a diameter within
    tolerance of a beam holds both readings), not the nominal diameter's."""
    return [f"{lo}" if lo == hi else f"{lo}..{hi}"
            for lo, hi in (map(int, r) for r in readings(pa, curtain))]


def plot_push_diameter_function(
    pa: PushAlign, path: Path, *, curtain: Curtain | None = None
) -> Path:
    """Diameter of the resting part against the initial orientation (§5.2.2), with the
    curtain's beam heights and each state's reading range."""
    fig = Figure(figsize=(8.0, 3.8))
    ax = fig.add_subplot()
    th = np.linspace(0.0, 360.0, 7201)
    d = pa.diameter_mm[pa.state_of(th)]
    ax.plot(th, d, ".", ms=1.5, color="k")
    ax.plot(pa.theta_deg, pa.diameter_mm, "x", color="k", ms=8, mew=2)
    _shade_resting_ranges(ax, pa, labels=False)
    lo_d, hi_d = float(np.min(pa.diameter_mm)), float(np.max(pa.diameter_mm))
    pad = max(1.0, 0.15 * (hi_d - lo_d))
    ax.set_ylim(lo_d - pad, hi_d + pad)
    if curtain is not None:
        for h in curtain.heights_mm:
            if lo_d - pad <= h <= hi_d + pad:
                ax.axhline(float(h), color="#4e79a7", lw=0.5, alpha=0.5)
        for k, text in enumerate(reading_labels(pa, curtain)):
            ax.annotate(
                f"{_edge_label(pa.edges[k])}: {text}",
                (float(pa.theta_deg[k]), float(pa.diameter_mm[k])),
                xytext=(0, 6),
                textcoords="offset points",
                ha="center",
                fontsize=7,
                color=_colour(k),
            )
    _theta_axis(ax)
    ax.set_ylabel("resting diameter (mm)")
    title = f"{pa.part.name}: push-diameter function"
    if curtain is not None:
        title += " (blue: beam heights; labels: edge: readings)"
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_part(pa: PushAlign, path: Path) -> Path:
    """The outline, its convex hull, the centre of mass and every hull edge by class."""
    part = pa.part
    fig = Figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot()
    v = np.vstack([part.vertices, part.vertices[:1]])
    ax.fill(v[:, 0], v[:, 1], color="0.85", zorder=1)
    ax.plot(v[:, 0], v[:, 1], color="0.3", lw=1.0, zorder=2)
    styles = {
        EdgeClass.STABLE: ("#59a14f", "-", 2.8),
        EdgeClass.UNSTABLE: ("0.5", "--", 1.2),
        EdgeClass.METASTABLE: ("#e15759", ":", 2.2),
    }
    stable = {e: k for k, e in enumerate(pa.edges)}
    # One collection per class: a 10,000-vertex outline draws in well under a second.
    label_all = len(part.hull) <= _MAX_LABELS
    for cls, (colour, ls, lw) in styles.items():
        edges = [e for e, c in zip(part.hull_edges, pa.edge_class, strict=True) if c is cls]
        if not edges:
            continue
        segs = [(tuple(part.vertices[i]), tuple(part.vertices[j])) for i, j in edges]
        ax.add_collection(
            LineCollection(segs, colors=colour, linestyles=ls, linewidths=lw, zorder=3)
        )
        for e in edges:
            if e in stable or label_all:
                mid = 0.5 * (part.vertices[e[0]] + part.vertices[e[1]])
                note = _edge_label(e) + (f" s{stable[e]}" if e in stable else "")
                ax.annotate(note, tuple(mid), fontsize=7, ha="center", color=colour, zorder=5)
    if len(part.vertices) <= _MAX_LABELS:
        for i, p in enumerate(part.vertices):
            ax.annotate(str(i), tuple(p), xytext=(3, 3), textcoords="offset points", fontsize=7)
    ax.plot(*part.com, "o", color="k", ms=5, zorder=6)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.25)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"{part.name}: green stable, grey unstable, red metastable", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


# ---------------------------------------------------------------------- plan tree


@dataclass(slots=True)
class _Box:
    text: str
    kind: str  # "catch", "act" or "goal"
    depth: int
    x: float = 0.0
    children: list[tuple[str, _Box]] | None = None


def _fmt(x: float) -> str:
    return f"{x:+.1f}"


def _tree(node: Node, label: str, kind: str, depth: int) -> _Box:
    box = _Box(label, kind, depth, children=[])
    assert box.children is not None
    for br in node.branches:
        reading = (
            ""
            if br.reading is None
            else (
                f"r={br.reading[0]}"
                if br.reading[0] == br.reading[1]
                else f"r={br.reading[0]}..{br.reading[1]}"
            )
        )
        step = br.then
        if isinstance(step, Goal):
            child = _Box(
                f"goal {step.part}\nedge {_edge_label(step.edge)}\n{step.theta_deg:.1f} deg",
                "goal",
                depth + 1,
                children=[],
            )
        else:
            assert isinstance(step, Act)
            child = _tree(step.next, f"turn {_fmt(step.action_deg)} deg\ncatch", "act", depth + 1)
        box.children.append((reading, child))
    return box


def _layout(box: _Box, next_x: list[float]) -> None:
    assert box.children is not None
    if not box.children:
        box.x = next_x[0]
        next_x[0] += 1.0
        return
    for _, c in box.children:
        _layout(c, next_x)
    xs = [c.x for _, c in box.children]
    box.x = 0.5 * (min(xs) + max(xs))


def _walk(box: _Box) -> Sequence[_Box]:
    out = [box]
    assert box.children is not None
    for _, c in box.children:
        out.extend(_walk(c))
    return out


def plot_plan_tree(plan: Plan, path: Path) -> Path:
    """The plan as a tree: catch, branch on the reading, turn, catch again, goal."""
    root = _tree(plan.root, "catch\n(part arrives)", "catch", 0)
    _layout(root, [0.0])
    boxes = _walk(root)
    leaves = sum(1 for b in boxes if not b.children)
    depth = max(b.depth for b in boxes)
    width = min(40.0, max(5.0, 1.5 * leaves + 1.0))
    height = min(30.0, max(3.0, 1.5 * (depth + 1) + 1.0))
    fig = Figure(figsize=(width, height))
    ax = fig.add_subplot()
    colours = {"catch": "#d4e4f7", "act": "#fbe3c8", "goal": "#cfe8cf"}

    def y(b: _Box) -> float:
        return -float(b.depth)

    compact = len(boxes) > _MAX_TREE_BOXES
    if compact:  # thousands of labelled boxes would be unreadable and slow to draw
        segs = [((b.x, y(b)), (c.x, y(c))) for b in boxes for _, c in (b.children or [])]
        ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.5))
        for kind, colour in colours.items():
            pts = [(b.x, y(b)) for b in boxes if b.kind == kind]
            if pts:
                xs, ys = zip(*pts, strict=True)
                ax.scatter(xs, ys, s=14, c=colour, edgecolors="0.4", linewidths=0.5, zorder=3)
    else:
        for b in boxes:
            for label, c in b.children or []:
                ax.annotate(
                    "",
                    xy=(c.x, y(c) + 0.22),
                    xytext=(b.x, y(b) - 0.22),
                    arrowprops={"arrowstyle": "->", "color": "0.4", "lw": 0.8},
                )
                if label:
                    ax.text(
                        0.5 * (b.x + c.x),
                        0.5 * (y(b) + y(c)),
                        label,
                        fontsize=7,
                        ha="center",
                        va="center",
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none"},
                    )
        for b in boxes:
            ax.text(
                b.x,
                y(b),
                b.text,
                ha="center",
                va="center",
                fontsize=7,
                bbox={"boxstyle": "round,pad=0.3", "fc": colours[b.kind], "ec": "0.4"},
            )
    ax.set_xlim(-0.8, max(leaves - 1, 0) + 0.8)
    ax.set_ylim(-depth - 0.6, 0.6)
    ax.axis("off")
    names = plan.part if isinstance(plan.part, str) else ", ".join(plan.part)
    sym = (
        f", up to symmetry {plan.symmetry_period_deg:g} deg"
        if plan.symmetry_period_deg is not None
        else ""
    )
    ax.set_title(
        f"{names}: {plan.mode} plan ({plan.algorithm}), worst case "
        f"{plan.worst_case_actions} action{'s' if plan.worst_case_actions != 1 else ''}, "
        f"expected {plan.expected_actions:.2f}{sym}"
        + (" (too large to label: see the text rendering)" if compact else ""),
        fontsize=9,
    )
    fig.tight_layout()
    return _save(fig, path)


def plot_design(doc: Mapping[str, Any], path: Path) -> Path:
    """Parts/min against belt speed of a ``celld.design/1`` document
    (:mod:`celld.design`): the best estimated candidate at each belt speed, the belt
    speeds where no candidate feeds the library (crosses on the axis, labelled with the
    limits that stop them), the binding limit as a dashed line, the twin's measured
    parts/min of the screened and confirmed candidates (hollow: a run below the success
    rate, its successful trials only), the target, and the chosen station as a star (at
    the twin's parts/min when it was confirmed)."""
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    best: dict[float, float] = {}
    stopped: dict[float, str] = {}
    for c in doc["candidates"]:
        v = float(c["belt_speed_mm_s"])
        if c["feasible"]:
            best[v] = max(best.get(v, 0.0), float(c["parts_per_min"]))
        else:
            kinds = [p["limit"] for p in c["parts"] if p["limit"]]
            have = stopped.setdefault(v, kinds[0] if kinds else "?")
            if kinds and kinds[0] not in have.split("/"):
                stopped[v] = f"{have}/{kinds[0]}"
    if best:
        vs = sorted(best)
        ax.plot(vs, [best[v] for v in vs], "o-", color=_colour(0),
                label=f"best candidate (estimate: {doc['cycle_model']})")
    bad = sorted(v for v in stopped if v not in best)
    if bad:
        ax.plot(bad, [0.0] * len(bad), "x", color=_colour(3), markersize=9,
                label="no candidate feeds the library")
        for v in bad:
            ax.annotate(stopped[v], (v, 0.0), textcoords="offset points", xytext=(0, 8),
                        ha="center", fontsize=7, color=_colour(3))
    runs = list(doc["screened"]) + ([doc["confirmation"]] if doc["confirmation"] else [])
    for passed, style, label in ((True, "s", "twin, measured (passed)"),
                                 (False, "s", "twin, successful trials of a failed run")):
        pts = [(float(r["belt_speed_mm_s"]), float(r["parts_per_min"])) for r in runs
               if r["parts_per_min"] is not None and bool(r["passed"]) == passed]
        if pts:
            ax.plot([m[0] for m in pts], [m[1] for m in pts], style, color=_colour(2),
                    markerfacecolor=_colour(2) if passed else "none", label=label)
    target = float(doc["target_parts_per_min"])
    ax.axhline(target, color="0.5", linestyle=":", linewidth=1.0,
               label=f"target {target:g} parts/min")
    chosen = doc["chosen"]
    if chosen is not None:
        conf = doc["confirmation"]
        measured_ppm = conf is not None and conf["parts_per_min"] is not None
        y = conf["parts_per_min"] if measured_ppm else chosen["parts_per_min"]
        ax.plot([chosen["belt_speed_mm_s"]], [y], "*", color=_colour(1), markersize=16,
                label="recommended" + (" (twin)" if measured_ppm else " (estimate)"))
    b = doc["binding_limit"]
    if b is not None and chosen is not None:
        faster = sorted(v for v in stopped if v > float(chosen["belt_speed_mm_s"]))
        if faster:
            x = 0.5 * (float(chosen["belt_speed_mm_s"]) + faster[0])
            ax.axvline(x, color=_colour(3), linestyle="--", linewidth=1.0)
            ax.annotate(f"binding: {b['limit']} ({b['part']})", (x, ax.get_ylim()[1]),
                        textcoords="offset points", xytext=(4, -14), fontsize=8,
                        color=_colour(3))
    ax.set_xlabel("belt speed (mm/s)")
    ax.set_ylabel("parts/min (library, equal mix)")
    ax.set_ylim(bottom=-0.3)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return _save(fig, path)
