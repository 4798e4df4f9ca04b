"""The stop photo-eye in the MuJoCo twin fires when the part physically touches the stop.

Ground truth is MuJoCo's contact list (the part's hull against the stop's geom), not
the eye's own geometry; the tilt is the one the daemon chooses for that state on the
packaged default station (``planning.mechanics.timing.choose_tilt`` over the
moving-fence tilt limit). ``benchmarks/bench_stop_eyes.py`` measures every packaged
part type; this is one state, both stops.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("mujoco")  # the optional twin dependency, not our code

from celld.config import load_station
from celld.devices import twin_station_for
from drivers.twin.experiments.eyes import measure_eye_latency
from planning.mechanics import push as mechanics
from planning.mechanics.limits import max_tilt_moving_deg
from planning.mechanics.timing import choose_tilt, safe_tilt_deg

pytestmark = [pytest.mark.twin, pytest.mark.timeout(120)]

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("side", ["right", "left"])
def test_the_eye_fires_within_a_few_ticks_of_the_physical_contact(side: str) -> None:
    """Triangle resting on its first stable edge, tilted as the daemon tilts it on the
    default station: the eye (default range) fires no earlier than 0.1 s before and no
    later than one tick after the first MuJoCo contact with the stop."""
    sf = load_station(ROOT / "configs" / "station.toml")
    assert sf.sim is not None
    geo = sf.geometry
    part = next(p.part for p in sf.station.parts if p.name == "triangle")
    pa = mechanics.push_align(part)
    edge = part.hull_edges[int(pa.stable_hull_edge[0])]
    theta = float(pa.theta_deg[0])

    def limit(speed_dps: float) -> float:
        g = replace(geo, fence=replace(geo.fence, tilt_speed_dps=speed_dps))
        return safe_tilt_deg([max_tilt_moving_deg(part, theta, side, g)])

    tilt = choose_tilt(limit, geo, direction=-1 if side == "right" else 1)
    assert tilt is not None
    r = measure_eye_latency(part, (int(edge[0]), int(edge[1])), side, twin_station_for(sf),
                            tilt_deg=abs(tilt.tilt_deg), tilt_speed_dps=tilt.tilt_speed_dps,
                            range_mm=sf.sim.stop_sensor_range_mm)
    assert r.touch_s is not None, "the part never touched the stop"
    assert r.seen_s is not None, "the eye never fired"
    assert r.touch_s > 1.0  # a real slide, not a part placed at the stop
    latency = r.latency_s
    assert latency is not None and -0.1 <= latency <= r.tick_s + 1e-9, r
