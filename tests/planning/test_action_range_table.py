"""The array-backed action ranges (ActionRangeTable) behave as the tuples they replace:
same ranges, same outcomes at every action (boundaries included), same plans; and
build_model no longer creates n**2 ActionRange objects up front."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planning.mechanics.push import action_ranges
from planning.orienting.build import build_model
from planning.orienting.model import ActionRangeTable, OrientingModel, overlap_ranges
from planning.orienting.planner import plan_on_model
from planning.orienting.sensor import Curtain
from planning.orienting.simulate import evaluate_on_model
from planning.part import Part, make_part

CURTAIN = Curtain(pitch_mm=2.0, first_beam_mm=1.0, beams=64, noise_mm=0.2)
PARTS = [
    make_part("rectangle", [[0, 0], [40, 0], [40, 20], [0, 20]], goal_edge=[0, 1]),
    make_part("triangle", [[0, 0], [50, 0], [0, 30]], goal_edge=[0, 1]),
    make_part("octagon", [[0, 0], [30, -4], [46, 6], [52, 22], [44, 36], [24, 42], [6, 34],
                          [-4, 16]], goal_edge=[0, 1]),
]


def many_sided(n: int) -> Part:
    """A near-regular n-gon with an off-centre com: ~0.8 n stable states."""
    rng = np.random.default_rng(0)
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + rng.uniform(-0.05, 0.05, n) * (
        2 * np.pi / n
    )
    r = 30.0 + rng.uniform(-0.001, 0.001, n)
    return make_part(f"{n}-gon", np.stack([r * np.cos(a), r * np.sin(a)], axis=1),
                     com=[0.5, 0.0])


def as_tuples(model: OrientingModel) -> OrientingModel:
    """The same model with plain tuples of ActionRange (as planning.orienting.uncertainty
    builds)."""
    return replace(model, action_ranges=tuple(tuple(rs) for rs in model.action_ranges))


def test_build_model_is_lazy_and_equal_to_the_mechanics_ranges() -> None:
    """build_model gives a table whose states' ranges equal mechanics.action_ranges, and
    materialises a state's ranges only when asked."""
    part = many_sided(200)
    model = build_model([part], CURTAIN)
    table = model.action_ranges
    assert isinstance(table, ActionRangeTable)
    assert len(table) == len(model.states) > 100
    assert all(c is None for c in table._cache)  # nothing built yet
    first = table[3]
    assert sum(c is not None for c in table._cache) == 1
    assert first is table[3]
    assert table == action_ranges(part)
    assert table[-1] == table[len(table) - 1]
    with pytest.raises(IndexError):
        table[len(table)]


def test_several_parts_concatenate_with_model_indices() -> None:
    """Outcomes of the second part's ranges are model indices past the first part's."""
    model = build_model(PARTS[:2], CURTAIN)
    n0 = sum(st.part_index == 0 for st in model.states)
    expected = action_ranges(PARTS[0]) + action_ranges(PARTS[1], outcome_offset=n0)
    assert model.action_ranges == expected
    assert model.deterministic


@pytest.mark.parametrize("part", [*PARTS, many_sided(60)], ids=lambda p: p.name)
def test_outcomes_at_every_action_match_the_tuple_model(part: Part) -> None:
    """outcome_masks_at agrees with the generic closed-interval rule at random actions
    and exactly at every range boundary (both neighbours count there)."""
    model = build_model([part], CURTAIN)
    plain = as_tuples(model)
    states = list(range(len(model.states)))
    bounds = sorted({r.hi_deg for rs in plain.action_ranges for r in rs})
    rng = np.random.default_rng(7)
    probes = list(rng.uniform(-180.0, 180.0, 200)) + bounds[:200] + [-180.0, 180.0, 181.0]
    for a in probes:
        assert model.outcome_masks_at(states, a) == plain.outcome_masks_at(states, a), a
    members = states[: min(6, len(states))]
    assert overlap_ranges(model, members) == overlap_ranges(plain, members)


@pytest.mark.parametrize("algorithm", ["andor", "bottom-up", "greedy", "bfs", "backchain"])
@pytest.mark.parametrize("goal", ["any", "edge"])
def test_plans_are_the_same_on_arrays_and_on_tuples(algorithm: str, goal: str) -> None:
    """Every planner gives the same plan on the table and on the tuple model, and the plan
    works on both."""
    sensorless = algorithm in ("bfs", "backchain")
    for part in PARTS:
        model = build_model([part], CURTAIN, sensorless=sensorless)
        plain = as_tuples(model)
        a = plan_on_model(model, sensorless=sensorless, algorithm=algorithm, goal=goal)
        b = plan_on_model(plain, sensorless=sensorless, algorithm=algorithm, goal=goal)
        assert a.root == b.root
        assert a.worst_case_actions == b.worst_case_actions
        assert evaluate_on_model(a, plain, sensorless=sensorless).ok
