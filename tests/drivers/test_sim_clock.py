"""The simulator's clocks and loops: manual, scaled, async and threaded."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from drivers.sim import ManualClock, ScaledClock, SimParams, StationSimulator
from drivers.stepper import start_stepper
from planning.mechanics.station import StationGeometry
from planning.part import make_part

TRIANGLE = make_part("triangle", [[0, 0], [50, 0], [0, 30]])


def test_manual_clock_moves_only_when_advanced() -> None:
    """A manual clock's time changes only through advance()."""
    c = ManualClock()
    assert c.now() == 0.0 and math.isinf(c.scale)
    assert c.advance(1.5) == 1.5
    assert c.now() == 1.5
    with pytest.raises(ValueError, match="dt_s"):
        c.advance(-1.0)


async def test_manual_clock_wakes_sleepers_in_deadline_order() -> None:
    """Coroutines sleeping on a manual clock wake once it passes their deadlines."""
    c = ManualClock()
    woke: list[str] = []

    async def sleeper(name: str, dt: float) -> None:
        await c.sleep(dt)
        woke.append(name)

    tasks = [asyncio.create_task(sleeper("late", 2.0)),
             asyncio.create_task(sleeper("early", 1.0))]
    await asyncio.sleep(0)
    c.advance(0.5)
    await asyncio.sleep(0)
    assert woke == []
    c.advance(0.6)
    await asyncio.sleep(0.01)
    assert woke == ["early"]
    c.advance(1.0)
    await asyncio.gather(*tasks)
    assert woke == ["early", "late"]


def test_scaled_clock_runs_faster_than_the_wall() -> None:
    """A 50x clock gains about 50 simulated seconds per wall second."""
    c = ScaledClock(50.0)
    w0, s0 = time.perf_counter(), c.now()
    time.sleep(0.2)
    ratio = (c.now() - s0) / (time.perf_counter() - w0)
    assert ratio == pytest.approx(50.0, rel=0.05)
    with pytest.raises(ValueError, match="scale"):
        ScaledClock(0.0)


async def test_stepper_in_scaled_time_catches_a_part() -> None:
    """At 40x, the stepper brings an arriving part to rest within a few wall seconds."""
    clock = ScaledClock(40.0)
    sim = StationSimulator(StationGeometry(), SimParams(), clock=clock)
    sim.feed(TRIANGLE, theta_deg=30.0, x_mm=0.0, y_mm=40.0)
    stop = start_stepper(sim, tick_wall_s=sim.params.tick_wall_s)
    try:
        deadline = time.perf_counter() + 10.0
        while time.perf_counter() < deadline:
            st = sim.part_state()
            if st is not None and st.mode == "resting":
                break
            await asyncio.sleep(0.01)
        st = sim.part_state()
        assert st is not None and st.mode == "resting"
        # The stepper wakes every 10 ms wall (0.4 s simulated here); allow for a busy
        # machine, where the OS may run its thread late once: the smallest lag of a few
        # samples. (The world's time first: the stepper may step on in between.)
        lags = []
        for _ in range(5):
            t = sim.time_s
            lags.append(clock.now() - t)
            await asyncio.sleep(0.01)
        assert min(lags) >= 0.0 and min(lags) < 2.0, lags
    finally:
        stop()


def test_stepper_steps_counts_its_cpu_and_stops() -> None:
    """start_stepper() steps the world on its own thread until stopped, counting the
    thread's CPU seconds."""
    sim = StationSimulator(clock=ScaledClock(20.0))
    stop = start_stepper(sim, tick_wall_s=0.01)
    try:
        sim.command_fence(5.0, 30.0)
        deadline = time.perf_counter() + 5.0
        while sim.fence_moving() and time.perf_counter() < deadline:
            time.sleep(0.005)
        assert not sim.fence_moving() and sim.fence_angle_deg() == 5.0
    finally:
        stop()
    t = sim.time_s
    time.sleep(0.05)
    assert sim.time_s == t
    assert stop.cpu_s > 0.0


def test_advance_needs_a_manual_clock() -> None:
    """advance() on a real-time simulator is refused with a message saying why."""
    with pytest.raises(RuntimeError, match="ManualClock"):
        StationSimulator(clock=ScaledClock(1.0)).advance(1.0)
    with pytest.raises(RuntimeError, match="real or scaled"):
        start_stepper(StationSimulator(), tick_wall_s=0.01)
