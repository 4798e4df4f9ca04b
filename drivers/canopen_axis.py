"""The ``canopen`` fence backend: a CiA 402 servo drive over CAN.

Uses the :mod:`canopen` package (SDO client, NMT master, PDO maps, EMCY consumer,
heartbeat consumer) on a :mod:`python-can <can>` bus. canopen's calls block, so
every one of them runs in :func:`asyncio.to_thread`; frames arriving on python-can's
notifier thread (TPDO, heartbeat, EMCY, error frames) are handed to the event loop
with ``loop.call_soon_threadsafe`` and wake whoever waits on the drive.

Bring-up (``open``), every step bounded by the open deadline:

1. connect the bus (``interface``/``channel``; ``virtual`` here, SocketCAN on a
   real cell), NMT PRE-OPERATIONAL;
2. check 0x1000 (CiA 402 device) and 0x6502 (profile position and homing);
3. set the heartbeat producer 0x1017 to ``heartbeat_period_s``;
4. map the PDOs over SDO: TPDO1 = statusword 0x6041 + position actual 0x6064 +
   mode display 0x6061 (event driven, event timer ``tpdo_period_s``, inhibit time
   ``tpdo_inhibit_s``);
   RPDO1 = controlword 0x6040 + mode 0x6060; RPDO2 = target 0x607A + profile
   velocity 0x6081; TPDO2 off;
5. NMT OPERATIONAL; wait for the first TPDO and the first heartbeat.

Motion: power state machine with the controlword (shutdown 0x06, switch on 0x07,
enable operation 0x0F, disable voltage 0x00, quick stop 0x02, fault reset rising
bit 7), each transition confirmed by the statusword. ``move_to`` uses profile
position mode: RPDO2 target and velocity, then controlword bit 4 (new set-point)
with bit 5 (change set immediately); the drive acknowledges with statusword bit 12,
the backend clears bit 4 and waits for bit 10 (target reached). ``home`` runs
homing mode 6 with ``homing_method`` (0x6098) and ``home_velocity_dps`` (0x6099),
waiting for statusword bits 12 and 10 (bit 13: homing error).

Supervision, checked by every wait: an EMCY latches the typed
:class:`~drivers.errors.DriveFault` (:func:`~drivers.errors.drive_fault_from_emcy`);
statusword FAULT raises it; no heartbeat within ``heartbeat_timeout_s`` raises
:class:`~drivers.errors.HeartbeatLost`; a CAN error frame or a failed send raises
:class:`~drivers.errors.BusError`; a heartbeat reporting a state other than
OPERATIONAL (a drive that rebooted) raises :class:`~drivers.errors.DeviceNotReady`.
All of them stay latched until :meth:`~drivers.fence.FenceAxis.fault_reset` succeeds.

Units: counts = degrees x ``counts_per_rev`` x ``gear_ratio`` / 360.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import can
import canopen
from canopen.profiles.p402 import State402
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from drivers.cia402_od import DEVICE_TYPE_402_SERVO, fence_drive_od
from drivers.errors import (
    BusError,
    DeviceNotReady,
    DriveFault,
    DriverTimeout,
    HeartbeatLost,
    IllegalState,
    drive_fault_from_emcy,
)
from drivers.fence import AxisState, FenceAxis, FenceAxisConfig, FenceStatus

__all__ = ["CanopenFenceAxis", "CanopenFenceConfig"]

logger = logging.getLogger(__name__)

_T = TypeVar("_T")

_SW_TARGET_REACHED = 1 << 10
_SW_BIT12 = 1 << 12  # set-point acknowledge (pp) / homing attained (homing)
_SW_BIT13 = 1 << 13  # following error (pp) / homing error (homing)
_CW_NEW_SETPOINT = 1 << 4
_CW_CHANGE_IMMEDIATELY = 1 << 5
_CW_FAULT_RESET = 1 << 7
_CW_HALT = 1 << 8
_MODE_PP = 1
_MODE_HOMING = 6
_NMT_OPERATIONAL = 5
_FAULT_RESET_S = 0.5  # how long a drive may take to leave FAULT after the reset edge

#: One step toward OPERATION ENABLED from each state: (next state, controlword).
_ENABLE_STEP = {
    "SWITCH ON DISABLED": ("READY TO SWITCH ON", State402.CW_SHUTDOWN),
    "READY TO SWITCH ON": ("SWITCHED ON", State402.CW_SWITCH_ON),
    "SWITCHED ON": ("OPERATION ENABLED", State402.CW_OPERATION_ENABLED),
    "QUICK STOP ACTIVE": ("OPERATION ENABLED", State402.CW_OPERATION_ENABLED),
}


def _state_name(statusword: int) -> str:
    for name, (mask, bits) in State402.SW_MASK.items():
        if statusword & mask == bits:
            return name
    return "NOT READY TO SWITCH ON"


@dataclass(frozen=True, slots=True)
class CanopenFenceConfig(FenceAxisConfig):
    """The ``canopen`` fence backend.

    Attributes
    ----------
    interface : str
        python-can interface (``virtual`` in tests and the default station,
        ``socketcan`` on a cell). ``udp_multicast`` is refused (it leaves loopback).
    channel : str
        python-can channel (``virtual``: any name shared with the emulator).
    bitrate : int or None
        Bus bitrate, bit/s (ignored by ``virtual``).
    node_id : int
        CANopen node id of the drive, 1..127.
    counts_per_rev : int
        Encoder counts per motor revolution.
    gear_ratio : float
        Motor revolutions per joint revolution.
    eds_path : str or None
        The drive's EDS/DCF file; ``None`` uses :func:`drivers.cia402_od.fence_drive_od`.
    homing_method : int
        CiA 402 homing method (0x6098). The default 19 homes on the home switch (the
        emulator's ``home_switch_deg``); 35 makes the current position home.
    tpdo_period_s : float
        TPDO1 event timer, seconds (also sent on every change).
    tpdo_inhibit_s : float
        TPDO1 inhibit time, seconds: the least time between two TPDOs, which bounds
        the bus load while the axis moves (0 = none).
    heartbeat_period_s : float
        Drive heartbeat producer time written to 0x1017, seconds.
    heartbeat_timeout_s : float
        Heartbeat consumer time: no heartbeat for this long raises ``HeartbeatLost``.
    sdo_timeout_s : float
        SDO response timeout, seconds.
    """

    interface: str = "virtual"
    channel: str = "celld-fence"
    bitrate: int | None = None
    node_id: int = 1
    counts_per_rev: int = 4096
    gear_ratio: float = 10.0
    eds_path: str | None = None
    homing_method: int = 19
    tpdo_period_s: float = 0.01
    tpdo_inhibit_s: float = 0.002
    heartbeat_period_s: float = 0.05
    heartbeat_timeout_s: float = 0.25
    sdo_timeout_s: float = 0.3

    def __post_init__(self) -> None:
        FenceAxisConfig.__post_init__(self)
        if self.interface == "udp_multicast":
            raise ValueError(
                "fence config 'interface': 'udp_multicast' sends beyond loopback and is not "
                "allowed; use 'virtual' (simulation) or 'socketcan' (hardware)"
            )
        if not isinstance(self.node_id, int) or not 1 <= self.node_id <= 127:
            raise ValueError(f"fence config 'node_id': expected 1..127, got {self.node_id!r}")
        if not isinstance(self.counts_per_rev, int) or self.counts_per_rev <= 0:
            raise ValueError(
                f"fence config 'counts_per_rev': expected an integer > 0, "
                f"got {self.counts_per_rev!r}"
            )
        for key in ("gear_ratio", "tpdo_period_s", "heartbeat_period_s", "heartbeat_timeout_s",
                    "sdo_timeout_s"):
            value = getattr(self, key)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"fence config {key!r}: expected a number > 0, got {value!r}")
        if self.heartbeat_timeout_s < 2 * self.heartbeat_period_s:
            raise ValueError(
                f"fence config 'heartbeat_timeout_s' ({self.heartbeat_timeout_s}) must be at "
                f"least twice 'heartbeat_period_s' ({self.heartbeat_period_s})"
            )
        if not 1 <= round(self.heartbeat_period_s * 1000) <= 0xFFFF:
            raise ValueError("fence config 'heartbeat_period_s': expected 0.001..65.535 s")
        if not 1 <= round(self.tpdo_period_s * 1000) <= 0xFFFF:
            raise ValueError("fence config 'tpdo_period_s': expected 0.001..65.535 s")
        if (not isinstance(self.tpdo_inhibit_s, int | float)
                or not 0 <= self.tpdo_inhibit_s < self.tpdo_period_s):
            raise ValueError(
                f"fence config 'tpdo_inhibit_s': expected 0 <= value < tpdo_period_s "
                f"({self.tpdo_period_s}), got {self.tpdo_inhibit_s!r}"
            )

    @property
    def counts_per_deg(self) -> float:
        """Encoder counts per joint degree."""
        return self.counts_per_rev * self.gear_ratio / 360.0


class _BusWatch(can.Listener):
    """Sees what canopen drops: error frames and a dying notifier thread."""

    def __init__(self, report: Callable[[str], None]) -> None:
        self._report = report

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self._report(f"CAN error frame (class 0x{msg.arbitration_id:03X})")

    def on_error(self, exc: Exception) -> None:
        self._report(f"CAN receive failed: {exc}")


class CanopenFenceAxis(FenceAxis):
    """Fence axis on a CiA 402 drive over CANopen.

    Parameters
    ----------
    config : CanopenFenceConfig
        Bus, node, units, timing and limits.
    """

    backend = "canopen"
    config_type = CanopenFenceConfig
    config: CanopenFenceConfig

    def __init__(self, config: CanopenFenceConfig) -> None:
        super().__init__(config)
        self._loop: asyncio.AbstractEventLoop | None = None
        # canopen 2.4 is only partly annotated: its objects are handled as Any here.
        self._network: Any = None
        self._node: Any = None
        self._changed = asyncio.Event()
        self._watchdog: asyncio.Task[None] | None = None
        # feedback (event loop only)
        self._statusword: int | None = None
        self._position_counts = 0
        self._mode_display = 0
        self._feedback_s = 0.0
        self._feedback_count = 0  # TPDOs received, to wait for one newer than a command
        self._heartbeat_s: float | None = None
        self._nmt_state: int | None = None
        self._supervise_nmt = False
        # latched failures
        self._fault: DriveFault | None = None
        self._bus_error: str | None = None
        self._heartbeat_lost = False
        self._nmt_lost: str | None = None
        # what we last commanded
        self._controlword = 0
        self._mode = _MODE_PP

    # -- thread -> loop ----------------------------------------------------------------

    def _post(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # loop closed between check and call
            loop.call_soon_threadsafe(fn, *args)

    def _wake(self) -> None:
        event, self._changed = self._changed, asyncio.Event()
        event.set()

    def _on_tpdo_thread(self, pdo: Any) -> None:
        values = {var.index: int(var.raw) for var in pdo}
        self._post(self._apply_feedback, values)

    def _apply_feedback(self, values: dict[int, int]) -> None:
        if 0x6041 in values:
            self._statusword = values[0x6041]
        if 0x6064 in values:
            self._position_counts = values[0x6064]
        if 0x6061 in values:
            self._mode_display = values[0x6061]
        self._feedback_s = time.monotonic()
        self._feedback_count += 1
        self._wake()

    def _on_heartbeat_thread(self, state: int) -> None:
        # Stamped here, on the receiving thread: a busy event loop must not look like
        # a missing heartbeat (a float store is atomic under the GIL).
        self._heartbeat_s = time.monotonic()
        self._post(self._apply_heartbeat, state)

    def _apply_heartbeat(self, state: int) -> None:
        self._nmt_state = state
        if self._supervise_nmt and state != _NMT_OPERATIONAL and self._nmt_lost is None:
            self._nmt_lost = (
                f"drive {self.config.name!r} left OPERATIONAL (NMT state {state}"
                f"{': rebooted' if state == 0 else ''}); reopen the axis"
            )
            logger.error("fence %s: %s", self.config.name, self._nmt_lost)
        self._wake()

    def _on_emcy_thread(self, entry: Any) -> None:
        self._post(self._apply_emcy, int(entry.code), int(entry.register))

    def _apply_emcy(self, code: int, register: int) -> None:
        if code & 0xFF00 == 0:
            logger.info("fence %s: EMCY error reset from the drive", self.config.name)
            return
        self._fault = drive_fault_from_emcy(self.config.name, code, register)
        logger.error("fence %s: %s", self.config.name, self._fault)
        self._wake()

    def _on_bus_error_thread(self, what: str) -> None:
        self._post(self._apply_bus_error, what)

    def _apply_bus_error(self, what: str) -> None:
        if self._bus_error is None:
            self._bus_error = what
            logger.error("fence %s: %s on %s", self.config.name, what, self.config.channel)
        self._wake()

    # -- blocking calls ----------------------------------------------------------------

    async def _blocking(self, what: str, fn: Callable[[], _T]) -> _T:
        """Run a blocking canopen / python-can call in a thread, translating errors."""
        try:
            return await asyncio.to_thread(fn)
        except SdoAbortedError as exc:
            raise IllegalState(
                f"drive {self.config.name!r} refused {what}: {exc}"
            ) from exc
        except SdoCommunicationError as exc:
            raise DriverTimeout(
                f"drive {self.config.name!r} {what}", self.config.sdo_timeout_s,
                f"no SDO answer from node {self.config.node_id} on "
                f"{self.config.interface}:{self.config.channel} ({exc})",
            ) from exc
        except can.CanError as exc:
            self._apply_bus_error(f"{what} failed: {exc}")
            raise BusError(f"drive {self.config.name!r} {what}: {exc}") from exc
        except canopen.nmt.NmtError as exc:
            raise DeviceNotReady(f"drive {self.config.name!r} {what}: {exc}") from exc
        except KeyError as exc:
            raise DeviceNotReady(
                f"drive {self.config.name!r} {what}: object {exc} missing from the object "
                f"dictionary ({self.config.eds_path or 'built-in'}); the backend needs "
                "0x6040/0x6041/0x6060/0x6061/0x6064/0x607A/0x6081/0x6098/0x6099, "
                "TPDO1 and RPDO1-2"
            ) from exc

    def _require_node(self) -> Any:
        if self._node is None:
            raise DeviceNotReady(f"fence {self.config.name!r}: not connected")
        return self._node

    async def _send_controlword(self, controlword: int, mode: int | None = None) -> None:
        node = self._require_node()
        if mode is not None:
            self._mode = mode
        self._controlword = controlword
        mode_now = self._mode

        def send() -> None:
            rpdo = node.rpdo[1]
            rpdo[0x6040].raw = controlword
            rpdo[0x6060].raw = mode_now
            rpdo.transmit()

        await self._blocking(f"controlword 0x{controlword:04X}", send)

    async def _send_setpoint(self, target_counts: int, velocity_counts: int) -> None:
        node = self._require_node()

        def send() -> None:
            rpdo = node.rpdo[2]
            rpdo[0x607A].raw = target_counts
            rpdo[0x6081].raw = velocity_counts
            rpdo.transmit()

        await self._blocking("set-point", send)

    # -- supervision -------------------------------------------------------------------

    def _state(self) -> str:
        return "NOT READY TO SWITCH ON" if self._statusword is None else _state_name(
            self._statusword
        )

    def _raise_latched(self, *, allow_fault: bool = False) -> None:
        name = self.config.name
        if self._bus_error is not None:
            raise BusError(f"fence {name!r}: {self._bus_error}; fault_reset() to clear")
        if self._heartbeat_lost:
            raise HeartbeatLost(
                f"fence {name!r}: no heartbeat from node {self.config.node_id} for more than "
                f"{self.config.heartbeat_timeout_s} s"
            )
        if self._nmt_lost is not None:
            raise DeviceNotReady(self._nmt_lost)
        if allow_fault:
            return
        if self._fault is not None:
            raise self._fault
        if self._statusword is not None and self._state() in ("FAULT", "FAULT REACTION ACTIVE"):
            raise DriveFault(f"drive {name!r} is in FAULT (no EMCY received); fault_reset()")

    async def _wait(self, predicate: Callable[[int], bool], *, allow_fault: bool = False,
                    require_enabled: bool = False, what: str = "") -> int:
        """Wait until ``predicate(statusword)``; raise on any supervised failure."""
        while True:
            self._raise_latched(allow_fault=allow_fault)
            sw = self._statusword
            if sw is not None:
                if require_enabled and _state_name(sw) != "OPERATION ENABLED":
                    raise IllegalState(
                        f"fence {self.config.name!r}: drive left OPERATION ENABLED "
                        f"({_state_name(sw)}) while waiting for {what}"
                    )
                if predicate(sw):
                    return sw
            event = self._changed
            await event.wait()

    async def _watch_heartbeat(self) -> None:
        timeout = self.config.heartbeat_timeout_s
        while True:
            await asyncio.sleep(timeout / 4)
            last = self._heartbeat_s
            if last is not None and time.monotonic() - last > timeout and not self._heartbeat_lost:
                self._heartbeat_lost = True
                logger.error("fence %s: heartbeat lost (node %d, > %.3f s)", self.config.name,
                             self.config.node_id, timeout)
                self._wake()

    def _require_enabled(self, operation: str) -> None:
        self._raise_latched()
        if self._state() != "OPERATION ENABLED":
            raise DeviceNotReady(
                f"fence {self.config.name!r} {operation}: drive is {self._state()}, "
                "expected OPERATION ENABLED (call enable())"
            )

    # -- lifecycle ---------------------------------------------------------------------

    def _object_dictionary(self) -> Any:
        cfg = self.config
        if cfg.eds_path is None:
            return fence_drive_od(cfg.node_id)
        try:
            return canopen.import_od(cfg.eds_path, cfg.node_id)
        except (OSError, ValueError, KeyError) as exc:
            raise DeviceNotReady(
                f"fence {cfg.name!r}: cannot read the drive's EDS/DCF {cfg.eds_path!r}: {exc}"
            ) from exc

    def _connect(self) -> None:
        cfg = self.config
        od = self._object_dictionary()
        kwargs: dict[str, Any] = {"interface": cfg.interface, "channel": cfg.channel}
        if cfg.bitrate is not None:
            kwargs["bitrate"] = cfg.bitrate
        bus = can.Bus(**kwargs)
        network: Any = canopen.Network(bus)
        network.NOTIFIER_CYCLE = 0.05
        network.NOTIFIER_SHUTDOWN_TIMEOUT = 1.0
        network.listeners.append(_BusWatch(self._on_bus_error_thread))
        network.connect()
        self._network = network
        node: Any = canopen.RemoteNode(cfg.node_id, od)
        node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout_s
        network.add_node(node)
        node.nmt.add_heartbeat_callback(self._on_heartbeat_thread)
        node.emcy.add_callback(self._on_emcy_thread)
        self._node = node

    def _configure(self) -> None:
        cfg = self.config
        node = self._require_node()
        node.nmt.state = "PRE-OPERATIONAL"
        device_type = int(node.sdo[0x1000].raw)
        if device_type & 0xFFFF != DEVICE_TYPE_402_SERVO & 0xFFFF:
            raise DeviceNotReady(
                f"node {cfg.node_id} is not a CiA 402 drive (0x1000 = 0x{device_type:08X})"
            )
        modes = int(node.sdo[0x6502].raw)
        if modes & 0x21 != 0x21:
            raise DeviceNotReady(
                f"drive node {cfg.node_id} lacks profile position or homing "
                f"(0x6502 = 0x{modes:08X})"
            )
        node.sdo[0x1017].raw = round(cfg.heartbeat_period_s * 1000)
        node.tpdo.read()
        node.rpdo.read()
        tpdo = node.tpdo[1]
        tpdo.clear()
        tpdo.add_variable(0x6041)
        tpdo.add_variable(0x6064)
        tpdo.add_variable(0x6061)
        tpdo.trans_type = 255
        tpdo.inhibit_time = round(cfg.tpdo_inhibit_s * 10_000)  # units of 100 us
        tpdo.event_timer = round(cfg.tpdo_period_s * 1000)
        tpdo.enabled = True
        for number in node.tpdo.map:
            if number != 1:
                node.tpdo[number].enabled = False
        rpdo1 = node.rpdo[1]
        rpdo1.clear()
        rpdo1.add_variable(0x6040)
        rpdo1.add_variable(0x6060)
        rpdo1.trans_type = 255
        rpdo1.enabled = True
        rpdo2 = node.rpdo[2]
        rpdo2.clear()
        rpdo2.add_variable(0x607A)
        rpdo2.add_variable(0x6081)
        rpdo2.trans_type = 255
        rpdo2.enabled = True
        node.tpdo.save()
        node.rpdo.save()
        tpdo.add_callback(self._on_tpdo_thread)
        node.nmt.state = "OPERATIONAL"

    async def _open(self) -> None:
        self._loop = asyncio.get_running_loop()
        cfg = self.config
        try:
            await asyncio.to_thread(self._connect)
        except (can.CanError, OSError, ValueError) as exc:
            raise BusError(
                f"fence {cfg.name!r}: cannot open CAN {cfg.interface}:{cfg.channel}: {exc}"
            ) from exc
        await self._blocking("configuration", self._configure)
        # Wait for the first TPDO and a heartbeat saying OPERATIONAL (bounded by open()).
        while (self._statusword is None or self._heartbeat_s is None
               or self._nmt_state != _NMT_OPERATIONAL):
            self._raise_latched(allow_fault=True)
            event = self._changed
            await event.wait()
        self._supervise_nmt = True
        self._nmt_lost = None
        self._watchdog = asyncio.get_running_loop().create_task(
            self._watch_heartbeat(), name=f"fence-{cfg.name}-heartbeat"
        )
        # A drive found enabled (a re-opened axis) keeps running: do not disable it.
        self._controlword = (State402.CW_OPERATION_ENABLED
                             if self._state() == "OPERATION ENABLED" else 0)
        logger.info("fence %s: node %d on %s:%s is %s", cfg.name, cfg.node_id, cfg.interface,
                    cfg.channel, self._state())

    async def _close(self) -> None:
        watchdog, self._watchdog = self._watchdog, None
        if watchdog is not None:
            watchdog.cancel()
            await asyncio.gather(watchdog, return_exceptions=True)
        network, self._network = self._network, None
        self._node = None
        self._loop = None
        if network is not None:
            try:
                await asyncio.to_thread(network.disconnect)
            except (can.CanError, OSError, RuntimeError) as exc:
                logger.warning("fence %s: disconnect: %s", self.config.name, exc)

    # -- power state machine -----------------------------------------------------------

    async def _enable(self) -> None:
        self._raise_latched()
        while (state := self._state()) != "OPERATION ENABLED":
            if state == "NOT READY TO SWITCH ON":
                await self._wait(lambda sw: _state_name(sw) != "NOT READY TO SWITCH ON")
                continue
            step = _ENABLE_STEP.get(state)
            if step is None:
                raise IllegalState(f"fence {self.config.name!r}: cannot enable from {state}")
            target, controlword = step
            await self._send_controlword(controlword, _MODE_PP)
            await self._wait(lambda sw, t=target: _state_name(sw) == t,  # type: ignore[misc]
                             what=target)
        await self._wait(lambda sw: self._mode_display == _MODE_PP, what="profile position mode")

    async def _disable(self) -> None:
        self._raise_latched(allow_fault=True)
        if self._state() in ("FAULT", "FAULT REACTION ACTIVE", "SWITCH ON DISABLED"):
            return
        await self._send_controlword(State402.CW_DISABLE_VOLTAGE)
        await self._wait(lambda sw: _state_name(sw) == "SWITCH ON DISABLED",
                         allow_fault=True, what="SWITCH ON DISABLED")

    async def _quick_stop(self) -> None:
        self._raise_latched(allow_fault=True)
        if self._state() != "OPERATION ENABLED":
            return
        await self._send_controlword(State402.CW_QUICK_STOP)
        await self._wait(
            lambda sw: _state_name(sw) in ("QUICK STOP ACTIVE", "SWITCH ON DISABLED"),
            allow_fault=True, what="QUICK STOP ACTIVE",
        )

    async def _fault_reset(self) -> None:
        cfg = self.config
        last_hb = self._heartbeat_s
        if self._heartbeat_lost:
            if last_hb is None or time.monotonic() - last_hb > cfg.heartbeat_timeout_s:
                raise HeartbeatLost(
                    f"fence {cfg.name!r}: heartbeat of node {cfg.node_id} is still missing"
                )
            self._heartbeat_lost = False
        if self._nmt_lost is not None:
            raise DeviceNotReady(self._nmt_lost)
        self._bus_error = None
        # Always run the reset sequence: an EMCY can arrive before the statusword that
        # shows FAULT, so the cached state may be stale. Disable voltage, then the rising
        # edge of bit 7; accept only a statusword sent after the command.
        sent_after = self._feedback_count
        await self._send_controlword(State402.CW_DISABLE_VOLTAGE)
        await self._send_controlword(State402.CW_DISABLE_VOLTAGE | _CW_FAULT_RESET)
        try:
            async with asyncio.timeout(_FAULT_RESET_S):
                await self._wait(
                    lambda sw: self._feedback_count > sent_after
                    and _state_name(sw) == "SWITCH ON DISABLED",
                    allow_fault=True, what="fault reset",
                )
        except TimeoutError as exc:
            state = self._state()
            if state in ("FAULT", "FAULT REACTION ACTIVE"):
                code = self._fault.code if self._fault is not None else 0
                raise drive_fault_from_emcy(cfg.name, code) if code else DriveFault(
                    f"drive {cfg.name!r} is still in FAULT after a fault reset: "
                    "the cause persists"
                ) from exc
            raise
        finally:
            await self._send_controlword(State402.CW_DISABLE_VOLTAGE)
        self._fault = None
        logger.info("fence %s: fault reset, drive is %s", cfg.name, self._state())

    # -- motion ------------------------------------------------------------------------

    async def _set_mode(self, mode: int) -> None:
        await self._send_controlword(State402.CW_OPERATION_ENABLED, mode)
        await self._wait(lambda sw: self._mode_display == mode, require_enabled=True,
                         what=f"mode {mode}")

    async def _home(self) -> None:
        cfg = self.config
        self._require_enabled("home()")
        node = self._require_node()
        speed = max(1, round(cfg.home_velocity_dps * cfg.counts_per_deg))

        def write() -> None:
            node.sdo[0x6098].raw = cfg.homing_method
            node.sdo[0x6099][1].raw = speed
            node.sdo[0x6099][2].raw = speed
            node.sdo[0x607C].raw = 0

        await self._blocking("homing parameters", write)
        await self._set_mode(_MODE_HOMING)
        await self._send_controlword(State402.CW_OPERATION_ENABLED | _CW_NEW_SETPOINT)
        sw = await self._wait(
            lambda sw: bool(sw & _SW_BIT13) or (sw & (_SW_BIT12 | _SW_TARGET_REACHED))
            == (_SW_BIT12 | _SW_TARGET_REACHED),
            require_enabled=True, what="homing attained",
        )
        await self._send_controlword(State402.CW_OPERATION_ENABLED)
        if sw & _SW_BIT13:
            raise IllegalState(f"fence {cfg.name!r}: drive reports a homing error "
                               f"(method {cfg.homing_method})")
        await self._set_mode(_MODE_PP)

    async def _move_to(self, angle_deg: float, velocity_dps: float) -> None:
        cfg = self.config
        self._require_enabled("move_to()")
        if self._mode_display != _MODE_PP:
            await self._set_mode(_MODE_PP)
        target = round(angle_deg * cfg.counts_per_deg)
        velocity = max(1, round(velocity_dps * cfg.counts_per_deg))
        await self._send_setpoint(target, velocity)
        run = State402.CW_OPERATION_ENABLED | _CW_CHANGE_IMMEDIATELY
        await self._send_controlword(run | _CW_NEW_SETPOINT)
        await self._wait(lambda sw: bool(sw & _SW_BIT12), require_enabled=True,
                         what="set-point acknowledge")
        await self._send_controlword(run)
        await self._wait(
            lambda sw: (sw & (_SW_BIT12 | _SW_TARGET_REACHED)) == _SW_TARGET_REACHED,
            require_enabled=True, what="target reached",
        )

    async def _halt(self) -> None:
        if self._node is None or self._state() != "OPERATION ENABLED":
            return
        await self._send_controlword(State402.CW_OPERATION_ENABLED | _CW_HALT)

    async def _fresh_feedback(self) -> None:
        stale_s = 3 * self.config.tpdo_period_s + 0.05
        while True:
            self._raise_latched(allow_fault=True)
            if self._statusword is not None and time.monotonic() - self._feedback_s <= stale_s:
                return
            event = self._changed
            await event.wait()

    async def _position_deg(self) -> float:
        await self._fresh_feedback()
        return self._position_counts / self.config.counts_per_deg

    async def _status(self) -> FenceStatus:
        await self._fresh_feedback()
        sw = self._statusword or 0
        state = AxisState(self._state())
        fault_code: int | None = None
        if self._fault is not None:
            fault_code = self._fault.code
        elif state in (AxisState.FAULT, AxisState.FAULT_REACTION_ACTIVE):
            fault_code = 0
        moving = state is AxisState.OPERATION_ENABLED and not sw & _SW_TARGET_REACHED
        return FenceStatus(
            state=state,
            position_deg=self._position_counts / self.config.counts_per_deg,
            homed=self._homed,
            moving=moving,
            fault_code=fault_code,
            timestamp_s=self._feedback_s,
        )

