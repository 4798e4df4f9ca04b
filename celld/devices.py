"""A station's devices, built from its station file: fence axis, curtain, belt, clock.

A hardware station opens the backends its file names (``[fence_axis]``,
``[curtain_device]``, ``[belt_device]``). A simulated station (a ``[sim]`` table) also
builds the world they act on, stepping on its own thread on a scaled clock: a
:class:`drivers.sim.station.StationSimulator` (``[sim] world = "kinematic"``, the
default) or the MuJoCo contact simulation :class:`drivers.twin.plant.TwinPlant`
(``world = "twin"``, physics from ``[twin]``); and, for the protocol backends, the simulated
devices behind the protocols: the CiA 402 drive emulator on python-can's ``virtual``
bus (``backend = "canopen"``) and the curtain firmware emulator on a pty pair
(``backend = "serial"``, ``port = "emulated"``). The daemon then talks to the
simulated station exactly as to a real one: SDO, PDO, heartbeat and EMCY frames on
the bus, framed scans on the serial line.

Station time: every wait the station runner makes (settling, sliding) is in station
seconds on :attr:`StationDevices.clock`; a hardware station runs at scale 1. Device
deadlines are wall seconds (:meth:`StationDevices.wall_s` converts).

Stop sensors (``[stop_sensors]``): the fence backend's config carries the
:class:`drivers.fence.StopSensors`; on a simulated station the fence drive's plant is
then :class:`drivers.eyes.StopEyes` (the world's joint plus a photo-eye at each stop,
range ``[sim] stop_sensor_range_mm``), whose word the drive emulator sends as 0x60FD
and the ``sim`` backend reads directly (:attr:`StationDevices.stop_eyes`).

Fault injection (simulated stations; ``celld/<cell>/<station>/sim/fault``) goes
through the simulated devices only, so the daemon sees what it would see on a cell:
:data:`FAULTS` lists the kinds.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import structlog

from celld.config import StationFile
from drivers.belt import BeltDrive
from drivers.curtain import LightCurtain
from drivers.fence import FenceAxis
from drivers.registry import (
    belt_backend,
    create_belt,
    create_curtain,
    create_fence,
    curtain_backend,
    fence_backend,
)
from drivers.sim.clock import Clock, ScaledClock
from drivers.stepper import start_stepper
from drivers.twin.station import TwinStation
from planning.mechanics.station import Belt, Fence, StationGeometry
from planning.part import Part

__all__ = [
    "FAULTS",
    "StationDevices",
    "open_devices",
    "twin_station_for",
    "twin_station_from_config",
]

log = structlog.get_logger("celld.devices")

_C = TypeVar("_C")

#: Injectable faults of a simulated station -> what they do.
FAULTS: dict[str, str] = {
    "drive_fault": "the drive enters FAULT and sends an EMCY (0x2310 over-current)",
    "heartbeat": "the drive stops its heartbeat for 1.5 s (wall clock), then resumes",
    "freeze": "the drive goes silent (no TPDO, heartbeat or SDO), a hung drive application, "
              "until an NMT reset node (the station's fault reset sends one)",
    "refuse_target": "the drive acknowledges the next set-point but never reaches it (once)",
    "dead_eye": "both stop photo-eyes go dark for good (a cut cable): every wait for a stop "
                "misses its deadline",
    "dead_eye_once": "both stop photo-eyes miss the next part that reaches them, then work "
                     "again once it has left",
    "curtain_garbage": "garbage bytes on the curtain's serial line",
    "curtain_vanish": "the curtain's serial port vanishes for 1 s (simulated), then returns",
    "foreign_part": "a part that is not in the library arrives next",
}


@dataclass(eq=False)
class StationDevices:
    """Open devices of one station (and, when simulated, the world behind them)."""

    fence: FenceAxis
    curtain: LightCurtain
    belt: BeltDrive | None
    clock: Clock
    sim: Any = None  # drivers.sim.station.StationSimulator
    drive_emulator: Any = None  # drivers.cia402.emulator.Cia402Emulator
    curtain_emulator: Any = None
    #: drivers.eyes.StopEyes: the simulated stop sensors (simulated stations with
    #: [stop_sensors] only)
    stop_eyes: Any = None
    _closers: list[Callable[[], Any]] = field(default_factory=list)
    _supply: Any = None
    _supply_held: bool = False
    sim_cpu: Any = None  # the simulator's Stepper (its cpu_s), simulated stations only

    @property
    def simulated(self) -> bool:
        return self.sim is not None

    @property
    def scale(self) -> float:
        s = self.clock.scale
        return 1.0 if math.isinf(s) else float(s)

    def now(self) -> float:
        """Station time, seconds."""
        return self.clock.now()

    def wall_s(self, station_s: float) -> float:
        """Wall seconds of a station-time duration."""
        return station_s / self.scale

    def set_supply(self, parts: tuple[Part, ...] | Any) -> None:
        """Simulated station: parts of these types (or this ``drivers.sim.Supply``)
        arrive from now on."""
        if self.sim is None:
            return
        from drivers.sim.supply import Supply

        if isinstance(parts, Supply):
            self._supply = parts
        else:
            self._supply = Supply(list(parts)) if len(parts) > 1 else Supply.single(parts[0])
        if not self._supply_held:
            self.sim.set_supply(self._supply)

    def stop_supply(self) -> None:
        """Simulated station: the supply runs empty; no part arrives until the next
        :meth:`set_supply` (a changeover sets one)."""
        if self.sim is None:
            return
        self._supply = None
        self.sim.set_supply(None)

    def hold_supply(self) -> None:
        """Close the escapement: no part is released until :meth:`release_supply`.

        The station holds the supply while it ejects, so the next part cannot arrive
        while the fence is swung away (on a cell: the singulator's gate output).
        """
        if self.sim is None or self._supply_held:
            return
        self._supply_held = True
        self.sim.set_supply(None)

    def release_supply(self) -> None:
        if self.sim is None or not self._supply_held:
            return
        self._supply_held = False
        if self._supply is not None:
            self.sim.set_supply(self._supply)

    async def inject(self, kind: str) -> str:
        """Inject a fault (simulated stations); returns what was done."""
        if self.sim is None:
            raise ValueError("fault injection needs a simulated station")
        if kind not in FAULTS:
            raise ValueError(f"unknown fault {kind!r}; expected one of {', '.join(FAULTS)}")
        emu = self.drive_emulator
        if kind in ("drive_fault", "heartbeat", "freeze", "refuse_target") and emu is None:
            raise ValueError(f"fault {kind!r} needs the canopen backend with the drive emulator")
        if kind == "drive_fault":
            emu.inject_fault(0x2310, 0x03)
        elif kind == "heartbeat":
            emu.stop_heartbeat()
            # Wall seconds: the heartbeat consumer's timeout is in wall time too.
            asyncio.get_running_loop().call_later(1.5, emu.resume_heartbeat)
        elif kind == "freeze":
            emu.freeze()
        elif kind == "refuse_target":
            emu.refuse_target(True, once=True)  # a drive that misses one target, then works
        elif kind in ("dead_eye", "dead_eye_once"):
            eyes = self.stop_eyes
            if eyes is None:
                raise ValueError(f"fault {kind!r} needs a station with [stop_sensors]")
            if kind == "dead_eye":
                eyes.kill()
            else:
                eyes.miss_next()
        elif kind in ("curtain_garbage", "curtain_vanish"):
            ce = self.curtain_emulator
            if ce is None:
                raise ValueError(f"{kind} needs the serial curtain with its emulator")
            if kind == "curtain_garbage":
                ce.send_garbage(bytes(range(7, 250, 3)) * 4)
            else:
                ce.vanish()
                asyncio.get_running_loop().call_later(self.wall_s(1.0), ce.reappear)
        elif kind == "foreign_part":
            from planning.part import make_part

            # A slender pentagon no library part matches: its readings are unexpected.
            foreign = make_part("foreign", [[0, 0], [70, 0], [75, 6], [35, 9], [2, 7]])
            self._foreign_next(foreign)
        return FAULTS[kind]

    def _foreign_next(self, part: Part) -> None:
        from drivers.sim.supply import Supply

        sim = self.sim
        previous = self._supply
        self._supply = Supply.single(part)
        if not self._supply_held:
            sim.set_supply(self._supply)
        done = False

        def restore(event: Any) -> None:
            nonlocal done
            if not done and event.kind == "arrived" and event.part == part.name:
                done = True
                self._supply = previous
                # The part has arrived: the next one is of the selected type again.
                sim.set_supply(previous if not self._supply_held else None)

        sim.add_listener(restore)

    async def aclose(self) -> None:
        """Close devices, then the simulated world (never raises)."""
        for dev in (self.fence, self.curtain, self.belt):
            if dev is None:
                continue
            try:
                await dev.aclose()
            except Exception:  # closing must go on for the others
                log.exception("device close failed", device=type(dev).__name__)
        for fn in reversed(self._closers):
            try:
                r = fn()
                if asyncio.iscoroutine(r):
                    await r
            except Exception:
                log.exception("simulator close failed")
        self._closers.clear()


def twin_station_for(sf: StationFile) -> TwinStation:
    """The :class:`drivers.twin.station.TwinStation` of a validated station file: its
    ``[twin]`` (which holds the file's belt and fence), or the twin's defaults with them.
    Does not import MuJoCo."""
    return twin_station_from_config(sf.fence, sf.belt, sf.twin)


def twin_station_from_config(fence: Fence, belt: Belt, twin: TwinStation | None = None
                             ) -> TwinStation:
    """The :class:`drivers.twin.station.TwinStation` of this belt and fence, with the
    physics extras of ``twin`` (None: the twin's defaults). Does not import MuJoCo."""
    if twin is None:
        return TwinStation(belt=belt, fence=fence)
    return replace(twin, belt=belt, fence=fence)


def _twin_world(sf: StationFile, clock: Clock) -> Any:
    from drivers.twin.plant import TwinPlant  # imports MuJoCo (the "twin" extra)

    s = sf.sim
    assert s is not None
    return TwinPlant(twin_station_for(sf), sf.sensor, clock=clock,
                     supply_interval_s=s.supply_interval_s,
                     spawn_distance_mm=s.spawn_distance_mm, seed=s.seed,
                     tick_wall_s=s.tick_wall_s)


def _sim_world(sf: StationFile, clock: Clock) -> Any:
    """The simulated world of a ``[sim]`` station: kinematic, or the MuJoCo twin."""
    assert sf.sim is not None
    if sf.sim.world == "twin":
        return _twin_world(sf, clock)
    return _kinematic_world(sf, clock)


def _kinematic_world(sf: StationFile, clock: Clock) -> Any:
    from drivers.sim.station import StationSimulator

    assert sf.sim is not None
    return StationSimulator(StationGeometry(belt=sf.belt, fence=sf.fence), sf.sim,
                            curtain=sf.sensor, clock=clock, supply=None)


def _device_config(cls: type[_C], where: str, **settings: Any) -> _C:
    """The backend's own frozen config, its errors prefixed with the file and table."""
    try:
        return cls(**settings)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def _velocity_limit(sf: StationFile) -> float:
    f = sf.fence
    return max(f.push_speed_dps, f.tilt_speed_dps, f.drop_speed_dps)


async def open_devices(sf: StationFile, *, time_scale: float | None = None) -> StationDevices:
    """Build and open a station's devices (and its simulated world when simulated).

    Parameters
    ----------
    sf : StationFile
    time_scale : float, optional
        Simulated stations only: station seconds per wall second (default ``[sim]
        time_scale``).

    Raises
    ------
    ValueError
        ``time_scale`` for a hardware station.
    drivers.errors.DriverError
        A device that does not come up within its deadline.
    """
    name = sf.station.name
    closers: list[Callable[[], Any]] = []
    sim = None
    if sf.sim is not None:
        clock: Clock = ScaledClock(time_scale if time_scale is not None else sf.sim.time_scale)
        sim = _sim_world(sf, clock)
        stepper = start_stepper(sim, tick_wall_s=sf.sim.tick_wall_s, name="station-sim")
        closers.append(stepper)
    else:
        if time_scale is not None and time_scale != 1.0:
            raise ValueError(f"station {name!r}: --time-scale applies to simulated stations "
                             "only (this one has no [sim] table)")
        clock = ScaledClock(1.0)
    scale = clock.scale
    fa = sf.fence_axis
    vmax = _velocity_limit(sf)
    drive_emulator = None
    curtain_emulator = None
    stop_eyes = None
    fence_plant: Any = sim  # what the fence drive moves (and reads its inputs from)
    if sim is not None and sf.stop_sensors is not None:
        from drivers.eyes import StopEyes

        assert sf.sim is not None
        stop_eyes = fence_plant = StopEyes(sim, sf.stop_sensors,
                                           range_mm=sf.sim.stop_sensor_range_mm)
    devs: list[Any] = []
    try:
        # --- fence axis: the backend is chosen by name through drivers.registry
        common: dict[str, Any] = {
            "name": f"{name}/fence", "min_deg": fa.min_deg, "max_deg": fa.max_deg,
            "max_velocity_dps": vmax, "home_velocity_dps": sf.fence.drop_speed_dps,
            "default_timeout_s": fa.timeout_s, "stop_sensors": sf.stop_sensors,
        }
        where = f"{sf.path}: [fence_axis]"
        fence_cls = fence_backend(fa.backend)
        settings: Any  # the backend's own config type
        if fa.backend == "canopen":
            settings = _device_config(
                fence_cls.config_type, where, **common, interface=fa.interface,
                channel=fa.channel, bitrate=fa.bitrate if fa.interface != "virtual" else None,
                node_id=fa.node_id, counts_per_rev=fa.counts_per_rev,
                gear_ratio=fa.gear_ratio, heartbeat_period_s=fa.heartbeat_ms / 1000.0,
                heartbeat_timeout_s=max(0.25, 5 * fa.heartbeat_ms / 1000.0),
                home_offset_deg=sf.fence.home_deg)
            if sim is not None:
                from drivers.cia402.emulator import Cia402Emulator, Cia402EmulatorConfig

                # The drive homes on its home switch (method 19) and the canopen backend
                # writes [fence].home_deg as the home offset (0x607C): the simulated
                # switch sits at home_deg, so home() alone ends there and the joint frame
                # is the plant's, as with the sim backend.
                drive_emulator = Cia402Emulator(
                    Cia402EmulatorConfig.matching(settings, home_switch_deg=sf.fence.home_deg),
                    fence_plant)
                drive_emulator.start()
                closers.append(drive_emulator.close)
        else:
            settings = _device_config(fence_cls.config_type, where, **common,
                                      home_deg=sf.fence.home_deg)
        fence = create_fence(fa.backend, settings,
                             plant=fence_plant if fa.backend == "sim" else None, where=where)
        # --- curtain
        cd = sf.curtain_device
        if cd.backend == "serial":
            curtain, curtain_emulator = _serial_curtain(sf, sim, closers, scale)
        else:
            where = f"{sf.path}: [curtain_device]"
            curtain = create_curtain("sim", _device_config(
                curtain_backend("sim").config_type, where, name=f"{name}/curtain",
                beams=sf.sensor.beams, default_timeout_s=cd.timeout_s,
                frame_interval_s=scan_wall_s(sf, scale)), plant=sim, where=where)
        # --- belt (None: run by the line, not by celld)
        belt: BeltDrive | None = None
        if sf.belt_device.backend == "sim":
            where = f"{sf.path}: [belt_device]"
            belt = create_belt("sim", _device_config(
                belt_backend("sim").config_type, where, name=f"{name}/belt",
                speed_mm_s=sf.belt.speed_mm_s), plant=sim, where=where)
        for dev in (fence, curtain, belt):
            if dev is not None:
                await dev.open()
                devs.append(dev)
    except BaseException:
        for dev in reversed(devs):
            with contextlib.suppress(Exception):
                await dev.aclose()
        for fn in reversed(closers):
            with contextlib.suppress(Exception):
                fn()
        raise
    log.info("devices open", station=name, simulated=sim is not None, time_scale=scale,
             fence=fa.backend, curtain=sf.curtain_device.backend)
    devices = StationDevices(fence=fence, curtain=curtain, belt=belt, clock=clock, sim=sim,
                             drive_emulator=drive_emulator, curtain_emulator=curtain_emulator,
                             stop_eyes=stop_eyes, _closers=closers)
    if sim is not None:
        devices.sim_cpu = stepper
    return devices


#: The emulated curtain never streams faster than this (wall seconds per scan).
MIN_SCAN_WALL_S = 0.002


def scan_wall_s(sf: StationFile, scale: float) -> float:
    """Wall seconds between the simulated curtain's scans: ``scan_interval_ms`` is the
    curtain's own period in station time, so a station simulated ``scale`` times faster
    scans that much faster too (down to :data:`MIN_SCAN_WALL_S`). Before, the period was
    in wall time: at 20x each read waited 0.4 station seconds for its scan and sensing
    took 2 s where a real curtain takes 0.3 s."""
    return max(sf.curtain_device.scan_interval_ms / 1000.0 / scale, MIN_SCAN_WALL_S)


def _serial_curtain(sf: StationFile, sim: Any, closers: list[Callable[[], Any]],
                    scale: float) -> tuple[LightCurtain, Any]:
    """The ``serial`` curtain backend; on a simulated station with its pty emulator."""
    cd = sf.curtain_device
    name = sf.station.name
    emulator = None
    port = cd.port
    if port == "emulated":
        if sim is None:
            raise ValueError(f"station {name!r}: port 'emulated' needs a simulated station")
        from drivers.curtain.emulator import CurtainEmulator, CurtainEmulatorConfig

        emulator = CurtainEmulator(
            CurtainEmulatorConfig(frame_interval_s=scan_wall_s(sf, scale)), sim)
        emulator.start()
        closers.append(emulator.close)
        port = emulator.port
    where = f"{sf.path}: [curtain_device]"
    curtain = create_curtain("serial", _device_config(
        curtain_backend("serial").config_type, where, name=f"{name}/curtain",
        beams=sf.sensor.beams, default_timeout_s=cd.timeout_s, port=port,
        baudrate=cd.baudrate), where=where)
    return curtain, emulator
