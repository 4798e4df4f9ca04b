"""celld.config: every error names the file, the key and what was expected."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from celld.config import (
    ConfigError,
    default_cell_path,
    load_cell,
    load_part,
    load_station,
)

PART = """
[part]
name = "tri"
vertices = [[0, 0], [50, 0], [0, 30]]
"""

STATION = """
[station]
name = "s1"
parts = ["tri.toml"]

[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 40
noise_mm = 0.5

[fence]
length_mm = 250.0
pivot_mm = [0.0, 0.0]

[sim]
seed = 3
"""

CELL = """
[cell]
name = "c1"
state_dir = "state"
stations = ["station.toml"]
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


@pytest.fixture
def station_dir(tmp_path: Path) -> Path:
    write(tmp_path, "tri.toml", PART)
    write(tmp_path, "station.toml", STATION)
    write(tmp_path, "cell.toml", CELL)
    return tmp_path


def expect_error(fn, path: Path, key: str | None, *words: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        fn(path)
    err = info.value
    assert err.path == str(path)
    assert err.key == key
    text = str(err)
    assert str(path) in text
    if key:
        assert key in text
    for w in words:
        assert w in text, text
    return err


# ------------------------------------------------------------------ part files


def test_part_minimal(tmp_path: Path) -> None:
    """A minimal part file gives a Part with the area centroid and no tolerance."""
    pf = load_part(write(tmp_path, "p.toml", PART))
    assert pf.part.name == "tri"
    assert pf.tolerance is None
    assert pf.part.com.tolist() == pytest.approx([50 / 3, 10.0])


def test_part_full(tmp_path: Path) -> None:
    """com, goal_edge and [part.tolerance] are read into the PartFile."""
    pf = load_part(write(tmp_path, "p.toml", PART + """
com = [15.0, 9.0]
goal_edge = [0, 1]
[part.tolerance]
vertex_mm = 0.2
com_mm = 0.5
"""))
    assert pf.part.goal_edge == (0, 1)
    assert pf.part.com_given
    assert pf.tolerance == (0.2, 0.5)


def test_part_tolerance_without_com(tmp_path: Path) -> None:
    """com_mm is optional in [part.tolerance]."""
    pf = load_part(write(tmp_path, "p.toml", PART + "[part.tolerance]\nvertex_mm = 0.1\n"))
    assert pf.tolerance == (0.1, None)


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        ("", "[part]", ("missing",)),
        ("[part]\nvertices = [[0,0],[1,0],[0,1]]\n", "[part].name", ("missing",)),
        ('[part]\nname = 3\nvertices = [[0,0],[1,0],[0,1]]\n', "[part].name", ("string",)),
        ('[part]\nname = "a"\n', "[part].vertices", ("missing",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0]]\n', "[part].vertices", ("3 distinct",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,"x"],[0,1]]\n', "[part].vertices",
         ("[x, y]",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[2,0]]\n', "[part].vertices",
         ("zero area",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,1],[1,0],[0,1]]\n', "[part].vertices",
         ("self-intersecting",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ncom = [5, 5]\n', "[part].com",
         ("outside",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ncom = [1]\n', "[part].com",
         ("[x, y]",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ngoal_edge = [1, 0]\n',
         "[part].goal_edge", ("other way round",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ngoal_edge = [0, 9]\n',
         "[part].goal_edge", ("0..2",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ngoal_edge = "01"\n',
         "[part].goal_edge", ("[i, j]",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ncolour = "red"\n',
         "[part].colour", ("unknown key",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\n[extra]\n', "[extra]",
         ("unknown key",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\n[part.tolerance]\ncom_mm = 1\n',
         "[part.tolerance].vertex_mm", ("missing",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\n[part.tolerance]\n'
         'vertex_mm = -1\n', "[part.tolerance].vertex_mm", (">= 0",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\n[part.tolerance]\n'
         'vertex_mm = 0.1\nangle = 2\n', "[part.tolerance].angle", ("unknown",)),
        ('[part]\nname = "a"\nvertices = [[0,0],[1,0],[0,1]]\ntolerance = 3\n',
         "[part.tolerance]", ("table",)),
        ('part = 3\n', "[part]", ("table",)),
        ('[part]\nname = "a\\u0000b"\nvertices = [[0,0],[1,0],[0,1]]\n', "[part].name",
         ("control characters",)),
        ('[part]\nname = "a\\nb"\nvertices = [[0,0],[1,0],[0,1]]\n', "[part].name",
         ("control characters",)),
    ],
)
def test_part_errors(tmp_path: Path, text: str, key: str, words: tuple[str, ...]) -> None:
    """Every bad part file names the file, the key and what was expected."""
    expect_error(load_part, write(tmp_path, "bad.toml", text), key, *words)


def test_part_invalid_part_becomes_config_error(tmp_path: Path) -> None:
    """planning's InvalidPart surfaces as ConfigError, chained."""
    p = write(tmp_path, "bad.toml", '[part]\nname = "a"\nvertices = [[0,0],[1,0],[2,0]]\n')
    with pytest.raises(ConfigError) as info:
        load_part(p)
    from planning.errors import InvalidPart

    assert isinstance(info.value.__cause__, InvalidPart)
    assert isinstance(info.value, ValueError)


def test_file_level_errors(tmp_path: Path) -> None:
    """Missing files, directories, invalid TOML and non-UTF-8 text are file-level errors."""
    expect_error(load_part, tmp_path / "none.toml", None, "no such file")
    expect_error(load_part, tmp_path, None, "directory")
    expect_error(load_part, write(tmp_path, "x.toml", "[part\n"), None, "invalid TOML")
    bad = tmp_path / "latin.toml"
    bad.write_bytes(b'[part]\nname = "\xe9"\n')
    expect_error(load_part, bad, None, "UTF-8")


# --------------------------------------------------------------- station files


def test_station_defaults(station_dir: Path) -> None:
    """Omitted keys take the thesis defaults; parts are loaded relative to the file."""
    sf = load_station(station_dir / "station.toml")
    assert sf.station.name == "s1"
    assert sf.station.part_names == ("tri",)
    assert sf.sensor.beams == 40 and sf.sensor.noise_mm == 0.5
    assert sf.planner.min_action_range_deg == 5.0
    assert sf.belt.speed_mm_s == 20.0
    assert sf.fence.push_speed_dps == 30.0 and sf.fence.tilt_speed_dps == 6.0
    assert sf.fence.pivot_mm == (0.0, 0.0)
    assert sf.simulated and sf.sim is not None and sf.sim.seed == 3
    assert sf.fence_axis.backend == "canopen" and sf.curtain_device.port == "emulated"


def test_station_planner_only(tmp_path: Path) -> None:
    """A planning-only station file ([sensor], [planner], [fence], [sim]) loads without parts."""
    p = write(tmp_path, "st.toml", """
[sensor]
pitch_mm = 1
first_beam_mm = 0
beams = 10
[planner]
min_action_range_deg = 2
[fence]
length_mm = 100
pivot_mm = [0, 0]
[sim]
""")
    sf = load_station(p)
    assert sf.planner.min_action_range_deg == 2.0
    assert sf.station.parts == ()


def test_onejoc_radius(tmp_path: Path) -> None:
    """[onejoc].min_stable_radius_mm is a number or a table keyed by "i,j"."""
    base = STATION.replace('parts = ["tri.toml"]', "")
    sf = load_station(write(tmp_path, "a.toml", base + "[onejoc]\nmin_stable_radius_mm = 12\n"))
    assert sf.onejoc.min_stable_radius_mm == 12.0
    sf = load_station(write(tmp_path, "b.toml", base + '[onejoc.min_stable_radius_mm]\n'
                            '"0,1" = 10\n"1, 2" = 20.5\n'))
    assert sf.onejoc.min_stable_radius_mm == {(0, 1): 10.0, (1, 2): 20.5}
    expect_error(load_station, write(tmp_path, "c.toml", base + '[onejoc.min_stable_radius_mm]'
                                     '\n"0-1" = 10\n'),
                 "[onejoc.min_stable_radius_mm].0-1", '"i,j"')
    expect_error(load_station, write(tmp_path, "d.toml", base + "[onejoc]\n"
                                     "min_stable_radius_mm = -1\n"),
                 "[onejoc].min_stable_radius_mm", "> 0")


def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new)


@pytest.mark.parametrize(
    ("old", "new", "key", "words"),
    [
        ("pitch_mm = 2.0", "pitch_mm = 0", "[sensor].pitch_mm", ("> 0",)),
        ("pitch_mm = 2.0", 'pitch_mm = "2"', "[sensor].pitch_mm", ("number", "string")),
        ("pitch_mm = 2.0", "pitch_mm = nan", "[sensor].pitch_mm", ("finite",)),
        ("pitch_mm = 2.0", "pitch_mm = true", "[sensor].pitch_mm", ("boolean",)),
        ("pitch_mm = 2.0\n", "", "[sensor].pitch_mm", ("missing",)),
        ("beams = 40", "beams = 40.0", "[sensor].beams", ("integer",)),
        ("beams = 40", "beams = 5000", "[sensor].beams", ("<= 4096",)),
        ("beams = 40", "beams = 0", "[sensor].beams", (">= 1",)),
        ("noise_mm = 0.5", "noise_mm = -0.5", "[sensor].noise_mm", (">= 0",)),
        ("noise_mm = 0.5", "noise_mm = 0.5\nnoise = 1", "[sensor].noise", ("unknown key",)),
        ("[sensor]", "[sensors]", "[sensor]", ("missing",)),
        ("pivot_mm = [0.0, 0.0]", "pivot_mm = [0.0]", "[fence].pivot_mm", ("[x, y]",)),
        ("pivot_mm = [0.0, 0.0]", "pivot_mm = 0", "[fence].pivot_mm", ("[x, y]",)),
        ("length_mm = 250.0", "length_mm = -1", "[fence].length_mm", ("> 0",)),
        ("length_mm = 250.0", "length_mm = 250.0\npush_speed_dps = 0",
         "[fence].push_speed_dps", ("> 0",)),
        ("length_mm = 250.0", "length_mm = 250.0\nfriction = -0.1", "[fence].friction",
         (">= 0",)),
        ('name = "s1"', 'name = "s 1"', "[station].name", ("Zenoh key chunk",)),
        ('name = "s1"', 'name = "s1"\npart = "nope"', "[station].part", ("'nope'",)),
        ('name = "s1"', 'name = "s1"\nautostart = 1', "[station].autostart", ("true or false",)),
        ('name = "s1"', 'name = "s1"\nchangeover_every = -1', "[station].changeover_every",
         (">= 0",)),
        ('parts = ["tri.toml"]', 'parts = "tri.toml"', "[station].parts", ("array",)),
        ('parts = ["tri.toml"]', 'parts = ["tri.toml", "tri.toml"]', "[station].parts",
         ("twice",)),
        ("seed = 3", "seed = 3\nsupply = [\"tri\", \"other\"]", "[sim].supply",
         ("'other' is not a part of the library (tri)",)),
        ("seed = 3", 'seed = 3\nsupply = ["tri", "tri"]', "[sim].supply", ("repeat",)),
        ("seed = 3", "seed = 3\nsupply = []", "[sim].supply", ("at least one",)),
        ("seed = 3", "seed = -3", "[sim].seed", (">= 0",)),
        ("seed = 3", "seed = 3\nturn_away_rate = 2", "[sim].turn_away_rate", ("<= 1",)),
        ("seed = 3", "seed = 3\nwarp = 9", "[sim].warp", ("unknown key",)),
        ("[sim]", "[fence_axis]\nbackend = \"ethercat\"\n[sim]", "[fence_axis].backend",
         ("'canopen'",)),
        ("[sim]", "[fence_axis]\nnode_id = 200\n[sim]", "[fence_axis].node_id", ("<= 127",)),
        ("[sim]", "[fence_axis]\ninterface = \"socketcan\"\n[sim]", "[fence_axis].interface",
         ("virtual",)),
        ("[sim]", "[fence_axis]\nmin_deg = 10\nmax_deg = 5\n[sim]", "[fence_axis].max_deg",
         ("max_deg > min_deg",)),
        ("[sim]", "[curtain_device]\nbackend = \"usb\"\n[sim]", "[curtain_device].backend",
         ("'serial'",)),
        ("[sim]", "[belt_device]\nbackend = \"plc\"\n[sim]", "[belt_device].backend",
         ("'sim'",)),
        ("[sim]", "[planner]\nalgorithm = \"astar\"\n[sim]", "[planner].algorithm",
         ("'andor'",)),
        ("[sim]", "[planner]\nmin_action_range_deg = -1\n[sim]",
         "[planner].min_action_range_deg", (">= 0",)),
        ("[sim]", "[belt]\nspeed_mm_s = 0\n[sim]", "[belt].speed_mm_s", ("> 0",)),
        ("[sim]", "[robot]\n[sim]", "[robot]", ("unknown key",)),
        ("[sim]\nseed = 3", "[curtain_device]\nport = \"emulated\"", "[curtain_device].port",
         ("/dev/tty",)),
        ("[sim]\nseed = 3", "[curtain_device]\nport = \"/dev/ttyUSB0\"\n[belt_device]\n"
         "backend = \"sim\"", "[belt_device].backend", ("external",)),
        ("[sim]\nseed = 3", "[curtain_device]\nport = \"/dev/ttyUSB0\"\n[fence_axis]\n"
         "backend = \"sim\"", "[fence_axis].backend", ("[sim] table",)),
    ],
)
def test_station_errors(
    station_dir: Path, old: str, new: str, key: str, words: tuple[str, ...]
) -> None:
    """Every bad station file names the file, the key path and what was expected."""
    p = write(station_dir, "station.toml", _edit(STATION, old, new))
    expect_error(load_station, p, key, *words)


def test_station_part_error_names_part_file(station_dir: Path) -> None:
    """A bad part named by a station file is reported against the part file."""
    write(station_dir, "tri.toml", PART.replace("[0, 30]", "[100, 0]"))
    with pytest.raises(ConfigError) as info:
        load_station(station_dir / "station.toml")
    assert info.value.path == str(station_dir / "tri.toml")
    assert info.value.key == "[part].vertices"


def test_station_contract_minimum(tmp_path: Path) -> None:
    """The planners' contract minimum, [sensor] and [planner], is a valid station file."""
    p = write(tmp_path, "st.toml", "[sensor]\npitch_mm = 1\nfirst_beam_mm = 0\nbeams = 8\n"
              "[planner]\nmin_action_range_deg = 5\n")
    sf = load_station(p)
    assert sf.fence.push_speed_dps == 30.0 and not sf.simulated


def test_hardware_station_belt_is_external(tmp_path: Path) -> None:
    """Without [sim] the belt defaults to one run by the line (not driven by celld)."""
    write(tmp_path, "tri.toml", PART)
    text = STATION.replace("[sim]\nseed = 3", '[curtain_device]\nport = "/dev/ttyUSB0"')
    sf = load_station(write(tmp_path, "hw.toml", text))
    assert not sf.simulated and sf.belt_device.backend == "external"
    assert sf.curtain_device.port == "/dev/ttyUSB0"


def test_cell_hardware_station_needs_curtain_port(station_dir: Path) -> None:
    """The daemon refuses a hardware station that names no curtain port."""
    write(station_dir, "station.toml", STATION.replace("[sim]\nseed = 3", ""))
    with pytest.raises(ConfigError) as info:
        load_cell(station_dir / "cell.toml")
    assert info.value.key == "[curtain_device]"
    assert "hardware station" in str(info.value)


def test_station_without_parts_flag(station_dir: Path) -> None:
    """with_parts=False skips the part files (celld plan gives its own)."""
    (station_dir / "tri.toml").unlink()
    sf = load_station(station_dir / "station.toml", with_parts=False)
    assert sf.station.parts == ()


# ------------------------------------------------------------------ cell files


def test_cell(station_dir: Path) -> None:
    """The cell file names stations; defaults: loopback listen, peer mode, Rerun off."""
    cf = load_cell(station_dir / "cell.toml")
    assert cf.name == "c1"
    assert cf.state_dir == str(station_dir / "state")
    assert cf.zenoh.listen == ("tcp/127.0.0.1:7447",)
    assert cf.zenoh.mode == "peer"
    assert not cf.rerun.enabled
    assert cf.simulated


@pytest.mark.parametrize(
    ("extra", "key", "words"),
    [
        ('[zenoh]\nmode = "hub"\n', "[zenoh].mode", ("'peer'",)),
        ('[zenoh]\nlisten = ["127.0.0.1:7447"]\n', "[zenoh].listen", ("tcp/127.0.0.1:7447",)),
        ('[zenoh]\nmode = "client"\n', "[zenoh].connect", ("at least one",)),
        ('[zenoh]\nscouting = true\n', "[zenoh].scouting", ("unknown key",)),
        ('[rerun]\nconnect = "rerun+http://10.0.0.2:9876/proxy"\n', "[rerun].connect",
         ("loopback",)),
        ('[zenoh]\nlisten = ["tcp/0x0:7447"]\n', "[zenoh].listen", ("every interface",)),
        ('[zenoh]\nlisten = ["tcp/10.1.2.3:7447"]\n', "[zenoh].listen", ("allow_listen",)),
        ('[zenoh]\nallow_listen = ["0.0.0.0"]\n', "[zenoh].allow_listen", ("0.0.0.0",)),
        ('[zenoh]\nallow_listen = ["cell-router"]\n', "[zenoh].allow_listen",
         ("interface address",)),
        ('[rerun]\nconnect = "rerun+http://127.0.0.1:9876@elsewhere.example/proxy"\n',
         "[rerun].connect", ("loopback",)),
        ('[rerun]\nserve = true\n', "[rerun].serve", ("unknown key",)),
        ('[log]\nlevel = "loud"\n', "[log].level", ("'info'",)),
    ],
)
def test_cell_errors(station_dir: Path, extra: str, key: str, words: tuple[str, ...]) -> None:
    """Bad [zenoh], [rerun] and [log] tables name their key."""
    p = write(station_dir, "cell.toml", CELL + extra)
    expect_error(load_cell, p, key, *words)


def test_cell_allows_a_named_interface_address(station_dir: Path) -> None:
    """[zenoh].allow_listen lets listen name that interface address (a multi-machine cell)."""
    p = write(station_dir, "cell.toml", CELL + '[zenoh]\nlisten = ["tcp/10.1.2.3:7447"]\n'
              'allow_listen = ["10.1.2.3"]\n')
    cf = load_cell(p)
    assert cf.zenoh.listen == ("tcp/10.1.2.3:7447",)
    assert cf.zenoh.allow_listen == ("10.1.2.3",)


def test_cell_station_errors(station_dir: Path) -> None:
    """Duplicate station names, bad names and a station without parts are refused."""
    p = write(station_dir, "cell.toml", CELL.replace('["station.toml"]',
                                                     '["station.toml", "station.toml"]'))
    expect_error(load_cell, p, "[cell].stations", "used by both")
    p = write(station_dir, "cell.toml", CELL.replace('"c1"', '"c/1"'))
    expect_error(load_cell, p, "[cell].name", "key chunk")
    p = write(station_dir, "cell.toml", CELL.replace('["station.toml"]', "[]"))
    expect_error(load_cell, p, "[cell].stations", "at least one")
    write(station_dir, "cell.toml", CELL)
    write(station_dir, "station.toml", STATION.replace('parts = ["tri.toml"]', ""))
    with pytest.raises(ConfigError) as info:
        load_cell(station_dir / "cell.toml")
    assert info.value.key == "[station].parts"


def test_packaged_default_loads() -> None:
    """The embedded default: one simulated station with at least three part types."""
    cf = load_cell(default_cell_path())
    assert len(cf.stations) == 1
    st = cf.stations[0]
    assert st.simulated
    assert len(st.station.parts) >= 3
    assert st.fence_axis.backend == "canopen" and st.curtain_device.backend == "serial"


def test_shipped_configs_load() -> None:
    """Every TOML under configs/ loads (cell, station or part file)."""
    root = Path(__file__).resolve().parents[2] / "configs"
    files = sorted(root.rglob("*.toml"))
    assert files, "configs/ ships example files"
    for f in files:
        head = f.read_text()
        if "[cell]" in head:
            load_cell(f)
        elif "[part]" in head:
            load_part(f)
        else:
            load_station(f)


# Every optional key, set to a value that is not its default; omitting any one of them
# must load and give the documented default (a default must pass its own check).
FULL_STATION = """
[station]
name = "full"
parts = ["tri.toml"]
part = "tri"
autostart = false
changeover_every = 3

[sensor]
pitch_mm = 2.0
first_beam_mm = 1.0
beams = 40
noise_mm = 0.5

[planner]
min_action_range_deg = 7.0
algorithm = "greedy"
goal = "any"
objective = "expected"

[belt]
speed_mm_s = 25.0
width_mm = 220.0

[fence]
length_mm = 240.0
pivot_mm = [1.0, 2.0]
push_speed_dps = 31.0
tilt_speed_dps = 7.0
drop_speed_dps = 32.0
friction = 0.2
pivot_along_mm = 100.0
home_deg = 1.0
max_action_deg = 140.0

[onejoc]
min_stable_radius_mm = 25.0

[fence_axis]
backend = "sim"
interface = "virtual"
channel = "other"
bitrate = 250000
node_id = 2
counts_per_rev = 2048
gear_ratio = 2.0
heartbeat_ms = 50
timeout_s = 3.0
min_deg = -170.0
max_deg = 170.0

[curtain_device]
backend = "sim"
port = "emulated"
baudrate = 9600
timeout_s = 2.0
scan_interval_ms = 10.0

[belt_device]
backend = "external"

[sim]
world = "kinematic"
supply_interval_s = 3.0
supply = ["tri"]
seed = 4
time_scale = 2.0
step_s = 0.004
spawn_distance_mm = 100.0
lateral_margin_mm = 3.0
nearly_unstable_deg = 5.0
short_catch_slowdown = 3.0
belt_ripple_period_s = 1.5
tick_wall_s = 0.02
stop_sensor_range_mm = 0.8
fence_angle_error_deg = 0.1
belt_ripple = 0.01
curtain_flicker_rate = 0.01
turn_away_rate = 0.01
short_catch_rate = 0.01

[twin]
tilt_deg = 40.0
pivot_radius_mm = 5.0
stop_height_mm = 12.0
belt_friction = 0.4
friction_spread = 0.1
part_thickness_mm = 4.0
part_density_kg_m3 = 1200.0
supports = 40
accel_dps2 = 250.0
timestep_s = 0.002

[stop_sensors]
left_input = 20
right_input = 21
"""

# Required keys, and [station].parts, which [station].part and [sim].supply refer to.
_REQUIRED = {("sensor", "pitch_mm"), ("sensor", "first_beam_mm"), ("sensor", "beams"),
             ("station", "parts")}
# Defaults that depend on the rest of the file rather than on the dataclass.
_CONTEXT_DEFAULTS = {("belt_device", "backend"): "sim", ("station", "name"): "station-1"}
# station file attribute holding each table
_SECTION = {"sensor": "sensor", "station": "station", "planner": "planner", "belt": "belt",
            "fence": "fence", "onejoc": "onejoc", "fence_axis": "fence_axis",
            "curtain_device": "curtain_device", "belt_device": "belt_device", "sim": "sim",
            "twin": "twin", "stop_sensors": "stop_sensors"}


def _optional_keys(text: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    table = ""
    for line in textwrap.dedent(text).splitlines():
        if line.startswith("["):
            table = line.strip("[]")
        elif " = " in line:
            key = line.split(" = ", 1)[0]
            if (table, key) not in _REQUIRED:
                out.append((table, key))
    return out


def _without(text: str, table: str, key: str) -> str:
    lines, current = [], ""
    for line in textwrap.dedent(text).splitlines():
        if line.startswith("["):
            current = line.strip("[]")
        if current == table and line.startswith(f"{key} = "):
            continue
        lines.append(line)
    return "\n".join(lines) + "\n"


def _dataclass_default(obj: object, key: str) -> object:
    import dataclasses

    f = next(f for f in dataclasses.fields(obj) if f.name == key)  # type: ignore[arg-type]
    assert f.default is not dataclasses.MISSING, key
    return f.default


def test_full_station_loads(tmp_path: Path) -> None:
    """The station with every optional key set loads with those values."""
    write(tmp_path, "tri.toml", PART)
    sf = load_station(write(tmp_path, "station.toml", FULL_STATION))
    assert sf.fence.pivot_mm == (1.0, 2.0) and sf.sim is not None and sf.sim.seed == 4
    assert sf.fence_axis.channel == "other" and sf.station.changeover_every == 3


@pytest.mark.parametrize(("table", "key"), _optional_keys(FULL_STATION),
                         ids=lambda v: str(v))
def test_each_optional_key_may_be_omitted(tmp_path: Path, table: str, key: str) -> None:
    """Omitting any one optional key loads and yields that key's default."""
    write(tmp_path, "tri.toml", PART)
    sf = load_station(write(tmp_path, "station.toml", _without(FULL_STATION, table, key)))
    section = getattr(sf, _SECTION[table])
    if table == "sim" and sf.sim is not None and hasattr(sf.sim.imperfections, key):
        section = sf.sim.imperfections  # [sim]'s imperfection keys
    if table == "twin" and key in ("stop_height_mm", "pivot_radius_mm"):
        section = sf.fence  # the stops' [twin] keys land in the Fence
    got = getattr(section, key)
    if (table, key) in _CONTEXT_DEFAULTS:
        expected = _CONTEXT_DEFAULTS[(table, key)]
    elif (table, key) == ("station", "part"):
        expected = None
    else:
        expected = _dataclass_default(section, key)
    assert got == expected, (table, key, got, expected)


def test_twin_table_and_world(tmp_path: Path) -> None:
    """[twin] is validated like every table; [sim].world picks the simulated world."""
    write(tmp_path, "tri.toml", PART)
    sf = load_station(write(tmp_path, "station.toml", FULL_STATION))
    assert sf.twin is not None and sf.twin.supports == 40 and sf.twin.tilt_deg == 40.0
    assert sf.sim is not None and sf.sim.world == "kinematic"
    plain = load_station(write(tmp_path, "plain.toml", STATION))
    assert plain.twin is None and plain.sim is not None and plain.sim.world == "kinematic"
    twin = load_station(write(tmp_path, "twin.toml", STATION.replace(
        "[sim]\n", '[sim]\nworld = "twin"\n')))
    assert twin.sim is not None and twin.sim.world == "twin"


def test_sections_are_the_consumers_types(tmp_path: Path) -> None:
    """[belt], [fence], [sim] and [twin] load into the types the mechanics, the simulator
    and the twin use (one declaration per field, no copies)."""
    from drivers.sim.params import SimParams
    from drivers.twin.station import TwinStation
    from planning.mechanics.station import Belt, Fence

    write(tmp_path, "tri.toml", PART)
    sf = load_station(write(tmp_path, "station.toml", FULL_STATION))
    assert type(sf.belt) is Belt and type(sf.fence) is Fence and type(sf.sim) is SimParams
    assert type(sf.twin) is TwinStation
    assert sf.twin.belt is sf.belt and sf.twin.fence is sf.fence
    assert sf.fence.stop_height_mm == 12.0 and sf.fence.pivot_radius_mm == 5.0
    assert sf.sim.imperfections.belt_ripple == 0.01
    assert sf.sim.fence_limit_deg == 170.0


@pytest.mark.parametrize(
    ("old", "new", "key", "words"),
    [
        ("[sim]\n", "[twin]\nthickness_mm = 3.0\n[sim]\n", "[twin].thickness_mm",
         ("unknown key",)),
        ("[sim]\n", "[twin]\ntilt_deg = 95.0\n[sim]\n", "[twin].tilt_deg", ("< 90",)),
        ("[sim]\n", "[twin]\nsupports = 2\n[sim]\n", "[twin].supports", (">= 3",)),
        ("[sim]\n", "[twin]\nbelt_friction = \"x\"\n[sim]\n", "[twin].belt_friction",
         ("a number",)),
        ("[station]\n", "twin = 3\n[station]\n", "[twin]", ("expected a table",)),
        ("[sim]\n", '[sim]\nworld = "mujoco"\n', "[sim].world", ("'kinematic'", "'twin'")),
        ("[sim]\n", '[sim]\nworld = "twin"\nbelt_ripple = 0.01\n', "[sim].belt_ripple",
         ("kinematic world",)),
    ],
)
def test_twin_errors(station_dir: Path, old: str, new: str, key: str,
                     words: tuple[str, ...]) -> None:
    """Bad [twin] and [sim].world values name the file and the key."""
    text = textwrap.dedent(STATION)
    path = station_dir / "station.toml"
    path.write_text(text.replace(old, new, 1))
    expect_error(load_station, path, key, *words)


# ------------------------------------------------- hostile files (issue 13, defect 8)

_DEEP = 500


@pytest.mark.parametrize(
    ("text", "key", "words"),
    [
        (PART + "x = " + "[" * _DEEP + "]" * _DEEP + "\n", "[part].x", ("nested",)),
        (PART + "[part.tolerance]\nvertex_mm = " + "{a = " * _DEEP + "1" + "}" * _DEEP + "\n",
         "[part.tolerance].vertex_mm", ("nested",)),
        (PART + "[part.t" + ".t" * 5000 + "]\n", "[part.t].t", ("nested",)),
        ('[part]\nname = "a"\nvertices = [[0, 0], [1' + "0" * 310 + ", 0], [0, 10]]\n",
         "[part].vertices", ("64-bit",)),
        (PART + "com = [1" + "0" * 320 + ", 1]\n", "[part].com", ("64-bit",)),
        (PART + "[part.tolerance]\nvertex_mm = 1" + "0" * 320 + "\n",
         "[part.tolerance].vertex_mm", ("64-bit",)),
        (PART + "x = 1" + "0" * 4400 + "\n", "[part].x", ("64-bit",)),
        (PART + "x = [[-1" + "0" * 5000 + "]]\n", "[part].x", ("64-bit",)),
        (PART + "x = 9223372036854775808\n", "[part].x", ("64-bit",)),
    ],
    ids=["deep-arrays", "deep-inline-tables", "deep-dotted-tables", "310-digits-vertex",
         "320-digits-com", "320-digits-tolerance", "4400-digits", "5000-digits-nested",
         "int64-plus-one"],
)
def test_hostile_part_files(tmp_path: Path, text: str, key: str, words: tuple[str, ...]) -> None:
    """Deep nesting and integers beyond TOML's 64 bits are refused naming the key path."""
    err = expect_error(load_part, write(tmp_path, "bad.toml", text), key, *words)
    assert len(str(err)) < 400, "the error must not echo the hostile value whole"


def test_largest_integer_is_read(tmp_path: Path) -> None:
    """2**63 - 1, TOML's largest integer, is an integer like any other."""
    p = write(tmp_path, "p.toml", PART + "x = 9223372036854775807\n")
    expect_error(load_part, p, "[part].x", "unknown key")


def test_nul_byte_in_file_path(tmp_path: Path) -> None:
    """A path with a NUL byte is refused as a file error, not a ValueError traceback."""
    bad = str(tmp_path / "a\0b.toml")
    for fn in (load_part, load_station, load_cell):
        with pytest.raises(ConfigError) as info:
            fn(bad)
        assert info.value.key is None and "NUL" in str(info.value)


@pytest.mark.parametrize("extra", ['com = "' + "x" * 1_000_000 + '"\n',
                                   '"' + "k" * 100_000 + '" = 1\n'],
                         ids=["long-value", "long-key"])
def test_errors_do_not_echo_a_huge_value(tmp_path: Path, extra: str) -> None:
    """A megabyte value or key is quoted in the refusal by a line, not whole."""
    with pytest.raises(ConfigError) as info:
        load_part(write(tmp_path, "bad.toml", PART + extra))
    assert str(tmp_path) in str(info.value) and len(str(info.value)) < 600


@pytest.mark.parametrize(
    ("tolerance", "key", "words"),
    [
        ("vertex_mm = 6\n", "[part.tolerance].vertex_mm", ("intersect", "expected vertex_mm <")),
        ("vertex_mm = 3.6\ncom_mm = 0.1\n", "[part.tolerance].vertex_mm",
         ("nonconvex", "expected")),
        ("vertex_mm = 0.1\ncom_mm = 20\n", "[part.tolerance].com_mm", ("centre-of-mass",)),
    ],
    ids=["discs-intersect", "turns-nonconvex", "com-disc"],
)
def test_tolerance_outside_the_model_is_refused_by_the_loader(
    tmp_path: Path, tolerance: str, key: str, words: tuple[str, ...]
) -> None:
    """A [part.tolerance] that breaks an assumption of thesis §6.1 is refused when the
    file is read, naming the file and the key (not later, by the planner, without them)."""
    p = write(tmp_path, "p.toml", '[part]\nname = "a"\nvertices = [[0, 0], [10, 0], [0, 10]]\n'
              "[part.tolerance]\n" + tolerance)
    expect_error(load_part, p, key, *words)


def test_given_com_needs_com_mm(tmp_path: Path) -> None:
    """A part that gives its centre of mass needs [part.tolerance].com_mm (App. C)."""
    p = write(tmp_path, "p.toml", PART + "com = [15, 9]\n[part.tolerance]\nvertex_mm = 0.1\n")
    expect_error(load_part, p, "[part.tolerance].com_mm", "required")


@pytest.mark.parametrize(
    ("name", "old", "new", "key"),
    [
        ("station.toml", 'parts = ["tri.toml"]', 'parts = ["tri\\u0000.toml"]', "[station].parts"),
        ("cell.toml", 'stations = ["station.toml"]', 'stations = ["st\\u0000.toml"]',
         "[cell].stations"),
        ("cell.toml", 'state_dir = "state"', 'state_dir = "st\\u0000ate"', "[cell].state_dir"),
        ("cell.toml", '["station.toml"]', '["station.toml"]\n[zenoh]\n'
         'config_file = "z\\u0000.json5"', "[zenoh].config_file"),
        ("cell.toml", '["station.toml"]', '["station.toml"]\n[rerun]\n'
         'file = "r\\u0000.rrd"', "[rerun].file"),
    ],
    ids=["station-parts", "cell-stations", "cell-state-dir", "zenoh-config-file", "rerun-file"],
)
def test_nul_byte_in_a_path_key(station_dir: Path, name: str, old: str, new: str,
                                key: str) -> None:
    """A path key holding a NUL byte is refused naming the file that holds it and the key."""
    text = {"station.toml": STATION, "cell.toml": CELL}[name]
    write(station_dir, name, text.replace(old, new))
    with pytest.raises(ConfigError) as info:
        load_cell(station_dir / "cell.toml")
    assert info.value.path == str(station_dir / name)
    assert info.value.key == key and "NUL" in str(info.value)


def test_named_file_missing_names_the_key(station_dir: Path) -> None:
    """A part or station file that does not exist is refused naming the key that names it."""
    write(station_dir, "station.toml", STATION.replace('"tri.toml"', '"gone.toml"'))
    expect_error(load_station, station_dir / "station.toml", "[station].parts", "gone.toml",
                 "no such file")
    write(station_dir, "cell.toml", CELL.replace('"station.toml"', '"."'))
    expect_error(load_cell, station_dir / "cell.toml", "[cell].stations", "directory")


@pytest.mark.parametrize("special", ["/dev/zero", "fifo"])
def test_only_regular_files_are_read(tmp_path: Path, special: str) -> None:
    """/dev/zero or a FIFO as a file (which would never end) is refused at once."""
    import os

    if special == "fifo":
        special = str(tmp_path / "fifo.toml")
        os.mkfifo(special)
    expect_error(load_part, Path(special), None, "regular file")
    write(tmp_path, "tri.toml", PART)
    p = write(tmp_path, "st.toml", STATION.replace('"tri.toml"', f'"{special}"'))
    expect_error(load_station, p, "[station].parts", "regular file")


def test_huge_file_refused(tmp_path: Path) -> None:
    """A file over MAX_BYTES is refused without parsing it."""
    p = tmp_path / "big.toml"
    p.write_text(PART + "# " + "x" * (5 * 2**20) + "\n")
    expect_error(load_part, p, None, "MiB")


@pytest.mark.parametrize("json5", ['{ mode: "peer", \n', "{listen: {endpoints: 5}}\n",
                                   "{a:" * 3000 + "1" + "}" * 3000])
def test_zenoh_config_file_zenoh_refuses(station_dir: Path, json5: str) -> None:
    """A [zenoh].config_file Zenoh cannot read is refused by the loader, naming the key
    (not a ZError traceback when the daemon opens its session)."""
    (station_dir / "z.json5").write_text(json5)
    p = write(station_dir, "cell.toml", CELL + '[zenoh]\nconfig_file = "z.json5"\n')
    err = expect_error(load_cell, p, "[zenoh].config_file", "not a Zenoh configuration")
    assert len(str(err)) < 600


def test_curtain_port_with_nul_byte(tmp_path: Path) -> None:
    """A serial port path open() cannot use is refused naming [curtain_device].port."""
    write(tmp_path, "tri.toml", PART)
    text = STATION.replace("[sim]\nseed = 3", '[curtain_device]\nport = "/dev/tty\\u0000S0"')
    expect_error(load_station, write(tmp_path, "hw.toml", text), "[curtain_device].port", "NUL")
