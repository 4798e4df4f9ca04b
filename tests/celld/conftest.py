"""Shared fixtures for celld tests: a fast simulated station on disk, a telemetry sink."""

from __future__ import annotations

import itertools
import shutil
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from celld.telemetry import NullTelemetry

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
width_mm = 140.0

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



class Recorder(NullTelemetry):
    """A telemetry sink that keeps everything (a scripted fake, not a mock)."""

    def __init__(self) -> None:
        self.states: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []
        self.sensors: list[dict[str, Any]] = []

    def state(self, station: str, doc: Mapping[str, Any]) -> None:
        self.states.append(dict(doc))

    def event(self, station: str, doc: Mapping[str, Any]) -> None:
        self.events.append(dict(doc))

    def sensor(self, station: str, doc: Mapping[str, Any]) -> None:
        self.sensors.append(dict(doc))
