"""celld.plots: every plot writes a PNG, for small and very large inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from celld import plots
from planning.mechanics.push import push_align
from planning.orienting.plan import Act, Branch, Goal, Node, Plan
from planning.orienting.sensor import Curtain
from planning.part import make_part

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(p: Path) -> bool:
    return p.read_bytes().startswith(PNG_MAGIC)


def test_function_plots_for_a_10000_vertex_outline(tmp_path: Path) -> None:
    """Part, radius, push and push-diameter plots of a 10,000-vertex part are written."""
    a = np.linspace(0.0, 2 * np.pi, 10_000, endpoint=False)
    v = np.c_[60 * np.cos(a), 25 * np.sin(a)]
    v[:, 1] = np.maximum(v[:, 1], -20.0)
    pa = push_align(make_part("ellipse", v))
    curtain = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=40, noise_mm=0.5)
    written = [
        plots.plot_part(pa, tmp_path / "a.png"),
        plots.plot_radius_function(pa, tmp_path / "b.png"),
        plots.plot_push_function(pa, tmp_path / "c.png"),
        plots.plot_push_diameter_function(pa, tmp_path / "d.png", curtain=curtain),
    ]
    assert all(_is_png(p) for p in written)


def _wide_plan(leaves: int) -> Plan:
    goal = Goal(part="p", edge=(0, 1), theta_deg=0.0)
    inner = Node(tuple(Branch((k, k), goal) for k in range(leaves)))
    root = Node((Branch(None, Act(action_deg=30.0, next=inner)),))
    return Plan(
        part="p",
        mode="sensor",
        algorithm="andor",
        worst_case_actions=1,
        expected_actions=1.0,
        planning_ms=0.0,
        root=root,
    )


def test_plan_tree_small_and_compact(tmp_path: Path) -> None:
    """A small tree is drawn with labels; a 600-leaf tree falls back to dots and lines."""
    assert _is_png(plots.plot_plan_tree(_wide_plan(3), tmp_path / "small.png"))
    assert _is_png(plots.plot_plan_tree(_wide_plan(600), tmp_path / "big.png"))
