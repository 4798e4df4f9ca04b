"""Shared fixtures for celld tests: a fast simulated station on disk, and a station
runner on scripted devices (:mod:`tests.celld.scripted_station`)."""

from __future__ import annotations

import itertools
import shutil
import textwrap
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

DATA = Path(__file__).resolve().parents[2] / "celld" / "data"

_channels = itertools.count(1)

#: The curtain and planner tables of the test stations (the packaged station's values).
SENSOR_AND_PLANNER = """
[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 48
noise_mm = 0.4

[planner]
min_action_range_deg = 5.0
"""

#: A small, quick station: short fence, faster belt and tilts (cycles of a few
#: simulated tens of seconds), perfect unless a test turns imperfections on.
FAST_STATION = """
[station]
name = "{name}"
parts = ["parts/bracket.toml", "parts/triangle.toml", "parts/tab.toml"]
part = "{part}"
autostart = {autostart}
""" + SENSOR_AND_PLANNER + """
[belt]
speed_mm_s = 40.0
width_mm = 200.0  # wider than the fence: no stop beyond a belt edge

[fence]
length_mm = 150.0
pivot_mm = [0.0, 0.0]
push_speed_dps = 60.0
tilt_speed_dps = 30.0
drop_speed_dps = 360.0
friction = 0.1

[fence_axis]
backend = "{fence}"
channel = "celld-test-{channel}"
heartbeat_ms = 50
timeout_s = 2.0

[curtain_device]
backend = "{curtain}"
port = "emulated"
scan_interval_ms = 10

[sim]
supply_interval_s = 1.0
seed = {seed}
spawn_distance_mm = 90.0
{imperfections}
"""

IMPERFECT = """
fence_angle_error_deg = 0.3
belt_ripple = 0.02
curtain_flicker_rate = 0.02
turn_away_rate = 0.05
short_catch_rate = 0.05
"""


def write_station(
    directory: Path,
    *,
    name: str = "s1",
    part: str = "bracket",
    fence: str = "sim",
    curtain: str = "sim",
    seed: int = 1,
    autostart: bool = True,
    imperfect: bool = False,
    extra: str = "",
) -> Path:
    """Write a fast station file (and the packaged parts) into ``directory``."""
    parts = directory / "parts"
    if not parts.exists():
        shutil.copytree(DATA / "parts", parts)
    text = FAST_STATION.format(
        name=name, part=part, fence=fence, curtain=curtain, seed=seed,
        autostart="true" if autostart else "false", channel=next(_channels),
        imperfections=IMPERFECT if imperfect else "",
    ) + textwrap.dedent(extra)
    path = directory / f"{name}.toml"
    path.write_text(text)
    return path


def write_cell(directory: Path, stations: list[Path], *, port: int, name: str = "c1") -> Path:
    path = directory / "cell.toml"
    files = ", ".join(f'"{p.name}"' for p in stations)
    path.write_text(textwrap.dedent(f"""
        [cell]
        name = "{name}"
        state_dir = "state"
        stations = [{files}]

        [zenoh]
        mode = "peer"
        listen = ["tcp/127.0.0.1:{port}"]
    """))
    return path



#: Executable plans of the scripted station, prepared once per session (the rig's
#: station file never changes, so the plan and the part types identify them).
_PREPARED: dict[tuple[str, str], Any] = {}


@pytest.fixture(scope="session")
def scripted_plan_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("scripted-plans")


@pytest.fixture
async def rig(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
              scripted_plan_dir: Path) -> AsyncIterator[Any]:
    """A station runner (selected part: triangle; library bracket, triangle; no
    autostart) on scripted devices and an instant station clock; its plans are
    prepared once per session."""
    import celld.station.runner as runner_module
    from celld.config import load_station
    from planning.orienting.execution import NotExecutable
    from tests.celld.scripted_station import Rig

    def station(directory: Path, parts: str) -> Any:
        directory.mkdir(exist_ok=True)
        path = write_station(directory, part="triangle", autostart=False)
        path.write_text(path.read_text().replace(
            '["parts/bracket.toml", "parts/triangle.toml", "parts/tab.toml"]', parts))
        return load_station(path)

    sf = station(tmp_path, '["parts/bracket.toml", "parts/triangle.toml"]')
    reload_sf = station(tmp_path / "reload", '["parts/triangle.toml"]')
    real = runner_module.prepare_plan
    made: Rig

    def prepare(plan: Any, parts: Any, *args: Any, **kw: Any) -> Any:
        label = "+".join(p.name for p in parts)
        if label in made.not_executable:
            raise NotExecutable(f"scripted: {label} cannot be executed here")
        key = (plan.to_json(), label)
        if key not in _PREPARED:
            _PREPARED[key] = real(plan, parts, *args, **kw)
        return _PREPARED[key]

    monkeypatch.setattr(runner_module, "prepare_plan", prepare)
    made = Rig(sf, reload_sf, scripted_plan_dir, tmp_path / "state")
    await made.start()
    try:
        yield made
    finally:
        await made.close()
