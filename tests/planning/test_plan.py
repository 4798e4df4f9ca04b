"""Plan trees: the celld.plan/1 JSON contract, validation, branch lookup, text rendering."""

from __future__ import annotations

import json
import re

import pytest

from planning.orienting.plan import (
    FORMAT,
    Act,
    Branch,
    Goal,
    InvalidPlan,
    Node,
    Plan,
    UnexpectedReading,
)


def _example() -> Plan:
    leaf = Node(
        (Branch((3, 4), Goal("tri", (0, 1), 0.0)), Branch((7, 7), Goal("tri", (2, 0), 90.0)))
    )
    root = Node(
        (
            Branch((3, 4), Goal("tri", (0, 1), 0.0), states=("(0,1)@0.0",)),
            Branch(
                (6, 8),
                Act(42.5, leaf, range_deg=(40.0, 45.0), transitions=("a -> b",)),
                states=("(1,2)@225.0", "(2,0)@90.0"),
            ),
        )
    )
    return Plan(
        part="tri",
        mode="sensor",
        algorithm="andor",
        worst_case_actions=1,
        expected_actions=0.4,
        planning_ms=1.25,
        root=root,
    )


def test_json_has_exactly_the_contract_keys() -> None:
    """The top level and every node, branch and step carry exactly the contract's keys."""
    doc = json.loads(_example().to_json())
    assert list(doc) == [
        "format", "part", "mode", "algorithm", "worst_case_actions", "expected_actions",
        "planning_ms", "root",
    ]
    assert doc["format"] == FORMAT == "celld.plan/1"
    b0, b1 = doc["root"]["branches"]
    assert b0 == {"reading": [3, 4], "then": {"goal": {"part": "tri", "edge": [0, 1],
                                                       "theta_deg": 0.0}}}
    assert set(b1["then"]) == {"action_deg", "next"}
    assert b1["then"]["action_deg"] == 42.5


def test_symmetry_period_only_for_symmetric_parts() -> None:
    """symmetry_period_deg appears in the JSON only when set."""
    p = _example()
    assert "symmetry_period_deg" not in p.to_dict()
    q = Plan(**{**{k: getattr(p, k) for k in p.__dataclass_fields__}, "symmetry_period_deg": 180.0})
    assert q.to_dict()["symmetry_period_deg"] == 180.0
    assert Plan.from_json(q.to_json()).symmetry_period_deg == 180.0


def test_round_trip_equals_and_drops_explanations_only() -> None:
    """from_json(to_json(plan)) equals the plan; explanations are not part of equality."""
    p = _example()
    back = Plan.from_json(p.to_json())
    assert back == p
    assert back.root.branches[1].states == ()


def test_multi_part_name_list_round_trips() -> None:
    """A multi-part plan names its parts as a JSON list."""
    p = _example()
    q = Plan(part=("tri", "sq"), mode=p.mode, algorithm=p.algorithm, worst_case_actions=1,
             expected_actions=0.4, planning_ms=1.0, root=p.root)
    doc = q.to_dict()
    assert doc["part"] == ["tri", "sq"]
    assert Plan.from_dict(doc) == q


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(format="celld.plan/2"), "$.format"),
        (lambda d: d.pop("root"), "missing key 'root'"),
        (lambda d: d.update(extra=1), "unknown key 'extra'"),
        (lambda d: d.update(mode="vision"), "$.mode"),
        (lambda d: d.update(worst_case_actions=-1), "$.worst_case_actions"),
        (lambda d: d.update(worst_case_actions=3), "longest path"),
        (lambda d: d.update(planning_ms="fast"), "$.planning_ms"),
        (lambda d: d["root"]["branches"][0].update(reading=[5, 2]), "LO <= HI"),
        (lambda d: d["root"]["branches"][0].update(reading=[3, 6]), "overlap"),
        (lambda d: d["root"]["branches"][1]["then"].update(action_deg=180.0), "(-180, 180)"),
        (lambda d: d["root"]["branches"][0]["then"]["goal"].update(part="sq"), "not one of"),
        (lambda d: d["root"].update(branches=[]), "non-empty list"),
        (lambda d: d["root"]["branches"][0].update(then={"stop": 1}), "expected {'goal'"),
        (lambda d: d["root"]["branches"][0].update(reading=None), "must be the only branch"),
    ],
)
def test_from_json_rejects_with_the_path(mutate, message: str) -> None:  # type: ignore[no-untyped-def]
    """Every contract violation is refused with the JSON path and what was expected."""
    doc = _example().to_dict()
    mutate(doc)
    with pytest.raises(InvalidPlan, match=re.escape(message)):
        Plan.from_dict(doc)


def test_from_json_rejects_non_json() -> None:
    """Text that is not JSON is an InvalidPlan, not a JSONDecodeError."""
    with pytest.raises(InvalidPlan, match="not JSON"):
        Plan.from_json("{nope")


def test_sensorless_plans_have_one_null_branch_per_node() -> None:
    """A sensorless document with a reading interval is refused."""
    doc = _example().to_dict()
    doc["mode"] = "sensorless"
    with pytest.raises(InvalidPlan, match="one null branch"):
        Plan.from_dict(doc)


def test_branch_for_takes_the_inclusive_interval_and_refuses_gaps() -> None:
    """Readings select the branch whose inclusive interval holds them; gaps are faults."""
    root = _example().root
    assert root.branch_for(3).then == Goal("tri", (0, 1), 0.0)
    assert root.branch_for(4).then == Goal("tri", (0, 1), 0.0)
    assert isinstance(root.branch_for(8).then, Act)
    with pytest.raises(UnexpectedReading, match="reading 5 is not expected"):
        root.branch_for(5)
    with pytest.raises(UnexpectedReading):
        root.branch_for(9)


def test_render_shows_readings_actions_goals_and_why() -> None:
    """The text names each reading interval, the action and its usable range, the goal
    edges and the states the part may be on."""
    text = _example().render()
    assert "reading 3..4" in text and "reading 6..8" in text and "reading 7" in text
    assert "turn +42.5 deg" in text and "+40.0..+45.0" in text
    assert "GOAL: tri rests on edge (2, 0), theta 90.0 deg" in text
    assert "(1,2)@225.0; (2,0)@90.0" in text
    assert "worst case 1 action," in text


def test_goals_and_depth_walk_the_tree() -> None:
    """depth() is the longest action path; goals() yields every leaf."""
    p = _example()
    assert p.depth() == 1
    assert sorted(g.edge for g in p.goals()) == [(0, 1), (0, 1), (2, 0)]


def test_invalid_plan_is_part_of_the_planning_error_tree() -> None:
    """A malformed document is a planning.errors.InvalidPlan and a ValueError."""
    from planning import errors

    with pytest.raises(errors.InvalidPlan):
        Plan.from_json("[]")
    with pytest.raises(ValueError, match=r"\$: expected an object"):
        Plan.from_json("[]")
