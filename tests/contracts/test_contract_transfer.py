"""Black-box contract tests of ``celld transfer pose`` / ``1joc`` and ``celld analyze``.

Pose plans (celld.pose-plan/1) and 1JOC plans (celld.1joc-plan/1) are checked with this
folder's own geometry: each pose push is replayed as a linear normal push (a catch in the
fence's frame, ``contract_sim.Part.catch``) and each 1JOC step by the jog and turn rules
of issue 6, the turn's drift computed from the rigid part alone.
"""

from __future__ import annotations

import json
import math
import re
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from contract_sim import Part, angle_diff_deg, run_celld, write_part, write_station

PARTS: dict[str, Part] = {
    "rect": Part("rect", [[0, 0], [40, 0], [40, 20], [0, 20]], (0, 1)),
    "isotri": Part("isotri", [[0, 0], [40, 0], [0, 40]], (0, 1)),
    "quad": Part("quad", [[0, 0], [52, 0], [44, 26], [9, 33]], (0, 1)),
    "flat": Part("flat", [[0, 0], [60, 0], [80, 10], [20, 10]], (0, 1)),
    "ell": Part("ell", [[0, 0], [50, 0], [50, 10], [12, 10], [12, 40], [0, 40]], (0, 1)),
}

STATION_EXTRA = """[belt]
speed_mm_s = 20.0
width_mm = 300.0
[fence]
length_mm = 250.0
pivot_mm = [0.0, 0.0]
push_speed_dps = 30.0
tilt_speed_dps = 6.0
drop_speed_dps = 180.0
friction = 0.15
[onejoc]
min_stable_radius_mm = 25.0
"""

POSE_CASES = [
    ("rect", "0,100,0", "50,150,90", "distance"),
    ("quad", "10,100,30", "-40,160,200", "distance"),
    ("quad", "10,100,30", "-40,160,200", "time"),
    ("ell", "0,100,0", "30,120,250", "distance"),
    ("ell", "0,100,0", "30,120,250", "time"),
    ("isotri", "0,80,10", "0,80,100", "distance"),
    ("isotri", "5,60,-20", "90,10,135", "distance"),
    ("rect", "0,100,0", "0,100,0", "distance"),
    ("quad", "0,100,0", "0,100,180", "distance"),
]

JOC_CASES = [
    ("rect", "0,1,60", "1,2,80"),
    ("quad", "0,1,70", "2,3,90"),
    ("quad", "0,1,70", "1,2,60"),
    ("isotri", "0,1,60", "1,2,50"),
    ("rect", "0,1,60", "0,1,90"),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The part files and a station file with the 1JOC tables."""
    d = tmp_path_factory.mktemp("transfer")
    out = {n: write_part(d / f"{n}.toml", p.name, p.vertices, p.goal_edge)
           for n, p in PARTS.items()}
    out["station"] = write_station(d / "station.toml", extra=STATION_EXTRA)
    return out


@pytest.fixture(scope="module")
def pose_runs(files: dict[str, Path]) -> list[Any]:
    """Every pose case through the CLI (two at a time)."""
    def one(case: tuple[str, str, str, str]) -> Any:
        name, start, goal, objective = case
        return run_celld("transfer", "pose", str(files[name]), f"--start={start}",
                         f"--goal={goal}", "--objective", objective, "--json")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(one, POSE_CASES))


@pytest.fixture(scope="module")
def joc_runs(files: dict[str, Path]) -> list[Any]:
    """Every 1JOC case through the CLI (two at a time)."""
    def one(case: tuple[str, str, str]) -> Any:
        name, start, goal = case
        return run_celld("transfer", "1joc", str(files[name]), "--station",
                         str(files["station"]), f"--start={start}", f"--goal={goal}",
                         "--json")
    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(one, JOC_CASES))


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _pose(x: Any) -> bool:
    return isinstance(x, list) and len(x) == 3 and all(_num(v) for v in x)


def _edge(x: Any) -> bool:
    return (isinstance(x, list) and len(x) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in x))


def _parse(s: str) -> list[float]:
    return [float(v) for v in s.split(",")]


# ------------------------------------------------------------------------- pose plans


@pytest.mark.parametrize("k", range(len(POSE_CASES)),
                         ids=["-".join(c) for c in POSE_CASES])
def test_pose_plan_json_and_pushes_chain(pose_runs: list[Any], k: int) -> None:
    """A pose plan is exact celld.pose-plan/1 JSON whose pushes chain to the goal."""
    name, start, goal, _ = POSE_CASES[k]
    proc = pose_runs[k]
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert set(doc) == {"format", "part", "start", "goal", "pushes", "total_distance_mm",
                        "execution_time_s"}, set(doc)
    assert doc["format"] == "celld.pose-plan/1"
    assert doc["part"] == name
    for got, want in ((doc["start"], _parse(start)), (doc["goal"], _parse(goal))):
        assert _pose(got) and got[:2] == pytest.approx(want[:2])
        assert angle_diff_deg(got[2], want[2]) < 1e-9, (got, want)
    assert _num(doc["total_distance_mm"]) and _num(doc["execution_time_s"])
    assert isinstance(doc["pushes"], list)
    pose = doc["start"]
    total = 0.0
    for push in doc["pushes"]:
        assert set(push) == {"kind", "edge", "push_dir_deg", "distance_mm", "pose_after"}
        assert push["kind"] in ("translate", "reorient")
        assert _edge(push["edge"]) and _num(push["push_dir_deg"])
        assert _num(push["distance_mm"]) and push["distance_mm"] >= 0
        assert _pose(push["pose_after"])
        after = push["pose_after"]
        if push["kind"] == "translate":
            assert angle_diff_deg(after[2], pose[2]) < 1e-6
            d = math.radians(push["push_dir_deg"])
            assert after[0] == pytest.approx(pose[0] + push["distance_mm"] * math.cos(d),
                                             abs=1e-6)
            assert after[1] == pytest.approx(pose[1] + push["distance_mm"] * math.sin(d),
                                             abs=1e-6)
        total += push["distance_mm"]
        pose = after
    assert pose[0] == pytest.approx(doc["goal"][0], abs=1e-6)
    assert pose[1] == pytest.approx(doc["goal"][1], abs=1e-6)
    assert angle_diff_deg(pose[2], doc["goal"][2]) < 1e-6
    assert doc["total_distance_mm"] == pytest.approx(total, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("k", range(len(POSE_CASES)),
                         ids=["-".join(c) for c in POSE_CASES])
def test_pose_pushes_are_linear_normal_pushes(pose_runs: list[Any], k: int) -> None:
    """Each push, replayed as a catch in the fence frame, ends on its edge and theta."""
    name = POSE_CASES[k][0]
    part = PARTS[name]
    doc = json.loads(pose_runs[k].stdout)
    theta = doc["start"][2]
    for push in doc["pushes"]:
        # turn the world so the push direction is +y: the fence is then y = 0 below
        # the part, as in the orienting frame
        frame = push["push_dir_deg"] - 90.0
        edge, rest = part.catch(theta - frame)
        assert not part.near_maximum(theta - frame, 1.0), push
        assert edge == tuple(push["edge"]), (push, edge)
        assert angle_diff_deg(rest + frame, push["pose_after"][2]) < 1e-4, (push, rest)
        theta = push["pose_after"][2]


def test_time_objective_never_worse_than_distance(pose_runs: list[Any]) -> None:
    """The execution-time plan is never slower than the distance plan for the same poses."""
    by_case = {c: json.loads(p.stdout) for c, p in zip(POSE_CASES, pose_runs, strict=True)}
    pairs = 0
    for (name, s, g, obj), doc in by_case.items():
        if obj == "time":
            base = by_case[(name, s, g, "distance")]
            assert doc["execution_time_s"] <= base["execution_time_s"] + 1e-6
            assert doc["total_distance_mm"] >= base["total_distance_mm"] - 1e-6
            pairs += 1
    assert pairs == 2


# ------------------------------------------------------------------------- 1JOC plans


def _edge_angle_deg(part: Part, edge: tuple[int, int]) -> float:
    p = np.asarray(part.vertices, dtype=float)
    d = p[edge[1]] - p[edge[0]]
    return math.degrees(math.atan2(d[1], d[0]))


def _turn_radius_mm(part: Part, edge: tuple[int, int], r_mm: float, raise_deg: float,
                    drop_deg: float, new_edge: tuple[int, int]) -> float:
    """Radius of ``new_edge``'s first vertex after a turn, from the rigid part alone.

    The part rests on ``edge`` with its first vertex at ``r_mm`` on the fence at 0 deg,
    is carried to ``raise_deg``, released, drifts toward -y (pure translation) and
    first touches the fence at ``drop_deg``. A flush landing puts both vertices of
    ``new_edge`` on the fence; otherwise (a convergent turn, thesis §3.2.2) the first
    contact must be a vertex of ``new_edge`` and the part pivots about it without slip
    onto that edge as the fence rises.
    """
    p = np.asarray(part.vertices, dtype=float)
    a = math.radians(_edge_angle_deg(part, edge))
    rot = np.array([[math.cos(-a), -math.sin(-a)], [math.sin(-a), math.cos(-a)]])
    local = (p - p[edge[0]]) @ rot.T + np.array([r_mm, 0.0])
    b = math.radians(raise_deg)
    rb = np.array([[math.cos(b), -math.sin(b)], [math.sin(b), math.cos(b)]])
    world = local @ rb.T
    q = math.radians(drop_deg)
    normal = np.array([-math.sin(q), math.cos(q)])
    along = np.array([math.cos(q), math.sin(q)])
    drift = (world @ normal) / math.cos(q)  # drop of each vertex until it meets the fence
    s = float(drift.min())
    landed = world - np.array([0.0, s])
    k, m = new_edge
    if abs(drift[k] - s) < 1e-6 and abs(drift[m] - s) < 1e-6:
        return float(landed[k] @ along)
    first = int(np.argmin(drift))
    assert first in (k, m), f"first contact at vertex {first}, not on {new_edge}"
    length = float(np.linalg.norm(p[m] - p[k]))
    return float(landed[first] @ along) - (length if first == m else 0.0)


@pytest.mark.parametrize("k", range(len(JOC_CASES)), ids=["-".join(c) for c in JOC_CASES])
def test_1joc_plan_json_and_steps(joc_runs: list[Any], k: int) -> None:
    """A celld.1joc-plan/1 plan's jogs and turns, replayed, end at the goal."""
    name, start, goal = JOC_CASES[k]
    part = PARTS[name]
    proc = joc_runs[k]
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    required = {"format", "part", "start", "goal", "steps", "stages", "time_s"}
    assert required <= set(doc), set(doc)
    # issue 6 asks for the sensitivity analysis "reported with each plan"
    assert set(doc) - required <= {"sensitivity"}, set(doc)
    assert doc["format"] == "celld.1joc-plan/1" and doc["part"] == name
    s, g = _parse(start), _parse(goal)
    assert doc["start"] == {"edge": [int(s[0]), int(s[1])], "r_mm": pytest.approx(s[2])}
    assert doc["goal"] == {"edge": [int(g[0]), int(g[1])], "r_mm": pytest.approx(g[2])}
    assert isinstance(doc["stages"], int) and doc["stages"] >= 0
    assert _num(doc["time_s"]) and doc["time_s"] >= 0
    stable = {e for e, _ in part.stable_edges()}
    edge, r = tuple(doc["start"]["edge"]), doc["start"]["r_mm"]
    assert doc["steps"]
    for step in doc["steps"]:
        assert _edge(step["edge_after"]) and _num(step["r_after_mm"])
        new_edge = tuple(step["edge_after"])
        if step["kind"] == "jog":
            assert set(step) == {"kind", "angle_deg", "edge_after", "r_after_mm"}
            a = math.radians(step["angle_deg"])
            assert new_edge == edge
            expect = r * math.cos(a) if step["angle_deg"] > 0 else r / math.cos(a)
        else:
            assert step["kind"] == "turn"
            assert set(step) == {"kind", "raise_deg", "drop_deg", "edge_after", "r_after_mm"}
            p_deg, q_deg = step["raise_deg"], step["drop_deg"]
            assert 0.0 <= p_deg < 90.0 and -90.0 < q_deg <= 0.0, step
            assert new_edge in stable, (new_edge, stable)
            turn = (_edge_angle_deg(part, edge) - _edge_angle_deg(part, new_edge)) % 360
            if abs(turn - 180.0) > 1e-9:  # only parallel edges need a convergent turn
                assert p_deg - q_deg == pytest.approx(turn, abs=1e-6), (step, turn)
            expect = _turn_radius_mm(part, edge, r, p_deg, q_deg, new_edge)
        assert step["r_after_mm"] == pytest.approx(expect, rel=1e-6, abs=1e-6), step
        assert step["r_after_mm"] > 0
        edge, r = new_edge, step["r_after_mm"]
    assert list(edge) == doc["goal"]["edge"]
    assert r == pytest.approx(doc["goal"]["r_mm"], abs=1e-6)


def test_1joc_convergent_turn_beyond_the_friction_angle_exits_2(
        files: dict[str, Path]) -> None:
    """The flat part's parallel edges need a convergent turn, which lands it on a vertex of
    a fence lowered far past the friction angle (0.15): in the twin it slides ~100 mm
    down the fence (issue 14), so there is no plan, and the reason says why."""
    proc = run_celld("transfer", "1joc", str(files["flat"]), "--station",
                     str(files["station"]), "--start=0,1,60", "--goal=2,3,60", "--json")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "convergent turn" in proc.stderr and "friction angle" in proc.stderr


def test_transfer_bad_input_exit_1(files: dict[str, Path]) -> None:
    """A 1JOC goal on an edge that is not stable, and a malformed pose, exit 1 with a message."""
    proc = run_celld("transfer", "1joc", str(files["ell"]), "--station",
                     str(files["station"]), "--start=0,1,80", "--goal=4,5,60", "--json")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "4, 5" in proc.stderr or "4,5" in proc.stderr
    proc = run_celld("transfer", "pose", str(files["rect"]), "--start=0,100",
                     "--goal=0,100,0", "--json")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------- analyze


def _check_png(path: Path) -> None:
    """Assert ``path`` is a well-formed PNG: signature, chunk CRCs, IHDR, IDAT, IEND."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    pos, kinds, idat = 8, [], b""
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length:pos + 12 + length])
        assert zlib.crc32(kind + body) == crc, (path, kind)
        kinds.append(kind)
        if kind == b"IDAT":
            idat += body
        pos += 12 + length
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and b"IDAT" in kinds
    w, h = struct.unpack(">II", data[16:24])
    assert w > 50 and h > 50
    assert len(zlib.decompress(idat)) > 0


@pytest.mark.parametrize("name", ["quad", "ell"])
def test_analyze_prints_stable_states_and_writes_pngs(tmp_path: Path, files: dict[str, Path],
                                                      name: str) -> None:
    """celld analyze exits 0, lists every stable state (edge, theta) and writes valid PNGs."""
    out = tmp_path / "plots"
    proc = run_celld("analyze", str(files[name]), "--station", str(files["station"]),
                     "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    numbers = [float(x) for x in re.findall(r"-?\d+\.\d+", text)]
    for (i, j), theta in PARTS[name].stable_edges():
        assert f"({i},{j})" in text or f"({i}, {j})" in text, (i, j)
        assert any(abs(v - theta) < 0.01 for v in numbers), theta
    pngs = sorted(out.glob("*.png"))
    assert pngs, list(out.iterdir())
    for png in pngs:
        _check_png(png)


ROOT = Path(__file__).resolve().parents[2]


def _user_docs() -> str:
    return "\n".join(p.read_text() for p in (ROOT / "README.md", ROOT / "configs" / "README.md")
                     if p.exists())


def test_orienting_and_zenoh_contracts_documented() -> None:
    """The user docs (README.md, configs/README.md) document the plan format and Zenoh keys."""
    docs = _user_docs()
    for text in ("celld.plan/1", "celld/<cell>/<station>/alive",
                 "celld/<cell>/<station>/status", "celld/<cell>/<station>/cmd/part",
                 "celld/<cell>/<station>/event"):
        assert text in docs, text


def test_transfer_contracts_documented() -> None:
    """The user docs document the celld.pose-plan/1 and celld.1joc-plan/1 formats."""
    docs = _user_docs()
    for text in ("celld.pose-plan/1", "celld.1joc-plan/1", "r_after_mm", "pose_after"):
        assert text in docs, text
