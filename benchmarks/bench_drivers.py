"""Driver-layer benchmark: command latency over the virtual CAN bus and the pty, CPU cost.

Run: ``.venv/bin/python benchmarks/bench_drivers.py`` (about 15 s). Prints one line per
measurement. Numbers depend on the machine; they are for the README, not for tests.

Measured
--------
- ``canopen`` fence: ``status()`` and a short ``move_to`` round trip (SDO-free path:
  RPDO out, TPDO back) against the CiA 402 emulator, median and 95th percentile;
- ``sim`` fence: the same calls straight to the plant, for comparison;
- ``canopen`` belt: ``set_speed`` round trip (RPDO out, velocity reached back);
- ``serial`` curtain: ``read()`` latency at a 4 ms scan period over a pty;
- :class:`~drivers.curtain.protocol.FrameDecoder` throughput on a clean stream;
- process CPU while an enabled canopen axis + emulator idle (TPDO every 10 ms,
  heartbeat every 50 ms) and while the curtain streams 250 scans/s.
"""

from __future__ import annotations

import asyncio
import statistics
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Awaitable, Callable
from pathlib import Path

from drivers.cia402.belt import CanopenBelt, CanopenBeltConfig
from drivers.cia402.emulator import (
    Cia402BeltEmulator,
    Cia402BeltEmulatorConfig,
    Cia402Emulator,
    Cia402EmulatorConfig,
)
from drivers.cia402.fence import CanopenFenceAxis, CanopenFenceConfig
from drivers.curtain.emulator import CurtainEmulator, CurtainEmulatorConfig
from drivers.curtain.protocol import FrameDecoder, encode_scan
from drivers.curtain.serial_link import SerialCurtain, SerialCurtainConfig
from drivers.simdev import SimFenceAxis, SimFenceConfig


class _Fence:
    """Kinematic fence plant (same physics as the tests' fake)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._a0 = self._target = 0.0
        self._v = 0.0
        self._t0 = time.monotonic()

    def _angle(self) -> float:
        span = self._target - self._a0
        done = self._v * (time.monotonic() - self._t0)
        if self._v <= 0 or done >= abs(span):
            return self._target
        return self._a0 + done * (1 if span > 0 else -1)

    def fence_angle_deg(self) -> float:
        with self._lock:
            return self._angle()

    def fence_moving(self) -> bool:
        with self._lock:
            return self._angle() != self._target

    def command_fence(self, target_deg: float, velocity_dps: float) -> None:
        with self._lock:
            self._a0, self._target, self._v = self._angle(), target_deg, velocity_dps
            self._t0 = time.monotonic()

    def halt_fence(self) -> None:
        with self._lock:
            self._a0 = self._target = self._angle()


class _Curtain:
    beams = 32

    def curtain_mask(self) -> int:
        return 0xFF


async def _timed(fn: Callable[[], Awaitable[object]], n: int) -> tuple[float, float]:
    samples = []
    for _ in range(n):
        t = time.perf_counter()
        await fn()
        samples.append(time.perf_counter() - t)
    samples.sort()
    return statistics.median(samples) * 1e3, samples[int(0.95 * (n - 1))] * 1e3


def _report(name: str, median_ms: float, p95_ms: float) -> None:
    print(f"{name:<44s} median {median_ms:7.3f} ms   p95 {p95_ms:7.3f} ms")


async def _cpu(seconds: float) -> float:
    c0, t0 = time.process_time(), time.monotonic()
    await asyncio.sleep(seconds)
    return (time.process_time() - c0) / (time.monotonic() - t0) * 100.0


async def bench_fence() -> None:
    plant = _Fence()
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    emulator = Cia402Emulator(Cia402EmulatorConfig(channel=channel), plant)
    emulator.start()
    axis = CanopenFenceAxis(CanopenFenceConfig(channel=channel, max_velocity_dps=400.0,
                                               home_velocity_dps=200.0))
    try:
        async with axis:
            await axis.enable()
            await axis.home()
            _report("canopen fence status()", *await _timed(axis.status, 200))
            flip = [0.0]

            async def small_move() -> None:
                flip[0] = 0.2 - flip[0]
                await axis.move_to(flip[0], 400.0)

            _report("canopen fence move_to(0.2 deg @ 400 deg/s)", *await _timed(small_move, 50))
            print(f"{'CPU, canopen axis + emulator idle':<44s} {await _cpu(2.0):6.1f} % of a core")
    finally:
        emulator.close()
    sim = SimFenceAxis(SimFenceConfig(max_velocity_dps=400.0, home_velocity_dps=200.0), _Fence())
    async with sim:
        await sim.enable()
        await sim.home()
        _report("sim fence status()", *await _timed(sim.status, 200))
        flip = [0.0]

        async def sim_move() -> None:
            flip[0] = 0.2 - flip[0]
            await sim.move_to(flip[0], 400.0)

        _report("sim fence move_to(0.2 deg @ 400 deg/s)", *await _timed(sim_move, 50))


class _Belt:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._speed = 0.0

    def set_belt(self, running: bool, speed_mm_s: float | None = None) -> None:
        with self._lock:
            self._speed = (speed_mm_s or self._speed) if running else 0.0

    def belt_speed_mm_s(self) -> float:
        with self._lock:
            return self._speed


async def bench_belt() -> None:
    channel = f"bench-belt-{uuid.uuid4().hex[:8]}"
    emulator = Cia402BeltEmulator(Cia402BeltEmulatorConfig(channel=channel), _Belt())
    emulator.start()
    try:
        async with CanopenBelt(CanopenBeltConfig(channel=channel)) as belt:
            await belt.start(20.0)
            flip = [20.0]

            async def change() -> None:
                flip[0] = 45.0 - flip[0]
                await belt.set_speed(flip[0])

            _report("canopen belt set_speed() round trip", *await _timed(change, 50))
    finally:
        emulator.close()


async def bench_curtain() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        link = str(Path(tmp) / "curtain")
        emulator = CurtainEmulator(CurtainEmulatorConfig(link_path=link, frame_interval_s=0.004),
                                   _Curtain())
        emulator.start()
        try:
            async with SerialCurtain(SerialCurtainConfig(port=link, beams=32)) as curtain:
                _report("serial curtain read() (4 ms scans)", *await _timed(curtain.read, 200))
                print(f"{'CPU, serial curtain streaming 250 scans/s':<44s} "
                      f"{await _cpu(2.0):6.1f} % of a core")
        finally:
            emulator.close()
    stream = b"".join(encode_scan(i, i, 32, (1 << (i % 32)) - 1) for i in range(20000))
    decoder = FrameDecoder()
    t = time.perf_counter()
    for i in range(0, len(stream), 4096):
        decoder.feed(stream[i:i + 4096])
    rate = decoder.frames / (time.perf_counter() - t)
    print(f"{'FrameDecoder throughput (32 beams)':<44s} {rate:10.0f} frames/s")


async def main() -> None:
    print(f"python {sys.version.split()[0]}")
    await bench_fence()
    await bench_belt()
    await bench_curtain()


if __name__ == "__main__":
    asyncio.run(main())
