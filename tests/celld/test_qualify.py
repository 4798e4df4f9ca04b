"""Qualification in the twin: the gating rule, the [qualify] table, the cache entry that
keeps it, and the runner that refuses a part type below the rate unless overridden.

The twin itself is not run here (a scripted qualifier stands in for it); the daemon
test in tests/e2e/test_qualify_daemon.py runs real twin trials."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from celld.bus import CommandError
from celld.cache import PlanCache
from celld.config import ConfigError, QualifyConfig, load_station
from celld.qualify import Qualification, QualifyJob, qualify_spec, refusal
from celld.station import StationRunner
from tests.celld.conftest import write_station

ON = QualifyConfig(trials=4, min_success=0.75)
LOW = Qualification(4, 1, (("lost", 3),), seed=0, cycle_s=20.0)
HIGH = Qualification(4, 3, (("push-turned", 1),), seed=0, cycle_s=21.5)


def test_gating_rule() -> None:
    """Off, not qualified (a mixed supply), at or above min_success, or overridden (by
    the command or by [qualify].override): the part type runs; below, or trials that
    could not run: refused, with the rate, the failure kinds and how to override."""
    assert refusal("tab", LOW, QualifyConfig()) is None
    assert refusal("tab", None, ON) is None
    assert refusal("tab", HIGH, ON) is None
    assert refusal("tab", LOW, ON, override=True) is None
    assert refusal("tab", LOW, QualifyConfig(trials=4, min_success=0.75,
                                             override=("tab",))) is None
    why = refusal("tab", LOW, ON)
    assert why is not None
    assert "1/4 (25%)" in why and "min_success 0.75" in why and "lost 3" in why
    assert '"override": true' in why
    broken = Qualification.failed("the twin trials could not run: no MuJoCo", trials=4, seed=0)
    assert "no MuJoCo" in (refusal("tab", broken, QualifyConfig(trials=4, min_success=0.0))
                           or "")


def test_qualification_document_round_trip() -> None:
    """to_dict / from_dict keep every field; a bad document is refused."""
    assert Qualification.from_dict(LOW.to_dict()) == LOW
    assert LOW.to_dict()["success_rate"] == 0.25
    with pytest.raises(ValueError):
        Qualification.from_dict({**LOW.to_dict(), "succeeded": 5})


@pytest.mark.parametrize(("table", "key", "word"), [
    ("min_success = 1.01", "[qualify].min_success", "<= 1"),
    ("min_success = -0.1", "[qualify].min_success", ">= 0"),
    ("trials = -1", "[qualify].trials", ">= 0"),
    ('override = ["widget"]', "[qualify].override", "not a part of the library"),
    ("rate = 0.9", "[qualify].rate", "unknown key"),
])
def test_qualify_table_is_validated(tmp_path: Path, table: str, key: str, word: str) -> None:
    """[qualify] keys are validated like every other: the file, the key, the reason."""
    path = write_station(tmp_path, extra=f"\n[qualify]\n{table}\n")
    with pytest.raises(ConfigError) as err:
        load_station(path)
    assert key in str(err.value) and word in str(err.value), str(err.value)


def test_qualification_is_off_by_default(tmp_path: Path) -> None:
    """Without [qualify] (or with trials = 0) no part type is qualified."""
    assert qualify_spec(load_station(write_station(tmp_path))) is None
    on = load_station(write_station(tmp_path, extra="\n[qualify]\ntrials = 3\nseed = 2\n"))
    spec = qualify_spec(on)
    assert spec is not None and spec.trials == 3 and spec.seed == 2
    assert on.qualify.min_success == 0.95


class ScriptedQualifier:
    """Stands in for the twin: a fixed result per part, counting its runs."""

    def __init__(self, results: dict[str, Qualification]) -> None:
        self.results = results
        self.runs: list[str] = []

    def __call__(self, job: QualifyJob) -> Qualification:
        self.runs.append(job.part.name)
        q = self.results[job.part.name]
        return Qualification(job.spec.trials, round(q.rate * job.spec.trials), q.failures,
                             job.spec.seed, q.cycle_s, 0.1, job.spec.settings())


async def test_runner_refuses_a_part_below_the_rate_until_overridden(tmp_path: Path) -> None:
    """tab qualifies below min_success: it is refused (cmd/part, status says why and
    shows the rate and failure kinds); the override runs it. The others run. A new
    runner on the same cache directory reuses the stored qualifications."""
    extra = "\n[qualify]\ntrials = 4\nmin_success = 0.75\n"
    sf = load_station(write_station(tmp_path, extra=extra))
    fake = ScriptedQualifier({"bracket": HIGH, "triangle": HIGH, "tab": LOW})
    runner = StationRunner(sf, PlanCache(tmp_path / "plans", version="t", qualifier=fake),
                           state_dir=tmp_path / "state", cell="c1")
    await runner.prepare_plans()
    assert sorted(fake.runs) == ["bracket", "tab", "triangle"]
    plans = runner.status()["plans"]
    assert plans["bracket"]["ok"] is True
    q = plans["bracket"]["qualification"]
    assert q["state"] == "done" and q["passed"] is True and q["succeeded"] == 3
    assert q["failures"] == {"push-turned": 1} and q["cycle_s"] == 21.5
    tab = plans["tab"]
    assert tab["ok"] is False and "below [qualify] min_success" in tab["error"]
    assert tab["qualification"]["passed"] is False
    assert tab["qualification"]["failures"] == {"lost": 3}
    with pytest.raises(CommandError, match="min_success"):
        await runner.command("part", {"part": "tab"})
    with pytest.raises(CommandError, match="override"):
        await runner.command("part", {"part": "tab", "override": "yes"})
    reply = await runner.command("part", {"part": "tab", "override": True})
    assert reply["part"] == "tab" and reply["planned"] is True
    tab = runner.status()["plans"]["tab"]
    assert tab["ok"] is True and tab["qualification"]["override"] is True
    assert runner.plan_for("tab") is not None

    entry = next(p for p in (tmp_path / "plans").glob("*.json")
                 if json.loads(p.read_text())["parts"] == ["tab"])
    assert json.loads(entry.read_text())["qualification"]["succeeded"] == 1
    again = ScriptedQualifier({})
    runner2 = StationRunner(sf, PlanCache(tmp_path / "plans", version="t", qualifier=again),
                            state_dir=tmp_path / "state2", cell="c1")
    await runner2.prepare_plans()
    assert again.runs == []  # stored with the plan: not run again
    assert runner2.status()["plans"]["tab"]["ok"] is False


async def test_other_settings_qualify_again(tmp_path: Path) -> None:
    """A stored qualification run with other settings (here: the seed) is run again."""
    fake = ScriptedQualifier({"bracket": HIGH, "triangle": HIGH, "tab": HIGH})
    for seed in (0, 1):
        extra = f"\n[qualify]\ntrials = 2\nseed = {seed}\n"
        sf = load_station(write_station(tmp_path, extra=extra))
        runner = StationRunner(sf, PlanCache(tmp_path / "plans", version="t", qualifier=fake),
                               state_dir=tmp_path / "state", cell="c1")
        await runner.prepare_plans()
    assert sorted(fake.runs) == ["bracket", "bracket", "tab", "tab", "triangle", "triangle"]


@pytest.mark.twin
def test_analyze_shows_the_qualification(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """celld analyze --qualify 1 tries the daemon's plan once in the twin and reports the
    rate, the failure kinds and the verdict against [qualify] min_success (text and
    JSON); --qualify out of range exits 1."""
    pytest.importorskip("mujoco")
    from celld.cli import main

    station = write_station(tmp_path, extra="\n[qualify]\nmin_success = 0.0\n")
    part = tmp_path / "parts" / "triangle.toml"
    assert main(["analyze", str(part), "--station", str(station), "--no-plots",
                 "--qualify", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)["qualification"]
    assert doc["state"] == "done" and doc["trials"] == 1 and doc["passed"] is True
    assert sum(doc["failures"].values()) == 1 - doc["succeeded"]
    assert main(["analyze", str(part), "--station", str(station), "--no-plots",
                 "--qualify", "-1"]) == 1
    assert "--qualify" in capsys.readouterr().err
    assert main(["analyze", str(part), "--station", str(station), "--no-plots"]) == 0
    assert "qualification in the twin" not in capsys.readouterr().out  # off by default


def test_cmd_part_payload_takes_an_override_flag() -> None:
    """cmd/part accepts "override": true / false beside the part, and nothing else."""
    from celld.bus import parse_command

    assert parse_command("part", b'{"part": "tab", "override": true}') == {
        "part": "tab", "override": True}
    with pytest.raises(CommandError, match="'override' must be true or false"):
        parse_command("part", b'{"part": "tab", "override": 1}')
    with pytest.raises(CommandError, match="unknown key 'force'"):
        parse_command("part", b'{"part": "tab", "force": true}')
    with pytest.raises(CommandError, match="unknown key 'override'"):
        parse_command("fault", b'{"fault": "heartbeat", "override": true}')
